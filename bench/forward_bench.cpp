// Forward-model throughput: one benchmark per question (STYLE.md).
//   BM_Render/<path>/<precision>/<W>x<H>  - a whole three-channel image, pixels/s
//   BM_Lines/<precision>                 - lines of sight, integrand evaluations/s
//   BM_Source/<source>/<precision>/<medium> - a 512 x 512 image of the tank lit at its centre
//     by the point or a frosted bulb of radius 5 mm (8 x 8 cap samples), the milk-like medium
//     (g 0.85-0.9) or the same at g 0.5: what the bulb's area costs (radial path)
// Figures and how to read them: docs/PERFORMANCE.md.
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>

#include "bench_support.h"
#include "forward_model.h"
#include "vulkan_context.h"

namespace {

using namespace dilute;

using bench::context;

using bench::tank_scene;

void BM_Render(benchmark::State& state, EvalPath path, Precision precision, int width, int height) {
  ForwardModel fm(context(), tank_scene(width, height), precision, default_quadrature(precision));
  RgbImage img;
  fm.render(path, img);  // warm-up: pipelines compile at first use, memory is first touched
  for (auto _ : state) {
    fm.render(path, img);
    benchmark::DoNotOptimize(img.channel[0].data());
  }
  state.counters["pixels/s"] =
      benchmark::Counter(double(width) * height * state.iterations(), benchmark::Counter::kIsRate);
}

void BM_Lines(benchmark::State& state, Precision precision) {
  ForwardModel fm(context(), tank_scene(512, 512), precision, default_quadrature(precision));
  std::vector<std::array<double, 2>> offsets(1 << 16);
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-1, 1);
  for (auto& o : offsets) {
    double rho = std::exp(std::log(0.5) + (std::log(300.0) - std::log(0.5)) * 0.5 * (u(rng) + 1));
    double a = 3.14159 * u(rng);
    o = {rho * std::cos(a), rho * std::sin(a)};
  }
  fm.trace(offsets);
  double evaluations = 0;
  const int nodes = default_quadrature(precision).panel_nodes;
  for (auto _ : state) {
    auto lines = fm.trace(offsets);
    // A point source's loop count is panels * (1 + nodes): the integrand runs nodes times per
    // panel, once per channel.
    for (const auto& l : lines) evaluations += 3 * l.loops * nodes / (nodes + 1.0);
  }
  state.counters["lines/s"] = benchmark::Counter(double(offsets.size()) * state.iterations(), benchmark::Counter::kIsRate);
  state.counters["evaluations/s"] = benchmark::Counter(evaluations, benchmark::Counter::kIsRate);
}

// radius_mm 0: the point; g below -1: tank_scene's g.
void BM_Source(benchmark::State& state, Precision precision, double radius_mm, double g) {
  Scene s = tank_scene(512, 512);
  s.source.position_mm = {150, 150, 125};
  s.camera.origin_mm = {0, 0};
  if (radius_mm > 0) s.source.kind = Source::Kind::Sphere, s.source.radius_mm = radius_mm, s.source.samples = {8, 8};
  if (g >= -1) s.medium->g = {g, g, g};
  ForwardModel fm(context(), s, precision, default_quadrature(precision));
  RgbImage img;
  fm.render(EvalPath::Radial, img);
  for (auto _ : state) {
    fm.render(EvalPath::Radial, img);
    benchmark::DoNotOptimize(img.channel[0].data());
  }
  state.counters["pixels/s"] = benchmark::Counter(512.0 * 512 * state.iterations(), benchmark::Counter::kIsRate);
}

}  // namespace

BENCHMARK_CAPTURE(BM_Lines, fp32, Precision::FP32)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(1.0);
BENCHMARK_CAPTURE(BM_Lines, fp64, Precision::FP64)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(1.0);
BENCHMARK_CAPTURE(BM_Render, radial/fp32/512x512, EvalPath::Radial, Precision::FP32, 512, 512)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Render, radial/fp64/512x512, EvalPath::Radial, Precision::FP64, 512, 512)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Render, pixel/fp32/512x512, EvalPath::Pixel, Precision::FP32, 512, 512)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Render, pixel/fp64/512x512, EvalPath::Pixel, Precision::FP64, 512, 512)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Render, radial/fp32/3504x2336, EvalPath::Radial, Precision::FP32, 3504, 2336)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Render, radial/fp64/3504x2336, EvalPath::Radial, Precision::FP64, 3504, 2336)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Render, pixel/fp32/3504x2336, EvalPath::Pixel, Precision::FP32, 3504, 2336)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(1);
BENCHMARK_CAPTURE(BM_Render, pixel/fp64/3504x2336, EvalPath::Pixel, Precision::FP64, 3504, 2336)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(1);

BENCHMARK_CAPTURE(BM_Source, point/fp64/milk, Precision::FP64, 0.0, -2.0)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Source, sphere5/fp64/milk, Precision::FP64, 5.0, -2.0)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Source, point/fp64/g0.5, Precision::FP64, 0.0, 0.5)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Source, sphere5/fp64/g0.5, Precision::FP64, 5.0, 0.5)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Source, point/fp32/milk, Precision::FP32, 0.0, -2.0)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Source, sphere5/fp32/milk, Precision::FP32, 5.0, -2.0)->Unit(benchmark::kMillisecond)->UseRealTime();

BENCHMARK_MAIN();
