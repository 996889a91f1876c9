#include "binning_report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include "atomic_file.h"
#include "errors.h"
#include "material_catalogue.h"
#include "monte_carlo.h"
#include "radial_interpolation.h"
#include "scene.h"
#include "vulkan_context.h"

namespace dilute::bench {

namespace {

// One radial Monte Carlo's multiple scattering and how it is spread over pixel radii.
struct Profile {
  LogRadialGrid grid;
  std::vector<double> m;
  double at(double rho) const {
    const RadialPosition p = locate(grid, rho);
    return interpolate_log_log(m[p.k0], m[p.k0 + 1], p.t);
  }
};

Profile tally(vk::Context& ctx, const Scene& scene, const BinningReportOptions& o, bool tent, double lo, double hi) {
  MonteCarloSettings s;
  s.photons = o.photons;
  s.seed = 5;  // the same for all three: the same paths
  s.channel = o.channel;
  s.bins = 64;
  s.rho_min_mm = lo, s.rho_max_mm = hi;
  s.forced = true;
  s.tent = tent;
  const MonteCarloProfile mc = run_monte_carlo(ctx, scene, s);
  const double e0 = std::log(mc.rho_edges_mm[0]), e1 = std::log(mc.rho_edges_mm[1]);
  // Tent: values at the centres; annulus: bin means put at the log-midpoints (as the photographs do).
  return Profile{LogRadialGrid{tent ? e0 : 0.5 * (e0 + e1), e1 - e0, 64, std::log(hi)}, mc.radiance[1]};
}

}  // namespace

int run_binning_report(const BinningReportOptions& o) {
  vk::Context ctx;
  Scene scene = load_scene(std::string(DILUTE_SOURCE_DIR) + "/examples/tank_centre.json");
  scene.camera.pixels = {o.pixels, o.pixels};
  scene.camera.mm_per_pixel = 300.0 / o.pixels;
  const Material& mat = find_material(table1(), o.medium);
  scene.medium = at_fraction(mat, measured_fraction(mat)).medium();
  const double p = scene.camera.mm_per_pixel, room = scene.face_disc_radius_mm();
  const auto& sp = scene.source.position_mm;
  // The pixels the reports fit: beyond 3 pixels of the source, within the disc on the face.
  std::vector<double> radii;
  double lo = HUGE_VAL;
  for (int j = 0; j < o.pixels; ++j)
    for (int i = 0; i < o.pixels; ++i) {
      const double r = std::hypot(scene.camera.origin_mm[0] + (i + 0.5) * p - sp[0], scene.camera.origin_mm[1] + (j + 0.5) * p - sp[1]);
      if (r >= 3 * p && r <= room) radii.push_back(r), lo = std::min(lo, r);
    }
  std::printf("%s (Table 1 dilution), channel %c: sigma %.6g, beta %.6g, g %.4g mm^-1; %d^2 pixels, %.3g photons, one seed\n",
              o.medium.c_str(), "RGB"[o.channel], scene.medium->extinction[o.channel], scene.medium->scattering[o.channel],
              scene.medium->g[o.channel], o.pixels, double(o.photons));
  const Profile fit = tally(ctx, scene, o, true, 0.999 * lo, room);          // the full-transport fit's tent bins
  const Profile old = tally(ctx, scene, o, false, 0.5, room);                // the photographs' bins until 2026-12-14
  const Profile now = tally(ctx, scene, o, false, 0.9 * 3 * p, room);        // bench/all_orders.cpp's bins now
  const double edges[] = {0, 18, 24, 32, 40, 52, 64, 80, 100, 125, 140, 1e9};
  std::string csv = "rho_from_mm,rho_to_mm,pixels,annulus_from_0.5mm_vs_tent,annulus_from_2.7px_vs_tent\n";
  std::printf("%-14s %7s %26s %26s\n", "rho (mm)", "pixels", "annulus from 0.5 mm / tent", "annulus from 2.7 px / tent");
  for (int q = 0; q + 1 < int(std::size(edges)); ++q) {
    double a = 0, b = 0;
    int n = 0;
    for (double r : radii)
      if (r >= edges[q] && r < edges[q + 1]) {
        const double t = fit.at(r);
        a += old.at(r) / t - 1, b += now.at(r) / t - 1, ++n;
      }
    if (!n) continue;
    const double hi = std::min(edges[q + 1], room);
    std::printf("%5.0f - %5.0f %7d %+25.3f%% %+25.3f%%\n", edges[q], hi, n, 100 * a / n, 100 * b / n);
    char buf[200];
    std::snprintf(buf, sizeof buf, "%g,%g,%d,%.6g,%.6g\n", edges[q], hi, n, a / n, b / n);
    csv += buf;
  }
  write_text_atomically(o.out + "/bins.csv", csv);
  std::printf("wrote %s/bins.csv (means over the pixels of each range of the relative difference of the multiple scattering)\n",
              o.out.c_str());
  return kExitOk;
}

}  // namespace dilute::bench
