// The scene: tank, source, medium, phase model, camera, effects (docs/SCENE.md).
// Millimetres and mm^-1 throughout (DESIGN.md §1).
#pragma once
#include <array>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json_fwd.hpp>

namespace dilute {

using Rgb = std::array<double, 3>;

struct Tank {
  std::array<double, 3> size_mm{300, 300, 250};  // W (x), H (y), D (z)
};

// L(Q) = L0 (1 + sum_k coefficients[k] mu^k), mu = n(Q) . axis; empty = uniform.
struct Emission {
  std::array<double, 3> axis{0, 0, -1};
  std::vector<double> coefficients;
  bool uniform() const;
  // Whether the emission keeps the scene symmetric about the z line through the source.
  bool symmetric_about_z() const;
};

struct Source {
  enum class Kind { Point, Sphere } kind = Kind::Point;
  std::array<double, 3> position_mm{0, 150, 125};
  Rgb intensity{1, 1, 1};  // far-field intensity I0 (W/sr); for a sphere pi r^2 L
  double radius_mm = 0;
  std::array<int, 2> samples{10, 10};  // sphere: cap samples in polar angle x azimuth
  Emission emission;
};

struct Medium {
  Rgb extinction{0, 0, 0};  // sigma, mm^-1
  Rgb scattering{0, 0, 0};  // beta, mm^-1
  Rgb g{0, 0, 0};
};

struct Phase {
  enum class Model { HG, HGLegendre } model = Model::HG;
  int terms = 0;  // hg-legendre only: N <= 99
};

struct Camera {
  std::array<int, 2> pixels{512, 512};
  double mm_per_pixel = 0.5859375;
  std::array<double, 2> origin_mm{0, 0};
};

struct Effects {
  bool single = true;
  bool direct = false;
  bool multiple = false;   // all orders >= 2 (Monte Carlo): single + multiple = all orders
  bool automatic = false;  // "auto": single (+ direct for a bulb) always, multiple where it matters
};

struct Scene {
  Tank tank;
  Source source;
  std::optional<Medium> medium;
  Phase phase;
  Camera camera;
  Effects effects;
  std::string origin;  // file it came from, for messages

  // Radially symmetric about the source's z line, so one profile E(rho) describes the image.
  bool symmetric() const;
  // The largest disc about the source's axis that lies on the tank's x-y face, mm (radial
  // Monte Carlo bins beyond it would not be whole annuli).
  double face_disc_radius_mm() const;
  // How near camera pixel (i, j)'s square comes to the source's axis (mm; 0 where it holds it).
  double pixel_distance_to_source_mm(int i, int j) const;
  const Medium& require_medium() const;  // InputError when the scene has none
};

// Parses and validates; throws InputError("ORIGIN: key: problem").
Scene parse_scene(const nlohmann::json& j, const std::string& origin);
// The same from JSON text; `origin` names it in errors (the fuzzer's entry point).
Scene parse_scene_text(std::string_view text, const std::string& origin);
Scene load_scene(const std::string& path);
// Validates a medium against the scene's rules (used for fitted or material media too).
void validate_medium(const Medium& m, const std::string& where);

}  // namespace dilute
