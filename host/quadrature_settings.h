// Every knob that trades accuracy for time in the forward model, in one plain struct.
#pragma once
#include <optional>
#include <string>

#include "shader_library.h"

namespace dilute {

struct QuadratureSettings {
  int panel_nodes = 8;            // Gauss-Legendre nodes per panel (<= 32)
  double panel_step = 1.0;        // panel size in grading units (log(t + grade) per panel)
  double exp_stretch = 4.0;       // e-folds of attenuation one panel may span
  double cutoff = 40.0;           // the integral stops after this many e-folds (e^-40 = 4e-18)
  double legendre_density = 0.5;  // panels per unit of N * a (truncated Legendre only)
  double footprint_tol = 1e-6;    // pixel-footprint averaging tolerance (relative)
  double far_tol = 1e-9;          // sphere: far-field form where its error estimate is below this
  int radial_bins = 2048;         // radial profile length (radial path images)
  bool allow_fp32_legendre = false;  // keep float32 for hg-legendre (ill-conditioned; tests only)
  bool operator==(const QuadratureSettings&) const = default;
};

// Defaults that meet the accuracy floor of each precision (docs/PERFORMANCE.md).
QuadratureSettings default_quadrature(Precision p);

// `--quality fast|balanced|exact`: points on the measured accuracy-versus-time front
// (`dilute-bench accuracy`, docs/PERFORMANCE.md). Unknown names: nullopt.
struct QualityPreset {
  Precision precision;
  QuadratureSettings quadrature;
};
std::optional<QualityPreset> quality_preset(const std::string& name);

}  // namespace dilute
