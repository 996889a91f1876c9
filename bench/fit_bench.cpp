// The fit's cost and its parts (issue 3): loading a half-float RGB EXR, masking, one device
// evaluation (profile + per-pixel reduction), and the end-to-end fit.
//   BM_LoadHalfExr/<W>x<H>, BM_Mask/<W>x<H>, BM_Evaluation/<W>x<H>, BM_Fit/<W>x<H>
//   BM_EvaluationSource/<point|sphere5>/<N>x<N>: one LM evaluation with the source at the
//   tank's centre, the point or a 5 mm bulb (8 x 8 cap samples), the fit's default mask.
#include <benchmark/benchmark.h>

#include <ImfRgbaFile.h>

#include <filesystem>

#include "estimator.h"
#include "exr_io.h"
#include "fit_mask.h"
#include "bench_support.h"
#include "forward_model.h"
#include "noise.h"

namespace {

using namespace dilute;

using bench::context;

Scene tank_scene(int w, int h) { return bench::tank_scene(w, h, 1e4); }  // half-float range

// A noisy synthetic photograph as a half-float RGBA EXR (what an HDR merge writes).
std::string half_exr(int width, int height) {
  std::string path = (std::filesystem::temp_directory_path() / ("dilute_fit_bench_v2_" + std::to_string(width) + ".exr")).string();
  if (std::filesystem::exists(path)) return path;
  ForwardModel fm(context(), tank_scene(width, height), Precision::FP64, default_quadrature(Precision::FP64));
  RgbImage img = fm.render(EvalPath::Radial);
  add_noise(img, NoiseModel{NoiseModel::Kind::Poisson, 1e5}, 1);  // ~1e6 photons at the brightest pixel
  std::vector<Imf::Rgba> px(size_t(width) * height);
  for (size_t k = 0; k < px.size(); ++k) px[k] = Imf::Rgba(img.channel[0][k], img.channel[1][k], img.channel[2][k], 1.0f);
  Imf::RgbaOutputFile out(path.c_str(), width, height, Imf::WRITE_RGBA);
  out.setFrameBuffer(px.data(), 1, width);
  out.writePixels(height);
  return path;
}

void BM_LoadHalfExr(benchmark::State& state, int w, int h) {
  std::string path = half_exr(w, h);
  for (auto _ : state) benchmark::DoNotOptimize(read_rgb_exr(path).channel[0].data());
}

void BM_Mask(benchmark::State& state, int w, int h) {
  RgbImage img = read_rgb_exr(half_exr(w, h));
  Scene s = tank_scene(w, h);
  for (auto _ : state) benchmark::DoNotOptimize(fit::build_mask(s, img, nullptr, 3 * s.camera.mm_per_pixel).used);
}

// One optimiser step: with the derivatives (an LM step) or without (a simplex step).
void BM_Evaluation(benchmark::State& state, int w, int h, bool derivatives) {
  RgbImage img = read_rgb_exr(half_exr(w, h));
  Scene s = tank_scene(w, h);
  ForwardModel fm(context(), s, Precision::FP64, default_quadrature(Precision::FP64));
  fm.upload_measurement(img, fit::build_mask(s, img, nullptr, 3 * s.camera.mm_per_pixel).mask);
  fm.reduce(Weighting::Poisson, 1e-12, false, derivatives);
  for (auto _ : state) benchmark::DoNotOptimize(fm.reduce(Weighting::Poisson, 1e-12, false, derivatives)[0].ER);
  state.counters["pixels/s"] = benchmark::Counter(double(w) * h * state.iterations(), benchmark::Counter::kIsRate);
}

// What a bulb costs a fit evaluation (its profile's radii start at the used pixels, outside the
// bulb's radius + 3 pixels, so the cap is traced only there); a noise-free rendering as data.
void BM_EvaluationSource(benchmark::State& state, double radius_mm, int n) {
  Scene s = tank_scene(n, n);
  s.source.position_mm = {150, 150, 125};
  s.camera.origin_mm = {0, 0};
  if (radius_mm > 0) s.source.kind = Source::Kind::Sphere, s.source.radius_mm = radius_mm, s.source.samples = {8, 8};
  ForwardModel fm(context(), s, Precision::FP64, default_quadrature(Precision::FP64));
  const RgbImage img = fm.render(EvalPath::Radial);
  fm.upload_measurement(img, fit::build_mask(s, img, nullptr, radius_mm + 3 * s.camera.mm_per_pixel).mask);
  fm.set_medium(Medium{{0.012, 0.012, 0.015}, {0.011, 0.011, 0.013}, {0.85, 0.85, 0.8}});  // near, not at, the truth
  fm.reduce(Weighting::Poisson, 1e-12);
  for (auto _ : state) benchmark::DoNotOptimize(fm.reduce(Weighting::Poisson, 1e-12)[0].ER);
  state.counters["projected"] = fm.last_reduce_projected() ? 1 : 0;
}

void BM_Fit(benchmark::State& state, int w, int h) {
  std::string path = half_exr(w, h);
  Scene s = tank_scene(w, h);
  s.medium = Medium{{0.02, 0.02, 0.02}, {0.01, 0.01, 0.01}, {0.5, 0.5, 0.5}};  // a start, not the truth
  int evaluations = 0;
  for (auto _ : state) {
    RgbImage img = read_rgb_exr(path);
    auto mask = fit::build_mask(s, img, nullptr, 3 * s.camera.mm_per_pixel);
    ForwardModel fm(context(), s, Precision::FP64, default_quadrature(Precision::FP64));
    fit::FitResult r = fit::fit_image(fm, img, mask.mask, fit::FitOptions{});
    evaluations = r.channels[0].iterations;
    benchmark::DoNotOptimize(r.channels[0].extinction);
  }
  state.counters["lm_iterations_R"] = evaluations;
}

}  // namespace

BENCHMARK_CAPTURE(BM_LoadHalfExr, 512x512, 512, 512)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_LoadHalfExr, 3504x2336, 3504, 2336)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
BENCHMARK_CAPTURE(BM_Mask, 512x512, 512, 512)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Mask, 3504x2336, 3504, 2336)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
BENCHMARK_CAPTURE(BM_Evaluation, 512x512, 512, 512, true)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Evaluation, 512x512_no_derivatives, 512, 512, false)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Evaluation, 3504x2336, 3504, 2336, true)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(2);
BENCHMARK_CAPTURE(BM_EvaluationSource, point/64x64, 0.0, 64)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_EvaluationSource, sphere5/64x64, 5.0, 64)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_EvaluationSource, point/512x512, 0.0, 512)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_EvaluationSource, sphere5/512x512, 5.0, 512)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_Fit, 512x512, 512, 512)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(1);
BENCHMARK_CAPTURE(BM_Fit, 3504x2336, 3504, 2336)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(1);

BENCHMARK_MAIN();
