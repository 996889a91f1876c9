#include "all_orders.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>

#include "forward_model.h"
#include "monte_carlo.h"
#include "noise.h"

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
// multiple scattering from its radial profile (64 log bins, interpolated log-log at the pixel
// centres). Per-pixel tallies would be firefly-dominated at these photon counts (a collision
// next to a pixel's line of sight with g ~ 0.9 adds ~60x the pixel's value); the radial
// profile of multiple scattering is smooth. Pixels beyond the largest disc on the tank's face
// (where the walls break the symmetry) are NaN: the fit's mask leaves them out.
RgbImage multiple_only_image(vk::Context& ctx, Scene scene, const Medium& m, uint64_t photons, uint32_t seed) {
  scene.medium = m;
  const auto& sp = scene.source.position_mm;
  const double room = scene.face_disc_radius_mm();
  MonteCarloSettings set;
  set.photons = photons;
  set.seed = seed;
  set.bins = 64;
  set.rho_min_mm = 0.5;
  set.rho_max_mm = room;
  const auto& cam = scene.camera;
  RgbImage img;
  img.width = cam.pixels[0], img.height = cam.pixels[1];
  for (int c = 0; c < 3; ++c) {
    img.channel[c].assign(size_t(img.width) * img.height, 0.0f);
    set.channel = c;
    if (!(m.scattering[c] > 0)) continue;
    const MonteCarloProfile mc = run_monte_carlo(ctx, scene, set);
    std::vector<double> lr, lv;
    for (int b = 0; b < set.bins; ++b) {
      lr.push_back(0.5 * (std::log(mc.rho_edges_mm[b]) + std::log(mc.rho_edges_mm[b + 1])));
      lv.push_back(std::log(std::max(mc.radiance[1][b], 1e-300)));
    }
    for (int j = 0; j < cam.pixels[1]; ++j)
      for (int i = 0; i < cam.pixels[0]; ++i) {
        const double rho = std::hypot(cam.origin_mm[0] + (i + 0.5) * cam.mm_per_pixel - sp[0],
                                      cam.origin_mm[1] + (j + 0.5) * cam.mm_per_pixel - sp[1]);
        float& px = img.channel[c][size_t(j) * cam.pixels[0] + i];
        if (rho > room) {
          px = std::numeric_limits<float>::quiet_NaN();
          continue;
        }
        // Log-log between the two bin centres around rho, and beyond the last centre (the outer
        // half bin holds 8.5 % of the disc's area) along the end pair's line: held constant
        // there, the photograph had too much light near the wall (2026-12-14). Held where an end
        // bin is empty.
        const double u = std::log(std::max(rho, 1e-9));
        const size_t n = lr.size();
        const size_t k0 = std::min<size_t>(size_t(std::max<std::ptrdiff_t>(std::upper_bound(lr.begin(), lr.end(), u) - lr.begin() - 1, 0)), n - 2);
        // Inside the first centre (the near-source pixels no fit uses) held, as before; beyond
        // the last at most the outer half bin (t <= 1.5).
        double t = std::clamp((u - lr[k0]) / (lr[k0 + 1] - lr[k0]), 0.0, 1.5);
        if (!(mc.radiance[1][k0] > 0 && mc.radiance[1][k0 + 1] > 0)) t = std::min(t, 1.0);
        px = float(std::exp(lv[k0] + t * (lv[k0 + 1] - lv[k0])));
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
