// Shared by the full-transport fit's module tests: a small photograph of the full model.
#pragma once
#include <array>
#include <cmath>
#include <string>
#include <vector>

#include "fit_mask.h"
#include "forward_model.h"
#include "full_model.h"
#include "full_transport.h"
#include "scene.h"
#include "test_support.h"

namespace dilute::testing {

// The optimiser's coordinates of a medium (log sigma, log beta, atanh g).
inline fit::full::Params params(double sigma, double beta, double g) { return {std::log(sigma), std::log(beta), std::atanh(g)}; }

// The modules' tests' medium (moderate: higher orders 30-50 % of the light at rho >= 5 mm) and
// all three channels.
inline const Medium kTruth{{0.01, 0.02, 0.005}, {0.006, 0.015, 0.004}, {0.6, 0.3, -0.4}};
inline constexpr std::array<bool, 3> kAll{true, true, true};

// The paper's tank seen at 32^2 with a centred bulb whose channels differ in intensity (so the
// model's per-channel scaling to the brightest is in play), its media, and an image of the full
// model at `truth` on a seed of its own.
struct Photograph {
  Scene scene;
  fit::FullTransportOptions ft;
  RgbImage image;
  std::vector<uint8_t> mask;
};
inline Photograph photograph(const Medium& truth) {
  Photograph u;
  u.scene = load_scene(std::string(DILUTE_SOURCE_DIR) + "/examples/tank_centre.json");
  u.scene.camera.pixels = {32, 32};
  u.scene.camera.mm_per_pixel = 300.0 / 32;
  u.scene.source.intensity = {1.0, 0.7, 1.3};
  u.scene.medium = truth;
  ForwardModel fm(context(), u.scene, Precision::FP64, default_quadrature(Precision::FP64));
  u.mask = fit::build_mask(u.scene, fm.render(EvalPath::Auto), nullptr, 3 * u.scene.camera.mm_per_pixel).mask;
  fit::FullTransportOptions image_ft;
  image_ft.photons = 1 << 16;
  image_ft.seed = 77;
  u.image = fit::full_transport_prediction(fm, u.mask, image_ft, truth);
  for (size_t k = 0; k < u.mask.size(); ++k) u.mask[k] = u.mask[k] && std::isfinite(u.image.channel[0][k]);
  u.ft.seed = 5;
  return u;
}

}  // namespace dilute::testing
