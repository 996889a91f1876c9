// Monte Carlo throughput: one benchmark per question (STYLE.md).
//   BM_Linearisation/<medium>/<way> - the full-transport fit's outer step at 2^17 photons (forced
//     collisions, reference sampling, 64 tent bins): a medium and its derivatives in log sigma,
//     log beta, atanh g, by central differences of seven media traced alone (group1) or along
//     one shared path (group7; bit for bit the same), or by tangents along the medium's paths
//     (the differences' limit). Compare the times: the same question answered. /sphere5: the
//     tangents with a frosted bulb of radius 5 mm (photons leave its surface, and it absorbs
//     what returns) instead of the point. /value: the medium's value alone on the same photons
//     (no tangents: what the fit's comparisons of two points at 4x-16x the photons run,
//     FullModel::linearize_value) - against /tangents, what the slopes cost on top.
//   BM_StartGrid/<way> - a grid shaped as the full-transport fit's coarse start (13 sigmas x
//     10 g x 8 albedo nodes, 2^14 photons each): every medium traced alone (group1, what the fit
//     runs), or each (sigma, g)'s eight albedos along one path (group8; bit for bit the same).
//   BM_CameraLobe/<medium>/<lobe> - the same outer step (tangents) with the camera lobe
//     (MonteCarloSettings::camera_lobe_percent) off and at its default, and for media at g
//     0.75-0.88 (below the default ramp's start, 0.9) with the ramp from 0.6: time, and the
//     median and worst relative standard error of the higher orders' bins - what the lobe buys
//     and what it costs (error x sqrt(time) is the figure of merit: lower is better).
// Figures and how to read them: docs/PERFORMANCE.md.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <vector>

#include "bench_support.h"
#include "monte_carlo.h"

namespace {

using namespace dilute;

// The full-transport fit's set-up: the tank's centre (the radial bins' symmetry), 64 bins
// 2-150 mm, forced collisions in a reference medium, tent bins.
Scene centred_tank() {
  Scene scene = bench::tank_scene(64, 64);
  scene.source.position_mm = {150, 150, 125};
  return scene;
}

MonteCarloSettings fit_settings(uint64_t photons) {
  MonteCarloSettings s;
  s.photons = photons;
  s.bins = 64;
  s.rho_min_mm = 2, s.rho_max_mm = 150;
  s.tent = s.forced = s.reference = true;
  return s;
}

// group 0: tangents; -1: the value alone.
void BM_Linearisation(benchmark::State& state, double sigma, double albedo, double g, int group, double radius_mm = 0) {
  Scene scene = centred_tank();
  if (radius_mm > 0) scene.source.kind = Source::Kind::Sphere, scene.source.radius_mm = radius_mm, scene.source.samples = {8, 8};
  MonteCarloSettings s = fit_settings(1 << 17);
  s.group = std::max(group, 1);
  s.tangents = group == 0;
  // The fit's seven: the point, then +-2 % in sigma, beta and atanh g, one reference.
  std::vector<SweepMedium> media;
  auto add = [&](double sg, double b, double gg) { media.push_back({sg, std::min(b, sg), gg, sigma, g}); };
  add(sigma, albedo * sigma, g);
  if (group > 0)
    for (double h : {0.02, -0.02}) {
      add(sigma * std::exp(h), albedo * sigma, g);
      add(sigma, albedo * sigma * std::exp(h), g);
      add(sigma, albedo * sigma, std::tanh(std::atanh(g) + h));
    }
  run_monte_carlo_sweep(bench::context(), scene, media, s);  // warm-up: the pipeline compiles
  for (auto _ : state) benchmark::DoNotOptimize(run_monte_carlo_sweep(bench::context(), scene, media, s).data());
  state.counters["traced photons/s"] =
      benchmark::Counter(double(s.photons) * media.size() * state.iterations(), benchmark::Counter::kIsRate);
}

void BM_StartGrid(benchmark::State& state, int group) {
  const Scene scene = centred_tank();
  MonteCarloSettings s = fit_settings(1 << 14);
  s.group = group;
  std::vector<SweepMedium> media;
  for (int i = 0; i < 13; ++i)
    for (int j = 0; j < 10; ++j)
      for (double w : {0.05, 0.15, 0.3, 0.5, 0.7, 0.85, 0.95, 1.0}) {
        const double sigma = 1e-4 * std::pow(1e3, i / 12.0), g = -0.8 + 1.75 * j / 9.0;
        media.push_back({sigma, w * sigma, g, sigma, g});
      }
  run_monte_carlo_sweep(bench::context(), scene, media, s);
  for (auto _ : state) benchmark::DoNotOptimize(run_monte_carlo_sweep(bench::context(), scene, media, s).data());
  state.counters["media/s"] = benchmark::Counter(double(media.size()) * state.iterations(), benchmark::Counter::kIsRate);
}

void BM_CameraLobe(benchmark::State& state, double sigma, double albedo, double g, int lobe_percent, double from_g) {
  const Scene scene = centred_tank();
  MonteCarloSettings s = fit_settings(1 << 17);
  s.tangents = true;
  s.camera_lobe_percent = lobe_percent;
  s.camera_lobe_from_g = from_g;
  const std::vector<SweepMedium> media = {{sigma, albedo * sigma, g, sigma, g}};
  run_monte_carlo_sweep(bench::context(), scene, media, s);
  std::vector<MonteCarloProfile> out;
  double seconds = 0;
  for (auto _ : state) {
    const auto t0 = std::chrono::steady_clock::now();
    out = run_monte_carlo_sweep(bench::context(), scene, media, s);
    seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    benchmark::DoNotOptimize(out.data());
  }
  std::vector<double> rel;
  for (size_t b = 0; b < out[0].radiance[1].size(); ++b)
    if (out[0].radiance[1][b] > 0) rel.push_back(out[0].std_error[1][b] / out[0].radiance[1][b]);
  std::sort(rel.begin(), rel.end());
  const double median = rel.empty() ? 0 : rel[rel.size() / 2], worst = rel.empty() ? 0 : rel.back();
  state.counters["median rel se %"] = 100 * median;
  state.counters["worst rel se %"] = 100 * worst;
  state.counters["median se x sqrt(s)"] = 100 * median * std::sqrt(seconds / std::max<double>(double(state.iterations()), 1));
}

}  // namespace

BENCHMARK_CAPTURE(BM_StartGrid, group1, 1)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_StartGrid, group8, 8)->Unit(benchmark::kMillisecond)->UseRealTime();

// Sea water (Table 1 dilution, G) and a milk-like medium (albedo ~ 1, g ~ 0.9: long paths).
BENCHMARK_CAPTURE(BM_Linearisation, sea_water/group1, 0.0336, 0.0718, 0.842, 1)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Linearisation, sea_water/group7, 0.0336, 0.0718, 0.842, 7)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Linearisation, sea_water/tangents, 0.0336, 0.0718, 0.842, 0)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Linearisation, sea_water/value, 0.0336, 0.0718, 0.842, -1)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Linearisation, milk/group1, 0.03, 0.999, 0.9, 1)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Linearisation, milk/group7, 0.03, 0.999, 0.9, 7)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Linearisation, milk/tangents, 0.03, 0.999, 0.9, 0)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Linearisation, milk/value, 0.03, 0.999, 0.9, -1)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Linearisation, sea_water/tangents/sphere5, 0.0336, 0.0718, 0.842, 0, 5.0)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Linearisation, milk/tangents/sphere5, 0.03, 0.999, 0.9, 0, 5.0)->Unit(benchmark::kMillisecond)->UseRealTime();

// A dense milk-like medium at g 0.96 (the lobe at its full 10 %) and beer's R (g 0.969, albedo
// 0.32); then below the default ramp: dense at g 0.85 and 0.88, sigma 0.01 albedo 0.9 at g 0.75.
BENCHMARK_CAPTURE(BM_CameraLobe, dense_g096/off, 0.03, 0.999, 0.96, 0, 0.9)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_CameraLobe, dense_g096/10, 0.03, 0.999, 0.96, 10, 0.9)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_CameraLobe, beer_R/off, 0.001535, 0.322, 0.969, 0, 0.9)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_CameraLobe, beer_R/10, 0.001535, 0.322, 0.969, 10, 0.9)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_CameraLobe, dense_g088/default, 0.03, 0.999, 0.88, 10, 0.9)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_CameraLobe, dense_g088/10_from_0.6, 0.03, 0.999, 0.88, 10, 0.6)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_CameraLobe, dense_g085/default, 0.03, 0.999, 0.85, 10, 0.9)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_CameraLobe, dense_g085/10_from_0.6, 0.03, 0.999, 0.85, 10, 0.6)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_CameraLobe, g075/default, 0.01, 0.9, 0.75, 10, 0.9)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_CameraLobe, g075/10_from_0.6, 0.01, 0.9, 0.75, 10, 0.6)->Unit(benchmark::kMillisecond)->UseRealTime();

BENCHMARK_MAIN();
