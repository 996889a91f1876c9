// The full-transport fit's model on its own (fit/full_model.h): the inner problem's gradient
// against its cost's slope, the linear model's per-pixel slopes against differences of its value
// on the same paths, the comparisons' value-only Monte Carlo against the full run's value, and
// the start grid's nodes against their own runs, the model finite at the fit's bounds, and an
// independent step's reported slope noise against its spread over slope seeds. The fit built on
// it: full_transport_test.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <string>
#include <utility>
#include <vector>

#include "fit_mask.h"
#include "forward_model.h"
#include "full_fit_support.h"
#include "full_inner_solve.h"
#include "full_model.h"
#include "full_transport.h"
#include "scene.h"
#include "test_support.h"

namespace dilute {
namespace {

using fit::full::FullModel;
using fit::full::Params;
using testing::context;
using testing::Photograph;
using testing::photograph;
using testing::kAll;
using testing::kTruth;
using testing::params;

// The inner problem's right side b (LmState's step solves H d = b) is minus half the gradient of
// its cost, whose value inner_eval gives without a Jacobian: central differences of that value
// against -2 b, at a point off the linearisation (dp != 0: the linear model's slopes in play)
// where the residuals are not small. The Monte Carlo part is exact (linear); the single
// scattering's slopes are central differences of renders (step 1e-4) stored as float32 images,
// whose rounding (6e-8 a pixel) leaves them ~1e-5 off: measured up to 8e-6 of |b| in the nine
// (R, log sigma), the same at steps 5e-4 .. 2e-3 here (not the test's truncation). A sign, a
// lost factor or the Monte Carlo's slopes left out (30-50 % of the gradient) is off by far more.
TEST(FullModel, TheInnerProblemsGradientIsItsCostsSlope) {
  const Photograph u = photograph(kTruth);
  FullModel fm(context(), u.scene, Precision::FP64, u.image, u.mask, Weighting::Poisson, u.ft);
  std::array<Params, 3> x0;
  for (int c = 0; c < 3; ++c) x0[c] = params(kTruth.extinction[c], kTruth.scattering[c], kTruth.g[c]);
  fm.linearize(x0, x0, kAll, 1 << 14);
  std::array<Params, 3> x = x0;
  for (int c = 0; c < 3; ++c) x[c].ls += 0.08, x[c].lb -= 0.05, x[c].t += 0.1;  // rms ~ percents
  const auto e = fm.inner_eval(x, kAll);
  constexpr double h = 1e-3;
  for (int c = 0; c < 3; ++c) {
    ASSERT_TRUE(std::isfinite(e[c].cost) && e[c].cost > 0) << c;
    // cost: both halves' squares; mean_cost: the square of their mean; cross_cost: their product.
    EXPECT_NEAR(e[c].cross_cost, 2 * e[c].mean_cost - e[c].cost, 1e-9 * e[c].cost) << c;
    EXPECT_GT(fit::full::rms_percent(e[c]), 0.5) << c << ": the residuals must not be small";
    for (int j = 0; j < 3; ++j) {
      std::array<Params, 3> xp = x, xm = x;
      double* cp[3] = {&xp[c].ls, &xp[c].lb, &xp[c].t};
      double* cm[3] = {&xm[c].ls, &xm[c].lb, &xm[c].t};
      *cp[j] += h, *cm[j] -= h;
      const double slope = (fm.inner_eval(xp, kAll, false, false)[c].cost - fm.inner_eval(xm, kAll, false, false)[c].cost) / (2 * h);
      const double scale = e[c].b.norm();
      std::printf("channel %c, coordinate %d: cost slope %.9g, -2b %.9g, relative %.2g\n", "RGB"[c], j, slope, -2 * e[c].b(j),
                  std::abs(slope + 2 * e[c].b(j)) / (2 * scale));
      EXPECT_NEAR(slope, -2 * e[c].b(j), 2e-5 * 2 * scale) << c << " " << j;
    }
    // H: the Gauss-Newton matrix, symmetric and positive definite.
    EXPECT_LT((e[c].H - e[c].H.transpose()).norm(), 1e-12 * e[c].H.norm()) << c;
    EXPECT_GT(e[c].H.ldlt().vectorD().minCoeff(), 0) << c;
  }
}

// The linear model's slopes per pixel (linearize: the Monte Carlo's tangents, spread over the
// pixels through the log-log interpolation's derivatives) against central differences of its
// value per pixel at x0 +- h in each coordinate, all on the same reference (the same paths:
// a smooth, deterministic function of the medium), in each half. The reference is off x0 (the
// likelihood ratios in play). Differences of float32 tallies: step 0.01, Richardson-extrapolated
// from 0.02 (the h^2 term), against the largest slope of the channel's coordinate. Measured:
// worst 8.8e-5 (B, atanh g; log sigma and log beta below 5e-6).
TEST(FullModel, TheLinearModelsSlopesAreItsValuesSlopesPerPixel) {
  const Photograph u = photograph(kTruth);
  FullModel fm(context(), u.scene, Precision::FP64, u.image, u.mask, Weighting::Poisson, u.ft);
  std::array<Params, 3> x0, ref;
  for (int c = 0; c < 3; ++c) {
    x0[c] = params(kTruth.extinction[c], kTruth.scattering[c], kTruth.g[c]);
    ref[c] = {x0[c].ls + 0.02, x0[c].lb, x0[c].t - 0.02};
  }
  constexpr uint64_t photons = 1 << 14;
  fm.linearize(x0, ref, kAll, photons);
  std::array<fit::full::Linear, 3> at;
  for (int c = 0; c < 3; ++c) at[c] = fm.linear(c);
  const auto value_at = [&](int j, double h) {
    std::array<Params, 3> x = x0;
    for (auto& p : x) (j == 0 ? p.ls : j == 1 ? p.lb : p.t) += h;
    fm.linearize(x, ref, kAll, photons);
    std::array<std::array<std::vector<float>, 2>, 3> out;
    for (int c = 0; c < 3; ++c) out[c] = fm.linear(c).M0;
    return out;
  };
  for (int j = 0; j < 3; ++j) {
    const auto p1 = value_at(j, 0.01), m1 = value_at(j, -0.01), p2 = value_at(j, 0.02), m2 = value_at(j, -0.02);
    for (int c = 0; c < 3; ++c)
      for (int half = 0; half < 2; ++half) {
        const auto& d = at[c].dM[half][j];
        ASSERT_EQ(d.size(), fm.pixels());
        double top = 0, worst = 0;
        for (float v : d) top = std::max(top, double(std::abs(v)));
        ASSERT_GT(top, 0) << c << " " << j;
        for (size_t i = 0; i < d.size(); ++i) {
          const double q1 = (double(p1[c][half][i]) - m1[c][half][i]) / 0.02, q2 = (double(p2[c][half][i]) - m2[c][half][i]) / 0.04;
          worst = std::max(worst, std::abs((4 * q1 - q2) / 3 - d[i]) / top);
        }
        std::printf("channel %c, half %d, coordinate %d: largest slope %.4g, worst difference %.2g of it\n", "RGB"[c], half, j, top,
                    worst);
        EXPECT_LT(worst, 5e-4) << c << " " << half << " " << j;
      }
  }
}

// The comparisons' value-only Monte Carlo (linearize_value) draws the same photons as the full
// run at the point sampled in itself (linearize(x, x)): the tangents add tallies, not draws. Its
// value, errors, batches and energy bit for bit; its slopes zero; and so the comparisons' cost and
// its noise the full run's.
TEST(FullModel, TheValueOnlyMonteCarloIsTheFullRunsValue) {
  const Photograph u = photograph(kTruth);
  FullModel fm(context(), u.scene, Precision::FP64, u.image, u.mask, Weighting::Poisson, u.ft);
  std::array<Params, 3> x;
  for (int c = 0; c < 3; ++c) x[c] = params(1.1 * kTruth.extinction[c], kTruth.scattering[c], kTruth.g[c]);
  constexpr uint64_t photons = 1 << 15;
  fm.linearize(x, x, kAll, photons);
  std::array<fit::full::Linear, 3> full;
  for (int c = 0; c < 3; ++c) full[c] = fm.linear(c);
  const auto e_full = fm.inner_eval(x, kAll, false, false, true);
  const std::array<bool, 3> two{true, false, true};  // a channel left out keeps its model
  fm.linearize_value(x, two, photons);
  const auto e_value = fm.inner_eval(x, kAll, false, false, true);
  for (int c = 0; c < 3; ++c) {
    const fit::full::Linear& v = fm.linear(c);
    EXPECT_EQ(v.m0, full[c].m0) << c;
    EXPECT_EQ(v.se, full[c].se) << c;
    EXPECT_EQ(v.batches, full[c].batches) << c;
    EXPECT_EQ(v.M0, full[c].M0) << c;
    EXPECT_EQ(v.energy.photons, full[c].energy.photons) << c;
    for (auto f : {&MonteCarloEnergy::emitted, &MonteCarloEnergy::escaped, &MonteCarloEnergy::absorbed, &MonteCarloEnergy::capped,
                   &MonteCarloEnergy::bulb, &MonteCarloEnergy::escaped_se, &MonteCarloEnergy::absorbed_se, &MonteCarloEnergy::bulb_se})
      EXPECT_EQ(v.energy.*f, full[c].energy.*f) << c;
    for (int h = 0; h < 2; ++h)
      for (int j = 0; j < 3; ++j) {
        const auto& d = v.dM[h][j];
        if (two[c])
          EXPECT_TRUE(std::all_of(d.begin(), d.end(), [](float q) { return q == 0; })) << c;
        else
          EXPECT_EQ(d, full[c].dM[h][j]) << c;
      }
    EXPECT_EQ(e_value[c].mean_cost, e_full[c].mean_cost) << c;
    EXPECT_EQ(e_value[c].cost_noise.bias, e_full[c].cost_noise.bias) << c;
    EXPECT_EQ(e_value[c].cost_noise.shifts, e_full[c].cost_noise.shifts) << c;
    EXPECT_GT(e_full[c].cost_noise.bias, 0) << c;
  }
}

// A start-grid node's cost, best albedo and share do not depend on which nodes run beside it (the
// close channels' rerun runs a subset of the coarse nodes; channels with one grid share one
// simulation): a subset of a channel's product grid, in another order, is that grid's nodes - its
// Monte Carlo bit for bit (monte_carlo_test), its single scattering to the quadrature's accuracy
// (three nodes share a render, one per colour channel, and its quadrature is set by all three:
// measured 9e-13 relative in the cost, 1e-12 in the share; asked within 1e-11); a channel with no
// nodes gets none.
TEST(FullModel, AGridNodeCostsTheSameWhicheverNodesRunBesideIt) {
  const Photograph u = photograph(kTruth);
  FullModel fm(context(), u.scene, Precision::FP64, u.image, u.mask, Weighting::Poisson, u.ft);
  const std::vector<double> sigmas = {0.004, 0.01, 0.025}, gs = {-0.3, 0.3, 0.6};
  constexpr uint64_t photons = 1 << 12;
  const FullModel::Grid product = fm.grid_search({sigmas, sigmas, sigmas}, {gs, gs, gs}, photons);
  for (int c = 0; c < 3; ++c) ASSERT_EQ(product[c].size(), sigmas.size() * gs.size());
  const std::vector<size_t> pick = {7, 2, 4};  // node k: sigmas[k / 3], gs[k % 3]
  std::array<std::vector<std::pair<double, double>>, 3> nodes;
  for (size_t k : pick) nodes[0].push_back({sigmas[k / gs.size()], gs[k % gs.size()]});
  nodes[2] = {nodes[0][1]};
  const FullModel::Grid part = fm.grid_search(nodes, photons);
  ASSERT_EQ(part[0].size(), pick.size());
  EXPECT_TRUE(part[1].empty());
  ASSERT_EQ(part[2].size(), 1u);
  for (size_t q = 0; q < pick.size(); ++q) {
    const auto& a = part[0][q];
    const auto& b = product[0][pick[q]];
    std::printf("node %zu: cost %.17g against %.17g, share %.17g against %.17g\n", pick[q], a.cost, b.cost, a.share, b.share);
    EXPECT_NEAR(a.cost, b.cost, 1e-11 * b.cost) << q;
    EXPECT_NEAR(a.share, b.share, 1e-11 * b.share) << q;
    EXPECT_EQ(a.x.ls, b.x.ls) << q;
    EXPECT_EQ(a.x.lb, b.x.lb) << q;
    EXPECT_EQ(a.x.t, b.x.t) << q;
    EXPECT_TRUE(std::isfinite(a.cost) && a.cost > 0) << q;
  }
  EXPECT_NEAR(part[2][0].cost, product[2][pick[1]].cost, 1e-11 * product[2][pick[1]].cost);
  EXPECT_NE(product[0][0].cost, product[0][1].cost);  // the nodes differ
  // The best of each sign: the lower-cost sign first, its share with it.
  const FullModel::Start st = FullModel::best_of_each_sign(product);
  for (int c = 0; c < 3; ++c) {
    double best[2] = {HUGE_VAL, HUGE_VAL};  // g < 0, g >= 0
    const FullModel::GridNode* first = nullptr;
    for (const auto& n : product[c]) {
      best[n.x.g() >= 0] = std::min(best[n.x.g() >= 0], n.cost);
      if (!first || n.cost < first->cost) first = &n;
    }
    EXPECT_EQ(st.cost[c][0], std::min(best[0], best[1])) << c;
    EXPECT_EQ(st.share[c], first->share) << c;
    EXPECT_EQ(st.cost[c][1], std::max(best[0], best[1])) << c;
    EXPECT_EQ(st.x[c][0].g() >= 0, best[1] <= best[0]) << c;
    EXPECT_EQ(st.x[c][1].g() >= 0, best[1] > best[0]) << c;
  }
}

// The model at the fit's bounds (g -> +-1, beta -> 0, tiny and huge sigma), in both precisions:
// its linear model, the inner problem's cost, Gauss-Newton system and Monte Carlo covariance,
// the comparisons' cost noise and the share all finite (the optimiser reaches these points as
// it travels; a NaN there would end a fit silently wrong). Per channel: R sigma 0.2 mm^-1 (the
// upper bound), albedo 0.999, g -0.99 (|g|'s bound: the camera lobe's weights heavy-tailed in so
// thick a medium, its energy balance unreliable - `dilute simulate` warns so - but finite); G
// sigma 1e-5 (the lower bound: higher orders ~ sigma L of the light), albedo 1, g +0.99; B
// albedo 1e-6 (beta's lower bound), g 0.
TEST(FullModel, StaysFiniteAtTheFitsBounds) {
  const Photograph u = photograph(kTruth);
  for (Precision precision : {Precision::FP64, Precision::FP32}) {
    SCOPED_TRACE(precision == Precision::FP64 ? "float64" : "float32");
    FullModel fm(context(), u.scene, precision, u.image, u.mask, Weighting::Poisson, u.ft);
    std::array<Params, 3> x = {params(0.2, 0.1998, -0.99), params(1e-5, 1e-5, 0.99), params(0.01, 1e-8, 0.0)};
    for (auto& p : x) p = fit::full::clamp(p);
    EXPECT_NEAR(x[0].g(), -0.99, 1e-12);
    EXPECT_NEAR(x[2].beta(), 1e-8, 1e-20);
    fm.linearize(x, x, kAll, 1 << 12);
    const auto e = fm.inner_eval(x, kAll, true, true, true);
    for (int c = 0; c < 3; ++c) {
      const fit::full::Linear& L = fm.linear(c);
      for (int h = 0; h < 2; ++h) {
        for (float v : L.M0[h]) ASSERT_TRUE(std::isfinite(v) && v >= 0) << c;
        for (const auto& d : L.dM[h])
          for (float v : d) ASSERT_TRUE(std::isfinite(v)) << c;
      }
      for (double v : {e[c].cost, e[c].mean_cost, e[c].cross_cost, e[c].share, e[c].share_se, e[c].cost_noise.bias})
        EXPECT_TRUE(std::isfinite(v)) << c;
      EXPECT_TRUE(e[c].H.allFinite() && e[c].b.allFinite() && e[c].mc.allFinite()) << c;
      EXPECT_GE(e[c].share, 0) << c;
      EXPECT_LE(e[c].share, 1) << c;
      for (double v : e[c].cost_noise.shifts) EXPECT_TRUE(std::isfinite(v)) << c;  // 2^12 photons fill every batch
      std::printf("%s, channel %c: rms %.3g %%, higher orders' share %.3g (se %.2g), capped %.3g of the emitted\n",
                  precision == Precision::FP64 ? "float64" : "float32", "RGB"[c], fit::full::rms_percent(e[c]), e[c].share,
                  e[c].share_se, L.energy.capped / std::max(L.energy.emitted, 1e-300));
    }
    EXPECT_GT(e[0].share, 0.5);   // sigma 0.2: nearly all the light at rho >= 5 mm is scattered more than once
    EXPECT_LT(e[1].share, 1e-2);  // sigma 1e-5: of the order of sigma L ~ 3e-3 (measured 1.65e-3)
    EXPECT_LT(e[2].share, 1e-3);  // albedo 1e-6: next to none
    fm.linearize_value(x, kAll, 1 << 12);
    const auto v = fm.inner_eval(x, kAll, false, false, true);
    for (int c = 0; c < 3; ++c) EXPECT_TRUE(std::isfinite(v[c].mean_cost) && std::isfinite(v[c].cost_noise.bias)) << c;
    // An independent step there: its slope's noise too.
    fm.linearize_independent(x, kAll, 1 << 12, 3, 4);
    const auto s = fm.inner_eval(x, kAll, true);
    for (int c = 0; c < 3; ++c) EXPECT_TRUE(s[c].mc_slope.allFinite() && s[c].mc.allFinite() && s[c].H.allFinite()) << c;
  }
}

// An independent step's slope noise (ChannelEval::mc_slope, from the slope's batches) against the
// step's actual spread over slope seeds: photograph, start and the value's seed held, only the
// slope redrawn, each step solved to its linear model's minimum. The start is off the truth (0.15
// in each coordinate) so that the slope's error times the step taken - how a start's own error
// leaks through a wrong slope - is in play beside its error times the residual.
TEST(FullModel, AnIndependentStepsSlopeNoiseIsItsSpreadOverSlopeSeeds) {
  const Photograph u = photograph(kTruth);
  FullModel fm(context(), u.scene, Precision::FP64, u.image, u.mask, Weighting::Poisson, u.ft);
  std::array<Params, 3> x0;
  for (int c = 0; c < 3; ++c) {
    x0[c] = params(kTruth.extinction[c], kTruth.scattering[c], kTruth.g[c]);
    x0[c].ls += 0.15, x0[c].lb += 0.15, x0[c].t += 0.15;
  }
  constexpr int kSeeds = 60;
  constexpr uint64_t photons = 1 << 16;
  const fit::FullTransportOptions ft;
  const fit::full::Eval eval = [&](const std::array<Params, 3>& x, const std::array<bool, 3>& act, bool jacobian) {
    return fm.inner_eval(x, act, false, jacobian);
  };
  std::array<std::vector<Eigen::Vector3d>, 3> ends;
  std::array<Eigen::Matrix3d, 3> slope, value;
  for (int c = 0; c < 3; ++c) slope[c].setZero(), value[c].setZero();
  for (int k = 0; k < kSeeds; ++k) {
    fm.linearize_independent(x0, kAll, photons, 11, 1000 + k);
    std::array<fit::full::LmState, 3> st;
    for (int c = 0; c < 3; ++c) st[c].x = x0[c];
    fit::full::run_lm(eval, st, kAll, 100, 1e-12, "test", ft);
    const auto e = fm.inner_eval({st[0].x, st[1].x, st[2].x}, kAll, true);
    for (int c = 0; c < 3; ++c) {
      const Eigen::Matrix3d Hi = e[c].H.inverse();
      slope[c] += Hi * e[c].mc_slope * Hi / kSeeds, value[c] += Hi * (e[c].mc - e[c].mc_slope) * Hi / kSeeds;
      ends[c].emplace_back(st[c].x.ls, st[c].x.lb, st[c].x.t);
    }
  }
  const char* coord[3] = {"log sigma", "log beta", "atanh g"};
  for (int c = 0; c < 3; ++c) {
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (const auto& v : ends[c]) mean += v / kSeeds;
    // The whole covariance at once: the ends' mean squared Mahalanobis distance under the
    // reported one, per coordinate (1 where it is right; its own sd over 60 seeds ~0.11).
    const Eigen::Matrix3d Si = slope[c].inverse();
    double m2 = 0;
    for (const auto& v : ends[c]) m2 += (v - mean).dot(Si * (v - mean)) / (3.0 * (kSeeds - 1));
    std::printf("channel %c: the ends' variance under the slope's reported covariance %.2f\n", "RGB"[c], m2);
    EXPECT_GT(m2, 0.6) << c;
    EXPECT_LT(m2, 1.6) << c;
    for (int j = 0; j < 3; ++j) {
      double var = 0;
      for (const auto& v : ends[c]) var += (v(j) - mean(j)) * (v(j) - mean(j)) / (kSeeds - 1);
      const double spread = std::sqrt(var), predicted = std::sqrt(slope[c](j, j));
      std::printf("channel %c, %s: step %+.4f, spread over slope seeds %.4g, slope's reported %.4g (ratio %.2f), value's %.4g\n",
                  "RGB"[c], coord[j], mean(j) - (j == 0 ? x0[c].ls : j == 1 ? x0[c].lb : x0[c].t), spread, predicted, spread / predicted,
                  std::sqrt(value[c](j, j)));
      EXPECT_GT(spread / predicted, 0.6) << c << " " << j;
      EXPECT_LT(spread / predicted, 1.5) << c << " " << j;
    }
  }
}

TEST(FullModel, TheBestOfEachSignWithOneSignMissing) {
  FullModel::Grid grid;
  const auto node = [](double g, double cost, double share) {
    FullModel::GridNode n;
    n.x = params(0.01, 0.005, g), n.cost = cost, n.share = share;
    return n;
  };
  grid[0] = {node(0.5, 3, 0.1), node(-0.5, 2, 0.2), node(0.2, 2.5, 0.3), node(-0.2, 2, 0.4)};  // equals: the first
  grid[1] = {node(0.4, 1, 0.5), node(0.6, 0.5, 0.6)};                                        // no g < 0
  const FullModel::Start st = FullModel::best_of_each_sign(grid);
  EXPECT_EQ(st.cost[0][0], 2);
  EXPECT_NEAR(st.x[0][0].g(), -0.5, 1e-12);
  EXPECT_EQ(st.share[0], 0.2);
  EXPECT_EQ(st.cost[0][1], 2.5);
  EXPECT_NEAR(st.x[0][1].g(), 0.2, 1e-12);
  EXPECT_EQ(st.cost[1][0], 0.5);
  EXPECT_EQ(st.share[1], 0.6);
  EXPECT_EQ(st.cost[1][1], HUGE_VAL);
  EXPECT_EQ(st.cost[2][0], HUGE_VAL);  // no nodes at all
  EXPECT_EQ(st.cost[2][1], HUGE_VAL);
}

}  // namespace
}  // namespace dilute
