// Forward-model properties against independent oracles: closed forms (isotropic phase, zero
// extinction), the far field of the sphere, radial vs per-pixel paths, footprint averages,
// the shared reference values, and no NaN/inf in degenerate media.
#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <fstream>
#include <numbers>
#include <sstream>

#include "cpu_reference.h"
#include "forward_model.h"
#include "gauss_legendre.h"
#include "test_support.h"

namespace dilute {
namespace {

using testing::context;
using testing::point_scene;
using testing::rel_error;
using testing::sphere_scene;
using cplx = std::complex<double>;

// Exponential integral E1 for complex z off the negative real axis: series near 0, the
// continued fraction elsewhere (Abramowitz & Stegun 5.1.11, 5.1.22).
cplx expint_e1(cplx z) {
  if (std::abs(z) < 3) {
    cplx sum = 0, term = 1;
    for (int k = 1; k < 200; ++k) {
      term *= -z / double(k);
      sum += term / double(k);
      if (std::abs(term) < 1e-18 * std::abs(sum)) break;
    }
    return -0.57721566490153286061 - std::log(z) - sum;
  }
  cplx f = 0;
  for (int k = 400; k >= 1; --k) f = double(k * k) / (z + double(2 * k + 1) - f);
  return std::exp(-z) / (z + 1.0 - f);
}

// Isotropic (g = 0) single scattering in closed form:
// E = beta I0 e^{-sigma zs} / (2 pi rho) * Im[e^{-ib}(E1(b(t0 - i)) - E1(b(t1 - i)))], b = sigma rho.
double isotropic_closed_form(double sigma, double beta, double zs, double depth, double rho) {
  auto half_tan = [](double r, double c) { double h = std::hypot(r, c); return c >= 0 ? r / (c + h) : (h - c) / r; };
  const double t0 = half_tan(rho, zs), t1 = half_tan(rho, zs - depth), b = sigma * rho;
  double integral;
  if (b == 0) {
    integral = std::atan(t1) - std::atan(t0);
  } else {
    const cplx i(0, 1);
    integral = (std::exp(-i * b) * (expint_e1(b * (t0 - i)) - expint_e1(b * (t1 - i)))).imag();
  }
  return beta * std::exp(-sigma * zs) * integral / (2 * std::numbers::pi * rho);
}

TEST(ClosedForm, ExponentialIntegralMatchesQuadratureOracle) {
  // The closed form itself against the adaptive oracle, so neither is trusted alone.
  for (double sigma : {0.0, 1e-3, 0.02, 0.3})
    for (double rho : {0.1, 10.0, 120.0}) {
      reference::Channel ch{sigma, 1, 0, 1};
      EXPECT_LE(rel_error(isotropic_closed_form(sigma, 1, 125, 250, rho), reference::point_radiance(ch, 0, 125, 250, rho)),
                1e-11)
          << sigma << " " << rho;
    }
}

TEST(ForwardModel, IsotropicPhaseMatchesClosedForm) {
  for (Precision p : {Precision::FP64, Precision::FP32}) {
    Scene s = point_scene(0.01, 0.01, 0.0);
    ForwardModel fm(context(), s, p, default_quadrature(p));
    for (double sigma : {0.0, 1e-4, 0.01, 0.1}) {
      fm.set_medium(Medium{{sigma, sigma, sigma}, {sigma, 0.5 * sigma, 0.0}, {0, 0, 0}});
      if (sigma == 0) fm.set_medium(Medium{{0, 0, 0}, {0, 0, 0}, {0, 0, 0}});
      for (double rho : {0.05, 1.0, 30.0, 250.0}) {
        std::array<double, 2> pt{rho, 150};
        auto e = fm.radiance_at(std::span(&pt, 1), EvalPath::Pixel)[0];
        if (sigma == 0) {
          for (int c = 0; c < 3; ++c) EXPECT_EQ(e[c], 0.0);  // beta = 0: exactly dark
          continue;
        }
        double want = isotropic_closed_form(sigma, sigma, 125, 250, rho);
        EXPECT_LE(rel_error(e[0], want), p == Precision::FP64 ? 1e-10 : 1e-5) << sigma << " " << rho;
        EXPECT_LE(rel_error(e[1], 0.5 * want), p == Precision::FP64 ? 1e-10 : 1e-5);
        EXPECT_EQ(e[2], 0.0);
      }
    }
  }
}

TEST(ForwardModel, ZeroExtinctionLimitIsTheAngleSpan) {
  // sigma -> 0 with beta fixed (formally beta > sigma is unphysical, so the limit is taken
  // through tiny sigma): E -> beta I0 (a1 - a0) / (4 pi rho).
  Scene s = point_scene(1e-12, 1e-12, 0.0);
  ForwardModel fm(context(), s, Precision::FP64, default_quadrature(Precision::FP64));
  for (double rho : {0.05, 3.0, 200.0}) {
    std::array<double, 2> pt{rho, 150};
    double e = fm.radiance_at(std::span(&pt, 1), EvalPath::Radial)[0][0];
    double want = 1e-12 * (std::atan2(rho, -125.0) - std::atan2(rho, 125.0)) / (4 * std::numbers::pi * rho);
    EXPECT_LE(rel_error(e, want), 1e-9) << rho;
  }
}

TEST(ForwardModel, SharedReferenceValues) {
  std::ifstream in(DILUTE_TEST_DATA "/single_scatter_points.csv");
  ASSERT_TRUE(in.good());
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#' || line[0] == 'x') continue;
    std::stringstream ss(line);
    double v[6];
    char comma;
    ss >> v[0] >> comma >> v[1] >> comma >> v[2] >> comma >> v[3] >> comma >> v[4] >> comma >> v[5];
    for (Precision p : {Precision::FP64, Precision::FP32}) {
      ForwardModel fm(context(), point_scene(v[2], v[3], v[4]), p, default_quadrature(p));
      std::array<double, 2> pt{v[0], v[1]};
      double e = fm.radiance_at(std::span(&pt, 1), EvalPath::Auto)[0][0];
      EXPECT_LE(rel_error(e, v[5]), p == Precision::FP64 ? 1e-9 : 1e-4) << line;
    }
    ++n;
  }
  EXPECT_EQ(n, 18);
}

// A small camera over the whole tank face, for image comparisons.
Scene small_camera(Scene s, int pixels) {
  s.camera.pixels = {pixels, pixels};
  s.camera.mm_per_pixel = 300.0 / pixels;
  return s;
}

double max_rel_image_difference(const RgbImage& a, const RgbImage& b, double floor_fraction) {
  double worst = 0, peak = 0;
  for (int c = 0; c < 3; ++c)
    for (float v : b.channel[c]) peak = std::max(peak, double(std::abs(v)));
  for (int c = 0; c < 3; ++c)
    for (size_t k = 0; k < a.channel[c].size(); ++k) {
      double x = a.channel[c][k], y = b.channel[c][k];
      EXPECT_TRUE(std::isfinite(x) && std::isfinite(y));
      if (std::abs(y) < floor_fraction * peak) continue;  // below what a float32 pixel resolves
      worst = std::max(worst, rel_error(x, y));
    }
  return worst;
}

TEST(ForwardModel, RadialAndPerPixelPathsAgreeOnSymmetricScenes) {
  struct Case {
    const char* name;
    Scene scene;
  };
  Scene point = small_camera(point_scene(0.02, 0.018, 0.9), 96);
  point.medium = Medium{{0.02, 0.01, 0.04}, {0.018, 0.005, 0.03}, {0.9, 0.5, -0.3}};
  Scene off = small_camera(point_scene(0.01, 0.009, 0.99, {137.3, 101.9, 60}), 96);
  Scene sphere = small_camera(sphere_scene(0.02, 0.018, 0.7, 4.0, {8, 8}), 64);
  sphere.effects.direct = true;
  for (Case k : {Case{"point", point}, Case{"off-centre point", off}, Case{"sphere+direct", sphere}}) {
    for (Precision p : {Precision::FP64, Precision::FP32}) {
      ForwardModel fm(context(), k.scene, p, default_quadrature(p));
      RgbImage radial = fm.render(EvalPath::Radial), pixel = fm.render(EvalPath::Pixel);
      double d = max_rel_image_difference(radial, pixel, 1e-30);
      std::printf("%s %s: radial vs per-pixel max relative difference %.3g\n", k.name, precision_name(p), d);
      // float32 pixels carry ~6e-8; the radial interpolation and footprint rule must stay
      // well inside the 1e-5 budget in both precisions.
      EXPECT_LE(d, 1e-5) << k.name << " " << precision_name(p);
    }
  }
}

TEST(ForwardModel, PixelIsTheAverageOverItsFootprint) {
  // A pixel next to the source and one far away, against the oracle averaged over the
  // footprint by a 24 x 24 Gauss rule (the 1/rho singularity lies outside the pixel).
  Scene s = small_camera(point_scene(0.03, 0.02, 0.95, {150, 150, 125}), 100);  // p = 3 mm
  s.medium = Medium{{0.03, 0.03, 0.03}, {0.02, 0.02, 0.02}, {0.95, 0.95, 0.95}};
  ForwardModel fm(context(), s, Precision::FP64, default_quadrature(Precision::FP64));
  RgbImage img = fm.render(EvalPath::Pixel);
  RgbImage rad = fm.render(EvalPath::Radial);
  QuadratureRule gl = gauss_legendre(24);
  reference::Channel ch{0.03, 0.02, 0.95, 1};
  for (auto [i, j] : {std::pair{51, 50}, std::pair{52, 53}, std::pair{90, 10}}) {
    double avg = 0;
    for (int a = 0; a < 24; ++a)
      for (int b = 0; b < 24; ++b) {
        double x = (i + 0.5 + 0.5 * gl.nodes[a]) * 3.0, y = (j + 0.5 + 0.5 * gl.nodes[b]) * 3.0;
        avg += 0.25 * gl.weights[a] * gl.weights[b] *
               reference::point_radiance(ch, 0, 125, 250, std::hypot(x - 150, y - 150), 1e-12);
      }
    const size_t k = size_t(j) * 100 + i;
    EXPECT_LE(rel_error(img.channel[0][k], avg), 2e-6) << i << "," << j;
    EXPECT_LE(rel_error(rad.channel[0][k], avg), 2e-6) << i << "," << j;
    // and the centre value would not do: the footprint matters here
    if (i == 51) {
      double centre = reference::point_radiance(ch, 0, 125, 250, std::hypot((i + 0.5) * 3 - 150, (j + 0.5) * 3 - 150));
      EXPECT_GT(rel_error(centre, avg), 1e-3);
    }
  }
  // The source's own pixels are masked (zero), never evaluated.
  EXPECT_EQ(img.channel[0][50 * 100 + 50], 0.0f);
  EXPECT_EQ(rad.channel[0][50 * 100 + 50], 0.0f);
}

// Sphere radiance at distance rho from its axis and the point source's times A(sigma r).
std::pair<double, double> sphere_and_point(double sigma, double g, double r, double rho) {
  QuadratureSettings q = default_quadrature(Precision::FP64);
  q.far_tol = 0;  // always integrate the cap
  ForwardModel fs(context(), sphere_scene(sigma, sigma, g, r, {16, 16}), Precision::FP64, q);
  ForwardModel fp(context(), point_scene(sigma, sigma, g, {150, 150, 125}), Precision::FP64, q);
  std::array<double, 2> pt{150 + rho, 150};
  return {fs.radiance_at(std::span(&pt, 1), EvalPath::Radial)[0][0],
          fp.radiance_at(std::span(&pt, 1), EvalPath::Radial)[0][0] * sphere_far_factor(sigma * r)};
}

TEST(ForwardModel, SphereTendsToPointFarFromTheBulb) {
  const double r = 5;
  // Without attenuation across the bulb the shader's sphere-vs-point difference is the
  // oracle's (the physics, not a quadrature artefact), and for g = 0 it falls like (r/d)^2.
  for (double g : {0.0, 0.5}) {
    double prev = 0;
    for (double rho : {20.0, 40.0, 80.0}) {
      auto [es, ep] = sphere_and_point(1e-9, g, r, rho);
      Scene s = sphere_scene(1e-9, 1e-9, g, r, {16, 16});
      double want = reference::scene_radiance(s, 0, rho, 0, 1e-10) / reference::point_radiance({1e-9, 1e-9, g, 1}, 0, 125, 250, rho) - 1;
      double err = es / ep - 1;
      std::printf("sigma=0 g=%g rho=%g: sphere/point - 1 = %.4g (oracle %.4g)\n", g, rho, err, want);
      EXPECT_NEAR(err, want, 1e-3 * std::abs(want));
      if (prev > 0) {
        EXPECT_GT(prev / err, g == 0 ? 3.3 : 2.0) << "g=" << g << " rho=" << rho;
      }
      if (prev > 0 && g == 0) {
        EXPECT_LT(prev / err, 4.7) << "rho=" << rho;
      }
      prev = err;
    }
  }
  // With attenuation the far field is the point source with I0 A(sigma r), A = mean of
  // e^{sigma r mu} over the bulb's disk (~1 + 2 sigma r / 3); what remains is
  // O((r/d)^2) + O(sigma r^2 / d) from the bulb's curvature, for any g.
  for (double g : {0.0, 0.5, 0.9}) {
    for (double rho : {40.0, 80.0}) {
      auto [es, ep] = sphere_and_point(0.01, g, r, rho);
      double err = rel_error(es, ep);
      std::printf("sigma=0.01 g=%g rho=%g: sphere vs point*A relative difference %.3g\n", g, rho, err);
      EXPECT_LT(err, (1 + 1 / ((1 - g) * (1 - g))) * (r / rho) * (r / rho) + 0.01 * r * r / rho) << g << " " << rho;
    }
  }
  EXPECT_NEAR(sphere_far_factor(0.05), 1 + 2 * 0.05 / 3 + 0.05 * 0.05 / 4, 1e-5);
  EXPECT_NEAR(sphere_far_factor(1e-4), 1 + 2e-4 / 3 + 1e-8 / 4, 1e-12);
  EXPECT_NEAR(sphere_far_factor(1 + 1e-12), sphere_far_factor(1 - 1e-12), 4e-12);  // series/closed-form seam (slope 1.44)
  EXPECT_NEAR(sphere_far_factor(0.5), 2 * ((0.5 - 1) * std::exp(0.5) + 1) / 0.25, 1e-14);
}

TEST(ForwardModel, SphereMatchesAdaptiveCapOracle) {
  // Lines of sight that end on the bulb, graze it and pass it, with the direct term. The cap
  // rule is the user's samples knob: the error must shrink from 8 x 12 to 16 x 24.
  for (double g : {0.0, 0.5, 0.9}) {
    double worst[2] = {0, 0};
    for (int k = 0; k < 2; ++k) {
      Scene s = sphere_scene(0.02, 0.015, g, 4.0, k == 0 ? std::array<int, 2>{8, 12} : std::array<int, 2>{16, 24});
      s.effects.direct = true;
      ForwardModel fm(context(), s, Precision::FP64, default_quadrature(Precision::FP64));
      for (auto [dx, dy] : {std::pair{1.0, 1.5}, std::pair{2.0, -3.0}, std::pair{5.0, 3.0}, std::pair{-12.0, 9.0},
                            std::pair{40.0, -30.0}}) {
        std::array<double, 2> pt{150 + dx, 150 + dy};
        double e = fm.radiance_at(std::span(&pt, 1), EvalPath::Pixel)[0][0];
        double want = reference::scene_radiance(s, 0, dx, dy, 1e-9);
        worst[k] = std::max(worst[k], rel_error(e, want));
      }
    }
    std::printf("g=%g: sphere vs adaptive cap oracle, worst relative error %.3g (8x12), %.3g (16x24)\n", g, worst[0],
                worst[1]);
    if (g == 0) {
      EXPECT_LE(worst[1], 1e-9);  // isotropic: the cap integrand is smooth, any rule converges
    } else {
      EXPECT_LT(worst[1], worst[0] / 4);
      // A forward lobe inside a wide cap (lines of sight ending on the bulb) needs samples:
      EXPECT_LE(worst[1], g < 0.6 ? 1e-6 : 5e-3);
    }
  }
}

// The fit's derivatives dq/dsigma, dq/dg (DERIVATIVES specialization) at the hard cases,
// against the oracle's adaptive quadrature of the same derivatives in the scattering angle a,
// q = integral e^{-sigma rho (tan(a/2) - t0)} P(g, a) da (a different variable and rule).
// (Finite differences of the shader's q are no oracle here: the panel grid is shared by the
// channels and moves with sigma, so q's quadrature error, not its slope, dominates them.)
TEST(ForwardModel, FitDerivativesMatchTheOracleAtHardCases) {
  const double gs[] = {-0.999, -0.9, 0.0, 0.9, 0.999};
  const double sigmas[] = {1e-6, 0.01, 0.5};
  const std::vector<std::array<double, 2>> at = {{0.05, 0}, {1, 0}, {30, 20}, {300, 0}};
  const double zs = 125, depth = 250;
  double worst[2] = {0, 0};
  for (Precision p : {Precision::FP64, Precision::FP32}) {
    ForwardModel fm(context(), point_scene(0.01, 0.01, 0.5), p, default_quadrature(p));
    for (double g : gs)
      for (double sigma : sigmas) {
        fm.set_medium(Medium{{sigma, sigma, sigma}, {sigma, sigma, sigma}, {g, g, g}});
        auto lines = fm.trace(at, true);
        for (size_t k = 0; k < at.size(); ++k) {
          const double rho = std::hypot(at[k][0], at[k][1]);
          const double a0 = std::atan2(rho, zs), a1 = std::atan2(rho, zs - depth), t0 = std::tan(0.5 * a0);
          auto hg = [&](double a, bool dg) {
            const double s2 = std::sin(0.5 * a) * std::sin(0.5 * a);
            const double den = (1 - g) * (1 - g) + 4 * g * s2;
            const double P = (1 - g * g) / (4 * std::numbers::pi * den * std::sqrt(den));
            return dg ? P * (-2 * g / (1 - g * g) - 1.5 * (-2 * (1 - g) + 4 * s2) / den) : P;
          };
          auto att = [&](double a) { return std::exp(-sigma * rho * (std::tan(0.5 * a) - t0)); };
          const double q = reference::integrate([&](double a) { return att(a) * hg(a, false); }, a0, a1, 1e-13);
          const double ds = reference::integrate(
              [&](double a) { return -rho * (std::tan(0.5 * a) - t0) * att(a) * hg(a, false); }, a0, a1, 1e-13);
          const double dg = reference::integrate([&](double a) { return att(a) * hg(a, true); }, a0, a1, 1e-13, 1e-15 * q);
          // dq/dg cancels (it vanishes at g = 0 when sigma -> 0, the source being at mid-depth):
          // its error is measured against the integral of |integrand|, its condition scale.
          const double dg_abs = reference::integrate([&](double a) { return std::abs(att(a) * hg(a, true)); }, a0, a1, 1e-10);
          const double es = rel_error(lines[k].dq_dsigma[0], ds);
          const double eg = std::abs(lines[k].dq_dg[0] - dg) / dg_abs;
          ASSERT_TRUE(std::isfinite(lines[k].dq_dsigma[0]) && std::isfinite(lines[k].dq_dg[0]));
          const int i = p == Precision::FP64 ? 0 : 1;
          worst[i] = std::max({worst[i], es, eg});
          EXPECT_LE(std::max(es, eg), p == Precision::FP64 ? 1e-8 : 1e-4)
              << precision_name(p) << " g=" << g << " sigma=" << sigma << " rho=" << rho << ": dq/dsigma "
              << lines[k].dq_dsigma[0] << " vs " << ds << ", dq/dg " << lines[k].dq_dg[0] << " vs " << dg;
        }
      }
  }
  std::printf("fit derivatives vs oracle: worst fp64 %.2g, fp32 %.2g\n", worst[0], worst[1]);
}

// The bulb's and the Legendre phase's derivatives, against central differences of the oracle's
// radiance (adaptive in the cap and in the angle: independent of the shaders' rules). dE/dsigma
// is compared on the scale E x 100 mm, dE/dg on the scale E (both can pass through zero).
TEST(ForwardModel, SphereAndLegendreDerivativesMatchDifferencesOfTheOracle) {
  auto check = [](Scene s, std::vector<std::array<double, 2>> at, double tol, const char* what) {
    const Medium m = *s.medium;
    const double sigma = m.extinction[0], g = m.g[0], zs = s.source.position_mm[2];
    auto oracle = [&](double ds, double dg) {
      Scene t = s;
      for (int c = 0; c < 3; ++c) t.medium->extinction[c] = sigma + ds, t.medium->g[c] = g + dg;
      std::vector<double> e;
      for (auto& p : at) e.push_back(reference::scene_radiance(t, 0, p[0], p[1], 1e-12));
      return e;
    };
    // Central differences with one Richardson step (error O(h^4): the Legendre sum's high
    // powers of g make the plain O(h^2) one visible).
    const double hs = 1e-4 * sigma, hg = 1e-4;
    auto richardson = [&](double h, bool in_sigma) {
      auto d = [&](double step) {
        auto p = in_sigma ? oracle(step, 0) : oracle(0, step), m = in_sigma ? oracle(-step, 0) : oracle(0, -step);
        std::vector<double> out;
        for (size_t k = 0; k < p.size(); ++k) out.push_back((p[k] - m[k]) / (2 * step));
        return out;
      };
      auto coarse = d(h), fine = d(0.5 * h);
      for (size_t k = 0; k < fine.size(); ++k) fine[k] = (4 * fine[k] - coarse[k]) / 3;
      return fine;
    };
    auto ds = richardson(hs, true), dgs = richardson(hg, false), e0 = oracle(0, 0);
    // Both precisions against the same differences (float32 to 1e-5: measured 1e-6;
    // hg-legendre requests run in float64, ForwardModel's note).
    for (Precision prec : {Precision::FP64, Precision::FP32}) {
    ForwardModel fm(context(), s, prec, default_quadrature(prec));
    auto lines = fm.trace(at, true);
    const double bound = prec == Precision::FP64 ? tol : std::max(tol, 1e-5);
    double worst = 0;
    for (size_t k = 0; k < at.size(); ++k) {
      const double rho = std::max(std::hypot(at[k][0], at[k][1]), 1e-6), h0 = std::hypot(rho, zs);
      const double f = m.scattering[0] * s.source.intensity[0] * std::exp(-sigma * h0) / rho;
      const double de_ds = f * (lines[k].dq_dsigma[0] - h0 * lines[k].q[0]), de_dg = f * lines[k].dq_dg[0];
      const double want_s = ds[k], want_g = dgs[k];
      const double es = std::abs(de_ds - want_s) / (100 * e0[k]), eg = std::abs(de_dg - want_g) / e0[k];
      worst = std::max({worst, es, eg});
      EXPECT_LE(std::max(es, eg), bound) << what << " " << precision_name(prec) << " g=" << g << " sigma=" << sigma << " at (" << at[k][0] << ", "
                                       << at[k][1] << "): dE/dsigma " << de_ds << " vs " << want_s << ", dE/dg " << de_dg
                                       << " vs " << want_g;
    }
    std::printf("%s %s g=%g sigma=%g: derivatives vs oracle differences, worst %.2g\n", what, precision_name(prec), g, sigma,
                worst);
    }
  };
  // Lines of sight that pass next to the bulb and far from it (cap 16 x 16), and for g = 0 one
  // that ends on it (for g = 0.5 the 16 x 16 cap rule's own error there is 2e-5 of dE/dg: the
  // fit masks the disk).
  for (double g : {0.0, 0.5})
    for (double sigma : {0.005, 0.03}) {
      if (g > 0 && sigma < 0.01) continue;  // (the oracle's nested cap is slow)
      std::vector<std::array<double, 2>> at = {{6, 0}, {12, 9}, {40, -30}};
      if (g == 0) at.push_back({1, 1.5});
      check(sphere_scene(sigma, 0.5 * sigma, g, 5.0, {16, 16}), at, 1e-5, "sphere");
    }
  for (double g : {0.9, 0.97}) {
    Scene s = point_scene(0.01, 0.005, g);
    s.phase.model = Phase::Model::HGLegendre;
    s.phase.terms = 50;
    check(s, {{0.5, 0}, {5, 0}, {50, 0}, {200, 0}}, 1e-6, "Legendre N=50");
  }
}

TEST(ForwardModel, DegenerateMediaGiveNoNaN) {
  for (Precision p : {Precision::FP32, Precision::FP64}) {
    for (auto m : {Medium{{0, 0.5, 1e-6}, {0, 0.5, 0}, {0.999, -0.999, 0}}, Medium{{0.5, 0.5, 0.5}, {0, 0, 0}, {0, 0, 0}}}) {
      Scene s = small_camera(point_scene(0.1, 0.1, 0.5), 64);
      s.medium = m;
      ForwardModel fm(context(), s, p, default_quadrature(p));
      for (EvalPath path : {EvalPath::Radial, EvalPath::Pixel}) {
        RgbImage img = fm.render(path);
        for (int c = 0; c < 3; ++c)
          for (float v : img.channel[c]) ASSERT_TRUE(std::isfinite(v) && v >= 0);
      }
    }
  }
}

}  // namespace
}  // namespace dilute
