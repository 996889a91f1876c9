// The shaders against the float64 adaptive-quadrature oracle over the hard grid of issue 2:
// g from -0.999 to 0.999, rho from 0.05 mm to the tank's far corner, sigma from 1e-6 to
// 0.5 mm^-1, albedo 1 / 0.5 / 0.01, off-axis points, two source depths.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "cpu_reference.h"
#include "forward_model.h"
#include "test_support.h"

namespace dilute {
namespace {

using testing::context;
using testing::point_scene;
using testing::rel_error;

const double kG[] = {-0.999, -0.9, 0, 0.5, 0.9, 0.95, 0.99, 0.999};
const double kRho[] = {0.05, 0.2, 1, 5, 20, 60, 150, 300, 335};
const double kSigma[] = {1e-6, 1e-3, 0.01, 0.04, 0.1, 0.5};
const double kAlbedo[] = {1, 0.5, 0.01};
const std::array<double, 3> kSources[] = {{0, 150, 125}, {150, 150, 40}};

struct Worst {
  double error = 0;
  std::string where;
  void update(double e, const std::string& w) {
    if (!(e <= error)) error = e, where = w;  // NaN counts as worst
  }
};

// Max relative error of one precision over the grid for a phase model (0 = HG). The three
// colour channels carry the three albedos; one ForwardModel per source and phase model.
Worst grid_error(Precision precision, EvalPath path, int legendre_terms, std::span<const double> gs,
                 std::span<const double> sigmas, bool pure_fp32 = false) {
  Worst worst;
  for (auto src : kSources) {
    Scene s = point_scene(0.01, 0.01, 0.5, src);
    if (legendre_terms) s.phase = {Phase::Model::HGLegendre, legendre_terms};
    QuadratureSettings q = default_quadrature(precision);
    q.allow_fp32_legendre = pure_fp32;
    ForwardModel fm(context(), s, precision, q);
    std::vector<std::array<double, 2>> pts;
    int k = 0;
    for (double rho : kRho) {
      double angle = 0.3 + 0.7 * k++;  // off-axis: dx and dy both non-zero
      pts.push_back({src[0] + rho * std::cos(angle), src[1] + rho * std::sin(angle)});
    }
    for (double g : gs)
      for (double sigma : sigmas) {
        Medium m;
        for (int c = 0; c < 3; ++c) m.extinction[c] = sigma, m.scattering[c] = kAlbedo[c] * sigma, m.g[c] = g;
        fm.set_medium(m);
        auto e = fm.radiance_at(pts, path);
        for (size_t i = 0; i < pts.size(); ++i) {
          double rho = std::hypot(pts[i][0] - src[0], pts[i][1] - src[1]);
          reference::Channel ch{sigma, sigma, g, 1};
          double ref1 = reference::point_radiance(ch, legendre_terms, src[2], 250, rho);  // albedo 1
          for (int c = 0; c < 3; ++c) {
            double ref = ref1 * kAlbedo[c];
            char where[200];
            std::snprintf(where, sizeof where, "g=%g sigma=%g albedo=%g rho=%g zs=%g: got %.17g want %.17g", g, sigma,
                          kAlbedo[c], rho, src[2], e[i][c], ref);
            EXPECT_TRUE(std::isfinite(e[i][c])) << where;
            worst.update(rel_error(e[i][c], ref), where);
          }
        }
      }
  }
  return worst;
}

TEST(ForwardModel, Float64MatchesReferenceOverHardGridHG) {
  Worst w = grid_error(Precision::FP64, EvalPath::Pixel, 0, kG, kSigma);
  std::printf("fp64 HG worst relative error %.3g at %s\n", w.error, w.where.c_str());
  EXPECT_LE(w.error, 1e-9) << w.where;
}

TEST(ForwardModel, Float32MatchesReferenceOverHardGridHG) {
  Worst w = grid_error(Precision::FP32, EvalPath::Pixel, 0, kG, kSigma);
  std::printf("fp32 HG worst relative error %.3g at %s\n", w.error, w.where.c_str());
  EXPECT_LE(w.error, 1e-4) << w.where;
}

TEST(ForwardModel, RadialPathPointsMatchReference) {
  Worst w = grid_error(Precision::FP64, EvalPath::Radial, 0, kG, kSigma);
  EXPECT_LE(w.error, 1e-9) << w.where;
}

const double kLegendreG[] = {-0.9, 0.5, 0.9, 0.95, 0.99, 0.999};
const double kLegendreSigma[] = {1e-6, 0.01, 0.1, 0.5};

// In float64 only: a float32 request runs in float64 (PureFloat32LegendreIsIllConditioned asserts
// the promotion), so it would repeat this exactly (it did, to the digit, at twice the time).
TEST(ForwardModel, LegendreTruncationMatchesReference) {
  for (int terms : {50, 99}) {
    Worst w = grid_error(Precision::FP64, EvalPath::Pixel, terms, kLegendreG, kLegendreSigma);
    std::printf("fp64, Legendre N=%d worst relative error %.3g at %s\n", terms, w.error, w.where.c_str());
    EXPECT_LE(w.error, 1e-9) << w.where;
  }
}

// Why float32 requests for hg-legendre run in float64: pure float32 misses the floor by far.
// This test keeps the measurement honest: it fails if float32 ever becomes good enough (then
// the promotion should go) or if the promotion stops happening.
TEST(ForwardModel, PureFloat32LegendreIsIllConditioned) {
  Worst w = grid_error(Precision::FP32, EvalPath::Pixel, 99, kLegendreG, kLegendreSigma, /*pure_fp32=*/true);
  std::printf("pure fp32 Legendre N=99 worst relative error %.3g at %s\n", w.error, w.where.c_str());
  EXPECT_GT(w.error, 1e-4);
  Scene s = point_scene(0.01, 0.01, 0.99);
  s.phase = {Phase::Model::HGLegendre, 99};
  ForwardModel fm(context(), s, Precision::FP32, default_quadrature(Precision::FP32));
  EXPECT_EQ(fm.precision(), Precision::FP64);
  EXPECT_EQ(fm.notes().size(), 1u);
}

}  // namespace
}  // namespace dilute
