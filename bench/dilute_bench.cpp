// dilute-bench accuracy [--quick] --out DIR: what accuracy costs in time. For fixed scenes,
// every knob that trades accuracy for speed is swept alone from the float64 defaults; each
// setting's error (against the float64 adaptive oracle, host/cpu_reference) and time are
// measured in one run, tabulated, written to DIR/accuracy.csv and drawn (DIR/accuracy.png).
#include <CLI/CLI.hpp>
#include <cairo.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <limits>
#include <thread>

#include "all_orders.h"
#include "atomic_file.h"
#include "binning_report.h"
#include "cpu_reference.h"
#include "errors.h"
#include "estimator.h"
#include "fit_mask.h"
#include "full_transport_report.h"
#include "forward_model.h"
#include "monte_carlo.h"
#include "native_kernel.h"
#include "pareto_plot.h"
#include "material_catalogue.h"
#include "noise.h"
#include "peer_fits.h"
#include "png_canvas.h"
#include "profile_plot.h"
#include "track_length_mc.h"
#include "quadrature_settings.h"
#include "vulkan_context.h"

namespace {

using namespace dilute;
using bench::Measurement;
using bench::all_orders_image;
using bench::expose;
using bench::multiple_only_image;

struct Case {
  std::string name;
  Scene scene;
  std::vector<std::array<double, 2>> points;  // tank coordinates (mm) where the error is measured
  std::vector<double> oracle;                 // channel R there
};

Scene base_scene(int pixels, double extent_mm, double sigma, double beta, double g) {
  Scene s;
  s.origin = "accuracy";
  s.source.position_mm = {150, 150, 125};
  s.medium = Medium{{sigma, sigma, sigma}, {beta, beta, beta}, {g, g, g}};
  s.camera.pixels = {pixels, pixels};
  s.camera.mm_per_pixel = extent_mm / pixels;
  s.camera.origin_mm = {150 - 0.5 * extent_mm, 150 - 0.5 * extent_mm};
  return s;
}

// Lines of sight at log-spaced distances from the source (off the pixel grid's axes).
std::vector<std::array<double, 2>> probe_points(double rho_min, double rho_max, int n) {
  std::vector<std::array<double, 2>> out;
  for (int k = 0; k < n; ++k) {
    const double rho = rho_min * std::pow(rho_max / rho_min, k / double(n - 1)), a = 0.3 + 1.1 * k;
    out.push_back({150 + rho * std::cos(a), 150 + rho * std::sin(a)});
  }
  return out;
}

std::vector<Case> cases(int pixels, int probes) {
  std::vector<Case> out;
  out.push_back({"easy (point, g 0.5, sigma 0.01)", base_scene(pixels, 300, 0.01, 0.008, 0.5), probe_points(0.5, 145, probes), {}});
  out.push_back({"hard (point, g 0.99 near the source)", base_scene(pixels, 20, 0.02, 0.019, 0.99), probe_points(0.05, 10, probes), {}});
  Scene sphere = base_scene(pixels, 80, 0.0091, 0.0089, 0.9);
  sphere.source.kind = Source::Kind::Sphere;
  sphere.source.radius_mm = 5;
  out.push_back({"sphere (bulb r 5 mm, g 0.9)", sphere, probe_points(5.5, 40, probes), {}});
  out.push_back({"absorber (sigma 0.05, beta 5e-5)", base_scene(pixels, 300, 0.05, 5e-5, 0.5), probe_points(0.5, 145, probes), {}});
  for (auto& c : out)
    for (auto& p : c.points)
      c.oracle.push_back(reference::scene_radiance(c.scene, 0, p[0] - 150, p[1] - 150, 1e-11));
  return out;
}

double seconds_of(const std::function<void()>& f, int reps) {
  double best = HUGE_VAL;
  for (int r = 0; r < reps; ++r) {
    auto t0 = std::chrono::steady_clock::now();
    f();
    best = std::min(best, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  return best;
}

double max_rel(const std::vector<Rgb>& got, const std::vector<double>& want) {
  double e = 0;
  for (size_t k = 0; k < want.size(); ++k) e = std::max(e, std::abs(got[k][0] - want[k]) / std::abs(want[k]));
  return e;
}

// Largest relative difference of two float32 images over pixels above 1e-9 of the brightest,
// beyond their own rounding (half an ulp each): a difference the float32 output cannot show
// counts as 0, so the figure is the method's error, not the file format's.
double image_rel(const RgbImage& a, const RgbImage& b) {
  double mx = 0, e = 0;
  for (float v : b.channel[0]) mx = std::max(mx, double(v));
  for (size_t k = 0; k < b.channel[0].size(); ++k) {
    const float x = a.channel[0][k], y = b.channel[0][k];
    if (!(y > 1e-9 * mx)) continue;
    const double rounding = 0.5 * (std::nextafter(x, INFINITY) - x) + 0.5 * (std::nextafter(y, INFINITY) - y);
    e = std::max(e, std::max(std::abs(double(x) - y) - rounding, 0.0) / y);
  }
  return e;
}

struct Report {
  std::vector<Measurement> rows;
  void add(const std::string& scene, const std::string& knob, const std::string& setting, double err, double s) {
    rows.push_back({scene, knob, setting, err, s});
    std::printf("  %-28s %-22s %12.3g %10.4f s\n", knob.c_str(), setting.c_str(), err, s);
    std::fflush(stdout);
  }
};

std::string fmt(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%g", v);
  return b;
}

void sweep_model(vk::Context& ctx, const Case& c, bool quick, Report& rep) {
  const bool sphere = c.scene.source.kind == Source::Kind::Sphere;
  const int reps = quick || sphere ? 1 : 3;  // a bulb's per-pixel image takes seconds
  auto measure = [&](const std::string& knob, const std::string& setting, Scene s, Precision p, QuadratureSettings q,
                     EvalPath path) {
    ForwardModel fm(ctx, s, p, q);
    RgbImage img;
    fm.render(path, img);  // warm: pipelines built, memory touched
    const double t = seconds_of([&] { fm.render(path, img); }, reps);
    const double err = max_rel(fm.radiance_at(c.points, EvalPath::Pixel), c.oracle);
    rep.add(c.name, knob, setting, err, t);
  };
  for (Precision p : {Precision::FP32, Precision::FP64})
    measure("precision", precision_name(p), c.scene, p, default_quadrature(p), EvalPath::Pixel);
  const QuadratureSettings d = default_quadrature(Precision::FP64);
  for (int n : quick ? std::vector<int>{3, 8} : std::vector<int>{2, 3, 4, 6, 8, 12}) {
    QuadratureSettings q = d;
    q.panel_nodes = n;
    measure("panel nodes (fp64)", std::to_string(n), c.scene, Precision::FP64, q, EvalPath::Pixel);
  }
  for (double st : quick ? std::vector<double>{2, 0.5} : std::vector<double>{3, 2, 1.5, 1, 0.75, 0.5}) {
    QuadratureSettings q = d;
    q.panel_step = st;
    measure("panel step (fp64)", fmt(st), c.scene, Precision::FP64, q, EvalPath::Pixel);
  }
  for (double st : quick ? std::vector<double>{2} : std::vector<double>{3, 2, 1.5}) {
    QuadratureSettings q = default_quadrature(Precision::FP32);
    q.panel_step = st;
    measure("panel step (fp32)", fmt(st), c.scene, Precision::FP32, q, EvalPath::Pixel);
  }
  if (sphere)
    for (int n : quick ? std::vector<int>{4, 10} : std::vector<int>{3, 4, 6, 8, 10, 12, 16}) {
      Scene s = c.scene;
      s.source.samples = {n, n};
      measure("area samples (fp64)", std::to_string(n) + "x" + std::to_string(n), s, Precision::FP64, d, EvalPath::Pixel);
    }
  // The presets users pick (--quality): the path they get (radial for these scenes); error as
  // for the footprint rule below, against the tight footprint image.
  {
    QuadratureSettings tight = d;
    tight.footprint_tol = 1e-10;
    tight.panel_step = 0.5;
    ForwardModel ref(ctx, c.scene, Precision::FP64, tight);
    RgbImage want = ref.render(EvalPath::Auto);
    for (const char* name : {"fast", "balanced", "exact"}) {
      const QualityPreset pr = *quality_preset(name);
      ForwardModel fm(ctx, c.scene, pr.precision, pr.quadrature);
      RgbImage img;
      fm.render(EvalPath::Auto, img);
      const double t = seconds_of([&] { fm.render(EvalPath::Auto, img); }, reps);
      const double line = max_rel(fm.radiance_at(c.points, EvalPath::Pixel), c.oracle);
      rep.add(c.name, "--quality preset", name, std::max(line, image_rel(img, want)), t);
    }
  }
  // The footprint rule (pixel = average over its footprint, s x s samples where the radiance
  // bends): images against the same image at tolerance 1e-10, radial path.
  double line_err64 = 0;
  {
    ForwardModel fm(ctx, c.scene, Precision::FP64, d);
    line_err64 = max_rel(fm.radiance_at(c.points, EvalPath::Pixel), c.oracle);
  }
  {
    QuadratureSettings tight = d;
    tight.footprint_tol = 1e-10;
    ForwardModel ref(ctx, c.scene, Precision::FP64, tight);
    RgbImage want = ref.render(EvalPath::Radial);
    for (double tol : quick ? std::vector<double>{1e-3, 1e-6} : std::vector<double>{1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8}) {
      QuadratureSettings q = d;
      q.footprint_tol = tol;
      ForwardModel fm(ctx, c.scene, Precision::FP64, q);
      RgbImage img;
      fm.render(EvalPath::Radial, img);
      const double t = seconds_of([&] { fm.render(EvalPath::Radial, img); }, reps);
      rep.add(c.name, "footprint tol (fp64, radial)", fmt(tol), std::max(image_rel(img, want), line_err64), t);
    }
  }
  // The radial path: its lines are the per-pixel path's; its error is the profile's
  // interpolation, measured against the per-pixel image with the same quadrature.
  for (Precision p : {Precision::FP32, Precision::FP64}) {
    ForwardModel ref(ctx, c.scene, p, default_quadrature(p));
    RgbImage pixel_img = ref.render(EvalPath::Pixel);
    const double line_err = max_rel(ref.radiance_at(c.points, EvalPath::Pixel), c.oracle);
    for (int bins : quick ? std::vector<int>{256, 2048} : std::vector<int>{128, 256, 512, 1024, 2048, 4096}) {
      QuadratureSettings q = default_quadrature(p);
      q.radial_bins = bins;
      ForwardModel fm(ctx, c.scene, p, q);
      RgbImage img;
      fm.render(EvalPath::Radial, img);
      const double t = seconds_of([&] { fm.render(EvalPath::Radial, img); }, reps);
      rep.add(c.name, std::string("radial path, bins (") + precision_name(p) + ")", std::to_string(bins),
              std::max(line_err, image_rel(img, pixel_img)), t);
    }
  }
}

// The fit: method and precision, on a noise-free image rendered by the per-pixel float64
// path (so the error includes the fitted model's own); error = worst of sigma, beta (relative)
// and g (absolute) over the channels.
// Monte Carlo photons: the first-order radial profile against the analytic model (the
// float64 oracle averaged over each annulus), worst relative error over the bins, and time.
void sweep_monte_carlo(vk::Context& ctx, bool quick, Report& rep) {
  Scene s = base_scene(128, 300, 0.01, 0.008, 0.5);
  MonteCarloSettings set;
  set.bins = 12;
  set.rho_min_mm = 2;
  set.rho_max_mm = 140;
  std::vector<double> want;
  const double u0 = std::log(set.rho_min_mm), du = (std::log(set.rho_max_mm) - u0) / set.bins;
  for (int b = 0; b < set.bins; ++b)
    want.push_back(reference::point_radiance_annulus({0.01, 0.008, 0.5, 1.0}, 0, 125, 250, std::exp(u0 + b * du),
                                                      std::exp(u0 + (b + 1) * du)));
  const std::string name = "Monte Carlo (point, g 0.5, sigma 0.01, first order)";
  for (int e = 14; e <= (quick ? 16 : 22); e += 2) {
    set.photons = uint64_t(1) << e;
    MonteCarloProfile mc = run_monte_carlo(ctx, s, set);
    double err = 0;
    for (int b = 0; b < set.bins; ++b) err = std::max(err, std::abs(mc.radiance[0][b] / want[b] - 1));
    rep.add(name, "Monte Carlo photons", "2^" + std::to_string(e), err, mc.seconds);
  }
}

void sweep_fit(vk::Context& ctx, bool quick, Report& rep) {
  const int n = quick ? 48 : 128;
  Scene s = base_scene(n, 300, 0.01, 0.008, 0.5);
  s.medium = Medium{{0.012, 0.02, 0.03}, {0.011, 0.01, 0.006}, {0.9, 0.5, -0.3}};
  const std::string name = "fit (point, " + std::to_string(n) + "^2, 3 media)";
  RgbImage img;
  {
    QuadratureSettings q = default_quadrature(Precision::FP64);
    q.panel_step = 0.5;
    ForwardModel truth(ctx, s, Precision::FP64, q);
    img = truth.render(EvalPath::Pixel);
  }
  auto mask = fit::build_mask(s, img, nullptr, 3 * s.camera.mm_per_pixel);
  Scene start = s;
  start.medium = Medium{{0.01, 0.01, 0.01}, {0.005, 0.005, 0.005}, {0.5, 0.5, 0.5}};
  struct Setting {
    std::string label;
    fit::Method method;
    Precision p;
    double tol;
  };
  std::vector<Setting> settings = {{"lm fp64 tol 1e-10", fit::Method::LevenbergMarquardt, Precision::FP64, 1e-10},
                                   {"lm fp64 tol 1e-4", fit::Method::LevenbergMarquardt, Precision::FP64, 1e-4},
                                   {"lm fp32", fit::Method::LevenbergMarquardt, Precision::FP32, 1e-10},
                                   {"nelder-mead fp64", fit::Method::NelderMead, Precision::FP64, 1e-10},
                                   {"paper fp64", fit::Method::Paper, Precision::FP64, 1e-10}};
  if (quick) settings.resize(2);
  for (const auto& st : settings) {
    ForwardModel fm(ctx, start, st.p, default_quadrature(st.p));
    fit::FitOptions o;
    o.method = st.method;
    o.weighting = st.method == fit::Method::Paper ? Weighting::Uniform : Weighting::Poisson;
    o.tolerance = st.tol;
    fit::fit_image(fm, img, mask.mask, o);  // warm: pipelines compile at first use
    fit::FitResult r = fit::fit_image(fm, img, mask.mask, o);
    double err = 0;
    for (int c = 0; c < 3; ++c) {
      err = std::max(err, std::abs(r.channels[c].extinction / s.medium->extinction[c] - 1));
      err = std::max(err, std::abs(r.channels[c].scattering / s.medium->scattering[c] - 1));
      err = std::max(err, std::abs(r.channels[c].g - s.medium->g[c]));
    }
    rep.add(name, "fit method", st.label, err, r.seconds);
  }
}

// Peers in the same run. Throughput: the shaders' integrand evaluations per second against
// the native vectorised kernel of the same integrand. Fit: dilute against a plain scalar
// float64 model (Simpson in z) with Nelder-Mead, and with Ceres' Levenberg-Marquardt, on one
// centre-sampled image (pixel = radiance at its centre, footprint_tol 10 -> one sample: the
// scalar peers model no footprint, and this keeps the comparison about the integral).
std::string run_peers(vk::Context& ctx, bool quick, Report& rep, std::string& peers_csv) {
  std::string summary;
  char buf[512];
  peers_csv = "comparison,peer,setting,max_rel_error,seconds,ratio_to_dilute\n";
  // --- integrand throughput
  const int lines_n = quick ? 1 << 16 : 1 << 19;
  std::vector<std::array<double, 2>> offsets(lines_n);
  peers::NativeLines nl;
  nl.g = 0.9;
  {
    Scene s = base_scene(512, 300, 0.0091, 0.0089, 0.9);
    for (int i = 0; i < lines_n; ++i) {
      const double rho = 0.5 * std::pow(600.0, (i + 0.5) / lines_n), a = 2.399 * i;
      offsets[i] = {rho * std::cos(a), rho * std::sin(a)};
      nl.t0.push_back(std::tan(0.5 * std::atan2(rho, 125.0)));
      nl.sigma_rho.push_back(0.0091 * rho);
    }
    // Marginal rates: the same lines at two panel sizes (3x the evaluations), so per-line
    // fixed costs (dispatch, buffers, readback; the native side's threads) cancel.
    for (Precision p : {Precision::FP32, Precision::FP64}) {
      double ev[2] = {0, 0}, ts[2] = {0, 0};
      for (int v = 0; v < 2; ++v) {
        QuadratureSettings q = default_quadrature(p);
        q.panel_step /= v == 0 ? 1.0 : 3.0;
        ForwardModel fm(ctx, s, p, q);
        fm.trace(offsets);
        std::vector<LineValues> lines;
        ts[v] = seconds_of([&] { lines = fm.trace(offsets); }, quick ? 2 : 5);
        for (const auto& l : lines) ev[v] += l.loops * q.panel_nodes / (q.panel_nodes + 1.0);  // one channel (grey)
      }
      const double shader_rate = (ev[1] - ev[0]) / (ts[1] - ts[0]);
      double tn[2];
      for (int v = 0; v < 2; ++v) {
        nl.panels = v == 0 ? 32 : 96;
        tn[v] = seconds_of([&] {
          auto q = p == Precision::FP32 ? peers::native_q_float(nl) : peers::native_q_double(nl);
          volatile double sink = q[0];
          (void)sink;
        }, quick ? 2 : 5);
      }
      const double native_rate = double(lines_n) * 64 * peers::kNativeNodes / (tn[1] - tn[0]);
      if (!(ts[1] > ts[0]) || !(tn[1] > tn[0])) {
        std::snprintf(buf, sizeof buf, "integrand throughput %s: not resolved (the timings' difference is below their noise)\n",
                      precision_name(p));
        summary += buf;
        continue;
      }
      std::snprintf(buf, sizeof buf,
                    "integrand throughput %s (marginal): shader %.3g evaluations/s (%s), native vectorised kernel %.3g/s "
                    "(-O3 -march=native, %u threads): shader/native = %.2f\n",
                    precision_name(p), shader_rate, ctx.info().name.c_str(), native_rate,
                    std::max(1u, std::thread::hardware_concurrency()), shader_rate / native_rate);
      summary += buf;
      std::snprintf(buf, sizeof buf, "throughput,native kernel / shader,%s,,%.6g,%.6g\n", precision_name(p), 1 / native_rate,
                    native_rate / shader_rate);
      peers_csv += buf;
    }
  }
  // --- full fit at equal accuracy, at two image sizes (the peers' cost grows with pixels and
  // with the Simpson intervals the pixels next to the source need)
  for (int n : quick ? std::vector<int>{20} : std::vector<int>{40, 128}) {
    Scene s = base_scene(n, 300, 0.012, 0.011, 0.9);
    QuadratureSettings centre = default_quadrature(Precision::FP64);
    centre.footprint_tol = 10;  // one sample per pixel, at its centre
    RgbImage img;
    {
      QuadratureSettings q = centre;
      q.panel_step = 0.5;
      ForwardModel truth(ctx, s, Precision::FP64, q);
      img = truth.render(EvalPath::Pixel);
    }
    auto mask = fit::build_mask(s, img, nullptr, 3 * s.camera.mm_per_pixel);
    const std::string scene = "peers: fit, point g 0.9, " + std::to_string(n) + "^2";
    auto error_of = [&](double sigma, double beta, double g) {
      return std::max({std::abs(sigma / 0.012 - 1), std::abs(beta / 0.011 - 1), std::abs(g - 0.9)});
    };
    Scene start = s;
    start.medium = Medium{{0.01, 0.01, 0.01}, {0.005, 0.005, 0.005}, {0.5, 0.5, 0.5}};
    ForwardModel fm(ctx, start, Precision::FP64, centre);
    fit::FitOptions o;
    fit::fit_image(fm, img, mask.mask, o);  // warm: pipelines
    fit::FitResult r = fit::fit_image(fm, img, mask.mask, o);
    const double dilute_err = error_of(r.channels[0].extinction, r.channels[0].scattering, r.channels[0].g);
    rep.add(scene, "dilute lm (GPU)", "defaults", dilute_err, r.seconds);
    std::snprintf(buf, sizeof buf, "fit %dx%d,dilute lm,defaults,%.6g,%.6g,1\n", n, n, dilute_err, r.seconds);
    peers_csv += buf;
    peers::PixelData d;
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        const size_t k = size_t(j) * n + i;
        if (!mask.mask[k]) continue;
        const double x = s.camera.origin_mm[0] + (i + 0.5) * s.camera.mm_per_pixel - 150;
        const double y = s.camera.origin_mm[1] + (j + 0.5) * s.camera.mm_per_pixel - 150;
        d.rho.push_back(std::hypot(x, y));
        d.value.push_back(img.channel[0][k]);
      }
    const char* names[2] = {"scalar Simpson + Nelder-Mead", "Ceres LM (autodiff, 2 threads)"};
    const double budget = quick ? 5 : 60;  // seconds one peer fit may take
    for (int peer = 0; peer < 2; ++peer) {
      double best_t = HUGE_VAL, best_e = HUGE_VAL, last_t = 0;
      int best_n = 0;
      for (int intervals = 16; intervals <= 4096; intervals *= 4) {
        if (last_t * 4 > budget) {
          std::snprintf(buf, sizeof buf, "  (%s: %d intervals skipped, predicted over %.0f s)\n", names[peer], intervals, budget);
          summary += buf;
          break;
        }
        peers::PeerFit f;
        const double t = seconds_of([&] {
          f = peer == 0 ? peers::scalar_nelder_mead_fit(d, intervals, 0.01, 0.005, 0.5) : peers::ceres_fit(d, intervals, 0.01, 0.005, 0.5);
        }, 1);
        last_t = t;
        const double e = error_of(f.sigma, f.beta, f.g);
        rep.add(scene, names[peer], std::to_string(intervals) + " intervals", e, t);
        std::snprintf(buf, sizeof buf, "fit %dx%d,%s,%d intervals,%.6g,%.6g,%.6g\n", n, n, names[peer], intervals, e, t, t / r.seconds);
        peers_csv += buf;
        best_e = std::min(best_e, e);
        if (e <= 2 * dilute_err) {  // equal accuracy: within 2x (both sit near the float32 data floor)
          best_t = t, best_n = intervals;
          break;
        }
      }
      if (best_t < HUGE_VAL)
        std::snprintf(buf, sizeof buf, "fit %dx%d: %s reaches dilute's accuracy (%.2g, within 2x) with %d intervals in %.3g s = %.2f x dilute's %.3g s\n",
                      n, n, names[peer], dilute_err, best_n, best_t, best_t / r.seconds, r.seconds);
      else
        std::snprintf(buf, sizeof buf, "fit %dx%d: %s did not reach dilute's accuracy %.2g (its best %.2g, last fit %.3g s); dilute %.3g s\n",
                      n, n, names[peer], dilute_err, best_e, last_t, r.seconds);
      summary += buf;
    }
  }
  return summary;
}

int run_accuracy(bool quick, const std::string& out_dir) {
  std::error_code ec;
  if (!std::filesystem::is_directory(out_dir, ec))
    throw Error(kExitOutput, out_dir + ": no such directory (create it first)");
  vk::Context ctx;
  const int pixels = quick ? 48 : 128, probes = quick ? 8 : 40;
  std::printf("dilute-bench accuracy%s on %s: images %d x %d, error at %d probe lines against the adaptive float64 oracle\n",
              quick ? " --quick" : "", ctx.info().name.c_str(), pixels, pixels, probes);
  std::printf("  %-28s %-22s %12s %12s\n", "knob", "setting", "max rel err", "time");
  Report rep;
  for (const Case& c : cases(pixels, probes)) {
    std::printf("%s\n", c.name.c_str());
    sweep_model(ctx, c, quick, rep);
  }
  std::printf("fit\n");
  sweep_fit(ctx, quick, rep);
  std::printf("Monte Carlo\n");
  sweep_monte_carlo(ctx, quick, rep);
  std::printf("peers\n");
  std::string peers_csv;
  const std::string peer_summary = run_peers(ctx, quick, rep, peers_csv);
  write_text_atomically(out_dir + "/peers.csv", peers_csv);
  const std::string csv_path = out_dir + "/accuracy.csv";
  std::string csv = "scene,knob,setting,max_rel_error,seconds\n";
  for (const auto& r : rep.rows) {
    char buf[400];
    std::snprintf(buf, sizeof buf, "\"%s\",\"%s\",\"%s\",%.6g,%.6g\n", r.scene.c_str(), r.knob.c_str(), r.setting.c_str(),
                  r.max_rel_error, r.seconds);
    csv += buf;
  }
  write_text_atomically(csv_path, csv);
  std::printf("\nPareto fronts (fastest first):\n");
  std::vector<std::string> scenes;
  for (const auto& r : rep.rows)
    if (std::find(scenes.begin(), scenes.end(), r.scene) == scenes.end()) scenes.push_back(r.scene);
  for (const auto& s : scenes) {
    std::printf("%s\n", s.c_str());
    for (size_t k : bench::pareto_front(rep.rows, s))
      std::printf("  %-28s %-22s %12.3g %10.4f s\n", rep.rows[k].knob.c_str(), rep.rows[k].setting.c_str(),
                  rep.rows[k].max_rel_error, rep.rows[k].seconds);
  }
  bench::write_pareto_plot(out_dir + "/accuracy.png", rep.rows,
                           std::string("dilute: accuracy against time on ") + ctx.info().name);
  std::printf("\nPeers (same run, same machine):\n%s", peer_summary.c_str());
  std::printf("wrote %s, %s/peers.csv and %s/accuracy.png\n", csv_path.c_str(), out_dir.c_str(), out_dir.c_str());
  return kExitOk;
}

// Issue 8, part 1: how biased is a single-scattering fit of an all-orders photograph? Table 1
// media at their listed dilutions (and four outside the table) in the paper's tank, all orders
// (analytic single + the Monte Carlo's multiple from its radial profile), Poisson noise, fitted
// as `dilute fit` does with each weighting; the errors of sigma, beta, g per channel.
void write_bias_plot(const std::string& path, const std::vector<std::array<double, 3>>& pts, const std::string& title) {
  // pts: (multiple share, |sigma error|, weighting index)
  const int W = 900, H = 600, left = 90, right = 30, top = 50, bottom = 70;
  PngCanvas canvas(W, H, title);
  cairo_t* cr = canvas.cr();
  const double ly0 = -4, ly1 = 1;  // log10 |relative error|
  auto X = [&](double x) { return left + (W - left - right) * x; };
  auto Y = [&](double e) { return top + (H - top - bottom) * (ly1 - std::clamp(std::log10(std::max(e, 1e-4)), ly0, ly1)) / (ly1 - ly0); };
  cairo_set_source_rgb(cr, 0, 0, 0);
  cairo_set_line_width(cr, 1);
  cairo_rectangle(cr, left, top, W - left - right, H - top - bottom);
  cairo_stroke(cr);
  cairo_set_font_size(cr, 12);
  char buf[64];
  for (int t = 0; t <= 10; t += 2) {
    std::snprintf(buf, sizeof buf, "%d %%", t * 10);
    cairo_move_to(cr, X(t / 10.0) - 12, H - bottom + 18);
    cairo_show_text(cr, buf);
  }
  for (int e = int(ly0); e <= int(ly1); ++e) {
    std::snprintf(buf, sizeof buf, "1e%d", e);
    cairo_move_to(cr, 40, Y(std::pow(10.0, e)) + 4);
    cairo_show_text(cr, buf);
    cairo_set_source_rgba(cr, 0, 0, 0, 0.15);
    cairo_move_to(cr, left, Y(std::pow(10.0, e)));
    cairo_line_to(cr, W - right, Y(std::pow(10.0, e)));
    cairo_stroke(cr);
    cairo_set_source_rgb(cr, 0, 0, 0);
  }
  cairo_move_to(cr, W / 2 - 190, H - 25);
  cairo_show_text(cr, "share of the energy at rho >= 5 mm that single scattering misses (Monte Carlo)");
  cairo_move_to(cr, 10, top - 10);
  cairo_show_text(cr, "|sigma error| (relative) of the single-scattering fit");
  const double colour[3][3] = {{0.1, 0.2, 0.85}, {0.85, 0.1, 0.1}, {0.1, 0.6, 0.1}};
  const char* names[3] = {"poisson", "uniform", "relative"};
  for (const auto& p : pts) {
    const int w = int(p[2]);
    cairo_set_source_rgb(cr, colour[w][0], colour[w][1], colour[w][2]);
    cairo_arc(cr, X(p[0]), Y(p[1]), 4, 0, 2 * M_PI);
    cairo_fill(cr);
  }
  for (int w = 0; w < 3; ++w) {
    cairo_set_source_rgb(cr, colour[w][0], colour[w][1], colour[w][2]);
    cairo_move_to(cr, left + 12, top + 18 + 16 * w);
    cairo_show_text(cr, (std::string("weighting ") + names[w]).c_str());
  }
  canvas.save(path);
}

int run_bias(bool quick, const std::string& out_dir) {
  vk::Context ctx;
  Scene scene = load_scene(std::string(DILUTE_SOURCE_DIR) + "/examples/tank_centre.json");
  scene.camera.pixels = quick ? std::array<int, 2>{64, 64} : std::array<int, 2>{128, 128};
  scene.camera.mm_per_pixel = 300.0 / scene.camera.pixels[0];
  struct Case {
    std::string name;
    Medium medium;
  };
  std::vector<Case> cases;
  const std::vector<std::string> names =
      quick ? std::vector<std::string>{"Soy Milk (lowfat)", "Wine (chardonnay)"}
            : std::vector<std::string>{"Milk (lowfat)", "Milk (regular)", "Coffee (espresso)", "Soy Milk (lowfat)", "Wine (chardonnay)",
                                       "Beer (yuengling)", "Apple Juice", "White Grapefruit Juice", "Shampoo (balancing)",
                                       "Head & Shoulders", "Mission Bay Surface Water (1-2 hours)"};
  for (const auto& n : names) {
    const Material& m = find_material(table1(), n);
    cases.push_back({n + " (Table 1 dilution)", at_fraction(m, measured_fraction(m)).medium()});
  }
  if (!quick) {
    auto uniform = [](double s, double k, double g) { return Medium{{s, s, s}, {s - k, s - k, s - k}, {g, g, g}}; };
    cases.push_back({"outside: sigma 0.0005, g 0.95", uniform(0.0005, 0, 0.95)});
    cases.push_back({"outside: sigma 0.002, g -0.3", uniform(0.002, 0, -0.3)});
    cases.push_back({"outside: sigma 0.01, kappa 0.005, g 0.5", uniform(0.01, 0.005, 0.5)});
    cases.push_back({"outside: sigma 0.05, kappa 0.045, g 0.8", uniform(0.05, 0.045, 0.8)});
  }
  const uint64_t photons = quick ? (1u << 18) : (1u << 22);
  const Weighting weightings[3] = {Weighting::Poisson, Weighting::Uniform, Weighting::Relative};
  const char* wnames[3] = {"poisson", "uniform", "relative"};
  std::string csv = "medium,image,weighting,channel,multiple_share,sigma_true,sigma_fit,sigma_rel_error,beta_true,beta_fit,beta_rel_error,"
                    "g_true,g_fit,g_error,rms_percent,seconds\n";
  std::vector<std::array<double, 3>> plot_pts;
  std::printf("%-46s %-7s %-9s %-28s %-28s %-24s %s\n", "medium", "image", "weighting", "sigma error R,G,B", "beta error R,G,B", "g error R,G,B",
              "misses (G)");
  char buf[500];
  MonteCarloSettings share_set;
  share_set.photons = 1 << 20;
  share_set.bins = 16;
  share_set.rho_min_mm = 5;
  share_set.rho_max_mm = 150;
  for (size_t i = 0; i < cases.size(); ++i) {
    const Medium& truth = cases[i].medium;
    std::array<double, 3> share{};
    for (int c = 0; c < 3; ++c) {
      Scene sc = scene;
      sc.medium = truth;
      share_set.channel = c;
      share[c] = truth.scattering[c] > 0 ? run_monte_carlo(ctx, sc, share_set).multiple_fraction : 0.0;
    }
    scene.medium = truth;
    ForwardModel fm(ctx, scene, Precision::FP64, default_quadrature(Precision::FP64));
    for (int kind = 0; kind < 2; ++kind) {  // 0: control (single scattering only), 1: all orders
      RgbImage img = kind == 1 ? all_orders_image(ctx, scene, truth, photons, 100 + uint32_t(i)) : fm.render(EvalPath::Auto);
      if (kind == 0) {  // the same pixels as the all-orders image (NaN beyond the disc on the face)
        const auto& sp = scene.source.position_mm;
        const auto& cam = scene.camera;
        for (int j = 0; j < cam.pixels[1]; ++j)
          for (int q = 0; q < cam.pixels[0]; ++q)
            if (std::hypot(cam.origin_mm[0] + (q + 0.5) * cam.mm_per_pixel - sp[0], cam.origin_mm[1] + (j + 0.5) * cam.mm_per_pixel - sp[1]) >
                150)
              for (auto& ch : img.channel) ch[size_t(j) * cam.pixels[0] + q] = std::numeric_limits<float>::quiet_NaN();
      }
      expose(img, 7 + i);
      const auto mask = fit::build_mask(scene, img, nullptr, 3 * scene.camera.mm_per_pixel);
      for (int w = 0; w < 3; ++w) {
        fit::FitOptions opt;
        opt.weighting = weightings[w];
        const auto t0 = std::chrono::steady_clock::now();
        fit::FitResult r;
        try {
          r = fit::fit_image(fm, img, mask.mask, opt);
        } catch (const Error& e) {  // e.g. a channel where nothing scatters: said, and the report goes on
          std::printf("%-46s %-7s %-9s refused: %s\n", cases[i].name.c_str(), kind ? "all" : "single", wnames[w], e.what());
          continue;
        }
        const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        std::array<double, 3> es{}, eb{}, eg{};
        for (int c = 0; c < 3; ++c) {
          const auto& ch = r.channels[c];
          es[c] = ch.extinction / truth.extinction[c] - 1;
          eb[c] = truth.scattering[c] > 0 ? ch.scattering / truth.scattering[c] - 1 : 0;
          eg[c] = ch.g - truth.g[c];
          std::snprintf(buf, sizeof buf, "\"%s\",%s,%s,%c,%.4g,%.6g,%.6g,%.4g,%.6g,%.6g,%.4g,%.4g,%.4g,%.4g,%.3g,%.2f\n",
                        cases[i].name.c_str(), kind ? "all_orders" : "single_only", wnames[w], "RGB"[c], share[c],
                        truth.extinction[c], ch.extinction, es[c], truth.scattering[c], ch.scattering, eb[c], truth.g[c], ch.g, eg[c],
                        ch.rms_error_percent, secs);
          csv += buf;
          if (kind == 1) plot_pts.push_back({share[c], std::abs(es[c]), double(w)});
        }
        std::printf("%-46s %-7s %-9s %+8.1f %+8.1f %+8.1f %% %+8.1f %+8.1f %+8.1f %% %+7.3f %+7.3f %+7.3f %5.1f %% (%.1f s)\n",
                    cases[i].name.c_str(), kind ? "all" : "single", wnames[w], 100 * es[0], 100 * es[1], 100 * es[2], 100 * eb[0],
                    100 * eb[1], 100 * eb[2], eg[0], eg[1], eg[2], 100 * share[1], secs);
        std::fflush(stdout);
      }
    }
  }
  write_text_atomically(out_dir + "/bias.csv", csv);
  write_bias_plot(out_dir + "/bias.png", plot_pts,
                  "Single-scattering fits of all-orders images: sigma error against the share of higher orders");
  std::printf("wrote %s/bias.csv and %s/bias.png\n", out_dir.c_str(), out_dir.c_str());
  return kExitOk;
}

// What the validity map means for Table 1: the share single scattering misses (rho >= 5 mm,
// the map's measure) for every medium at its listed dilution in the paper's tank, per channel,
// all media of a channel in one batched Monte Carlo.
int run_table1(bool quick, const std::string& out_dir) {
  vk::Context ctx;
  Scene scene = load_scene(std::string(DILUTE_SOURCE_DIR) + "/examples/tank_centre.json");
  const auto& media = table1();
  MonteCarloSettings set;
  set.photons = quick ? (1u << 16) : (1u << 20);
  set.bins = 16;
  set.rho_min_mm = 5;
  set.rho_max_mm = 150;
  std::array<std::vector<MonteCarloProfile>, 3> mc;
  double seconds = 0;
  for (int c = 0; c < 3; ++c) {
    std::vector<SweepMedium> pts;
    for (const auto& m : media) {
      const Medium d = at_fraction(m, measured_fraction(m)).medium();
      pts.push_back({d.extinction[c], d.scattering[c], d.g[c]});
    }
    set.channel = c;
    mc[c] = run_monte_carlo_sweep(ctx, scene, pts, set);
    seconds += mc[c][0].seconds;
  }
  std::string csv = "medium,channel,extinction,absorption,g,energy_difference,std_error\n";
  std::printf("%-40s %-24s %-22s %s\n", "medium (its Table 1 dilution)", "sigma R,G,B (mm^-1)", "kappa/sigma R,G,B",
              "single scattering misses R, G, B");
  char buf[300];
  int within = 0;
  for (size_t i = 0; i < media.size(); ++i) {
    const Medium d = at_fraction(media[i], measured_fraction(media[i])).medium();
    bool ok = true;
    for (int c = 0; c < 3; ++c) {
      std::snprintf(buf, sizeof buf, "\"%s\",%c,%.6g,%.6g,%.4g,%.5g,%.2g\n", media[i].name.c_str(), "RGB"[c], d.extinction[c],
                    d.extinction[c] - d.scattering[c], d.g[c], mc[c][i].multiple_fraction, mc[c][i].multiple_fraction_se);
      csv += buf;
      ok = ok && mc[c][i].multiple_fraction < 0.05;
    }
    within += ok;
    std::printf("%-40s %.4f %.4f %.4f  %.2f %.2f %.2f        %5.1f %5.1f %5.1f %%\n", media[i].name.c_str(), d.extinction[0],
                d.extinction[1], d.extinction[2], 1 - d.scattering[0] / d.extinction[0], 1 - d.scattering[1] / d.extinction[1],
                1 - d.scattering[2] / d.extinction[2], 100 * mc[0][i].multiple_fraction, 100 * mc[1][i].multiple_fraction,
                100 * mc[2][i].multiple_fraction);
  }
  std::printf("%d of %zu media within 5 %% in all channels; %llu photons per point, %.1f s (%.1f points/s)\n", within, media.size(),
              (unsigned long long)set.photons, seconds, 3.0 * double(media.size()) / seconds);
  write_text_atomically(out_dir + "/table1_multiple.csv", csv);
  std::printf("wrote %s/table1_multiple.csv\n", out_dir.c_str());
  return kExitOk;
}

// The validity map checked by a second renderer (peers/track_length_mc): the share single
// scattering misses at rho >= 5 mm in the paper's tank, GPU collision estimator against the
// CPU float64 track-length estimator, at points across the map (and near its 5 % contour).
int run_crosscheck(bool quick, const std::string& out_dir) {
  vk::Context ctx;
  Scene scene = load_scene(std::string(DILUTE_SOURCE_DIR) + "/examples/tank_centre.json");
  struct Point {
    double sigma, kappa, g;
  };
  std::vector<Point> pts = {{0.0003, 0, 0},     {0.0005, 0, 0.9},   {0.001, 0, 0.5},  {0.005, 0, 0},    {0.005, 0, 0.9},
                            {0.005, 0.004, 0.5}, {0.01, 0.002, 0.9}, {0.02, 0, 0.5},  {0.04, 0, 0.9},   {0.04, 0.004, 0.9},
                            {0.06, 0.01, 0},    {0.03, 0.029, 0.5}};
  if (quick) pts = {{0.001, 0, 0.5}, {0.02, 0.004, 0.9}};
  const uint64_t photons = quick ? (1u << 18) : (1u << 22);
  MonteCarloSettings set;
  set.photons = photons;
  set.bins = 16;
  set.rho_min_mm = 5;
  set.rho_max_mm = 150;
  std::string csv = "extinction,absorption,g,gpu_energy_difference,gpu_std_error,cpu_energy_difference,cpu_std_error,z,gpu_seconds,cpu_seconds\n";
  std::printf("%-9s %-9s %-5s %-22s %-22s %7s\n", "sigma", "kappa", "g", "GPU collision (f32)", "CPU track-length (f64)", "z");
  double worst = 0, chi2 = 0;
  for (const auto& p : pts) {
    scene.medium = Medium{{p.sigma, p.sigma, p.sigma}, {p.sigma - p.kappa, p.sigma - p.kappa, p.sigma - p.kappa}, {p.g, p.g, p.g}};
    const MonteCarloProfile gpu = run_monte_carlo(ctx, scene, set);
    const peers::TrackLengthResult cpu = peers::track_length_mc(scene, p.sigma, p.sigma - p.kappa, p.g, 5, 150, photons, 7);
    const double z = (gpu.multiple_fraction - cpu.fraction) / std::hypot(gpu.multiple_fraction_se, cpu.fraction_se);
    worst = std::max(worst, std::abs(z)), chi2 += z * z;
    char buf[300];
    std::snprintf(buf, sizeof buf, "%g,%g,%g,%.6g,%.3g,%.6g,%.3g,%.3f,%.3f,%.3f\n", p.sigma, p.kappa, p.g, gpu.multiple_fraction,
                  gpu.multiple_fraction_se, cpu.fraction, cpu.fraction_se, z, gpu.seconds, cpu.seconds);
    csv += buf;
    std::printf("%-9g %-9g %-5g %9.5f +- %-9.2g %9.5f +- %-9.2g %7.2f\n", p.sigma, p.kappa, p.g, gpu.multiple_fraction,
                gpu.multiple_fraction_se, cpu.fraction, cpu.fraction_se, z);
  }
  write_text_atomically(out_dir + "/crosscheck.csv", csv);
  std::printf("%zu points, %llu photons each: worst |z| %.2f, chi2/points %.2f; wrote %s/crosscheck.csv\n", pts.size(),
              (unsigned long long)photons, worst, chi2 / pts.size(), out_dir.c_str());
  return kExitOk;
}

// Issue 8, evidence for a method: "fit single -> simulate the higher orders at the estimate
// (common random numbers: one seed for every iterate) -> subtract -> refit", from the product's
// single-scattering fit, on all-orders images of two Table 1 media; the iterates' errors.
int run_subtract(bool quick, bool from_truth, const std::string& out_dir) {
  vk::Context ctx;
  Scene scene = load_scene(std::string(DILUTE_SOURCE_DIR) + "/examples/tank_centre.json");
  scene.camera.pixels = quick ? std::array<int, 2>{64, 64} : std::array<int, 2>{128, 128};
  scene.camera.mm_per_pixel = 300.0 / scene.camera.pixels[0];
  const std::vector<std::string> names = quick ? std::vector<std::string>{"Soy Milk (lowfat)"}
                                               : std::vector<std::string>{"Soy Milk (lowfat)", "Coffee (espresso)", "Milk (lowfat)"};
  const uint64_t photons = quick ? (1u << 18) : (1u << 22);
  std::string csv = "medium,iteration,channel,sigma_rel_error,beta_rel_error,g_error,rms_percent\n";
  char buf[300];
  for (const auto& n : names) {
    const Material& mat = find_material(table1(), n);
    const Medium truth = at_fraction(mat, measured_fraction(mat)).medium();
    RgbImage img = all_orders_image(ctx, scene, truth, photons, 41);
    expose(img, 9);
    scene.medium = truth;
    ForwardModel fm(ctx, scene, Precision::FP64, default_quadrature(Precision::FP64));
    const auto mask = fit::build_mask(scene, img, nullptr, 3 * scene.camera.mm_per_pixel);
    // Started in the forward-scattering basin (the product's global search can land on a
    // wrong-sign g for these images: docs/BIAS.md): sigma 0.005, albedo 0.9, g 0.5.
    fit::FitOptions opt;
    opt.start = from_truth ? truth : Medium{{0.005, 0.005, 0.005}, {0.0045, 0.0045, 0.0045}, {0.5, 0.5, 0.5}};
    opt.global_start = false;
    // Iterate 0 subtracts the higher orders at the start itself (not at a single-scattering fit
    // of the all-orders image, whose sigma runs to 0 and leaves nothing to subtract).
    fit::FitResult r;
    for (int c = 0; c < 3; ++c) {
      r.channels[c].extinction = opt.start->extinction[c];
      r.channels[c].scattering = opt.start->scattering[c];
      r.channels[c].g = opt.start->g[c];
    }
    for (int it = 0; it <= (quick ? 4 : 8); ++it) {
      Medium est;
      for (int c = 0; c < 3; ++c) {
        est.extinction[c] = std::clamp(r.channels[c].extinction, 1e-7, 1.0);  // the model's and the MC's range
        est.scattering[c] = std::clamp(r.channels[c].scattering, 0.0, est.extinction[c]);
        est.g[c] = std::clamp(r.channels[c].g, -0.999, 0.999);
      }
      std::printf("%-20s iteration %d:", n.c_str(), it);
      for (int c = 0; c < 3; ++c) {
        const double es = r.channels[c].extinction / truth.extinction[c] - 1, eb = r.channels[c].scattering / truth.scattering[c] - 1,
                     eg = r.channels[c].g - truth.g[c];
        std::printf("  %c sigma %+7.1f %% beta %+7.1f %% g %+6.3f (rms %.1f %%)", "RGB"[c], 100 * es, 100 * eb, eg,
                    r.channels[c].rms_error_percent);
        std::snprintf(buf, sizeof buf, "\"%s\",%d,%c,%.4g,%.4g,%.4g,%.3g\n", n.c_str(), it, "RGB"[c], es, eb, eg,
                      r.channels[c].rms_error_percent);
        csv += buf;
      }
      std::printf("\n");
      std::fflush(stdout);
      const RgbImage m = multiple_only_image(ctx, scene, est, photons, 77);  // the same seed every iterate
      RgbImage sub = img;
      for (int c = 0; c < 3; ++c)
        for (size_t i = 0; i < sub.channel[c].size(); ++i) sub.channel[c][i] -= m.channel[c][i];
      fit::FitOptions next = opt;
      next.start = est;
      next.global_start = false;
      try {
        r = fit::fit_image(fm, sub, mask.mask, next);
      } catch (const Error& e) {  // said, and the next medium
        std::printf("%-20s iteration %d: the fit failed: %s\n", n.c_str(), it + 1, e.what());
        break;
      }
    }
  }
  write_text_atomically(out_dir + "/subtract.csv", csv);
  std::printf("wrote %s/subtract.csv\n", out_dir.c_str());
  return kExitOk;
}

// Paper Fig. 11: fit a dilute image (all orders, noisy) with the single-scattering model,
// scale sigma and beta by c2/c1 (Eq. 8), and compare the all-orders prediction at c2 with the
// Monte Carlo of the true medium there; also the single-scattering-only prediction.
int run_extrapolate(bool quick, const std::string& out_dir) {
  vk::Context ctx;
  Scene scene = load_scene(std::string(DILUTE_SOURCE_DIR) + "/examples/tank_centre.json");
  const Material& milk = find_material(table1(), "Milk (lowfat)");
  const double c2 = measured_fraction(milk), c1 = c2 / 8;  // fit at 2 ml, predict the table's 16 ml
  const Medium truth1 = at_fraction(milk, c1).medium(), truth2 = at_fraction(milk, c2).medium();
  const uint64_t photons = quick ? (1u << 18) : (1u << 22);
  RgbImage img = all_orders_image(ctx, scene, truth1, photons, 11);
  add_noise(img, parse_noise("poisson:1e9"), 5);
  scene.medium = truth1;
  ForwardModel fm(ctx, scene, Precision::FP64, default_quadrature(Precision::FP64));
  const auto mask = fit::build_mask(scene, img, nullptr, 3 * scene.camera.mm_per_pixel);
  // Two fits: the product's (global start), and one started at the truth without the global
  // search - whether a bias is the model's or the start's.
  fit::FitOptions opt;
  const fit::FitResult r = fit::fit_image(fm, img, mask.mask, opt);
  fit::FitOptions from_truth = opt;
  from_truth.start = truth1;
  from_truth.global_start = false;
  const fit::FitResult rt = fit::fit_image(fm, img, mask.mask, from_truth);
  for (int c = 0; c < 3; ++c)
    std::printf("fit at %.3g ml, channel %c: truth sigma %.6f beta %.6f g %.3f | global start: %.6f %.6f %.3f (rms %.1f %%) | "
                "from the truth: %.6f %.6f %.3f (rms %.1f %%)\n",
                c1 * 23000, "RGB"[c], truth1.extinction[c], truth1.scattering[c], truth1.g[c], r.channels[c].extinction,
                r.channels[c].scattering, r.channels[c].g, r.channels[c].rms_error_percent, rt.channels[c].extinction,
                rt.channels[c].scattering, rt.channels[c].g, rt.channels[c].rms_error_percent);
  // Eq. 8: sigma and beta scale with the concentration, g does not. beta > sigma (unphysical)
  // is clamped to sigma for the Monte Carlo, and said.
  const fit::FitResult* fits[2] = {&r, &rt};
  const char* fit_names[2] = {"global start", "from the truth"};
  Medium predicted[2];
  std::string clamped;
  for (int f = 0; f < 2; ++f)
    for (int c = 0; c < 3; ++c) {
      predicted[f].extinction[c] = fits[f]->channels[c].extinction * c2 / c1;
      predicted[f].scattering[c] = fits[f]->channels[c].scattering * c2 / c1;
      predicted[f].g[c] = fits[f]->channels[c].g;
      if (predicted[f].scattering[c] > predicted[f].extinction[c]) {
        clamped += std::string(clamped.empty() ? "" : ", ") + fit_names[f] + " " + "RGB"[c];
        predicted[f].scattering[c] = predicted[f].extinction[c];
      }
    }
  for (const auto& w : r.warnings) std::printf("fit warning (global start): %s\n", w.c_str());
  MonteCarloSettings set;
  set.photons = photons * 4;
  set.bins = 24;
  set.rho_min_mm = 3;
  set.rho_max_mm = 150;
  std::string csv = "channel,rho_min_mm,rho_max_mm,truth_all_orders,truth_se,global_fit_all_orders,global_fit_single_only,"
                    "truth_start_fit_all_orders,truth_start_fit_single_only\n";
  fit::RadialProfile truth_p, pred_p;
  char buf[400];
  std::array<std::array<double, 3>, 2> worst_all{}, energy_all{}, energy_single{};
  for (int c = 0; c < 3; ++c) {
    set.channel = c;
    std::vector<SweepMedium> media = {{truth2.extinction[c], truth2.scattering[c], truth2.g[c]}};
    for (const auto& m : predicted) media.push_back({m.extinction[c], m.scattering[c], m.g[c]});
    const auto mc = run_monte_carlo_sweep(ctx, scene, media, set);
    double et = 0;
    std::array<double, 2> ea{}, es{};
    for (int b = 0; b < set.bins; ++b) {
      const double area = M_PI * (std::pow(mc[0].rho_edges_mm[b + 1], 2) - std::pow(mc[0].rho_edges_mm[b], 2));
      const double t = mc[0].radiance[0][b] + mc[0].radiance[1][b];
      const double ts = std::hypot(mc[0].std_error[0][b], mc[0].std_error[1][b]);
      std::snprintf(buf, sizeof buf, "%c,%.6g,%.6g,%.6g,%.3g", "RGB"[c], mc[0].rho_edges_mm[b], mc[0].rho_edges_mm[b + 1], t, ts);
      csv += buf;
      et += t * area;
      for (int f = 0; f < 2; ++f) {
        const double p = mc[1 + f].radiance[0][b] + mc[1 + f].radiance[1][b], ps = mc[1 + f].radiance[0][b];
        std::snprintf(buf, sizeof buf, ",%.6g,%.6g", p, ps);
        csv += buf;
        worst_all[f][c] = std::max(worst_all[f][c], std::abs(p / t - 1));
        ea[f] += p * area, es[f] += ps * area;
      }
      csv += "\n";
      if (c == 0) {
        const double rho = std::sqrt(mc[0].rho_edges_mm[b] * mc[0].rho_edges_mm[b + 1]);
        truth_p.rho_mm.push_back(rho), pred_p.rho_mm.push_back(rho);
        truth_p.value.push_back({}), pred_p.value.push_back({});
        truth_p.pixels.push_back(1), pred_p.pixels.push_back(1);
      }
      truth_p.value[size_t(b)][c] = t;
      pred_p.value[size_t(b)][c] = mc[2].radiance[0][b] + mc[2].radiance[1][b];
    }
    for (int f = 0; f < 2; ++f) energy_all[f][c] = ea[f] / et - 1, energy_single[f][c] = es[f] / et - 1;
  }
  if (!clamped.empty()) std::printf("beta > sigma (unphysical) in %s: clamped to beta = sigma for the prediction\n", clamped.c_str());
  std::printf("at %.3g ml, against the Monte Carlo of the true medium (rho 3-150 mm):\n", c2 * 23000);
  for (int f = 0; f < 2; ++f)
    for (int c = 0; c < 3; ++c)
      std::printf("  fit %-15s %c: sigma %.5f (true %.5f), g %.3f (true %.3f); all orders: energy %+.1f %%, worst bin %.0f %%; "
                  "single only: energy %+.1f %%\n",
                  fit_names[f], "RGB"[c], predicted[f].extinction[c], truth2.extinction[c], predicted[f].g[c], truth2.g[c],
                  100 * energy_all[f][c], 100 * worst_all[f][c], 100 * energy_single[f][c]);
  write_text_atomically(out_dir + "/extrapolation.csv", csv);
  fit::write_profile_plot(out_dir + "/extrapolation.png", truth_p, pred_p,
                          "Lowfat milk, 16 ml: Monte Carlo of the true medium (dots) vs all orders from the 2 ml fit x 8, truth start (lines)");
  std::printf("wrote %s/extrapolation.csv and %s/extrapolation.png\n", out_dir.c_str(), out_dir.c_str());
  return kExitOk;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"dilute-bench: what accuracy costs in time"};
  app.require_subcommand(1);
  bool quick = false, from_truth = false;
  std::string out;
  auto* acc = app.add_subcommand("accuracy", "Sweep every accuracy knob; CSV, table and accuracy-vs-time plot");
  acc->add_flag("--quick", quick, "A seconds-long version (small images, fewer settings)");
  acc->add_option("--out", out, "Output directory (must exist)")->required();
  auto* extra = app.add_subcommand("extrapolate", "Paper Fig. 11: fit a dilute all-orders image, scale by Eq. 8, compare with the Monte Carlo");
  extra->add_flag("--quick", quick, "Fewer photons");
  extra->add_option("--out", out, "Output directory (must exist)")->required();
  auto* tab = app.add_subcommand("table1", "The share single scattering misses for every Table 1 medium at its dilution");
  tab->add_flag("--quick", quick, "Fewer photons");
  tab->add_option("--out", out, "Output directory (must exist)")->required();
  auto* bias = app.add_subcommand("bias", "Issue 8: the bias of single-scattering fits of all-orders images (Table 1 media)");
  bias->add_flag("--quick", quick, "Two media, 64^2, fewer photons");
  bias->add_option("--out", out, "Output directory (must exist)")->required();
  auto* sub = app.add_subcommand("subtract", "Issue 8 evidence: iterate fit single / simulate higher orders / subtract / refit");
  sub->add_flag("--quick", quick, "One medium, 64^2");
  sub->add_flag("--from-truth", from_truth, "Start the first fit at the true medium (is the fixed point attractive?)");
  sub->add_option("--out", out, "Output directory (must exist)")->required();
  auto* cross = app.add_subcommand("crosscheck", "The validity map's points by a second renderer (CPU float64 track-length Monte Carlo)");
  cross->add_flag("--quick", quick, "Two points, 2^18 photons");
  cross->add_option("--out", out, "Output directory (must exist)")->required();
  bench::FullReportOptions fo;
  auto add_full = [&](CLI::App* f) {
    f->add_flag("--quick", fo.quick, "One medium, 64^2, fewer photons");
    f->add_option("--pixels", fo.pixels, "Camera pixels per side over the 300 mm face (default 128)")->check(CLI::Range(32, 4096));
    f->add_option("--truth-photons", fo.truth_photons, "The photographs' Monte Carlo photons per channel (default 2^23)");
    f->add_option("--photons", fo.photons, "The fit's Monte Carlo photons per medium and evaluation (default 2^21)")
        ->check(CLI::Range(uint64_t(4096), uint64_t(1) << 31));
    f->add_option("--target-error", fo.target_error_percent,
                  "The fit's --target-error: refit at more photons until the Monte Carlo part of the error is below this (percent)")
        ->check(CLI::Range(1e-3, 100.0));
    f->add_option("--max-photons", fo.max_photons, "The fit's --max-photons with --target-error (default 2^25)")
        ->check(CLI::Range(uint64_t(4096), uint64_t(1) << 31));
    f->add_option("--lobe-from", fo.lobe_from_g,
                  "The fit's Monte Carlo camera lobe from this |g| (default 0.9; the photographs keep 0.9)")
        ->check(CLI::Range(0.3, 0.95));
    f->add_option("--max-albedo", fo.max_albedo, "The fit's largest albedo beta / sigma (default 1, the physical bound)")
        ->check(CLI::Range(1.0, 1.2));
    f->add_option("--independent-steps", fo.independent_steps,
                   "The fit's last steps on independent Monte Carlos (default 1; 0: its fixed point; FullTransportOptions::independent_steps)")
        ->check(CLI::Range(0, 4));
    f->add_flag("--bounded-albedo", fo.bounded_albedo,
                "The fit's estimate censored at albedo 1 (not freed past it where it meets the bound; FullTransportOptions::free_albedo)");
    f->add_flag("--steps-only", fo.steps_only, "No fixed point: the fit's independent steps from its start alone (with --start-at-truth: "
                "where they land from the truth)");
    f->add_option("--media", fo.media, "Media by name (Table 1, or 'outside N'); default: 11 Table 1 media and 4 outside");
    f->add_option("--out", fo.out_dir, "Output directory (must exist)");
    f->add_flag("--self", fo.self,
                "Photographs of the fit's own model on its seed, with photon noise (they share the fit's Monte Carlo noise: not an "
                "independent test, docs/FULL_TRANSPORT.md)");
    f->add_flag("--seed-per-medium", fo.seed_per_medium,
                "The fit's Monte Carlo seed 1 + the medium's index (default: 1 for all): the media's errors independent");
    f->add_option("--sphere-radius", fo.sphere_radius_mm,
                  "A frosted bulb of this radius in mm (8 x 8 cap samples) instead of the point source (default 0: a point); "
                  "below --exclude-mm (default 3 pixels: 14 mm at 64^2, 1.76 mm at 512^2)")
        ->check(CLI::Range(0.0, 50.0));
    f->add_option("--exclude-mm", fo.exclude_mm,
                  "The disc around the source the fits leave out, in mm (default 3 pixels; `dilute fit` leaves out a bulb's "
                  "radius + 3 pixels)")
        ->check(CLI::Range(0.0, 75.0));
    f->add_flag("--fp32", fo.fp32, "The fits' single scattering in float32 (default float64; the all-orders photographs stay float64, --self ones follow the fit)");
    f->add_flag("--verbose", fo.verbose, "The fit's progress on stderr");
  };
  bench::BinningReportOptions bo;
  auto* bins = app.add_subcommand("bins", "Issue 8: the photographs' radial bins against the full-transport fit's, on the same photon paths");
  bins->add_option("--medium", bo.medium, "A Table 1 medium (at its dilution; default Coffee (espresso))");
  bins->add_option("--channel", bo.channel, "0, 1, 2: R, G, B")->check(CLI::Range(0, 2));
  bins->add_option("--pixels", bo.pixels, "Camera pixels across the tank (default 64)")->check(CLI::Range(16, 4096));
  bins->add_option("--photons", bo.photons, "Per tally (default 2^26)")->check(CLI::Range(uint64_t(1) << 12, uint64_t(1) << 31));
  bins->add_option("--out", bo.out, "Output directory (must exist)")->required();
  auto* full = app.add_subcommand("full", "Issue 8: full-transport and single-scattering fits of all-orders photographs");
  add_full(full);
  full->add_option("--first-index", fo.first_index,
                   "Seed the media as if the list began at this index: rerun one medium of a longer list (default 0)")
      ->check(CLI::Range(0, 1000));
  auto* seeds = app.add_subcommand("full-seeds", "Issue 8: the full-transport fit's reported errors against its spread over seeds");
  add_full(seeds);
  seeds->add_option("--seeds", fo.seeds, "Noise seeds (default 20; 1: that seed's estimate alone, no spread)")->check(CLI::Range(1, 1000));
  seeds->add_flag("--self-independent", fo.self_independent,
                  "Photographs of the fit's own model from an independent seed at --truth-photons (the estimator alone)");
  auto* at_truth = seeds->add_flag("--start-at-truth", fo.start_at_truth, "Start the fit at the truth instead of its start grid");
  seeds->add_option("--start-offset", fo.start_offset,
                    "With --start-at-truth: the start moved off the truth by LS LB T (log sigma, log beta, atanh g)")
      ->expected(3)
      ->check(CLI::Validator(
          [](std::string& v) {
            double x = NAN;
            try {
              x = std::stod(v);
            } catch (...) {
            }
            return std::isfinite(x) && std::abs(x) <= 3 ? std::string() : "must be a finite number within -3..3, not " + v;
          },
          "-3..3"))
      ->needs(at_truth);
  seeds->add_flag("--rms-check", fo.rms_check,
                  "Also the full model's rms at the estimate and at the truth (the fit's seed, and an independent one at 4x photons)");
  seeds->add_option("--vary", fo.vary, "Which noise changes per seed: both (default), photo (the fit's seed fixed), fit (one photograph)")
      ->check(CLI::IsMember({"both", "photo", "fit"}));
  seeds->add_option("--first-index", fo.first_index, "The first seed's index: seeds N..N+seeds-1, as a longer run's (default 0)")
      ->check(CLI::Range(0, 1000));
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);
    std::fprintf(stderr, "dilute-bench: %s\n", e.what());
    return kExitUsage;
  }
  try {
    // Before the work (a report runs for an hour): a missing output directory said now.
    for (const std::string* dir : {&out, &fo.out_dir, &bo.out})
      if (!dir->empty()) check_output_path(*dir + "/full.csv");
    if (full->parsed() || seeds->parsed()) {
      if (std::isnan(fo.target_error_percent)) throw Error(kExitUsage, "--target-error: not a number");
      if (fo.quick) fo.pixels = std::min(fo.pixels, 64), fo.truth_photons = std::min<uint64_t>(fo.truth_photons, 1 << 20),
                    fo.photons = std::min<uint64_t>(fo.photons, 1 << 18);
      return full->parsed() ? bench::run_full_transport(fo) : bench::run_full_transport_seeds(fo);
    }
    if (bins->parsed()) return bench::run_binning_report(bo);
    if (cross->parsed()) return run_crosscheck(quick, out);
    if (extra->parsed()) return run_extrapolate(quick, out);
    if (tab->parsed()) return run_table1(quick, out);
    if (bias->parsed()) return run_bias(quick, out);
    if (sub->parsed()) return run_subtract(quick, from_truth, out);
    return run_accuracy(quick, out);
  } catch (const Error& e) {
    std::fprintf(stderr, "dilute-bench: %s\n", e.what());
    return e.code;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "dilute-bench: internal error: %s\n", e.what());
    return kExitInternal;
  }
}
