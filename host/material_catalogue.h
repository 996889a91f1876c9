// The paper's Table 1 (data/table1.json, embedded at build time) plus the user's catalogue,
// concentration scaling (paper Eq. 8), mixtures (Eq. 9-10) and renderer export.
#pragma once
#include <array>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "scene.h"

namespace dilute {

using OptRgb = std::array<std::optional<double>, 3>;  // g: null where beta = 0 (undefined)

struct Material {
  std::string name;
  std::optional<double> volume;  // as printed, in volume_unit; none: measured undiluted
  std::string volume_unit;       // ml, tsp, tbsp, cup
  Rgb extinction{}, scattering{};  // mm^-1 at the measured dilution
  OptRgb g;
  double rms_error_percent = 0;
  bool user = false;  // from the user's catalogue
};

// A medium at some volume fraction of the undiluted material (1 = undiluted).
struct MediumDescription {
  std::string name;
  double fraction = 1;
  Rgb extinction{}, scattering{}, absorption{};
  OptRgb g;
  Medium medium() const;  // for a scene (undefined g -> 0: it multiplies beta = 0)
};

constexpr double kTankLitres = 23;
double volume_ml(double volume, const std::string& unit);  // US customary tsp/tbsp/cup
double measured_fraction(const Material& m);              // V / 23 l, or 1 when undiluted

const std::vector<Material>& table1();
// Table 1 plus the user's catalogue ($DILUTE_MATERIALS, else ~/.config/dilute/materials.json).
std::vector<Material> catalogue();
std::string user_catalogue_path();
// Case-insensitive, exact or unique prefix; InputError listing the close names otherwise.
const Material& find_material(const std::vector<Material>& all, const std::string& name);

MediumDescription at_fraction(const Material& m, double fraction);
// Undiluted components mixed by volume parts (Eq. 9: volume-weighted sigma, beta, kappa;
// Eq. 10: g weighted by volume x beta), then diluted to `fraction` of the mixture.
MediumDescription mix(const std::vector<std::pair<const Material*, double>>& parts, double fraction);

std::string to_json(const MediumDescription& d);
// scale: scene units per mm (mm: 1, m: 1000) - renderers multiply coefficients by it.
std::string to_pbrt(const MediumDescription& d, double scale, const std::string& unit);
std::string to_mitsuba(const MediumDescription& d, double scale, const std::string& unit);

// Appends a fitted result (RESULT.json) to the user catalogue as NAME measured at volume_ml.
void save_fit_result(const std::string& result_path, const std::string& name, std::optional<double> volume_ml,
                     const std::string& catalogue_path);

}  // namespace dilute
