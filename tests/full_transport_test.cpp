// The full-transport fit (issue 8): its Monte Carlo's tent bins against the analytic single
// scattering, and parameter recovery on images of its own model (single scattering plus the
// Monte Carlo's higher orders) where the higher orders carry a large share of the light.
// Accuracy on independent all-orders photographs is the report's (`dilute-bench full`,
// docs/FULL_TRANSPORT.md), too long for a test.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <initializer_list>
#include <numbers>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "batch_share.h"
#include "cpu_reference.h"
#include "errors.h"
#include "estimator.h"
#include "fit_mask.h"
#include "forward_model.h"
#include "full_transport.h"
#include "gauss_legendre.h"
#include "monte_carlo.h"
#include "pixel_binning.h"
#include "test_support.h"

namespace dilute {
namespace {

using testing::context;

// The oracle's radiance averaged with the tent bin's hat weights around centre u (log rho).
double hat_mean(const Scene& s, double u, double du) {
  static const auto rule = gauss_legendre(8);
  double num = 0, den = 0;
  for (int side = -1; side <= 1; side += 2)
    for (size_t i = 0; i < rule.nodes.size(); ++i) {
      const double x = 0.5 + 0.5 * rule.nodes[i];  // 0..1 from the centre outwards
      const double rho = std::exp(u + side * x * du), w = 0.5 * rule.weights[i] * (1 - x) * rho * rho;
      num += w * reference::scene_radiance(s, 0, rho, 0, 1e-7);
      den += w;
    }
  return num / den;
}

// The radial Monte Carlo as these tests compare it: 16 tent bins, 64 batches, 2^20 photons.
MonteCarloSettings tent_settings(double rho_min_mm, double rho_max_mm) {
  MonteCarloSettings set;
  set.photons = 1 << 20;
  set.bins = 16;
  set.batches = 64;
  set.rho_min_mm = rho_min_mm;
  set.rho_max_mm = rho_max_mm;
  set.tent = true;
  return set;
}

// Two estimates of the higher orders, bin by bin within their batch errors: chi2 / bins, worst |z|.
std::pair<double, double> agreement(const MonteCarloProfile& a, const MonteCarloProfile& b) {
  double chi2 = 0, worst = 0;
  for (size_t k = 0; k < a.radiance[1].size(); ++k) {
    const double z = (a.radiance[1][k] - b.radiance[1][k]) / std::hypot(a.std_error[1][k], b.std_error[1][k]);
    chi2 += z * z, worst = std::max(worst, std::abs(z));
  }
  return {chi2 / a.radiance[1].size(), worst};
}

TEST(FullTransport, TentBinsFirstOrderEqualsTheAnalyticSingleScattering) {
  Scene s = testing::point_scene(0.01, 0.008, 0.9, {150, 150, 125});
  MonteCarloSettings set = tent_settings(3, 140);
  set.forced = true;  // as the full-transport fit runs it
  const MonteCarloProfile mc = run_monte_carlo(context(), s, set);
  ASSERT_EQ(mc.rho_edges_mm.size(), size_t(set.bins));  // the centres
  const double du = std::log(set.rho_max_mm / set.rho_min_mm) / set.bins;
  double chi2 = 0, worst = 0;
  for (int b = 0; b < set.bins; ++b) {
    const double want = hat_mean(s, std::log(mc.rho_edges_mm[b]), du);
    const double z = (mc.radiance[0][b] - want) / mc.std_error[0][b];
    chi2 += z * z, worst = std::max(worst, std::abs(z));
    EXPECT_LT(std::abs(z), 4.5) << "bin " << b << " at " << mc.rho_edges_mm[b] << " mm: MC " << mc.radiance[0][b] << " +- "
                                << mc.std_error[0][b] << ", analytic " << want;
    EXPECT_LT(mc.std_error[0][b], 0.2 * want) << "the test needs resolving power, bin " << b;
  }
  std::printf("tent bins: first order vs analytic over %d bins: chi2/bins %.2f, worst |z| %.2f\n", set.bins, chi2 / set.bins, worst);
  EXPECT_LT(chi2 / set.bins, 2.5);
  EXPECT_GT(chi2 / set.bins, 0.2) << "errors far larger than the scatter (overstated)";
}

TEST(FullTransport, TentBinsMakeTheCommonRandomNumberMonteCarloContinuousInTheMedium) {
  // A 0.1 % change of sigma moves every collision a little: with tent bins the profile moves
  // by about that much; with annulus bins, collisions hop between bins and it jumps.
  Scene s = testing::point_scene(0.02, 0.018, 0.85, {150, 150, 125});
  MonteCarloSettings set;
  set.photons = 1 << 16;
  set.bins = 64;
  set.rho_min_mm = 10;
  set.rho_max_mm = 150;
  double jump[3];
  for (int mode = 0; mode < 3; ++mode) {
    set.tent = mode >= 1;
    set.forced = mode == 2;
    const auto p = run_monte_carlo_sweep(context(), s, {{0.02, 0.018, 0.85}, {0.02 * 1.001, 0.018, 0.85}}, set);
    double worst = 0;
    for (int b = 0; b < set.bins; ++b) worst = std::max(worst, std::abs(p[1].radiance[1][b] / p[0].radiance[1][b] - 1));
    jump[mode] = worst;
  }
  std::printf("largest relative change of a bin for sigma x 1.001: annulus bins %.3g, tent bins %.3g, tent + forced %.3g\n", jump[0],
              jump[1], jump[2]);
  EXPECT_LT(jump[1], 0.5 * jump[0]);
  EXPECT_LT(jump[2], 0.01);
  EXPECT_LT(jump[2], 0.5 * jump[1]);
}

TEST(FullTransport, ForcedCollisionsKeepTheHigherOrders) {
  // The forced estimator against the analog one (independent seeds, the same tent bins) for
  // all orders >= 2: the same expectation, bin by bin within their batch errors.
  for (const SweepMedium m : {SweepMedium{0.033623, 0.002415, 0.842}, SweepMedium{0.01, 0.0099, 0.9}}) {
    Scene s = testing::point_scene(m.sigma, m.beta, m.g, {150, 150, 125});
    MonteCarloSettings set = tent_settings(10, 150);  // at 2^23: mean differences +0.04 % and -0.6 %, chi2/bins 1.26 and 0.83
    const MonteCarloProfile analog = run_monte_carlo(context(), s, set);
    set.forced = true;
    set.seed = 2;
    const MonteCarloProfile forced = run_monte_carlo(context(), s, set);
    const auto [chi2, worst] = agreement(forced, analog);
    double mean = 0;
    for (int b = 0; b < set.bins; ++b) mean += (forced.radiance[1][b] - analog.radiance[1][b]) / analog.radiance[1][b] / set.bins;
    std::printf("sigma %g albedo %.2f g %g: forced vs analog higher orders over %d bins: chi2/bins %.2f, worst |z| %.2f, mean "
                "relative difference %+.4f\n", m.sigma, m.beta / m.sigma, m.g, set.bins, chi2, worst, mean);
    EXPECT_LT(chi2, 2.5);
    EXPECT_LT(worst, 4.5);
  }
}

TEST(FullTransport, ReferenceSamplingKeepsTheExpectationAndIsSmoothInG) {
  // A medium sampled in a reference 3 % away in sigma and 0.03 in atanh g (likelihood-ratio
  // weights) against the same medium sampled in itself, independent seeds: the same
  // expectation. Then the smoothness the full-transport fit needs: g changed by 2e-3 moves the
  // bins by a smooth, small amount when both share a reference, and by more where the paths
  // fork (common random numbers alone, g ~ 0.9).
  for (const SweepMedium m : {SweepMedium{0.033623, 0.002415, 0.842}, SweepMedium{0.01, 0.0099, 0.9}}) {
    Scene s = testing::point_scene(m.sigma, m.beta, m.g, {150, 150, 125});
    MonteCarloSettings set = tent_settings(10, 150);
    set.forced = true;
    SweepMedium own = m;
    own.sigma_ref = m.sigma, own.g_ref = m.g;
    const MonteCarloProfile direct = run_monte_carlo_sweep(context(), s, {own}, set)[0];
    SweepMedium shifted = m;
    shifted.sigma_ref = m.sigma * 1.03, shifted.g_ref = std::tanh(std::atanh(m.g) + 0.03);
    set.reference = true;
    set.seed = 2;
    const MonteCarloProfile weighted = run_monte_carlo_sweep(context(), s, {shifted}, set)[0];
    const auto [chi2, worst] = agreement(weighted, direct);
    std::printf("sigma %g albedo %.2f g %g: reference-sampled vs direct higher orders: chi2/bins %.2f, worst |z| %.2f\n", m.sigma,
                m.beta / m.sigma, m.g, chi2, worst);
    EXPECT_LT(chi2, 2.5);
    EXPECT_LT(worst, 4.5);

    // Smoothness: the second difference over g - h, g, g + h (largest relative, over the bins).
    // For an analytic function it is ~ M'' h^2: a quarter when h halves; where the paths fork
    // it is the noise's.
    set.photons = 1 << 18;
    auto change = [&](bool reference, double h) {
      set.reference = reference;
      std::vector<SweepMedium> media;
      for (double dg : {-h, 0.0, h}) {
        SweepMedium q = m;
        q.g = m.g + dg;
        q.sigma_ref = m.sigma, q.g_ref = m.g;
        if (!reference) q.g_ref = q.g;
        media.push_back(q);
      }
      const auto r = run_monte_carlo_sweep(context(), s, media, set);
      double curvature = 0;
      for (int b = 0; b < set.bins; ++b)
        curvature = std::max(curvature, std::abs(r[2].radiance[1][b] - 2 * r[1].radiance[1][b] + r[0].radiance[1][b]) / r[1].radiance[1][b]);
      return curvature;
    };
    const double forked = change(false, 2e-3), shared = change(true, 2e-3), shared2 = change(true, 4e-3);
    std::printf("  second difference over g +- 2e-3: %.2e with common random numbers, %.2e with a shared reference (%.2e at "
                "+- 4e-3)\n", forked, shared, shared2);
    EXPECT_LT(shared, 0.1 * forked);
    EXPECT_NEAR(shared2 / shared, 4, 1) << "a shared reference makes the Monte Carlo analytic in g: second differences ~ h^2";
  }
}

Scene tank(int pixels, const Medium& m) {
  Scene s = load_scene(std::string(DILUTE_SOURCE_DIR) + "/examples/tank_centre.json");
  s.camera.pixels = {pixels, pixels};
  s.camera.mm_per_pixel = 300.0 / pixels;
  s.medium = m;
  return s;
}

// Noise-free images of the full model (its own Monte Carlo, the fit's seed, each medium sampled
// in itself): the fit samples in a reference medium near its iterate, i.e. on other paths, so
// the image is another realisation of its Monte Carlo and the estimate must land within its
// reported error (which is the Monte Carlo's, there being no photon noise), that error small
// enough to mean something. Not an independent realisation, though (measured 2026-12-20): with
// common random numbers the paths move continuously with the medium, so a reference near the
// truth traces nearly the image's own, the image's noise correlates with the model's, and the
// halves' pairing no longer removes the simulated-least-squares bias - on milk (lowfat) at 2^19
// R came out +2.9 % in all 12 seeds (an independent image seed: +0.8 +- 1.3 %). These tests
// check the optimiser on such images; the estimator's bias is measured on independent ones
// (docs/FULL_TRANSPORT.md, "Milk (lowfat)'s bias taken apart"), and the model's truth against
// independent all-orders photographs with photon noise is the report's. recovers_its_own_model
// below therefore draws its image on a seed of its own at 4x the fit's photons: the estimate
// must land within its reported error on an independent realisation (the image's noise, a
// quarter of the fit's in variance, in no reported error: ~1.12x the reported spread expected).
// sd_limits: the reported sd must be below these fractions of sigma and beta (the errors must
// mean something).
// The fit's own model at `truth` as the image (ft's photons and seed), and the mask of the
// pixels it covers.
std::pair<RgbImage, std::vector<uint8_t>> own_model_image(ForwardModel& fm, const fit::FullTransportOptions& ft, const Medium& truth) {
  const Scene& s = fm.scene();
  std::vector<uint8_t> mask = fit::build_mask(s, fm.render(EvalPath::Auto), nullptr, 3 * s.camera.mm_per_pixel).mask;
  RgbImage img = fit::full_transport_prediction(fm, mask, ft, truth);
  for (size_t k = 0; k < mask.size(); ++k) mask[k] = mask[k] && std::isfinite(img.channel[0][k]);
  return {std::move(img), std::move(mask)};
}

// The full fit of a 40 x 40 image of its own model at `truth`, from `start` or the grid. The
// image on the fit's seed and photons (image_seed 0), or on image_seed at 4x the photons: an
// independent realisation, whose noise (a quarter of the fit's in variance) is in no reported
// error.
fit::FitResult fit_own_image(const Medium& truth, const std::optional<Medium>& start, uint64_t photons, uint32_t seed,
                             uint32_t image_seed = 0) {
  Scene s = tank(40, truth);
  ForwardModel fm(context(), s, Precision::FP64, default_quadrature(Precision::FP64));
  fit::FullTransportOptions ft;
  ft.photons = photons;
  ft.start_photons = 1 << 14;
  ft.seed = seed;
  if (std::getenv("DILUTE_TEST_VERBOSE")) ft.progress = [](const std::string& l) { std::fprintf(stderr, "%s\n", l.c_str()); };
  fit::FullTransportOptions image_ft = ft;
  if (image_seed) image_ft.seed = image_seed, image_ft.photons = 4 * photons;
  const auto [img, mask] = own_model_image(fm, image_ft, truth);
  fit::FitOptions opt;
  if (start) opt.start = start, opt.global_start = false;
  return fit::fit_full_transport(fm, img, mask, opt, ft);
}

// Whether the result warns about channel c with any of `needles` in the warning.
bool channel_warned(const fit::FitResult& r, int c, std::initializer_list<const char*> needles) {
  for (const auto& w : r.warnings) {
    if (w.rfind(std::string("channel ") + "RGB"[c] + ":", 0) != 0) continue;
    for (const char* n : needles)
      if (w.find(n) != std::string::npos) return true;
  }
  return false;
}

// A milk-like medium (albedo 0.99, g 0.9, ~75 % of the light in higher orders) and a start 5 %
// away from it.
struct MilkLike {
  Medium truth{{0.01, 0.01, 0.01}, {0.0099, 0.0099, 0.0099}, {0.9, 0.9, 0.9}};
  Medium start() const {
    Medium m = truth;
    for (int c = 0; c < 3; ++c) m.extinction[c] *= 1.05, m.scattering[c] *= 0.9, m.g[c] -= 0.03;
    return m;
  }
};

void recovers_its_own_model(const Medium& truth, double min_share, const std::optional<Medium>& start = std::nullopt,
                            uint64_t photons = 1 << 18, std::array<double, 2> sd_limits = {0.08, 0.15}) {
  const fit::FitResult r = fit_own_image(truth, start, photons, 3, 1009);
  EXPECT_EQ(r.transport, "full");
  for (int c = 0; c < 3; ++c) {
    const auto& ch = r.channels[c];
    std::printf("channel %d: sigma %.6g (true %.6g), beta %.6g (%.6g), g %.4f (%.4f), share %.2f, %d iterations (%s)\n", c,
                ch.extinction, truth.extinction[c], ch.scattering, truth.scattering[c], ch.g, truth.g[c],
                ch.higher_order_share.value_or(-1), ch.iterations, ch.stopped.c_str());
    std::printf("  sd: sigma %.3g beta %.3g g %.3g; the largest batch's share of the Monte Carlo part's variance %.2f\n",
                ch.sd_extinction, ch.sd_scattering, ch.sd_g, ch.mc_top_batch_share);
    // No heavy-tail warning where g is moderate (normal batch means: above 0.6 ~0.3 % per parameter).
    EXPECT_LT(ch.mc_top_batch_share, 0.6) << c;
    EXPECT_NEAR(ch.extinction, truth.extinction[c], 3.5 * ch.sd_extinction) << c;
    EXPECT_NEAR(ch.scattering, truth.scattering[c], 3.5 * ch.sd_scattering) << c;
    EXPECT_NEAR(ch.g, truth.g[c], 3.5 * ch.sd_g) << c;
    // The errors must mean something: at 2^18 photons, 40 x 40, measured (2026-12-20, with the
    // independent last step) sigma 3.4-5.4 %, beta 3.4-13 %, g 0.004-0.007 over the three
    // channels; on the independent image (2026-12-21) 3.2-4.3 %, 3.4-11 %, 0.003-0.009, the
    // errors within 1.5 of them; the milk-like case at 2^20 7.2 %, 4.7 %, 0.006, within 0.5 of
    // them. At the fixed point alone 1.3-3.5 %, 3.1-4.6 %, 0.002-0.004 (its normal matrix
    // averages the two halves' slopes, whose difference - noise - adds to it along the
    // sigma-beta valley; the step's has one slope, independent of its value).
    // sd_limits default {0.08, 0.15}.
    EXPECT_LT(ch.sd_extinction, sd_limits[0] * truth.extinction[c]) << c;
    EXPECT_LT(ch.sd_scattering, sd_limits[1] * truth.scattering[c]) << c;
    EXPECT_LT(ch.sd_g, 0.01) << c;
    EXPECT_EQ(ch.stopped, "outer step below tolerance") << c;
    ASSERT_TRUE(ch.higher_order_share.has_value());
    EXPECT_GT(ch.sd_mc_extinction, 0) << "the model's own Monte Carlo noise is part of the error";
    EXPECT_GE(ch.sd_extinction, ch.sd_mc_extinction);
    EXPECT_EQ(ch.photons_per_evaluation, photons) << c;
    // Converged near the truth, its fixed point fits about as well as the best outer iterate (no
    // warning of a false fixed point); the iterate's rms is reported. (The estimate's own rms is
    // on the independent step's Monte Carlo, which does not share the image's noise.)
    EXPECT_GT(ch.outer_best_rms_percent, 0) << c;
    EXPECT_LE(ch.fixed_point_rms_percent, 1.5 * ch.outer_best_rms_percent) << c;
    EXPECT_GT(ch.rms_error_percent, 0) << c;
  }
  for (int c = 0; c < 3; ++c) EXPECT_FALSE(channel_warned(r, c, {"false fixed point"})) << c;
  EXPECT_GT(*r.channels[1].higher_order_share, min_share);
  EXPECT_GT(r.monte_carlo_photons, 0u);
}

TEST(FullTransport, RecoversTheMediumOfAnImageOfItsOwnModel) {
  // From the grid's start. Sea water at its Table 1 dilution (mostly absorbing: a fifth of the
  // light in higher orders), a juice-like medium (about half) and a moderate scatterer.
  recovers_its_own_model({{0.033623, 0.015, 0.008}, {0.002415, 0.006, 0.004}, {0.842, 0.7, 0.5}}, 0.3);
}

// From a start 10x below the truth in sigma and beta, over four seeds. The outer iteration
// travels (0.3 in log sigma per step, the step's bound) and its reference moves at nearly every
// step; sigma is weakly determined there (a thin medium), so the inner step wants sigma far down
// and beta up, across the bound beta <= sigma. Measured before (2026-12-20): the landed fit
// stopped seed 3's three channels at the outer iteration limit (rms 42-60 %), its reference
// frozen at the fifth move (wine R of the 15-media report stopped so at 2^21); with moves while
// travelling free but beta still clamped to the lowered sigma, seeds 4-6 crept down to fixed
// points at sigma 8-19x low (rms 72 %), reported converged; with the step onto the bound but
// travelling moves counted, 8 of 12 channels stopped at the outer limit, up to 81 % off.
TEST(FullTransport, FollowsItsReferenceFromAFarStart) {
  const Medium truth{{0.005, 0.004, 0.003}, {0.002, 0.002, 0.0015}, {0.7, 0.8, 0.6}};
  Medium start = truth;
  for (int c = 0; c < 3; ++c) start.extinction[c] /= 10, start.scattering[c] /= 10, start.g[c] -= 0.1;
  int heavy = 0;
  for (uint64_t seed : {3, 4, 5, 6}) {
    const fit::FitResult r = fit_own_image(truth, start, 1 << 18, seed);
    for (int c = 0; c < 3; ++c) {
      const auto& ch = r.channels[c];
      std::printf("seed %d channel %d: sigma %.6g (true %.6g), beta %.6g (%.6g), g %.4f (%.4f), sd %.3g %.3g %.3g, top batch %.2f, %s\n",
                  int(seed), c, ch.extinction, truth.extinction[c], ch.scattering, truth.scattering[c], ch.g, truth.g[c],
                  ch.sd_extinction, ch.sd_scattering, ch.sd_g, ch.mc_top_batch_share, ch.stopped.c_str());
      EXPECT_EQ(ch.stopped, "outer step below tolerance") << seed << " " << c;
      EXPECT_NEAR(ch.extinction, truth.extinction[c], 3.5 * ch.sd_extinction) << seed << " " << c;
      EXPECT_NEAR(ch.scattering, truth.scattering[c], 3.5 * ch.sd_scattering) << seed << " " << c;
      EXPECT_NEAR(ch.g, truth.g[c], 3.5 * ch.sd_g) << seed << " " << c;
      // Errors that mean something (measured: sigma 1.3-4.3 %, beta 0.75-1.6 %, g 0.0014-0.0029).
      EXPECT_LT(ch.sd_extinction, 0.05 * truth.extinction[c]) << seed << " " << c;
      EXPECT_LT(ch.sd_scattering, 0.05 * truth.scattering[c]) << seed << " " << c;
      EXPECT_LT(ch.sd_g, 0.01) << seed << " " << c;
      EXPECT_FALSE(channel_warned(r, c, {"false fixed point", "did not converge"})) << seed << " " << c;
      heavy += ch.mc_top_batch_share > fit::kTopBatchShare;
    }
  }
  // The heavy-tail check's threshold is passed by normal batch means 0.3-0.9 % of the time per
  // channel (batch_share.h): two of these twelve would be a 0.5 % event. (Seed 3's B channel
  // reaches 0.62; over seeds 4-10 that channel's median is 0.3, its largest 0.48.)
  EXPECT_LE(heavy, 1);
}

// --target-error: each channel refitted at the photons its Monte Carlo error asks for until the
// target is met, or stopped at --max-photons with a warning; the estimates stay within their
// (now smaller) errors. From 2^16 photons to the cap 2^18 in one round (one channel meets 3 %
// there, two stay above: the warning), a start near the truth (the grid is the tests' above),
// an image of 2^21 photons on another seed (its own noise is in no reported error, so it must
// have many more than the fit, and its paths must not be the fit's).
TEST(FullTransport, RaisesItsPhotonsUntilTheTargetErrorIsMet) {
  const Medium truth{{0.015, 0.01, 0.008}, {0.009, 0.006, 0.004}, {0.7, 0.6, 0.5}};
  Scene s = tank(32, truth);
  ForwardModel fm(context(), s, Precision::FP64, default_quadrature(Precision::FP64));
  fit::FullTransportOptions ft;
  ft.seed = 11;  // the image's; the fit's below
  ft.photons = 1 << 21;
  std::vector<uint8_t> mask = fit::build_mask(s, fm.render(EvalPath::Auto), nullptr, 3 * s.camera.mm_per_pixel).mask;
  const RgbImage img = fit::full_transport_prediction(fm, mask, ft, truth);
  for (size_t k = 0; k < mask.size(); ++k) mask[k] = mask[k] && std::isfinite(img.channel[0][k]);
  ft.seed = 3;
  ft.photons = 1 << 16;
  ft.target_error_percent = 3;
  ft.max_photons = 1 << 18;
  std::vector<std::string> lines;
  ft.progress = [&](const std::string& l) {
    lines.push_back(l);
    if (std::getenv("DILUTE_TEST_VERBOSE")) std::fprintf(stderr, "%s\n", l.c_str());
  };
  fit::FitOptions opt;
  opt.global_start = false, opt.start = truth;
  for (int c = 0; c < 3; ++c) opt.start->extinction[c] *= 1.05, opt.start->scattering[c] *= 0.9, opt.start->g[c] -= 0.03;
  const fit::FitResult r = fit::fit_full_transport(fm, img, mask, opt, ft);
  bool raised = false, capped = false;
  for (int c = 0; c < 3; ++c) {
    const auto& ch = r.channels[c];
    std::printf("channel %d: %llu photons, sigma %.6g (true %.6g) +- %.2g (mc %.2g), beta %.6g (%.6g) +- %.2g (mc %.2g), "
                "g %.4f (%.4f) +- %.2g (mc %.2g), %s\n", c, (unsigned long long)ch.photons_per_evaluation, ch.extinction,
                truth.extinction[c], ch.sd_extinction, ch.sd_mc_extinction, ch.scattering, truth.scattering[c], ch.sd_scattering,
                ch.sd_mc_scattering, ch.g, truth.g[c], ch.sd_g, ch.sd_mc_g, ch.stopped.c_str());
    const double t = ft.target_error_percent / 100;
    const bool met = ch.sd_mc_extinction <= t * ch.extinction && ch.sd_mc_scattering <= t * ch.scattering && ch.sd_mc_g <= t;
    EXPECT_TRUE(met || ch.photons_per_evaluation == ft.max_photons) << c;
    capped = capped || !met;
    raised = raised || ch.photons_per_evaluation > ft.photons;
    EXPECT_GT(ch.sd_mc_extinction, 0) << c;
    EXPECT_NEAR(ch.extinction, truth.extinction[c], 3.5 * ch.sd_extinction) << c;
    EXPECT_NEAR(ch.scattering, truth.scattering[c], 3.5 * ch.sd_scattering) << c;
    EXPECT_NEAR(ch.g, truth.g[c], 3.5 * ch.sd_g) << c;
    EXPECT_EQ(ch.stopped, "outer step below tolerance") << c;
  }
  EXPECT_TRUE(raised) << "2^16 photons cannot meet 3 %";
  // Each photon count's first outer iteration samples in a reference at its own start: a refit
  // that kept the previous stage's (spent) reference had its iterate drift from it (beer at 2^26).
  int refit_outers = 0;
  for (const auto& l : lines) {
    if (l.find("target error, outer 1, channel") == std::string::npos) continue;
    ++refit_outers;
    const auto from = l.find("from sigma "), ref = l.find("(reference 1: sigma ");
    ASSERT_NE(from, std::string::npos) << l;
    ASSERT_NE(ref, std::string::npos) << "the refit's first reference: " << l;
    EXPECT_EQ(std::stod(l.substr(from + 11)), std::stod(l.substr(ref + 20))) << l;
  }
  EXPECT_GT(refit_outers, 0) << "no refit's first outer iteration in the progress";
  bool warned = false;
  for (const auto& w : r.warnings) warned = warned || w.find("--target-error") != std::string::npos;
  EXPECT_EQ(warned, capped) << "a warning exactly when some channel stopped at --max-photons";
}

// A milk-like medium (albedo 0.99, g 0.9, ~75 % of the light in higher orders) from a start 5 %
// away. It used not to converge: the iterate wandered to beta 1.6 sigma, where the model's
// higher orders stay at albedo 1 while its single scattering grows. With the bound beta <= sigma
// (and steps along it, not projected onto it) it does (2026-12-14, 40 x 40, 2^20 photons: sigma
// +4.2 %, beta +1.8 %, g -0.003; reported sd 4.9 %, 3.7 %, 0.005). The milks' Monte Carlo noise
// is their problem: the sd limit here is 8 % (sigma), not 5 %.
TEST(FullTransport, ConvergesForAMilkLikeMediumFromANearbyStart) {
  const MilkLike milk;
  recovers_its_own_model(milk.truth, 0.5, milk.start(), 1 << 20, {0.08, 0.15});
}

// The false-fixed-point warning fires: on seed 15 of the milk-like case (docs/FULL_TRANSPORT.md,
// "The milk-like fit over seeds") the outer iteration passed rms 0.57 % at sigma -1.1 % and
// converged at sigma +7.8 % with rms 2.31 %. The warning names that point, and the figure is in
// the result. (A seed-specific case: another draw of the Monte Carlo would move it.)
TEST(FullTransport, WarnsWhereTheIterationLeftAPointThatFitsBetter) {
  const MilkLike milk;
  const fit::FitResult r = fit_own_image(milk.truth, milk.start(), 1 << 20, 15);
  for (int c = 0; c < 3; ++c) {
    const auto& ch = r.channels[c];
    std::printf("channel %d: sigma %.6g, rms %.3f %% at the fixed point, best outer rms %.3f %%\n", c, ch.extinction,
                ch.fixed_point_rms_percent, ch.outer_best_rms_percent);
    ASSERT_GT(ch.outer_best_rms_percent, 0) << c;
    EXPECT_GT(ch.fixed_point_rms_percent, 1.5 * ch.outer_best_rms_percent) << c;
    EXPECT_TRUE(channel_warned(r, c, {"false fixed point"})) << c;
  }
}

// A grey medium (albedo 1) fitted on its own model from the truth, with the albedo bounded at 1
// (free_albedo off): a channel that lands on the bound beta = sigma (here R) says so, and its
// errors are the censored estimate's (estimate_covariance): finite, positive, the Monte Carlo's
// part within them, and large enough to cover the estimate. (Whether they match the spread over
// seeds is the report's: docs/FULL_TRANSPORT.md, "outside 1".)
fit::FitResult fit_grey_at_albedo_one(bool free_albedo) {
  const Medium truth{{0.004, 0.004, 0.004}, {0.004, 0.004, 0.004}, {0.8, 0.5, 0.2}};
  Scene s = tank(32, truth);
  ForwardModel fm(context(), s, Precision::FP64, default_quadrature(Precision::FP64));
  fit::FullTransportOptions ft;
  ft.photons = 1 << 16;
  ft.seed = 5;
  ft.free_albedo = free_albedo;
  const auto [img, mask] = own_model_image(fm, ft, truth);
  fit::FitOptions opt;
  opt.start = truth, opt.global_start = false;
  return fit::fit_full_transport(fm, img, mask, opt, ft);
}

TEST(FullTransport, AtTheAlbedoBoundTheErrorsAreTheCensoredEstimates) {
  const Medium truth{{0.004, 0.004, 0.004}, {0.004, 0.004, 0.004}, {0.8, 0.5, 0.2}};
  const fit::FitResult r = fit_grey_at_albedo_one(false);
  int on_bound = 0;
  for (int c = 0; c < 3; ++c) {
    const auto& ch = r.channels[c];
    if (ch.scattering < ch.extinction) continue;
    ++on_bound;
    for (double sd : {ch.sd_extinction, ch.sd_scattering, ch.sd_g}) EXPECT_TRUE(std::isfinite(sd) && sd > 0) << c;
    EXPECT_LE(ch.sd_mc_extinction, ch.sd_extinction * (1 + 1e-12)) << c;
    EXPECT_NEAR(ch.extinction, truth.extinction[c], 3.5 * ch.sd_extinction) << c;
    EXPECT_NEAR(ch.g, truth.g[c], 3.5 * ch.sd_g) << c;
    bool warned = false;
    for (const auto& w : r.warnings) warned = warned || (w.find(std::string("channel ") + "RGB"[c]) != std::string::npos &&
                                                         w.find("censored at the bound") != std::string::npos);
    EXPECT_TRUE(warned) << c;
    std::printf("channel %c on the bound: sigma %.5g (sd %.2g, Monte Carlo %.2g), g %.4f (sd %.2g)\n", "RGB"[c], ch.extinction,
                ch.sd_extinction, ch.sd_mc_extinction, ch.g, ch.sd_g);
  }
  EXPECT_GE(on_bound, 1) << "a grey medium's own image, from the truth, leaves no channel on the bound";
}

// The same with the default free_albedo: the independent last step is free past the bound, so
// no channel stays on it censored; an estimate above albedo 1 says so, and all are within their
// (free) errors.
TEST(FullTransport, AChannelThatMeetsTheAlbedoBoundIsFreedPastIt) {
  const Medium truth{{0.004, 0.004, 0.004}, {0.004, 0.004, 0.004}, {0.8, 0.5, 0.2}};
  const fit::FitResult bounded = fit_grey_at_albedo_one(false), r = fit_grey_at_albedo_one(true);
  int freed = 0, above = 0;
  for (int c = 0; c < 3; ++c) {
    const auto& ch = r.channels[c];
    const bool was_on = bounded.channels[c].scattering >= bounded.channels[c].extinction;
    freed += was_on;
    std::printf("channel %c: bounded sigma %.5g beta %.5g; free sigma %.5g (sd %.2g) beta %.5g (sd %.2g) g %.4f (sd %.2g)\n", "RGB"[c],
                bounded.channels[c].extinction, bounded.channels[c].scattering, ch.extinction, ch.sd_extinction, ch.scattering,
                ch.sd_scattering, ch.g, ch.sd_g);
    EXPECT_FALSE(channel_warned(r, c, {"ran to its bound 1 ("})) << c;  // not censored at albedo 1
    for (double sd : {ch.sd_extinction, ch.sd_scattering, ch.sd_g}) EXPECT_TRUE(std::isfinite(sd) && sd > 0) << c;
    EXPECT_NEAR(ch.extinction, truth.extinction[c], 3.5 * ch.sd_extinction) << c;
    EXPECT_NEAR(ch.scattering, truth.scattering[c], 3.5 * ch.sd_scattering) << c;
    EXPECT_NEAR(ch.g, truth.g[c], 3.5 * ch.sd_g) << c;
    if (ch.scattering >= 1.1 * ch.extinction * (1 - 1e-9)) {
      // At 2^16 photons the free estimate's albedo spreads by ~8 %: it can meet the free bound
      // 1.1 (here R: sigma -13 %, 1.8 sd), where it is censored again, and says so.
      ++above;
      EXPECT_TRUE(channel_warned(r, c, {"ran to its bound 1.1"})) << c;
    } else if (ch.scattering > ch.extinction) {
      ++above;
      EXPECT_TRUE(channel_warned(r, c, {"albedo came out above 1"})) << c;
    } else {
      EXPECT_FALSE(channel_warned(r, c, {"albedo came out above 1"})) << c;
    }
  }
  for (const auto& w : r.warnings) std::printf("warning: %s\n", w.c_str());
  EXPECT_GE(freed, 1) << "no channel met the bound when bounded: the test does not exercise the freedom";
  std::printf("%d channels met the bound, %d came out above albedo 1\n", freed, above);
}

// The hard cases (the promise that they stay numerically stable), each on its own model's image
// (2^22 photons: its noise ~1/64 of the fit's in variance) from the truth, 32 x 32, the fit at
// 2^16 photons: an albedo of 1 % (beta -> 0: the higher orders vanish), a thin medium
// (sigma L 0.06) and the single scattering in float32 must land within 3.5 reported sd; where g
// is near the fit's bound |g| <= 0.99 both ways (albedo 0.9) only stability is asked - finite
// estimates and errors, positive errors, the bounds kept - because the fit is not accurate
// there: measured (2026-12-15, fit seeds 8-11, docs/FULL_TRANSPORT.md "Hard cases"), g 0.98 and
// -0.95 landed up to 10 sd off at 2^16 photons, and with the camera lobe still up to 8 sd
// (seed 9: sigma -52 %, converged, no heavy tail seen), at 2^21 3.6 sd (sigma -28 %). So those
// must say so: not converged, heavy-tailed, or outside the tested domain (|g| >= 0.95 at a
// higher-order share above 10 %). may_warn: a channel
// that must land within 3.5 sd or say that it did not converge or that one batch decides its
// error (top_batch_share): at 2^16, 32x below the default photons, moderate media too can stop
// at the outer iteration limit (float32 B at seed 11: g 0.12 against 0.3, warned).
// The hard cases' and the sphere's recipe: the scene's own full model at `truth` as the image
// (2^22 photons, seed 7: its noise ~1/64 of a 2^16 fit's in variance), fitted from the truth at
// `fit_photons` (fit_seed, 8). from_grid: from the start grid instead, the fit's progress lines
// kept in `said`; second_looks: FullTransportOptions' solve_from_other_best and settle_basins
// (false: the winner of the two starts by the rms at the fit's photons stands).
fit::FitResult fit_hard_case_recipe(const Scene& s, const Medium& truth, Precision precision, uint64_t fit_photons,
                                    bool from_grid = false, std::vector<std::string>* said = nullptr, uint32_t fit_seed = 8,
                                    bool second_looks = true) {
  ForwardModel fm(context(), s, precision, default_quadrature(precision));
  fit::FullTransportOptions ft;
  ft.photons = 1 << 22;
  ft.seed = 7;
  const bool verbose = std::getenv("DILUTE_TEST_VERBOSE");
  if (verbose) ft.progress = [](const std::string& l) { std::fprintf(stderr, "%s\n", l.c_str()); };
  const auto [img, mask] = own_model_image(fm, ft, truth);
  ft.seed = fit_seed;
  ft.photons = fit_photons;
  ft.solve_from_other_best = ft.settle_basins = second_looks;
  if (said)
    ft.progress = [said, verbose](const std::string& l) {
      said->push_back(l);
      if (verbose) std::fprintf(stderr, "%s\n", l.c_str());
    };
  fit::FitOptions opt;
  if (!from_grid) opt.start = truth, opt.global_start = false;
  fit::FitResult r = fit::fit_full_transport(fm, img, mask, opt, ft);
  if (r.start_grid) {  // whether the start grid's two signs of g were too close to call
    const auto& q = r.start_grid->other_sign_cost_ratio;
    std::printf("fit seed %u: the start grid's other-sign cost ratios %.3g, %.3g, %.3g: %s\n", fit_seed, q[0], q[1], q[2],
                r.start_grid->ran_again ? "ran again at more photons" : "not run again");
  }
  return r;
}

enum class Ask { Within, WithinOrWarned, StableAndWarned };
// A hard case's fit and its checks per channel (`ask`); from the grid the fit's progress lines
// are kept in `said` where given.
fit::FitResult recovers_a_hard_case(const Medium& truth, Precision precision, const std::array<Ask, 3>& ask, const char* what,
                                    uint64_t photons = 1 << 16, bool from_grid = false, uint32_t fit_seed = 8,
                                    std::vector<std::string>* said_out = nullptr) {
  SCOPED_TRACE(what);
  std::vector<std::string> own;
  std::vector<std::string>& said = said_out ? *said_out : own;
  const fit::FitResult r = fit_hard_case_recipe(tank(32, truth), truth, precision, photons, from_grid, from_grid ? &said : nullptr, fit_seed);
  EXPECT_EQ(r.transport, "full");
  if (r.transport != "full") return r;
  for (int c = 0; c < 3 && from_grid; ++c) {
    const std::string tag = std::string("other sign of g, channel ") + "RGB"[c] + ": abandoned";
    const bool stopped = std::any_of(said.begin(), said.end(), [&](const std::string& l) { return l.find(tag) != std::string::npos; });
    std::printf("%s, channel %c: the second start %s\n", what, "RGB"[c], stopped ? "stopped early (plainly worse)" : "solved to the end");
  }
  for (int c = 0; c < 3; ++c) {
    const auto& ch = r.channels[c];
    std::printf("%s, channel %c: sigma %.5g (true %.5g) sd %.2g, beta %.5g (%.5g) sd %.2g, g %.4f (%.4f) sd %.2g, %s, top batch %.2f, share %.2f\n",
                what, "RGB"[c], ch.extinction, truth.extinction[c], ch.sd_extinction, ch.scattering, truth.scattering[c],
                ch.sd_scattering, ch.g, truth.g[c], ch.sd_g, ch.stopped.c_str(), ch.mc_top_batch_share, ch.higher_order_share.value_or(-1));
    for (double v : {ch.extinction, ch.scattering, ch.g, ch.rms_error_percent, ch.mc_top_batch_share})
      EXPECT_TRUE(std::isfinite(v)) << c;
    for (double sd : {ch.sd_extinction, ch.sd_scattering, ch.sd_g}) EXPECT_TRUE(std::isfinite(sd) && sd > 0) << c;
    EXPECT_LE(std::abs(ch.g), 0.99 + 1e-12) << c;
    EXPECT_LE(ch.scattering, ch.extinction * (1 + 1e-12)) << c;
    const bool within = std::abs(ch.extinction - truth.extinction[c]) <= 3.5 * ch.sd_extinction &&
                        std::abs(ch.scattering - truth.scattering[c]) <= 3.5 * ch.sd_scattering &&
                        std::abs(ch.g - truth.g[c]) <= 3.5 * ch.sd_g;
    const bool warned =
        channel_warned(r, c, {"did not converge", "heavy-tailed", "outside what the full transport is tested accurate on", "wrong basin"});
    if (ask[c] == Ask::WithinOrWarned) {
      EXPECT_TRUE(within || warned) << c << ": off by more than 3.5 sd, unwarned";
    } else if (ask[c] == Ask::Within) {
      EXPECT_TRUE(within) << c;
    } else {
      EXPECT_TRUE(warned) << c << ": a channel the fit is not accurate on, unwarned";
    }
  }
  return r;
}

// A bulb of radius 5 mm (4 x 4 cap samples) instead of the point: the single scattering
// integrates the sphere's area samples, the Monte Carlo emits from its surface and lets the bulb
// absorb what comes back (docs/MONTE_CARLO.md). Its own model's image from the truth, as the
// hard cases: every channel within 3.5 reported sd, and no channel warned. At 2^18 photons
// (measured 2026-12-15, fit seeds 8-10: R sigma -3.4, +3.1, -2.9 %, all within 1.6 sd); at 2^16
// the errors of R reached 13 %. The point source on this image at 2^18 is no closer (fit seeds
// 8-13: R sigma -20 .. +12 %, up to 2.7 sd, docs/FULL_TRANSPORT.md).
TEST(FullTransport, FitsASphereSourceWithinItsErrors) {
  const Medium truth{{0.01, 0.02, 0.005}, {0.009, 0.01, 0.004}, {0.8, 0.5, 0.3}};
  Scene s = tank(32, truth);
  s.source.kind = Source::Kind::Sphere;
  s.source.radius_mm = 5;
  s.source.samples = {4, 4};
  const fit::FitResult r = fit_hard_case_recipe(s, truth, Precision::FP64, 1 << 18);
  ASSERT_EQ(r.transport, "full");
  for (int c = 0; c < 3; ++c) {
    const auto& ch = r.channels[c];
    std::printf("sphere r 5 mm, channel %c: sigma %.5g (true %.5g) sd %.2g, beta %.5g (%.5g) sd %.2g, g %.4f (%.4f) sd %.2g, %s, share %.2f\n",
                "RGB"[c], ch.extinction, truth.extinction[c], ch.sd_extinction, ch.scattering, truth.scattering[c], ch.sd_scattering,
                ch.g, truth.g[c], ch.sd_g, ch.stopped.c_str(), ch.higher_order_share.value_or(-1));
    EXPECT_NEAR(ch.extinction, truth.extinction[c], 3.5 * ch.sd_extinction) << c;
    EXPECT_NEAR(ch.scattering, truth.scattering[c], 3.5 * ch.sd_scattering) << c;
    EXPECT_NEAR(ch.g, truth.g[c], 3.5 * ch.sd_g) << c;
    EXPECT_LT(ch.sd_extinction, 0.15 * truth.extinction[c]) << c << ": an error too large to mean anything";
  }
  for (const auto& w : r.warnings) {
    std::printf("warning: %s\n", w.c_str());
    EXPECT_EQ(w.rfind("channel ", 0), std::string::npos) << w;
  }
}

TEST(FullTransport, HardCasesStayFiniteAndTheFitAbleOnesWithinTheirErrors) {
  recovers_a_hard_case({{0.01, 0.01, 0.01}, {0.009, 0.009, 0.0001}, {0.98, -0.95, 0.5}}, Precision::FP64,
                       {Ask::StableAndWarned, Ask::StableAndWarned, Ask::Within}, "g 0.98, g -0.95, albedo 0.01");
  recovers_a_hard_case({{0.0002, 0.004, 0.02}, {0.00018, 0.002, 0.018}, {0.7, 0.6, 0.3}}, Precision::FP32,
                       {Ask::Within, Ask::WithinOrWarned, Ask::WithinOrWarned}, "float32: sigma 2e-4, 0.004, 0.02");
}

// The model's Monte Carlo ends a path after 3000 orders; where more than 0.1 % of the energy is
// still in the medium then, the model lacks it and the estimate is biased: the fit must say so
// for that channel and for no other. R: sigma 0.2 mm^-1 (the fit's bound), albedo 1, g -0.9
// (1.67 % capped, `dilute simulate`; 0.5 % at sigma 0.18); G and B dilute (nothing capped). From
// the truth, at few photons (what is asked is the warning, not the estimate: finite).
TEST(FullTransport, WarnsWhereItsMonteCarloLeavesEnergyInTheMedium) {
  const Medium truth{{0.2, 0.01, 0.005}, {0.2, 0.009, 0.004}, {-0.9, 0.5, 0.3}};
  ForwardModel fm(context(), tank(12, truth), Precision::FP64, default_quadrature(Precision::FP64));
  fit::FullTransportOptions ft;
  ft.photons = 1 << 12;
  ft.seed = 7;
  if (std::getenv("DILUTE_TEST_VERBOSE")) ft.progress = [](const std::string& l) { std::fprintf(stderr, "%s\n", l.c_str()); };
  const auto [img, mask] = own_model_image(fm, ft, truth);
  fit::FitOptions opt;
  opt.start = truth, opt.global_start = false;
  const fit::FitResult r = fit::fit_full_transport(fm, img, mask, opt, ft);
  ASSERT_EQ(r.transport, "full");
  for (const auto& w : r.warnings) std::printf("warning: %s\n", w.c_str());
  EXPECT_TRUE(channel_warned(r, 0, {"of the emitted energy was still in the medium after 3000 scattering orders"}));
  for (int c = 1; c < 3; ++c) EXPECT_FALSE(channel_warned(r, c, {"still in the medium"})) << c;
  for (const auto& ch : r.channels)
    for (double v : {ch.extinction, ch.scattering, ch.g}) EXPECT_TRUE(std::isfinite(v));
}

// The hard cases from the start grid, at the fit's default 2^21 photons: the grid and its
// second start (the other sign of g) must find the truth's basin or say that they did not.
// Measured before the second start was solved whatever its grid cost (2026-12-22, eighteenth
// session): g -0.95 (G) landed at g +0.90, sigma 3x, and float32 B (sigma 0.02, albedo 0.9,
// g 0.3) at sigma -28 %, g -0.09 (~40 sd), both converged and unwarned - the second start's grid
// node cost 2.3-2.9x the first's and was not solved, although its basin fits better (rms 0.34 %
// against 0.46 %, B). At 2^16 photons the Monte Carlo's noise hides that difference (B: 1.60 %
// against 1.30 %: the wrong basin wins), so these tests run at the default. Over fit seeds 8-11
// the mended fit passed at 8, 9 and 11 and failed at 10 (float32 B at sigma -29 %, unwarned: both
// starts in a basin that straddles g = 0 - mended in the nineteenth session, next test; G in the
// wrong basin, warned - since the twentieth session's inner-solve stop seed 10 lands right, and
// seeds 11, 13, 16 needed the third solve from the losing start's best point or the finer early
// stop: the tests after it). Until the twenty-fifth session one more test asked the same of both
// cases at fit seed 8 (347 s of the sanitized CI's 2700 s of tests); the three draws below, each
// kept for a failure it mended, ask every channel what it asked: float32 at fit seed 10, the
// g +-0.95 case at fit seeds 11 and 16.
//
// Float32 B of the hard cases (sigma 0.02, albedo 0.9, g 0.3) from the grid at fit seed 10
// (2026-12-22, nineteenth session): the coarse grid's best node is g 0.0, its finer grid's best
// g -0.05, and the cost along sigma 0.01-0.018 is flat over g -0.2 .. 0.3 at the grid's photons.
// With the second start on the other side of the coarse node (g -0.2) both starts lay in a basin
// at g -0.1 that straddles g = 0: sigma -29 %, unwarned (also at fit seeds 14 and 16, from a
// second start at g 0.05 / 0.0; six other seeds of 8-16 were right). The second start now takes
// the other sign of the first start's g, at least 0.25 from it (g 0.25 here), and the fit must
// land in the truth's basin, within its errors (seeds 8-16 all did, by hand).
TEST(FullTransport, ASecondStartAcrossGZeroFromTheFirstStartsSide) {
  recovers_a_hard_case({{0.0002, 0.004, 0.02}, {0.00018, 0.002, 0.018}, {0.7, 0.6, 0.3}}, Precision::FP32,
                       {Ask::Within, Ask::Within, Ask::Within}, "grid, fit seed 10: float32: sigma 2e-4, 0.004, 0.02", 1 << 21, true, 10);
}

// The hard case from the grid at fit seed 11 (2026-12-22, twentieth session): G (g -0.95,
// albedo 0.9) has its second start reach rms 1.55 % near the truth and wander off along g, so the
// first start's 2.94 % at sigma 3x, g +0.90 wins. Without the third solve from the losing start's
// best point and the comparison at more photons (FullTransportOptions::solve_from_other_best,
// settle_basins false) that winner stands, and the fit must say so: the estimate fits worse than
// a point its other start passed. (The same wrong basin
// was warned at fit seeds 10, 12, 14 in the nineteenth session's code; its inner solve ended
// later, and seed 10 was this test's draw.)
//
// Skipped unless DILUTE_LONG_TESTS is set (twenty-seventh session): the sanitized CI ran 31.5 min
// on a slow day (tests 1501 s), this test 165 s of it, and it checks a warning of a non-default
// option (the fit's defaults run the third solve, next test). Run it with
// `DILUTE_LONG_TESTS=1 ctest --test-dir build -R WarnsWhereTheOtherStart`.
TEST(FullTransport, WarnsWhereTheOtherStartPassedAPointThatFitsBetter) {
  if (!std::getenv("DILUTE_LONG_TESTS")) GTEST_SKIP() << "a long test (165 s sanitized): set DILUTE_LONG_TESTS=1 to run it";
  const Medium truth{{0.01, 0.01, 0.01}, {0.009, 0.009, 0.0001}, {0.98, -0.95, 0.5}};
  const fit::FitResult r = fit_hard_case_recipe(tank(32, truth), truth, Precision::FP64, 1 << 21, true, nullptr, 11, false);
  for (const auto& w : r.warnings) std::printf("warning: %s\n", w.c_str());
  const auto& g = r.channels[1];
  std::printf("G: sigma %.5g (true 0.01), g %.4f (true -0.95), sd %.2g\n", g.extinction, g.g, g.sd_extinction);
  EXPECT_TRUE(channel_warned(r, 1, {"wrong basin"}))
      << "G unwarned: if it now lands in the truth's basin (g " << g.g << "), this draw no longer exercises the warning";
  // B (albedo 0.01) lands within its error, its second start stopped early: no such warning.
  EXPECT_FALSE(channel_warned(r, 2, {"wrong basin"}));
}

// The same draw with the third solve (the default): from the second start's best point (rms
// 1.55 %) it settles at 1.76 % and is kept; G must land in the truth's basin, within 3.5 sd.
// Over fit seeds 8-16 this hard case now lands in the truth's basin at all nine (the nineteenth
// session's code: five; docs/FULL_TRANSPORT.md, "A third solve").
TEST(FullTransport, ASolveFromTheLosingStartsBestPointFindsTheTruthsBasin) {
  const Medium truth{{0.01, 0.01, 0.01}, {0.009, 0.009, 0.0001}, {0.98, -0.95, 0.5}};
  std::vector<std::string> said;
  // R (g 0.98) only stable and warned, as every hard case at |g| >= 0.95; G and B within 3.5 sd.
  const fit::FitResult r = recovers_a_hard_case(truth, Precision::FP64, {Ask::StableAndWarned, Ask::Within, Ask::Within},
                                                "grid, fit seed 11: g 0.98, g -0.95, albedo 0.01", 1 << 21, true, 11, &said);
  for (const auto& w : r.warnings) std::printf("warning: %s\n", w.c_str());
  const auto kept = [&](char ch) {
    const std::string tag = std::string("channel ") + ch + ": from the ";  // the other start's or the winner's own best point
    return std::any_of(said.begin(), said.end(), [&](const std::string& l) {
      return l.find(tag) != std::string::npos && l.find(" best point (rms") != std::string::npos && l.find(": kept") != std::string::npos;
    });
  };
  EXPECT_TRUE(kept('G')) << "the third solve did not run or was not kept: this draw no longer exercises it";
  // Its two comparisons of ends apart are plain at 4x the photons (predicted at 3.3 and 3.7
  // standard errors; the 16x runs they spare agreed, docs/FULL_TRANSPORT.md): decided there.
  EXPECT_TRUE(std::any_of(said.begin(), said.end(), [](const std::string& l) {
    return l.find("channel G: two ends apart") != std::string::npos && l.find("(decided there: ") != std::string::npos;
  })) << "no comparison decided at 4x the photons: this draw no longer exercises it";
  const auto& g = r.channels[1];
  std::printf("G: sigma %.5g (true 0.01) sd %.2g, beta %.5g (0.009) sd %.2g, g %.4f (-0.95) sd %.2g\n", g.extinction,
              g.sd_extinction, g.scattering, g.sd_scattering, g.g, g.sd_g);
  EXPECT_FALSE(channel_warned(r, 1, {"wrong basin"}));
}

// The same hard case at fit seed 16 (twentieth session): the second start's first full-photon
// outer iteration had rms 5.13 % at its iterate, above the early stop's bar (1.5 x the first
// start's 3.31 %), while its step led to an inner 2.74 %, into the truth's basin. Stopped on the
// iterate's rms alone, the first start's sigma 5.4x, g +0.93 stood, unwarned; the early stop now
// asks the inner solve's rms too, and G must land in the truth's basin (g < 0, sigma and beta
// within 3.5 sd; its g, at -0.960 against -0.95, is 3.7 sd off and warned as outside the tested
// domain, |g| >= 0.95).
TEST(FullTransport, TheEarlyStopSparesASecondStartOnItsWayDown) {
  const Medium truth{{0.01, 0.01, 0.01}, {0.009, 0.009, 0.0001}, {0.98, -0.95, 0.5}};
  std::vector<std::string> said;
  // R stable and warned, B within 3.5 sd; G as below (its g may be warned instead).
  const fit::FitResult r = recovers_a_hard_case(truth, Precision::FP64, {Ask::StableAndWarned, Ask::WithinOrWarned, Ask::Within},
                                                "grid, fit seed 16: g 0.98, g -0.95, albedo 0.01", 1 << 21, true, 16, &said);
  for (const auto& w : r.warnings) std::printf("warning: %s\n", w.c_str());
  const bool stopped = std::any_of(said.begin(), said.end(), [](const std::string& l) {
    return l.find("other sign of g, channel G: abandoned") != std::string::npos;
  });
  EXPECT_FALSE(stopped) << "G's second start was stopped early";
  const auto& g = r.channels[1];
  std::printf("G: sigma %.5g (true 0.01) sd %.2g, beta %.5g (0.009) sd %.2g, g %.4f (-0.95) sd %.2g\n", g.extinction,
              g.sd_extinction, g.scattering, g.sd_scattering, g.g, g.sd_g);
  EXPECT_LT(g.g, 0) << "G in the wrong basin";
  EXPECT_NEAR(g.extinction, 0.01, 3.5 * g.sd_extinction);
  EXPECT_NEAR(g.scattering, 0.009, 3.5 * g.sd_scattering);
  EXPECT_TRUE(channel_warned(r, 1, {"outside what the full transport is tested accurate on"}) ||
              std::abs(g.g + 0.95) <= 3.5 * g.sd_g)
      << "g off by more than 3.5 sd, unwarned";
}

// A full-resolution photograph is fitted in k x k blocks (pixel_binning.h): a block's mean is
// the pixel of a camera with k times larger pixels, which the forward model renders by its own
// footprint quadrature - an independent check of the block means and of the binned camera's
// geometry (origin, pitch, the remainder dropped).
TEST(FullTransport, BinnedPixelsAreTheLargerCamerasPixels) {
  EXPECT_EQ(fit::binning_factor(1000, 1024), 1);
  EXPECT_EQ(fit::binning_factor(4096, 1024), 2);
  EXPECT_EQ(fit::binning_factor(4097, 1024), 3);
  EXPECT_EQ(fit::binning_factor(24000000, size_t(1) << 20), 5);
  const Medium m{{0.01, 0.02, 0.004}, {0.009, 0.01, 0.004}, {0.8, 0.5, -0.3}};
  Scene s = tank(66, m);  // 66 = 3 x 22: binned by 4, two rows and columns are left over
  s.camera.pixels = {66, 63};
  ForwardModel fine(context(), s, Precision::FP64, default_quadrature(Precision::FP64));
  RgbImage img = fine.render(EvalPath::Auto);
  std::vector<uint8_t> mask = fit::build_mask(s, img, nullptr, 3 * s.camera.mm_per_pixel).mask;
  img.channel[1][size_t(40) * 66 + 50] = NAN;  // a NaN pixel drops its block (mask kept: bin_pixels checks)
  mask[size_t(10) * 66 + 9] = 0;               // and so does one masked-out pixel
  const fit::BinnedImage b = fit::bin_pixels(s, img, mask, 4);
  ASSERT_EQ(b.scene.camera.pixels[0], 16);
  ASSERT_EQ(b.scene.camera.pixels[1], 15);
  EXPECT_EQ(b.mask[size_t(10) * 16 + 12], 0) << "the block holding the NaN";
  EXPECT_EQ(b.mask[size_t(2) * 16 + 2], 0) << "the block holding the masked-out pixel";
  ForwardModel coarse(context(), b.scene, Precision::FP64, default_quadrature(Precision::FP64));
  const RgbImage want = coarse.render(EvalPath::Auto);
  double worst = 0;
  size_t used = 0;
  for (size_t q = 0; q < b.mask.size(); ++q) {
    if (!b.mask[q]) continue;
    ++used;
    for (int c = 0; c < 3; ++c) worst = std::max(worst, std::abs(double(b.image.channel[c][q]) / want.channel[c][q] - 1));
  }
  std::printf("%zu blocks used, worst relative difference to the coarse camera's render %.2e\n", used, worst);
  EXPECT_GT(used, 150u);
  EXPECT_LT(worst, 1e-4);
}

// --transport auto from a given start (--start scene|water: no grid): the share of higher orders
// is predicted by one Monte Carlo at the start, and below the tolerance the fit hands back to
// single scattering before any iteration. A dense medium (sigma 0.02 in the paper's tank: ~85 %
// of the light at rho >= 5 mm in higher orders, Cli.FitReportsTheShareOfHigherOrdersAtItsEstimate).
TEST(FullTransport, AutoPredictsTheShareAtAGivenStart) {
  const Medium m{{0.02, 0.02, 0.02}, {0.018, 0.018, 0.018}, {0.6, 0.6, 0.6}};
  Scene s = tank(32, m);
  ForwardModel fm(context(), s, Precision::FP64, default_quadrature(Precision::FP64));
  const RgbImage img = fm.render(EvalPath::Auto);
  const std::vector<uint8_t> mask = fit::build_mask(s, img, nullptr, 3 * s.camera.mm_per_pixel).mask;
  fit::FitOptions opt;
  opt.global_start = false, opt.start = m;
  fit::FullTransportOptions ft;
  ft.auto_tolerance = 0.95;
  const fit::FitResult r = fit::fit_full_transport(fm, img, mask, opt, ft);
  EXPECT_EQ(r.transport, "single");
  double share[3] = {0, 0, 0};
  ASSERT_EQ(std::sscanf(r.transport_why.c_str(), "the start predicts %lf %%, %lf %%, %lf %%", &share[0], &share[1], &share[2]), 3)
      << r.transport_why;
  for (double v : share) {
    EXPECT_GT(v, 60) << r.transport_why;
    EXPECT_LT(v, 95) << r.transport_why;
  }
  EXPECT_GT(r.monte_carlo_photons, 0u);
  EXPECT_LE(r.monte_carlo_photons, 3u << 16) << "one Monte Carlo at the start, no grid";
}

// Without the global start and without a given one (`dilute fit --start scene`) the fit begins
// at the scene's medium, as the single-scattering fit does: until the twenty-first session the
// full transport ran its grid there instead, silently.
TEST(FullTransport, WithoutTheGlobalStartBeginsAtTheScenesMedium) {
  const Medium truth{{0.02, 0.02, 0.02}, {0.018, 0.018, 0.018}, {0.6, 0.6, 0.6}};
  Scene s = tank(24, truth);
  ForwardModel fm(context(), s, Precision::FP64, default_quadrature(Precision::FP64));
  fit::FullTransportOptions ft;
  ft.photons = 1 << 14;
  ft.fixed_point = false;  // the independent step from the start alone: the test is of where it begins
  std::vector<std::string> said;
  ft.progress = [&](const std::string& l) { said.push_back(l); };
  const auto [img, mask] = own_model_image(fm, ft, truth);
  fit::FitOptions opt;
  opt.global_start = false;
  ASSERT_FALSE(opt.start.has_value());
  const fit::FitResult r = fit::fit_full_transport(fm, img, mask, opt, ft);
  EXPECT_EQ(r.transport, "full");
  for (const char* ch : {"R", "G", "B"})
    for (int k = 0; k < 2; ++k) {
      const std::string want = std::string("full transport: start ") + ch + " " + std::to_string(k) + ": sigma 0.02 beta 0.018 g 0.600";
      EXPECT_NE(std::find_if(said.begin(), said.end(), [&](const std::string& l) { return l.rfind(want, 0) == 0; }), said.end())
          << want;
    }
  for (const auto& l : said) EXPECT_EQ(l.find("start grid"), std::string::npos) << l;
}

TEST(FullTransport, RefusesWhatItCannotFit) {
  const Medium m{{0.01, 0.01, 0.01}, {0.009, 0.009, 0.009}, {0.8, 0.8, 0.8}};
  Scene s = tank(24, m);
  ForwardModel fm(context(), s, Precision::FP32, default_quadrature(Precision::FP32));
  const RgbImage img = fm.render(EvalPath::Auto);
  const std::vector<uint8_t> mask(img.channel[0].size(), 1);
  fit::FitOptions paper;
  paper.method = fit::Method::Paper;
  try {
    fit::fit_full_transport(fm, img, mask, paper, {});
    FAIL() << "the paper's method was accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.code, kExitUsage);
  }
  Scene side = s;
  side.source.position_mm = {0, 150, 125};  // no disc on the face around the source
  ForwardModel fs(context(), side, Precision::FP32, default_quadrature(Precision::FP32));
  EXPECT_THROW(fit::fit_full_transport(fs, fs.render(EvalPath::Auto), mask, fit::FitOptions{}, {}), InputError);
}

}  // namespace
}  // namespace dilute
