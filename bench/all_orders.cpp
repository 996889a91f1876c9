#include "all_orders.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>

#include "forward_model.h"
#include "monte_carlo.h"
#include "noise.h"
#include "radial_interpolation.h"

namespace dilute::bench {

// Poisson noise at an exposure where the median lit pixel (all channels) collects 1e4
// photo-electrons (1 %), as a well-exposed HDR photograph (a channel where nothing scatters
// stays dark).
void expose(RgbImage& img, uint64_t seed) {
  std::vector<float> v;
  for (const auto& ch : img.channel)
    for (float x : ch)
      if (std::isfinite(x) && x > 0) v.push_back(x);
  if (v.empty()) return;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  add_noise(img, NoiseModel{NoiseModel::Kind::Poisson, 1e4 / double(v[v.size() / 2])}, seed);
}

// All orders per pixel: the analytic single scattering (float64) plus the Monte Carlo's
// multiple scattering from its radial profile (64 log bins from just inside the reports'
// exclusion of 3 pixels around the source, spread over the pixel centres by
// radial_interpolation.h). Per-pixel tallies would be firefly-dominated at these photon counts
// (a collision next to a pixel's line of sight with g ~ 0.9 adds ~60x the pixel's value); the
// radial profile of multiple scattering is smooth. Pixels beyond the largest disc on the tank's face
// (where the walls break the symmetry) are NaN: the fit's mask leaves them out.
RgbImage multiple_only_image(vk::Context& ctx, Scene scene, const Medium& m, uint64_t photons, uint32_t seed) {
  scene.medium = m;
  const auto& sp = scene.source.position_mm;
  const double room = scene.face_disc_radius_mm();
  MonteCarloSettings set;
  set.photons = photons;
  set.bins = 64;
  // From 0.9 x the 3 pixels every report's mask leaves out around the source (its first centre
  // still inside them). From 0.5 mm instead the bins were 2.4x wider at 64^2, and log-log between
  // their centres bent the profile near the wall: -0.3 % at rho 125-140 mm, +0.35 % beyond,
  // against the fit's tent bins on the same paths (espresso, 2026-12-14): most of espresso's
  // +0.6..1.0 % in the full fit's sigma at 2^26 photons (docs/FULL_TRANSPORT.md). From here
  // within +-0.11 % beyond 18 mm, nothing at the wall (`dilute-bench bins`).
  set.rho_min_mm = 0.9 * 3 * scene.camera.mm_per_pixel;
  set.rho_max_mm = room;
  // Forced collisions (same expectation, tests/full_transport_test.cpp checks them against the
  // analog estimator): in a thin medium most analog photons leave the tank unscattered, and at
  // 2^24 of them the higher orders of "outside 1" (sigma L 0.15) carried a 7 % Monte Carlo error
  // in total (~50 % per bin), 0.4 % forced, for twice the time. That noise is the benchmark's,
  // not a photograph's, and it had moved the fits by up to 4 reported sd (2026-12-14).
  set.forced = true;
  const auto& cam = scene.camera;
  RgbImage img;
  img.width = cam.pixels[0], img.height = cam.pixels[1];
  for (int c = 0; c < 3; ++c) {
    img.channel[c].assign(size_t(img.width) * img.height, 0.0f);
    set.channel = c;
    set.seed = seed + 7919u * uint32_t(c);  // channels of a grey medium are independent draws
    if (!(m.scattering[c] > 0)) continue;
    const MonteCarloProfile mc = run_monte_carlo(ctx, scene, set);
    // Annulus bins: centres at the log-midpoints of their edges.
    const double e0 = std::log(mc.rho_edges_mm[0]), e1 = std::log(mc.rho_edges_mm[1]);
    const LogRadialGrid grid{0.5 * (e0 + e1), e1 - e0, set.bins, std::log(room)};
    const auto& v = mc.radiance[1];
    for (int j = 0; j < cam.pixels[1]; ++j)
      for (int i = 0; i < cam.pixels[0]; ++i) {
        const double rho = std::hypot(cam.origin_mm[0] + (i + 0.5) * cam.mm_per_pixel - sp[0],
                                      cam.origin_mm[1] + (j + 0.5) * cam.mm_per_pixel - sp[1]);
        float& px = img.channel[c][size_t(j) * cam.pixels[0] + i];
        if (rho > room) {
          px = std::numeric_limits<float>::quiet_NaN();
          continue;
        }
        // The near-source pixels inside the first centre (no fit uses them) held.
        const RadialPosition at = locate(grid, rho);
        px = float(interpolate_log_log(v[at.k0], v[at.k0 + 1], at.t));
      }
  }
  return img;
}

RgbImage all_orders_image(vk::Context& ctx, Scene scene, const Medium& m, uint64_t photons, uint32_t seed) {
  scene.medium = m;
  scene.effects = {true, scene.source.kind == Source::Kind::Sphere, false, false};
  ForwardModel fm(ctx, scene, Precision::FP64, default_quadrature(Precision::FP64));
  RgbImage img = fm.render(EvalPath::Auto);
  const RgbImage multiple = multiple_only_image(ctx, scene, m, photons, seed);
  for (int c = 0; c < 3; ++c)
    for (size_t i = 0; i < img.channel[c].size(); ++i) img.channel[c][i] += multiple.channel[c][i];
  return img;
}

}  // namespace dilute::bench
