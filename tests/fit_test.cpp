// Parameter recovery on synthetic images (noise-free and noisy) for every method, against
// the truth and against the Cramer-Rao bound the fit reports.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>

#include <cairo.h>

#include "errors.h"
#include "estimator.h"
#include "fit_mask.h"
#include "water_calibration.h"
#include "forward_model.h"
#include "noise.h"
#include "test_support.h"

namespace dilute {
namespace {

using testing::context;

Scene camera_scene(int pixels) {
  Scene s = testing::point_scene(0.01, 0.01, 0.5);
  s.camera.pixels = {pixels, pixels};
  s.camera.mm_per_pixel = 300.0 / pixels;
  return s;
}

// Fine pixels (0.15 mm: one footprint sample away from the source, so the fit projects), the
// source 20 pixels from a corner: most pixels far from it.
Scene fine_pixel_scene() {
  Scene s = testing::point_scene(0.01, 0.01, 0.5, {150, 150, 125});
  s.camera.pixels = {400, 300};
  s.camera.mm_per_pixel = 0.15;
  s.camera.origin_mm = {147, 147};
  return s;
}

struct Case {
  Medium truth;
  Medium start;
};

// Parameter sets over the valid domain (sigma 0.002-0.04, albedo 0.05-1, g -0.9..0.99), three
// per image (one per channel), with random starts; deterministic.
std::vector<Case> cases(int count, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<Case> out;
  for (int k = 0; k < count; ++k) {
    Case c;
    for (int ch = 0; ch < 3; ++ch) {
      double sigma = 0.002 * std::pow(20.0, u(rng));
      double albedo = 0.05 + 0.95 * u(rng);
      double g = -0.9 + 1.89 * u(rng);
      c.truth.extinction[ch] = sigma, c.truth.scattering[ch] = albedo * sigma, c.truth.g[ch] = g;
      c.start.extinction[ch] = 0.002 * std::pow(20.0, u(rng));
      c.start.scattering[ch] = 0.5 * c.start.extinction[ch];
      c.start.g[ch] = -0.8 + 1.6 * u(rng);
    }
    out.push_back(c);
  }
  return out;
}

// Pixels the fit leaves out around the source: 3 pixels, plus the bulb's disk.
double exclusion(const Scene& s) {
  return 3 * s.camera.mm_per_pixel + (s.source.kind == Source::Kind::Sphere ? s.source.radius_mm : 0.0);
}

fit::FitResult fit_synthetic(ForwardModel& fm, const Case& c, fit::Method method, Weighting w, RgbImage* keep = nullptr) {
  fm.set_medium(c.truth);
  RgbImage img = fm.render(EvalPath::Radial);
  auto mask = fit::build_mask(fm.scene(), img, nullptr, exclusion(fm.scene()));
  fit::FitOptions o;
  o.method = method;
  o.weighting = w;
  o.start = c.start;
  if (keep) *keep = img;
  return fit::fit_image(fm, img, mask.mask, o);
}

void recover(const Scene& scene, const std::vector<Case>& sets, fit::Method method, const char* what) {
  ForwardModel fm(context(), scene, Precision::FP64, default_quadrature(Precision::FP64));
  const int pixels = scene.camera.pixels[0], images = int(sets.size());
  double worst_s = 0, worst_b = 0, worst_g = 0;
  int worst_iterations = 0, most_evaluations = 0;
  for (const Case& c : sets) {
    fit::FitResult r = fit_synthetic(fm, c, method, Weighting::Poisson);
    most_evaluations = std::max(most_evaluations, r.evaluations);
    for (int ch = 0; ch < 3; ++ch) {
      const auto& got = r.channels[ch];
      double es = std::abs(got.extinction / c.truth.extinction[ch] - 1);
      double eb = std::abs(got.scattering / c.truth.scattering[ch] - 1);
      double eg = std::abs(got.g - c.truth.g[ch]);
      worst_s = std::max(worst_s, es), worst_b = std::max(worst_b, eb), worst_g = std::max(worst_g, eg);
      worst_iterations = std::max(worst_iterations, got.iterations);
      EXPECT_LE(es, 1e-5) << "sigma " << c.truth.extinction[ch] << " albedo " << c.truth.scattering[ch] / c.truth.extinction[ch]
                          << " g " << c.truth.g[ch] << " got " << got.extinction << " (" << got.stopped << ")";
      EXPECT_LE(eb, 1e-5) << "beta, truth sigma " << c.truth.extinction[ch] << " g " << c.truth.g[ch];
      EXPECT_LE(eg, 1e-5) << "g, truth " << c.truth.g[ch] << " got " << got.g;
    }
  }
  std::printf("%s %s %dx%d, %d parameter sets: worst relative error sigma %.2g beta %.2g, |g| %.2g, most iterations %d, "
              "most device evaluations per image %d\n",
              fit::method_name(method), what, pixels, pixels, 3 * images, worst_s, worst_b, worst_g, worst_iterations,
              most_evaluations);
}

void recover(int pixels, int images, fit::Method method, uint32_t seed) {
  recover(camera_scene(pixels), cases(images, seed), method, "point HG");
}

TEST(Fit, LevenbergMarquardtRecoversNoiseFreeParameters256) { recover(256, 17, fit::Method::LevenbergMarquardt, 1); }
// The same 17 parameter sets in three tests, so that ctest runs them side by side.
void recover_part(int pixels, int images, fit::Method method, uint32_t seed, int part, int parts) {
  const auto all = cases(images, seed);
  const size_t a = all.size() * part / parts, b = all.size() * (part + 1) / parts;
  recover(camera_scene(pixels), std::vector<Case>(all.begin() + a, all.begin() + b), method, "point HG");
}
TEST(Fit, NelderMeadRecoversNoiseFreeParameters256Part1) { recover_part(256, 17, fit::Method::NelderMead, 1, 0, 3); }
TEST(Fit, NelderMeadRecoversNoiseFreeParameters256Part2) { recover_part(256, 17, fit::Method::NelderMead, 1, 1, 3); }
TEST(Fit, NelderMeadRecoversNoiseFreeParameters256Part3) { recover_part(256, 17, fit::Method::NelderMead, 1, 2, 3); }
TEST(Fit, LevenbergMarquardtRecoversNoiseFreeParameters512Part1) { recover_part(512, 17, fit::Method::LevenbergMarquardt, 2, 0, 2); }
TEST(Fit, LevenbergMarquardtRecoversNoiseFreeParameters512Part2) { recover_part(512, 17, fit::Method::LevenbergMarquardt, 2, 1, 2); }
TEST(Fit, NelderMeadRecoversNoiseFreeParameters512) { recover(512, 1, fit::Method::NelderMead, 3); }

// The paper's real source: a frosted bulb (cap samples in the model and its derivatives).
TEST(Fit, SphereSourceRecoversNoiseFreeParameters) {
  Scene s = testing::sphere_scene(0.01, 0.01, 0.5, 5.0, {8, 8}, {150, 150, 125});
  s.camera.pixels = {192, 192};
  s.camera.mm_per_pixel = 300.0 / 192;
  recover(s, cases(3, 5), fit::Method::LevenbergMarquardt, "sphere HG");
}

// g > 0.95 with the paper's truncated Legendre phase (section 4.3): model and fit share it.
TEST(Fit, TruncatedLegendrePhaseRecoversStrongForwardScattering) {
  Scene s = camera_scene(160);
  s.phase.model = Phase::Model::HGLegendre;
  s.phase.terms = 50;
  auto sets = cases(2, 6);
  for (auto& c : sets)
    for (int ch = 0; ch < 3; ++ch) c.truth.g[ch] = 0.9 + 0.09 * (ch + 1) / 3.0;  // 0.93, 0.96, 0.99
  recover(s, sets, fit::Method::LevenbergMarquardt, "point Legendre N=50");
}

// The fit's profile starts just inside its used pixels (most of a sphere's bins lay inside the
// bulb's excluded disc, and they were traced every evaluation): its sums must equal those of the
// per-pixel path (which reads no profile) over the used pixels, for the point and a 5 mm bulb,
// at the fit's usual exclusion and at a wide one (14 pixels), where the grid starts far out; in
// both precisions, for a moderate medium and the hard ones (g +-0.99, sigma 1e-6, sigma 0.3 with
// beta 1e-7: its radiance, ~1e-26, squared underflowed float32's sums before they were scaled).
TEST(Fit, ItsProfileCoversTheUsedPixelsAndOnlyThem) {
  for (const Precision precision : {Precision::FP64, Precision::FP32})
    for (const bool sphere : {false, true})
      for (const double extra_px : {0.0, 11.0})
        for (const Medium& m : {Medium{{0.012, 0.02, 0.03}, {0.011, 0.01, 0.006}, {0.9, 0.5, -0.3}},
                                Medium{{1e-6, 0.005, 0.3}, {1e-6, 0.005, 1e-7}, {0.99, -0.99, 0.0}}}) {
          Scene s = sphere ? testing::sphere_scene(0.01, 0.01, 0.5, 5.0, {8, 8}, {150, 150, 125})
                           : testing::point_scene(0.01, 0.01, 0.5, {150, 150, 125});
          s.camera.pixels = {64, 64};
          s.camera.mm_per_pixel = 300.0 / 64;
          ForwardModel fm(context(), s, precision, default_quadrature(precision));
          fm.set_medium(m);
          const RgbImage img = fm.render(EvalPath::Pixel);
          const auto mask = fit::build_mask(s, img, nullptr, exclusion(s) + extra_px * s.camera.mm_per_pixel);
          fm.upload_measurement(img, mask.mask);
          const auto sums = fm.reduce(Weighting::Uniform, 1e-12, true);
          ASSERT_FALSE(fm.last_reduce_projected());
          for (int c = 0; c < 3; ++c) {
            // The data are the model itself: E = beta R, so ER = beta RR = sum E^2 / beta.
            double ee = 0;
            for (size_t k = 0; k < mask.mask.size(); ++k)
              if (mask.mask[k]) ee += double(img.channel[c][k]) * img.channel[c][k];
            const double beta = m.scattering[c];
            SCOPED_TRACE(std::string(precision_name(precision)) + (sphere ? " sphere" : " point") + " +" +
                         std::to_string(int(extra_px)) + " px, sigma " + std::to_string(m.extinction[c]) + ", channel " + "RGB"[c]);
            ASSERT_GT(ee, 0);
            EXPECT_NEAR(sums[c].count, double(mask.used), 0.0);
            // float32 data (the image) against the model: 1e-6 in float64; float32 sums 1e-5.
            const double tol = precision == Precision::FP64 ? 1e-6 : 1e-5;
            EXPECT_NEAR(sums[c].EE, ee, (precision == Precision::FP64 ? 1e-12 : 1e-6) * ee);
            EXPECT_NEAR(sums[c].ER, ee / beta, tol * ee / beta);
            EXPECT_NEAR(sums[c].RR, ee / (beta * beta), tol * ee / (beta * beta));
          }
        }
}

// A simplex's step (no derivatives) on both passes: the same EE, ER, RR, max R and count as
// the step with them (`exact` plain, `proj` projected; the listed pixels' atomic order and
// float32 rounding within `tol`), and the derivative sums left 0.
void expect_same_without_derivatives(ForwardModel& fm, Weighting w, double floor, const std::array<ChannelSums, 3>& exact,
                                     const std::array<ChannelSums, 3>& proj, double tol) {
  for (bool plain : {true, false}) {
    const auto& with = plain ? exact : proj;
    auto without = fm.reduce(w, floor, plain, false);
    const char* pass = plain ? "plain" : "projected";
    EXPECT_EQ(fm.last_reduce_projected(), !plain);
    for (int c = 0; c < 3; ++c) {
      const double a[] = {with[c].EE, with[c].ER, with[c].RR, with[c].max_R, with[c].count};
      const double b[] = {without[c].EE, without[c].ER, without[c].RR, without[c].max_R, without[c].count};
      for (int k = 0; k < 5; ++k)
        EXPECT_NEAR(b[k], a[k], tol * std::abs(a[k])) << pass << " weighting " << int(w) << " channel " << c << " sum " << k
                                                      << " without derivatives";
      for (double d : {without[c].ERs, without[c].ERg, without[c].RRs, without[c].RRg, without[c].RsRs, without[c].RsRg,
                       without[c].RgRg})
        EXPECT_EQ(d, 0.0) << pass << " channel " << c;
    }
  }
}

// Fine pixels (p <= 0.18 mm: one footprint sample away from the source) use the projection
// onto the profile's basis: its sums must equal the plain pass over every pixel, for each
// weighting, and a fit through it must recover the medium.
TEST(Fit, ProjectedSumsEqualThePlainPassAndRecoverTheMedium) {
  const Scene s = fine_pixel_scene();
  ForwardModel fm(context(), s, Precision::FP64, default_quadrature(Precision::FP64));
  const Medium truth{{0.012, 0.02, 0.03}, {0.011, 0.01, 0.006}, {0.9, 0.5, -0.3}};
  fm.set_medium(truth);
  RgbImage img = fm.render(EvalPath::Radial);
  auto mask = fit::build_mask(s, img, nullptr, exclusion(s));
  fm.upload_measurement(img, mask.mask);
  double worst = 0;
  for (Weighting w : {Weighting::Uniform, Weighting::Poisson, Weighting::Relative}) {
    fm.set_medium(Medium{{0.015, 0.015, 0.02}, {0.015, 0.015, 0.02}, {0.7, 0.3, 0.1}});
    fm.update_weight_model();
    auto exact = fm.reduce(w, 1e-9, true);
    ASSERT_FALSE(fm.last_reduce_projected());
    auto proj = fm.reduce(w, 1e-9);
    ASSERT_TRUE(fm.last_reduce_projected());
    for (int c = 0; c < 3; ++c) {
      const double a[] = {exact[c].EE, exact[c].ER, exact[c].ERs, exact[c].ERg, exact[c].RR, exact[c].RRs,
                          exact[c].RRg, exact[c].RsRs, exact[c].RsRg, exact[c].RgRg, exact[c].count};
      const double b[] = {proj[c].EE, proj[c].ER, proj[c].ERs, proj[c].ERg, proj[c].RR, proj[c].RRs,
                          proj[c].RRg, proj[c].RsRs, proj[c].RsRg, proj[c].RgRg, proj[c].count};
      for (int k = 0; k < 11; ++k) {
        EXPECT_NEAR(b[k], a[k], 1e-6 * std::abs(a[k])) << "weighting " << int(w) << " channel " << c << " sum " << k;
        worst = std::max(worst, std::abs(b[k] / a[k] - 1));
      }
    }
    expect_same_without_derivatives(fm, w, 1e-9, exact, proj, 1e-12);
  }
  std::printf("projected vs plain sums: worst relative difference %.2g\n", worst);
  fit::FitOptions o;
  o.start = Medium{{0.02, 0.01, 0.02}, {0.01, 0.005, 0.01}, {0.5, 0.2, 0.1}};
  fit::FitResult r = fit::fit_image(fm, img, mask.mask, o);
  EXPECT_TRUE(fm.last_reduce_projected());
  for (int c = 0; c < 3; ++c) {
    EXPECT_NEAR(r.channels[c].extinction, truth.extinction[c], 1e-5 * truth.extinction[c]);
    EXPECT_NEAR(r.channels[c].scattering, truth.scattering[c], 1e-5 * truth.scattering[c]);
    EXPECT_NEAR(r.channels[c].g, truth.g[c], 1e-5);
  }
}

// The same equality at the hard media (g = +-0.99, sigma 1e-6, sigma at 0.04 with beta tiny)
// and in float32 too, where both passes sum in float32 per invocation (so their agreement is
// float32's, not the projection's).
TEST(Fit, ProjectedSumsHoldAtHardMediaInBothPrecisions) {
  const Scene s = fine_pixel_scene();
  const Medium truth{{0.012, 0.02, 0.03}, {0.011, 0.01, 0.006}, {0.9, 0.5, -0.3}};
  const Medium hard{{1e-6, 0.005, 0.04}, {1e-6, 0.005, 1e-7}, {0.99, -0.99, 0.0}};
  for (Precision p : {Precision::FP64, Precision::FP32}) {
    ForwardModel fm(context(), s, p, default_quadrature(p));
    fm.set_medium(truth);
    RgbImage img = fm.render(EvalPath::Radial);
    auto mask = fit::build_mask(s, img, nullptr, exclusion(s));
    fm.upload_measurement(img, mask.mask);
    fm.set_medium(hard, false);
    fm.update_weight_model();
    double worst = 0;
    for (Weighting w : {Weighting::Uniform, Weighting::Poisson}) {
      auto exact = fm.reduce(w, 1e-12, true);
      auto proj = fm.reduce(w, 1e-12);
      ASSERT_TRUE(fm.last_reduce_projected());
      for (int c = 0; c < 3; ++c) {
        const double a[] = {exact[c].ER, exact[c].ERs, exact[c].ERg, exact[c].RR, exact[c].RRs, exact[c].RsRs, exact[c].RgRg};
        const double b[] = {proj[c].ER, proj[c].ERs, proj[c].ERg, proj[c].RR, proj[c].RRs, proj[c].RsRs, proj[c].RgRg};
        for (int k = 0; k < 7; ++k) {
          ASSERT_TRUE(std::isfinite(b[k])) << precision_name(p) << " channel " << c << " sum " << k;
          const double e = std::abs(b[k] / a[k] - 1);
          worst = std::max(worst, e);
          EXPECT_LT(e, p == Precision::FP64 ? 1e-6 : 1e-5) << precision_name(p) << " weighting " << int(w) << " channel " << c
                                                            << " sum " << k << ": " << b[k] << " vs " << a[k];
        }
      }
      expect_same_without_derivatives(fm, w, 1e-12, exact, proj, p == Precision::FP64 ? 1e-12 : 1e-6);
    }
    std::printf("%s, hard media: projected vs plain sums, worst relative difference %.2g\n", precision_name(p), worst);
  }
}

// HDR data in any units: float32 fits with the source (and so the image) at 2^-83 and 2^83 W/sr
// (~1e-25, ~1e25: the sums' squares beyond float32's range either way, below 1e-38 or above
// 3e38, until the fit's sums were scaled by powers of two) give bit for bit the estimates and
// errors at 1 W/sr, for each weighting (the plain pass: a deterministic order); at 1e-25 and
// 1e25 W/sr (the data rounded differently) the Poisson fit still recovers the medium.
TEST(Fit, Float32FitsAreIndifferentToTheRadianceUnits) {
  Scene s = testing::point_scene(0.01, 0.01, 0.5, {150, 150, 125});
  s.camera.pixels = {64, 64};
  s.camera.mm_per_pixel = 300.0 / 64;
  const Medium truth{{0.012, 0.02, 0.03}, {0.011, 0.01, 0.006}, {0.9, 0.5, -0.3}};
  const Case c{truth, Medium{{0.02, 0.01, 0.02}, {0.01, 0.005, 0.01}, {0.5, 0.2, 0.1}}};
  auto fit_at = [&](double intensity, Weighting w) {
    Scene at = s;
    at.source.intensity = {intensity, intensity, intensity};
    ForwardModel fm(context(), at, Precision::FP32, default_quadrature(Precision::FP32));
    return fit_synthetic(fm, c, fit::Method::LevenbergMarquardt, w);
  };
  for (const Weighting w : {Weighting::Uniform, Weighting::Poisson, Weighting::Relative}) {
    const fit::FitResult one = fit_at(1.0, w);
    // Uniform weights in float32 carry percent errors at fine pixels (docs/FIT.md): said.
    const bool warned = std::any_of(one.warnings.begin(), one.warnings.end(),
                                    [](const std::string& s) { return s.find("float32 with uniform weights") != std::string::npos; });
    EXPECT_EQ(warned, w == Weighting::Uniform);
    for (const int e : {-83, 83}) {
      const fit::FitResult r = fit_at(std::ldexp(1.0, e), w);
      for (int ch = 0; ch < 3; ++ch) {
        SCOPED_TRACE("weighting " + std::to_string(int(w)) + ", 2^" + std::to_string(e) + " W/sr, channel " + "RGB"[ch]);
        const auto &a = one.channels[ch], &b = r.channels[ch];
        EXPECT_EQ(b.extinction, a.extinction);
        EXPECT_EQ(b.scattering, a.scattering);
        EXPECT_EQ(b.g, a.g);
        EXPECT_EQ(b.sd_extinction, a.sd_extinction);
        EXPECT_EQ(b.sd_g, a.sd_g);
        EXPECT_EQ(b.rms_error_percent, a.rms_error_percent);
      }
    }
  }
  for (const double intensity : {1e-25, 1e25}) {
    const fit::FitResult r = fit_at(intensity, Weighting::Poisson);
    for (int ch = 0; ch < 3; ++ch) {
      SCOPED_TRACE(std::to_string(intensity) + " W/sr, channel " + "RGB"[ch]);
      // float32's noise-free recovery here: within 6e-5 at 1 W/sr and at these (measured).
      EXPECT_NEAR(r.channels[ch].extinction, truth.extinction[ch], 5e-4 * truth.extinction[ch]);
      EXPECT_NEAR(r.channels[ch].scattering, truth.scattering[ch], 5e-4 * truth.scattering[ch]);
      EXPECT_NEAR(r.channels[ch].g, truth.g[ch], 5e-4);
    }
  }
}

// The projection's sums (fine pixels) undo the scales too: the image at 2^-83 W/sr gives the
// sums at 1 W/sr times the powers of two they carry, for each weighting (to float32's rounding;
// the listed pixels are summed in pixel order, so the two agree closer than that).
TEST(Fit, Float32ProjectedSumsAreIndifferentToTheRadianceUnits) {
  const Scene s = fine_pixel_scene();
  const Medium truth{{0.012, 0.02, 0.03}, {0.011, 0.01, 0.006}, {0.9, 0.5, -0.3}};
  const Medium other{{0.015, 0.015, 0.02}, {0.015, 0.015, 0.02}, {0.7, 0.3, 0.1}};
  std::array<std::array<ChannelSums, 3>, 3> at_one;
  for (const int e : {0, -83}) {
    Scene at = s;
    at.source.intensity = {std::ldexp(1.0, e), std::ldexp(1.0, e), std::ldexp(1.0, e)};
    ForwardModel fm(context(), at, Precision::FP32, default_quadrature(Precision::FP32));
    fm.set_medium(truth);
    RgbImage img = fm.render(EvalPath::Radial);
    auto mask = fit::build_mask(at, img, nullptr, exclusion(at));
    fm.upload_measurement(img, mask.mask);
    fm.set_medium(other);
    fm.update_weight_model();
    for (const Weighting w : {Weighting::Uniform, Weighting::Poisson, Weighting::Relative}) {
      const int pw = int(w);
      const auto sums = fm.reduce(w, std::ldexp(1e-9, e));
      ASSERT_TRUE(fm.last_reduce_projected());
      if (e == 0) {
        at_one[pw] = sums;
        // Reproducible: a new projection lists the pixels next to the source in pixel order, not
        // an atomic's (a fit's sigma moved by 2e-8 from run to run at 2048^2 in float64).
        fm.upload_measurement(img, mask.mask);
        const auto again = fm.reduce(w, std::ldexp(1e-9, e));
        for (int ch = 0; ch < 3; ++ch) {
          EXPECT_EQ(again[ch].ER, sums[ch].ER) << "weighting " << pw;
          EXPECT_EQ(again[ch].RR, sums[ch].RR) << "weighting " << pw;
          EXPECT_EQ(again[ch].RsRs, sums[ch].RsRs) << "weighting " << pw;
        }
        continue;
      }
      for (int ch = 0; ch < 3; ++ch) {
        const auto &a = at_one[pw][ch], &b = sums[ch];
        // data and model both carry 2^e: EE, ER, RR (and their derivatives) 2^(2e), weights 2^(-pw e)
        const double k = std::ldexp(1.0, (2 - pw) * e);
        const double one[] = {a.EE, a.ER, a.ERs, a.ERg, a.RR, a.RRs, a.RRg, a.RsRs, a.RsRg, a.RgRg};
        const double got[] = {b.EE, b.ER, b.ERs, b.ERg, b.RR, b.RRs, b.RRg, b.RsRs, b.RsRg, b.RgRg};
        for (int q = 0; q < 10; ++q)
          EXPECT_NEAR(got[q] / k, one[q], 1e-5 * std::abs(one[q])) << "weighting " << pw << " channel " << ch << " sum " << q;
      }
    }
  }
}

// The water calibration's verdict: a disk dimmer than single scattering predicts is fine, a
// brighter one (light the model lacks: multiple scattering) or a much dimmer one is said.
TEST(Fit, CalibrationWarnsWhereTheDimmingDisagreesWithTheFit) {
  fit::FitResult r;
  for (auto& ch : r.channels) ch.extinction = 0.01;
  fit::BulbCalibration cal;
  cal.sigma_hat = {0.0099, 0.008, 0.012};
  cal.predicted_sigma_hat = Rgb{0.01, 0.01, 0.01};
  fit::add_calibration_warnings(r, cal);
  ASSERT_EQ(r.warnings.size(), 2u);
  EXPECT_NE(r.warnings[0].find("channel G"), std::string::npos);
  EXPECT_NE(r.warnings[0].find("multiple scattering"), std::string::npos);
  EXPECT_NE(r.warnings[1].find("channel B"), std::string::npos);
  EXPECT_NE(r.warnings[1].find("same bulb"), std::string::npos);
}

// The water calibration refuses a clipped disk, and only that: a float image may hold a bulb
// brighter than half's ceiling (camera units; it was refused as "clipped"), a half channel at
// 65504 is clipped. The bulb here: I0 = 1e7 W/sr, r 6 mm, its disk ~9e4 W mm^-2 sr^-1.
TEST(Fit, WaterCalibrationRefusesHalfsCeilingNotBrightFloats) {
  Scene s = testing::sphere_scene(0.0, 0.0, 0.0, 6.0, {8, 8});
  s.camera.pixels = {96, 96};
  s.camera.mm_per_pixel = 1.25;
  s.camera.origin_mm = {90, 90};
  s.effects.direct = true;
  s.source.intensity = {1e7, 1e7, 1e7};
  ForwardModel water_fm(context(), s, Precision::FP64, default_quadrature(Precision::FP64));
  const RgbImage water = water_fm.render(EvalPath::Radial);
  Scene m = s;
  m.medium = Medium{{0.012, 0.02, 0.03}, {0.011, 0.012, 0.006}, {0.9, 0.5, -0.3}};
  ForwardModel medium_fm(context(), m, Precision::FP64, default_quadrature(Precision::FP64));
  const RgbImage medium = medium_fm.render(EvalPath::Radial);
  const fit::BulbCalibration cal = fit::calibrate_bulb(s, water, "water.exr", medium, "medium.exr");
  ASSERT_GT(cal.pixels, 0u);
  for (int c = 0; c < 3; ++c) {
    EXPECT_GT(cal.water_radiance[c], 65504.0);
    EXPECT_NEAR(cal.intensity[c], 1e7, 1e-6 * 1e7);
  }
  RgbImage clipped = water;
  for (auto& ch : clipped.channel)
    for (float& v : ch) v = std::min(v, 65504.0f);  // what a merge saved as half holds
  clipped.half = {true, true, true};
  try {
    fit::calibrate_bulb(s, clipped, "water_half.exr", medium, "medium.exr");
    ADD_FAILURE() << "a disk at half's ceiling was taken";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("water_half.exr: bulb pixel"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("clipped"), std::string::npos) << e.what();
  }
}

// A PNG mask: alpha where the image has transparency, else nonzero colour.
TEST(Fit, PngMasksFollowAlphaElseColour) {
  Scene s = camera_scene(16);
  s.camera.pixels = {16, 8};
  const std::string dir = ::testing::TempDir();
  for (cairo_format_t fmt : {CAIRO_FORMAT_ARGB32, CAIRO_FORMAT_RGB24}) {
    cairo_surface_t* surf = cairo_image_surface_create(fmt, 16, 8);
    cairo_t* cr = cairo_create(surf);
    cairo_set_operator(cr, CAIRO_OPERATOR_SOURCE);
    cairo_set_source_rgba(cr, 0, 0, 0, fmt == CAIRO_FORMAT_ARGB32 ? 0 : 1);  // left: excluded
    cairo_paint(cr);
    cairo_set_source_rgba(cr, fmt == CAIRO_FORMAT_ARGB32 ? 0 : 1, 1, 1, 1);  // right half: used
    cairo_rectangle(cr, 8, 0, 8, 8);
    cairo_fill(cr);
    cairo_destroy(cr);
    const std::string path = dir + "/mask_" + std::to_string(int(fmt)) + ".png";
    ASSERT_EQ(cairo_surface_write_to_png(surf, path.c_str()), CAIRO_STATUS_SUCCESS);
    cairo_surface_destroy(surf);
    auto m = fit::read_mask(path, s);
    for (int j = 0; j < 8; ++j)
      for (int i = 0; i < 16; ++i) EXPECT_EQ(m[j * 16 + i], i >= 8) << int(fmt) << " " << i << "," << j;
  }
  s.camera.pixels = {17, 8};
  EXPECT_THROW(fit::read_mask(dir + "/mask_0.png", s), InputError);
}

TEST(Fit, PaperMethodConvergesInUnder100Iterations) {
  ForwardModel fm(context(), camera_scene(256), Precision::FP64, default_quadrature(Precision::FP64));
  for (const Case& c : cases(3, 4)) {
    fit::FitResult r = fit_synthetic(fm, c, fit::Method::Paper, Weighting::Uniform);
    for (int ch = 0; ch < 3; ++ch) {
      EXPECT_LT(r.channels[ch].iterations, 100);
      // fminsearch's TolX = 1e-4: the paper's method stops well short of the other two.
      EXPECT_LE(std::abs(r.channels[ch].extinction / c.truth.extinction[ch] - 1), 0.05);
      EXPECT_LE(std::abs(r.channels[ch].g - c.truth.g[ch]), 0.01);
    }
  }
}

// Over many noise seeds the estimate must be unbiased within its standard error, and its
// spread must match the Cramer-Rao bound the fit reports (within 1.5x).
TEST(Fit, NoisyImagesAreUnbiasedAndReachTheReportedBound) {
  // 100 seeds: the spread known to ~7 %; 96^2: the same check as 128^2 at half the cost. Each fit
  // starts at the truth without the grid: the spread is the estimator's at its minimum (which
  // minimum the grid and the other sign of g find is the noise-free tests' and the CLI's matter),
  // and the fit costs a third (CI time).
  const int seeds = 100, pixels = 96;
  ForwardModel fm(context(), camera_scene(pixels), Precision::FP64, default_quadrature(Precision::FP64));
  Case c;
  c.truth = Medium{{0.012, 0.02, 0.03}, {0.011, 0.01, 0.006}, {0.9, 0.5, -0.3}};
  fm.set_medium(c.truth);
  RgbImage clean = fm.render(EvalPath::Radial);
  const double gain = 2e8;  // photons per unit radiance: ~1e5 at the brightest pixels
  std::vector<std::array<double, 9>> est;
  std::array<double, 9> reported{};
  for (int seed = 0; seed < seeds; ++seed) {
    RgbImage img = clean;
    add_noise(img, NoiseModel{NoiseModel::Kind::Poisson, gain}, 1000 + seed);
    auto mask = fit::build_mask(fm.scene(), img, nullptr, 3 * fm.scene().camera.mm_per_pixel);
    fit::FitOptions o;
    o.start = c.truth;
    o.global_start = false;
    fit::FitResult r = fit::fit_image(fm, img, mask.mask, o);
    std::array<double, 9> v{};
    for (int ch = 0; ch < 3; ++ch) {
      v[3 * ch] = r.channels[ch].extinction, v[3 * ch + 1] = r.channels[ch].scattering, v[3 * ch + 2] = r.channels[ch].g;
      reported[3 * ch] += r.channels[ch].sd_extinction / seeds;
      reported[3 * ch + 1] += r.channels[ch].sd_scattering / seeds;
      reported[3 * ch + 2] += r.channels[ch].sd_g / seeds;
    }
    est.push_back(v);
  }
  const char* names[3] = {"sigma", "beta", "g"};
  for (int k = 0; k < 9; ++k) {
    double mean = 0, var = 0;
    for (auto& v : est) mean += v[k] / seeds;
    for (auto& v : est) var += (v[k] - mean) * (v[k] - mean) / (seeds - 1);
    const double sd = std::sqrt(var), truth = k % 3 == 0 ? c.truth.extinction[k / 3] : k % 3 == 1 ? c.truth.scattering[k / 3] : c.truth.g[k / 3];
    const double bias_z = (mean - truth) / (sd / std::sqrt(double(seeds)));
    std::printf("channel %d %s: truth %.6g mean %.6g (bias %.2f standard errors), spread %.3g, reported %.3g (ratio %.2f)\n",
                k / 3, names[k % 3], truth, mean, bias_z, sd, reported[k], sd / reported[k]);
    EXPECT_LT(std::abs(bias_z), 3.5) << names[k % 3] << " channel " << k / 3;
    EXPECT_LT(sd / reported[k], 1.5) << names[k % 3] << " channel " << k / 3;
    EXPECT_GT(sd / reported[k], 1 / 1.5) << names[k % 3] << " channel " << k / 3;
  }
}

}  // namespace
}  // namespace dilute
