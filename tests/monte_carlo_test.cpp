// The Monte Carlo against independent oracles: its first order against the analytic single
// scattering (the float64 adaptive oracle, averaged over each radial bin), the energy balance,
// the escape of a pure absorber against a quadrature over the sphere of directions, and
// bit-for-bit reproducibility whatever the dispatch size.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <numbers>
#include <vector>

#include "cpu_reference.h"
#include "errors.h"
#include "forward_model.h"
#include "gauss_legendre.h"
#include "monte_carlo.h"
#include "radial_interpolation.h"
#include "test_support.h"

namespace dilute {
namespace {

using testing::context;

Scene centre_scene(double sigma, double beta, double g) { return testing::point_scene(sigma, beta, g, {150, 150, 125}); }

// The analytic radiance averaged over an annulus.
double annulus_mean(const Scene& s, double r0, double r1) {
  const Medium& m = *s.medium;
  reference::Channel ch{m.extinction[0], m.scattering[0], m.g[0], s.source.intensity[0]};
  return reference::point_radiance_annulus(ch, 0, s.source.position_mm[2], s.tank.size_mm[2], r0, r1);
}

TEST(MonteCarlo, FirstOrderEqualsTheAnalyticSingleScattering) {
  for (double g : {0.0, 0.9, -0.5}) {
    Scene s = centre_scene(0.01, 0.008, g);
    MonteCarloSettings set;
    set.photons = 1 << 21;
    set.bins = 20;
    set.batches = 64;  // batch means: more batches, a steadier error estimate
    set.rho_min_mm = 2;
    set.rho_max_mm = 140;
    MonteCarloProfile mc = run_monte_carlo(context(), s, set);
    double chi2 = 0, worst = 0;
    for (int b = 0; b < set.bins; ++b) {
      const double want = annulus_mean(s, mc.rho_edges_mm[b], mc.rho_edges_mm[b + 1]);
      const double z = (mc.radiance[0][b] - want) / mc.std_error[0][b];
      chi2 += z * z;
      worst = std::max(worst, std::abs(z));
      EXPECT_LT(std::abs(z), 4.5) << "g=" << g << " bin " << b << " rho " << mc.rho_edges_mm[b] << ": MC " << mc.radiance[0][b]
                                  << " +- " << mc.std_error[0][b] << ", analytic " << want;
      EXPECT_LT(mc.std_error[0][b], 0.2 * want) << "the test needs resolving power, bin " << b;
    }
    std::printf("g=%g: first order vs analytic over %d bins: chi2/bins %.2f, worst |z| %.2f, %.2f s (%.3g photons/s)\n", g,
                set.bins, chi2 / set.bins, worst, mc.seconds, double(mc.photons) / mc.seconds);
    EXPECT_LT(chi2 / set.bins, 2.5) << "g=" << g;
    EXPECT_GT(chi2 / set.bins, 0.2) << "g=" << g << ": errors far larger than the scatter (overstated)";
  }
}

// The oracle's radiance of a sphere scene averaged over an annulus (area weights, 8-node
// Gauss-Legendre in rho, split at the bulb's rim where the profile has a kink).
double sphere_annulus_mean(const Scene& s, double r0, double r1) {
  const double r = s.source.radius_mm;
  static const auto rule = gauss_legendre(8);
  auto part = [&](double a, double b) {
    double sum = 0;
    for (size_t i = 0; i < rule.nodes.size(); ++i) {
      const double rho = 0.5 * (a + b) + 0.5 * (b - a) * rule.nodes[i];
      sum += 0.5 * (b - a) * rule.weights[i] * 2 * std::numbers::pi * rho * reference::scene_radiance(s, 0, rho, 0, 1e-6);
    }
    return sum;
  };
  const double sum = r0 < r && r < r1 ? part(r0, r) + part(r, r1) : part(r0, r1);
  return sum / (std::numbers::pi * (r1 * r1 - r0 * r0));
}

struct ZScores {
  double chi2 = 0, worst = 0;
  int n = 0;
  void add(double got, double want, double se) {
    const double z = (got - want) / se;
    chi2 += z * z, worst = std::max(worst, std::abs(z)), ++n;
  }
};

TEST(MonteCarlo, SphereFirstOrderEqualsTheAnalyticSingleScattering) {
  // A 5 mm bulb: the bins start in front of it (lines of sight that end on the bulb) and run
  // past its rim; the Monte Carlo hides collisions behind the bulb from the camera.
  for (double g : {0.0, 0.9, -0.5}) {
    Scene s = testing::sphere_scene(0.01, 0.008, g, 5.0, {16, 16});
    s.effects = {true, false};
    MonteCarloSettings set;
    set.photons = 1 << 21;
    set.bins = 16;
    set.batches = 64;
    set.rho_min_mm = 1;
    set.rho_max_mm = 140;
    MonteCarloProfile mc = run_monte_carlo(context(), s, set);
    ZScores z;
    for (int b = 0; b < set.bins; ++b) {
      const double want = sphere_annulus_mean(s, mc.rho_edges_mm[b], mc.rho_edges_mm[b + 1]);
      z.add(mc.radiance[0][b], want, mc.std_error[0][b]);
      EXPECT_LT(std::abs(mc.radiance[0][b] - want), 4.5 * mc.std_error[0][b])
          << "g=" << g << " bin " << b << " rho " << mc.rho_edges_mm[b] << ": MC " << mc.radiance[0][b] << " +- "
          << mc.std_error[0][b] << ", analytic " << want;
      EXPECT_LT(mc.std_error[0][b], 0.2 * want) << "the test needs resolving power, bin " << b;
    }
    std::printf("sphere g=%g: first order vs analytic over %d bins: chi2/bins %.2f, worst |z| %.2f\n", g, z.n, z.chi2 / z.n,
                z.worst);
    EXPECT_LT(z.chi2 / z.n, 2.5) << "g=" << g;
    EXPECT_GT(z.chi2 / z.n, 0.2) << "g=" << g;
    // kappa > 0 here: emitted = escaped + absorbed (medium) + absorbed by the bulb.
    EXPECT_GT(mc.bulb, 0.0);
    EXPECT_NEAR(mc.escaped + mc.absorbed + mc.bulb + mc.capped, mc.emitted, 1e-5 * mc.emitted);
  }
}

TEST(MonteCarlo, HardMediaFirstOrderEqualsTheAnalytic) {
  // g -> +-1 (the HG sample and the camera's phase in versine form) and a large sigma (mean
  // free path 4 mm: the camera sees collisions within a few mm of the front only).
  struct Case {
    double sigma, beta, g, rho_min, rho_max;
  };
  for (const Case& c : {Case{0.01, 0.009, 0.99, 2, 140}, Case{0.01, 0.009, -0.99, 2, 140}, Case{0.25, 0.2, 0.5, 1, 20}}) {
    Scene s = centre_scene(c.sigma, c.beta, c.g);
    s.source.position_mm[2] = c.sigma > 0.1 ? 10 : 125;  // a large sigma: a source near the front
    MonteCarloSettings set;
    set.photons = 1 << 22;
    set.bins = 12;
    set.batches = 64;
    set.rho_min_mm = c.rho_min;
    set.rho_max_mm = c.rho_max;
    MonteCarloProfile mc = run_monte_carlo(context(), s, set);
    ZScores z;
    for (int b = 0; b < set.bins; ++b) {
      const double want = annulus_mean(s, mc.rho_edges_mm[b], mc.rho_edges_mm[b + 1]);
      z.add(mc.radiance[0][b], want, mc.std_error[0][b]);
      EXPECT_LT(std::abs(mc.radiance[0][b] - want), 4.5 * mc.std_error[0][b])
          << "sigma " << c.sigma << " g " << c.g << " bin " << b << ": MC " << mc.radiance[0][b] << " +- " << mc.std_error[0][b]
          << ", analytic " << want;
      EXPECT_LT(mc.std_error[0][b], 0.25 * want) << "resolving power, bin " << b;
    }
    std::printf("sigma %g g %g: chi2/bins %.2f, worst |z| %.2f\n", c.sigma, c.g, z.chi2 / z.n, z.worst);
    EXPECT_LT(z.chi2 / z.n, 2.5);
  }
}

TEST(MonteCarlo, PixelImageFirstOrderEqualsTheAnalyticImage) {
  // Per-pixel tallies against the forward model's footprint-averaged image (float64), on a
  // coarse camera over the whole face; a sphere with a tilted emission profile, so the image
  // is not symmetric (the radial bins could not represent it).
  Scene s = testing::sphere_scene(0.01, 0.008, 0.6, 5.0, {16, 16});
  s.source.emission.axis = {1, 0, 0};
  s.source.emission.coefficients = {0.6};
  s.effects = {true, false};
  s.camera.pixels = {20, 20};
  s.camera.mm_per_pixel = 15;
  s.camera.origin_mm = {0, 0};
  MonteCarloSettings set;
  set.photons = 1 << 22;
  set.batches = 32;
  MonteCarloImage mc = run_monte_carlo_image(context(), s, set, true);
  ASSERT_EQ(mc.batches, 32);
  ForwardModel fm(context(), s, Precision::FP64, default_quadrature(Precision::FP64));
  const RgbImage want = fm.render(EvalPath::Pixel);
  ZScores z;
  for (int i = 0; i < 400; ++i) {
    const double w = want.channel[0][size_t(i)];
    if (!(mc.std_error[0][i] < 0.2 * w)) continue;  // the corners: too few collisions to judge
    z.add(mc.radiance[0][i], w, mc.std_error[0][i]);
  }
  std::printf("per-pixel first order vs analytic: %d pixels, chi2/pixels %.2f, worst |z| %.2f; multiple at centre %.3g\n", z.n,
              z.chi2 / z.n, z.worst, mc.radiance[1][10 * 20 + 10]);
  EXPECT_GT(z.n, 300);
  EXPECT_LT(z.chi2 / z.n, 2.0);
  EXPECT_GT(z.chi2 / z.n, 0.3);
  EXPECT_LT(z.worst, 5.0);
  // Brighter on the +x side (the emission's axis) than the -x side, as the model says.
  EXPECT_GT(mc.radiance[0][10 * 20 + 13], 1.2 * mc.radiance[0][10 * 20 + 6]);
}

TEST(MonteCarlo, PixelImageIsBitForBitWhateverTheSplitAndOmitsTheFirstOrderWhenAsked) {
  Scene s = testing::point_scene(0.02, 0.018, 0.8, {150, 150, 125});
  s.camera.pixels = {64, 64};
  s.camera.mm_per_pixel = 300.0 / 64;
  s.camera.origin_mm = {0, 0};
  MonteCarloSettings a;
  a.photons = 100000;
  MonteCarloSettings b = a;
  b.photons_per_dispatch = 4096 + 16 * 5;
  auto ra = run_monte_carlo_image(context(), s, a, true), rb = run_monte_carlo_image(context(), s, b, true);
  EXPECT_EQ(ra.radiance[0], rb.radiance[0]);
  EXPECT_EQ(ra.radiance[1], rb.radiance[1]);
  EXPECT_EQ(ra.std_error[1], rb.std_error[1]);
  auto rc = run_monte_carlo_image(context(), s, a, false);
  EXPECT_TRUE(rc.radiance[0].empty());
  EXPECT_EQ(ra.radiance[1], rc.radiance[1]);  // the same photons: the same multiple scattering
  EXPECT_EQ(ra.escaped, rc.escaped);
}

TEST(MonteCarlo, ASweepsPointsInOneDispatchAreBitForBitTheirOwnRuns) {
  Scene s = centre_scene(0.02, 0.018, 0.8);
  MonteCarloSettings set;
  set.photons = 50000;
  set.bins = 8;
  const std::vector<SweepMedium> media = {{0.02, 0.018, 0.8}, {0.005, 0.004, -0.3}, {0.04, 0.04, 0.95}};
  const auto batched = run_monte_carlo_sweep(context(), s, media, set);
  ASSERT_EQ(batched.size(), media.size());
  for (size_t i = 0; i < media.size(); ++i) {
    s.medium = Medium{{media[i].sigma, media[i].sigma, media[i].sigma}, {media[i].beta, media[i].beta, media[i].beta},
                      {media[i].g, media[i].g, media[i].g}};
    const MonteCarloProfile own = run_monte_carlo(context(), s, set);
    EXPECT_EQ(batched[i].radiance[0], own.radiance[0]) << i;
    EXPECT_EQ(batched[i].radiance[1], own.radiance[1]) << i;
    EXPECT_EQ(batched[i].multiple_fraction, own.multiple_fraction) << i;
    EXPECT_EQ(batched[i].escaped, own.escaped) << i;
  }
  EXPECT_NE(batched[0].multiple_fraction, batched[1].multiple_fraction);
  // In chunks of two points per dispatch (as grids larger than one dispatch run): the same bits.
  MonteCarloSettings chunked = set;
  chunked.points_per_dispatch = 2;
  const auto parts = run_monte_carlo_sweep(context(), s, media, chunked);
  ASSERT_EQ(parts.size(), media.size());
  for (size_t i = 0; i < media.size(); ++i) {
    EXPECT_EQ(parts[i].radiance[1], batched[i].radiance[1]) << i;
    EXPECT_EQ(parts[i].multiple_fraction, batched[i].multiple_fraction) << i;
  }
}

TEST(MonteCarlo, MediaGroupedOnOnePathAreBitForBitTheirOwnRuns) {
  // Reference sampling: a group of seven media sharing one reference traced along one path
  // (MonteCarloSettings::group) against each traced alone. A milk-like group (albedo ~ 1, g ~ 0.9:
  // thousands of bounces, near lavapipe's loop budget), a moderate one, both source kinds.
  struct Case {
    Scene scene;
    SweepMedium ref;
  };
  const std::vector<Case> cases = {{centre_scene(0.02, 0.0199, 0.9), {0.02, 0.0199, 0.9, 0.02, 0.9}},  // ~2700 bounces
                                   {testing::sphere_scene(0.01, 0.005, 0.5, 5.0, {16, 16}), {0.01, 0.005, 0.5, 0.01, 0.5}}};
  for (const Case& c : cases) {
    MonteCarloSettings set;
    set.photons = 20000;
    set.bins = 12;
    set.tent = true;
    set.forced = true;
    set.reference = true;
    std::vector<SweepMedium> media;
    for (double f : {1.0, 1.02, 0.98}) media.push_back({c.ref.sigma * f, c.ref.beta * f, c.ref.g, c.ref.sigma_ref, c.ref.g_ref});
    for (double f : {0.98, 0.96}) media.push_back({c.ref.sigma, c.ref.beta * f, c.ref.g, c.ref.sigma_ref, c.ref.g_ref});
    for (double dg : {0.01, -0.01}) media.push_back({c.ref.sigma, c.ref.beta, c.ref.g + dg, c.ref.sigma_ref, c.ref.g_ref});
    const auto alone = run_monte_carlo_sweep(context(), c.scene, media, set);
    set.group = 7;
    const auto grouped = run_monte_carlo_sweep(context(), c.scene, media, set);
    ASSERT_EQ(grouped.size(), media.size());
    for (size_t i = 0; i < media.size(); ++i) {
      EXPECT_EQ(grouped[i].radiance[0], alone[i].radiance[0]) << i;
      EXPECT_EQ(grouped[i].radiance[1], alone[i].radiance[1]) << i;
      EXPECT_EQ(grouped[i].escaped, alone[i].escaped) << i;
      EXPECT_EQ(grouped[i].absorbed, alone[i].absorbed) << i;
      EXPECT_EQ(grouped[i].capped, alone[i].capped) << i;
      EXPECT_EQ(grouped[i].bulb, alone[i].bulb) << i;
    }
    EXPECT_NE(grouped[1].radiance[1], grouped[2].radiance[1]);  // the media differ
    EXPECT_GT(grouped[0].radiance[1][4], 0);
  }
  // A group must fill whole groups and share its reference.
  MonteCarloSettings set;
  set.photons = 1000;
  set.forced = set.reference = true;
  set.group = 2;
  const Scene s = centre_scene(0.01, 0.005, 0.5);
  EXPECT_THROW(run_monte_carlo_sweep(context(), s, {{0.01, 0.005, 0.5, 0.01, 0.5}}, set), Error);
  EXPECT_THROW(run_monte_carlo_sweep(context(), s, {{0.01, 0.005, 0.5, 0.01, 0.5}, {0.01, 0.005, 0.5, 0.011, 0.5}}, set), Error);
  set.reference = false;
  EXPECT_THROW(run_monte_carlo_sweep(context(), s, {{0.01, 0.005, 0.5}, {0.01, 0.005, 0.5}}, set), Error);
}

TEST(MonteCarlo, TangentsAreTheLimitOfDifferencesOnTheSamePaths) {
  // MonteCarloSettings::tangents against central differences of media sharing the reference
  // (the same paths, so the difference quotient is a deterministic function of the step and
  // converges to the tangent as h^2). The reference is off the medium (likelihood ratios in
  // play); a milk-like medium (hundreds of flights per path) and a moderate one, and the hard
  // ends the fit can reach: g 0.99 in a nearly empty tank (sigma L 0.03), sigma at the fit's
  // upper bound (0.2 mm^-1, sigma L 60), and beta far below sigma (albedo 0.02: paths end at
  // the forced estimator's weight floor within a few orders).
  // Each case's step h keeps the quotient above the float32 tallies' rounding (a thin medium's
  // derivative in sigma is ~3 % of its value) and its Richardson extrapolation removes the h^2
  // term (sigma L 60: the quotient's own error is ~1 % at h 0.01; h 0.02 at g 0.97 and albedo
  // 0.02, whose errors at 0.01, 1.5-2e-5, sat at that rounding once the seeding changed). `rough`: below it the
  // higher orders' quotient in sigma need not converge. In the thin tank a path's weight falls
  // ~70x per flight (the chance of colliding before the wall, times the albedo) and reaches the
  // forced estimator's floor (1e-6) after 3-4 collisions: whether an order-4 tally happens
  // switches as sigma moves, ~5e-4 of that tangent, which is only ~3 % of the tallies there (not
  // in order 1, which no floor cuts; in beta and g the tangents are of the tallies' size). At
  // albedo 0.02 the floor comes as early, but the sigma tangent is of the tallies' size too.
  // lobe: MonteCarloSettings::camera_lobe_percent (it acts above |g_ref| 0.9). The thin g 0.99
  // case is the floor's (above), run without the lobe, whose extra draw gives other paths and so
  // other floor crossings at the same ~5e-4 level; the lobe's tangents are checked at g 0.97 in a
  // medium the floor does not cut.
  struct Case {
    Scene scene;
    SweepMedium m;
    double h, rough;
    int lobe = 10;
  };
  const std::vector<Case> cases = {
      {centre_scene(0.02, 0.0196, 0.9), {0.02, 0.0196, 0.9, 0.0203, 0.905}, 0.01, 1e-5},
      {testing::sphere_scene(0.01, 0.005, 0.5, 5.0, {16, 16}), {0.01, 0.005, 0.5, 0.0098, 0.49}, 0.01, 1e-5},
      {centre_scene(1e-4, 5e-5, 0.99), {1e-4, 5e-5, 0.99, 1.02e-4, 0.991}, 0.08, 1e-3, 0},
      {centre_scene(0.01, 0.009, 0.97), {0.01, 0.009, 0.97, 0.0101, 0.972}, 0.02, 1e-5},
      {centre_scene(0.2, 0.06, 0.8), {0.2, 0.06, 0.8, 0.202, 0.802}, 0.01, 1e-5},
      {centre_scene(0.01, 2e-4, 0.7), {0.01, 2e-4, 0.7, 0.0101, 0.705}, 0.02, 1e-5}};
  for (const Case& c : cases) {
    MonteCarloSettings set;
    set.photons = 20000;
    set.bins = 12;
    set.tent = set.forced = set.reference = true;
    set.camera_lobe_percent = c.lobe;
    const auto own = run_monte_carlo_sweep(context(), c.scene, {c.m}, set)[0];
    set.tangents = true;
    const auto tan = run_monte_carlo_sweep(context(), c.scene, {c.m}, set);
    ASSERT_EQ(tan.size(), 4u);
    EXPECT_EQ(tan[0].radiance[1], own.radiance[1]);  // the medium's own tallies unchanged
    EXPECT_EQ(tan[0].escaped, own.escaped);
    set.tangents = false;
    // Central differences in log sigma (beta held), log beta, atanh g.
    auto quotient = [&](int p, double h) {
      std::vector<SweepMedium> media;
      for (double s : {h, -h}) {
        SweepMedium q = c.m;
        if (p == 0) q.sigma *= std::exp(s);
        if (p == 1) q.beta *= std::exp(s);
        if (p == 2) q.g = std::tanh(std::atanh(q.g) + s);
        media.push_back(q);
      }
      const auto r = run_monte_carlo_sweep(context(), c.scene, media, set);
      std::array<std::vector<double>, 2> dq;
      for (int o = 0; o < 2; ++o)
        for (int b = 0; b < set.bins; ++b) dq[o].push_back((r[0].radiance[o][b] - r[1].radiance[o][b]) / (2 * h));
      return dq;
    };
    // The quotient's error ~ h^2 M'''/6: a quarter at half the step, and the extrapolation
    // (4 q(h/2) - q(h)) / 3 closer still.
    for (int p = 0; p < 3; ++p) {
      const double h = c.h;
      const auto d1 = quotient(p, h), d2 = quotient(p, h / 2);
      for (int o = 0; o < 2; ++o) {
        double top = 0;
        for (double v : tan[1 + p].radiance[o]) {
          ASSERT_TRUE(std::isfinite(v));
          top = std::max(top, std::abs(v));
        }
        double e1 = 0, e2 = 0, er = 0;
        for (int b = 0; b < set.bins; ++b) {
          const double t = tan[1 + p].radiance[o][b];
          e1 = std::max(e1, std::abs(d1[o][b] - t) / top);
          e2 = std::max(e2, std::abs(d2[o][b] - t) / top);
          er = std::max(er, std::abs((4 * d2[o][b] - d1[o][b]) / 3 - t) / top);
        }
        std::printf("sigma %g g %g parameter %d order %d: |quotient - tangent| / max |tangent|: h %.3f %.2e, h %.4f %.2e, "
                    "extrapolated %.2e\n", c.m.sigma, c.m.g, p, o + 1, h, e1, h / 2, e2, er);
        EXPECT_LT(er, 1e-3) << c.m.sigma << " " << p << " " << o;
        const double floor = (p == 0 && o == 1) ? c.rough : 1e-5;
        if (e1 > floor) {  // converging (~ a quarter); below, already at rounding level
          EXPECT_LT(e2, 0.5 * e1) << c.m.sigma << " " << p << " " << o;
        }
      }
    }
  }
}

// MonteCarloSettings::max_albedo: the full-transport fit's estimator free across albedo 1
// (FullTransportOptions::max_albedo). A medium at albedo 1 exactly (milk-like: sigma L 3.75 in
// this tank, g 0.86, the paths' weights still falling at the walls) and its neighbours at
// albedo e^{+-h} on the same reference paths: the model continues through 1 along its tangent
// in log beta (the quotient converges to it as h^2) - nothing clamps the albedo or ends a path
// differently above 1. Beyond max_albedo, or above 1 without it, the medium is refused.
TEST(MonteCarlo, AlbedoPastOneContinuesAlongItsTangent) {
  const Scene scene = centre_scene(0.0125, 0.0125, 0.86);
  MonteCarloSettings set;
  set.photons = 20000;
  set.bins = 12;
  set.tent = set.forced = set.reference = true;
  set.max_albedo = 1.05;
  const SweepMedium m{0.0125, 0.0125, 0.86, 0.0125, 0.86};
  set.tangents = true;
  const auto tan = run_monte_carlo_sweep(context(), scene, {m}, set);
  set.tangents = false;
  auto quotient = [&](double h) {
    SweepMedium up = m, down = m;
    up.beta *= std::exp(h), down.beta *= std::exp(-h);
    const auto r = run_monte_carlo_sweep(context(), scene, {up, down}, set);
    std::vector<double> q;
    for (int b = 0; b < set.bins; ++b) q.push_back((r[0].radiance[1][b] - r[1].radiance[1][b]) / (2 * h));
    return q;
  };
  const double h = 0.04;  // albedo 1.041 above, within max_albedo
  const auto d1 = quotient(h), d2 = quotient(h / 2);
  double top = 0;
  for (double v : tan[2].radiance[1]) top = std::max(top, std::abs(v));
  ASSERT_GT(top, 0);
  double e1 = 0, e2 = 0, er = 0;
  for (int b = 0; b < set.bins; ++b) {
    const double t = tan[2].radiance[1][b];
    ASSERT_TRUE(std::isfinite(t));
    e1 = std::max(e1, std::abs(d1[b] - t) / top);
    e2 = std::max(e2, std::abs(d2[b] - t) / top);
    er = std::max(er, std::abs((4 * d2[b] - d1[b]) / 3 - t) / top);
  }
  std::printf("albedo 1 +- h, higher orders: |quotient - tangent| / max |tangent|: h %.2f %.2e, h %.2f %.2e, extrapolated %.2e\n", h,
              e1, h / 2, e2, er);
  // A clamp at 1 would make the quotient half the tangent (e ~ 0.5).
  EXPECT_LT(e1, 0.05);
  EXPECT_LT(e2, 0.35 * e1);  // ~ a quarter: h^2
  EXPECT_LT(er, 0.2 * e2);
  SweepMedium over = m;
  over.beta = 1.06 * m.sigma;
  EXPECT_THROW(run_monte_carlo_sweep(context(), scene, {over}, set), Error);
  set.max_albedo = 1;
  over.beta = 1.001 * m.sigma;
  EXPECT_THROW(run_monte_carlo_sweep(context(), scene, {over}, set), Error);
  set.max_albedo = 1.3;
  EXPECT_THROW(run_monte_carlo_sweep(context(), scene, {m}, set), Error);
  // A thick medium (sigma 0.2 mm^-1, sigma L 50) at albedo 1.2: the orders diverge (a path
  // gains more per collision than the walls take), refused with a message, not returned as inf.
  set.max_albedo = 1.2;
  set.photons = 2048;
  set.tangents = false;
  const Scene thick = centre_scene(0.2, 0.2, 0.0);
  try {
    run_monte_carlo_sweep(context(), thick, {{0.2, 0.24, 0.0, 0.2, 0.0}}, set);
    ADD_FAILURE() << "a diverging sweep was returned";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("diverged"), std::string::npos) << e.what();
  }
}

// The camera lobe (MonteCarloSettings::camera_lobe_percent, shaders/monte_carlo.glsl) at g
// near +-1. Its expectation: the lobe at 10 % against the lobe at 30 % on another seed (two
// mixtures, so a weight that did not undo the mixture would differ between them; each
// light-tailed, so their batch errors hold) - the run without the lobe is no oracle here: its
// heavy tail makes a typical run fall short of the mean (at g 0.98, 2^22 photons, two seeds:
// 2-9 % low at 50-90 mm, about one of its own batch errors, which are too small). And its error
// against the run without it at the same photons: the point of it (measured 2026-12-15: median
// 9x smaller at g 0.98, 1.4x at -0.95, whose tail is lighter - (1 + g^2) / (1 - g^2)^3 is
// 31 600 against 2 050). Forced collisions as the full-transport fit runs them; the first
// order (no turn before it) is bit for bit the same.
// Also at the sigma ends (a nearly empty tank, sigma L 0.03; sigma 0.2 mm^-1 with the source
// 10 mm deep, sigma L 60), the lobe's expectation only (min_gain 0). And with the ramp started
// lower (camera_lobe_from_g 0.6: the lobe at its full 10 % from 0.65) at g 0.85 and in the ramp
// at g 0.62, where the run without the lobe is light-tailed enough to be an oracle as well.
TEST(MonteCarlo, CameraLobeKeepsTheExpectationAndCutsTheHeavyTail) {
  struct Case {
    double sigma, beta, g, rho_max, min_gain, from = 0.9;
  };
  for (const Case& k : {Case{0.01, 0.009, 0.98, 140, 3.0}, Case{0.01, 0.009, -0.95, 140, 1.2}, Case{1e-4, 9e-5, 0.99, 140, 0},
                        Case{0.2, 0.1, 0.97, 20, 0}, Case{0.02, 0.0198, 0.85, 140, 1.1, 0.6}, Case{0.01, 0.009, -0.62, 140, 0, 0.6}}) {
    const double g = k.g;
    Scene s = centre_scene(k.sigma, k.beta, g);
    if (k.sigma > 0.1) s.source.position_mm[2] = 10;
    MonteCarloSettings set;
    set.photons = 1 << 20;
    set.bins = 16;
    set.batches = 64;
    set.rho_min_mm = k.sigma > 0.1 ? 1 : 3;
    set.rho_max_mm = k.rho_max;
    set.forced = true;
    set.camera_lobe_from_g = k.from;
    set.camera_lobe_percent = 0;
    const MonteCarloProfile plain = run_monte_carlo(context(), s, set);
    set.camera_lobe_percent = 10;
    const MonteCarloProfile lobe = run_monte_carlo(context(), s, set);
    set.camera_lobe_percent = 30;
    set.seed = 2;
    const MonteCarloProfile wide = run_monte_carlo(context(), s, set);
    EXPECT_EQ(plain.radiance[0], lobe.radiance[0]) << g;
    ZScores z;
    std::vector<double> ratio;
    for (int b = 0; b < set.bins; ++b) {
      z.add(lobe.radiance[1][b], wide.radiance[1][b], std::hypot(lobe.std_error[1][b], wide.std_error[1][b]));
      ratio.push_back(plain.std_error[1][b] / lobe.std_error[1][b]);
    }
    std::sort(ratio.begin(), ratio.end());
    std::printf("sigma %g g %g: multiple scattering, lobe 10 %% against 30 %%: chi2/bins %.2f, worst |z| %.2f; error without the "
                "lobe / with: median %.2f (%.2f .. %.2f)\n", k.sigma, g, z.chi2 / z.n, z.worst, ratio[ratio.size() / 2], ratio.front(),
                ratio.back());
    EXPECT_LT(z.chi2 / z.n, 2.5) << g;
    EXPECT_LT(z.worst, 4.5) << g;
    if (std::abs(g) < 0.9) {  // light-tailed: the run without the lobe (seed 1) against the wide one (seed 2)
      ZScores zp;
      for (int b = 0; b < set.bins; ++b)
        zp.add(plain.radiance[1][b], wide.radiance[1][b], std::hypot(plain.std_error[1][b], wide.std_error[1][b]));
      std::printf("  without the lobe against the lobe at 30 %%: chi2/bins %.2f, worst |z| %.2f\n", zp.chi2 / zp.n, zp.worst);
      EXPECT_LT(zp.chi2 / zp.n, 2.5) << g;
      EXPECT_LT(zp.worst, 4.5) << g;
    }
    EXPECT_GT(ratio[ratio.size() / 2], k.min_gain) << g << ": the lobe should cut the error";
    for (const auto* p : {&lobe, &wide})
      EXPECT_NEAR(p->escaped + p->absorbed + p->capped, p->emitted, 2e-3 * p->emitted) << g;
  }
}

TEST(MonteCarlo, EnergyLeavesThroughTheWallsOrIsAbsorbed) {
  // kappa = 0: everything emitted leaves through the walls.
  {
    MonteCarloSettings set;
    set.photons = 1 << 18;
    MonteCarloProfile mc = run_monte_carlo(context(), centre_scene(0.02, 0.02, 0.7), set);
    EXPECT_NEAR(mc.escaped + mc.capped, mc.emitted, 1e-5 * mc.emitted);
    EXPECT_EQ(mc.absorbed, 0.0);
    EXPECT_LT(mc.capped, 1e-6 * mc.emitted);
  }
  // kappa > 0: escaped + absorbed = emitted, each with its error.
  {
    MonteCarloSettings set;
    set.photons = 1 << 18;
    MonteCarloProfile mc = run_monte_carlo(context(), centre_scene(0.03, 0.02, 0.5), set);
    const double se = std::hypot(mc.escaped_se, mc.absorbed_se);
    EXPECT_NEAR(mc.escaped + mc.absorbed + mc.capped, mc.emitted, 4 * se + 1e-5 * mc.emitted);
    EXPECT_GT(mc.absorbed, 0.1 * mc.emitted);
  }
}

// A pure absorber: a photon escapes with probability e^{-sigma r} along its first flight, so
// the escaped fraction is sum over the six walls of (1/4 pi) int e^{-sigma r} h / r^3 dA (h the
// source's distance to the wall's plane): 2D Gauss-Legendre on each wall, split at the foot
// of the perpendicular where the integrand peaks.
double escape_fraction(const Scene& s, double sigma) {
  const auto rule = gauss_legendre(64);
  const auto& p = s.source.position_mm;
  const double size[3] = {s.tank.size_mm[0], s.tank.size_mm[1], s.tank.size_mm[2]};
  double total = 0;
  for (int axis = 0; axis < 3; ++axis)
    for (int side = 0; side < 2; ++side) {
      const double h = side == 0 ? p[axis] : size[axis] - p[axis];
      const int u = (axis + 1) % 3, v = (axis + 2) % 3;
      // The wall spans [0, size[u]] x [0, size[v]]; offsets from the foot (p[u], p[v]).
      const double us[2][2] = {{-p[u], 0}, {0, size[u] - p[u]}}, vs[2][2] = {{-p[v], 0}, {0, size[v] - p[v]}};
      for (const auto& ur : us)
        for (const auto& vr : vs)
          for (size_t i = 0; i < rule.nodes.size(); ++i)
            for (size_t j = 0; j < rule.nodes.size(); ++j) {
              const double x = 0.5 * (ur[0] + ur[1]) + 0.5 * (ur[1] - ur[0]) * rule.nodes[i];
              const double y = 0.5 * (vr[0] + vr[1]) + 0.5 * (vr[1] - vr[0]) * rule.nodes[j];
              const double r = std::sqrt(x * x + y * y + h * h);
              const double w = 0.25 * (ur[1] - ur[0]) * (vr[1] - vr[0]) * rule.weights[i] * rule.weights[j];
              total += w * std::exp(-sigma * r) * h / (r * r * r) / (4 * std::numbers::pi);
            }
    }
  return total;
}

TEST(MonteCarlo, PureAbsorberEscapesAsTheWallIntegral) {
  const double sigma = 0.01;
  Scene s = centre_scene(sigma, 0.0, 0.0);
  s.source.position_mm = {100, 170, 80};  // off-centre: the six walls at different distances
  EXPECT_NEAR(escape_fraction(s, 0.0), 1.0, 1e-9);  // the walls close the solid angle
  MonteCarloSettings set;
  set.photons = 1 << 20;
  set.batches = 64;
  MonteCarloProfile mc = run_monte_carlo(context(), s, set);
  const double want = escape_fraction(s, sigma);
  const double got = mc.escaped / mc.emitted, se = mc.escaped_se / mc.emitted;
  std::printf("pure absorber: escaped fraction %.6f +- %.6f, wall integral %.6f (z %.2f)\n", got, se, want, (got - want) / se);
  EXPECT_LT(std::abs(got - want), 4 * se);
  EXPECT_NEAR(mc.escaped + mc.absorbed, mc.emitted, 1e-5 * mc.emitted);
}

TEST(MonteCarlo, SameSeedSameOutputBitForBitWhateverTheSplit) {
  Scene s = centre_scene(0.02, 0.018, 0.8);
  MonteCarloSettings a;
  a.photons = 100000;  // not a multiple of the dispatch or block size
  MonteCarloSettings b = a;
  b.photons_per_dispatch = 4096 + 16 * 3;
  auto ra = run_monte_carlo(context(), s, a), rb = run_monte_carlo(context(), s, b), rc = run_monte_carlo(context(), s, a);
  EXPECT_EQ(ra.radiance[0], rc.radiance[0]);
  EXPECT_EQ(ra.radiance[1], rc.radiance[1]);
  EXPECT_EQ(ra.radiance[0], rb.radiance[0]);
  EXPECT_EQ(ra.radiance[1], rb.radiance[1]);
  EXPECT_EQ(ra.escaped, rb.escaped);
  MonteCarloSettings c = a;
  c.seed = 2;
  auto rd = run_monte_carlo(context(), s, c);
  EXPECT_NE(ra.radiance[1], rd.radiance[1]);
}

// The shader's PCG hash and a seed's key (trace_photon), replicated to find two seeds that once
// ran the same photons: with the key xor-ed into the raw photon ids, N = 2^16 photons of two
// seeds whose keys agree in their top 16 bits started from the same set of states.
uint32_t pcg_hash(uint32_t v) {
  const uint32_t state = v * 747796405u + 2891336453u;
  const uint32_t word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
  return (word >> 22u) ^ word;
}
uint32_t seed_key(uint32_t seed) { return pcg_hash(seed ^ pcg_hash(0u + 0x9E3779B9u)); }

TEST(MonteCarlo, SeedsWhoseKeysShareTheirHighBitsRunDifferentPhotons) {
  constexpr int kLogPhotons = 16;
  std::map<uint32_t, uint32_t> seen;  // key's top bits -> seed
  uint32_t s1 = 0, s2 = 0;
  for (uint32_t seed = 1; seed < (1u << 20) && s2 == 0; ++seed) {
    auto [it, fresh] = seen.emplace(seed_key(seed) >> kLogPhotons, seed);
    if (!fresh) s1 = it->second, s2 = seed;
  }
  ASSERT_NE(s2, 0u);
  Scene s = centre_scene(0.02, 0.018, 0.8);
  MonteCarloSettings a;
  a.photons = uint64_t(1) << kLogPhotons;
  a.bins = 32;
  a.seed = s1;
  MonteCarloSettings b = a;
  b.seed = s2;
  const auto ra = run_monte_carlo(context(), s, a), rb = run_monte_carlo(context(), s, b);
  // Independent runs: chi^2 of their difference ~1 per bin (16 batches each); the same photons
  // permuted differ only by the float sums' order (~1e-12 per bin).
  for (int order = 0; order < 2; ++order) {
    double chi2 = 0;
    int n = 0;
    for (int k = 0; k < a.bins; ++k) {
      const double v = ra.std_error[order][k] * ra.std_error[order][k] + rb.std_error[order][k] * rb.std_error[order][k];
      if (!(v > 0)) continue;
      const double d = ra.radiance[order][k] - rb.radiance[order][k];
      chi2 += d * d / v, ++n;
    }
    ASSERT_GT(n, 16) << order;
    std::printf("seeds %u and %u (keys %08x, %08x), order %d: chi^2 of the difference %.3g per bin over %d bins\n", s1, s2,
                seed_key(s1), seed_key(s2), order + 1, chi2 / n, n);
    EXPECT_GT(chi2 / n, 0.3) << order;
  }
}

// A profile's spread over pixels (radial_interpolation.h): a power law in rho is log-log linear,
// so it is reproduced exactly between centres and along the last pair up to the outer edge,
// held inside the first centre and not extrapolated past the edge.
TEST(RadialInterpolation, PowerLawsExactHeldInsideStoppedAtTheEdge) {
  const int n = 8;
  const double u0 = std::log(2.0), du = 0.4;
  const LogRadialGrid grid{u0, du, n, u0 + (n - 1) * du + 0.5 * du};  // annulus-like: half a bin beyond the last centre
  std::vector<double> m(n);
  auto law = [](double rho) { return 3.0 * std::pow(rho, -1.7); };
  for (int k = 0; k < n; ++k) m[k] = law(std::exp(u0 + k * du));
  for (double u = u0; u <= grid.u_edge; u += 0.013) {
    const RadialPosition at = locate(grid, std::exp(u));
    ASSERT_GE(at.k0, 0);
    ASSERT_LE(at.k0, n - 2);
    EXPECT_NEAR(interpolate_log_log(m[at.k0], m[at.k0 + 1], at.t) / law(std::exp(u)), 1.0, 1e-12) << u;
  }
  const RadialPosition inside = locate(grid, 1.0), past = locate(grid, 1e3);
  EXPECT_EQ(inside.k0, 0);
  EXPECT_EQ(inside.t, 0.0);
  EXPECT_EQ(past.k0, n - 2);
  EXPECT_NEAR(past.t, 1.5, 1e-12);
  // Tent-like (the fit's): the edge a whole bin beyond the last centre, t up to 2.
  const LogRadialGrid tent{u0, du, n, u0 + n * du};
  const double u_end = u0 + n * du;
  const RadialPosition at_edge = locate(tent, std::exp(u_end - 1e-12)), beyond = locate(tent, 1e3);
  EXPECT_EQ(at_edge.k0, n - 2);
  EXPECT_NEAR(at_edge.t, 2.0, 1e-9);
  EXPECT_NEAR(beyond.t, 2.0, 1e-12);
  EXPECT_NEAR(interpolate_log_log(m[n - 2], m[n - 1], at_edge.t) / law(std::exp(u_end)), 1.0, 1e-9);
  // Derivatives in the two bin values, against central differences.
  double d0 = 0, d1 = 0;
  const double t = 0.3, a = 2.0, b = 0.5, h = 1e-6;
  interpolate_log_log(a, b, t, &d0, &d1);
  EXPECT_NEAR(d0, (interpolate_log_log(a + h, b, t) - interpolate_log_log(a - h, b, t)) / (2 * h), 1e-7);
  EXPECT_NEAR(d1, (interpolate_log_log(a, b + h, t) - interpolate_log_log(a, b - h, t)) / (2 * h), 1e-7);
  // An empty bin: linear, never extrapolated (it could go negative), never NaN.
  EXPECT_DOUBLE_EQ(interpolate_log_log(0.0, 2.0, 0.25), 0.5);
  EXPECT_DOUBLE_EQ(interpolate_log_log(2.0, 0.0, 1.5), 0.0);
  EXPECT_DOUBLE_EQ(interpolate_log_log(0.0, 0.0, 0.5), 0.0);
}

}  // namespace
}  // namespace dilute
