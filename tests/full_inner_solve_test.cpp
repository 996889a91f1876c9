// The full-transport fit's inner solve on its own (fit/full_inner_solve.h): Levenberg-Marquardt
// on quadratic costs whose minimum is known in closed form - free, and beyond the albedo bound
// (the bound's own minimum, from below and at a bound past 1) - and the estimate's covariance
// at the bound as documented, its censoring constant against a simulation. No GPU: the cost is
// synthetic.
#include <gtest/gtest.h>

#include <Eigen/Dense>

#include <algorithm>
#include <array>
#include <cmath>
#include <functional>
#include <random>

#include "full_inner_solve.h"

namespace dilute {
namespace {

using fit::full::ChannelEval;
using fit::full::LmState;
using fit::full::Params;

// cost(x) = (x - x*)^T A (x - x*) + floor per channel, in the inner problem's convention
// (ChannelEval: b = minus half the gradient, H = half the Gauss-Newton matrix), so that the
// Levenberg-Marquardt step H d = b is Newton's.
struct Quadratic {
  std::array<Eigen::Matrix3d, 3> A;
  std::array<Eigen::Vector3d, 3> xs;
  double floor = 1e-3;
  int evaluations = 0;
  std::array<ChannelEval, 3> operator()(const std::array<Params, 3>& x, const std::array<bool, 3>& active, bool jacobian) {
    ++evaluations;
    std::array<ChannelEval, 3> out;
    for (int c = 0; c < 3; ++c) {
      if (!active[c]) continue;
      const Eigen::Vector3d d = Eigen::Vector3d(x[c].ls, x[c].lb, x[c].t) - xs[c];
      out[c].cost = out[c].mean_cost = d.dot(A[c] * d) + floor;
      if (jacobian) out[c].H = A[c], out[c].b = -A[c] * d;
    }
    return out;
  }
};

Eigen::Matrix3d spd(std::mt19937& rng, double condition) {
  std::normal_distribution<double> n;
  Eigen::Matrix3d Q = Eigen::Matrix3d::NullaryExpr([&] { return n(rng); }).householderQr().householderQ();
  const Eigen::Vector3d ev(1.0, std::sqrt(condition), condition);
  return Q * ev.asDiagonal() * Q.transpose();
}

std::array<LmState, 3> states(const std::array<Params, 3>& from, double lam) {
  std::array<LmState, 3> st;
  for (int c = 0; c < 3; ++c) st[c].x = from[c], st[c].lam = lam;
  return st;
}

Eigen::Vector3d vec(const Params& p) { return {p.ls, p.lb, p.t}; }

// A free minimum (albedo below the bound) from a start far from it, ill-conditioned as the
// sigma-beta valley is (condition 1e4): to the minimum within 1e-7, each channel stopped by its
// own test, not the iteration limit.
TEST(InnerSolve, FindsAFreeMinimum) {
  std::mt19937 rng(3);
  Quadratic q;
  std::array<Params, 3> start;
  for (int c = 0; c < 3; ++c) {
    q.A[c] = spd(rng, 1e4);
    q.xs[c] = Eigen::Vector3d(std::log(0.01 * (c + 1)), std::log(0.006 * (c + 1)), 0.3 - 0.4 * c);
    start[c] = {q.xs[c](0) + 0.5, q.xs[c](1) - 0.7, q.xs[c](2) + 0.4};
  }
  auto st = states(start, 0);
  fit::FullTransportOptions ft;
  fit::full::run_lm(std::ref(q), st, {true, true, true}, 100, 1e-10, "test", ft);
  for (int c = 0; c < 3; ++c) {
    EXPECT_LT((vec(st[c].x) - q.xs[c]).norm(), 1e-7) << c;
    EXPECT_NE(st[c].stopped, "iteration limit") << c;
    EXPECT_NEAR(st[c].at.cost, q.floor, 1e-12) << c;
  }
  EXPECT_LT(q.evaluations, 60);
}

// A minimum beyond the albedo bound (beta > sigma, lam = 0) from a start below it: the solve ends
// on the bound (log beta = log sigma exactly) at the bound's own minimum, x = T e with
// e = (T^T A T)^-1 T^T A x* - not the free minimum projected onto the bound. And with the bound
// past 1 (lam = log 1.1: log beta = log sigma + lam), the same on that plane.
TEST(InnerSolve, EndsAtTheBoundsOwnMinimumWhereTheFreeOneIsBeyondIt) {
  for (double lam : {0.0, std::log(1.1)}) {
    SCOPED_TRACE(lam);
    std::mt19937 rng(11);
    Quadratic q;
    std::array<Params, 3> start;
    for (int c = 0; c < 3; ++c) {
      q.A[c] = spd(rng, 300);
      const double ls = std::log(0.004 * (c + 1));
      q.xs[c] = Eigen::Vector3d(ls, ls + lam + 0.2 + 0.1 * c, 0.5 - 0.5 * c);  // albedo 1.22 .. 1.49 x the bound
      start[c] = {ls + 0.3, ls - 1.0, q.xs[c](2) - 0.3};                         // albedo 0.27
    }
    auto st = states(start, lam);
    fit::FullTransportOptions ft;
    fit::full::run_lm(std::ref(q), st, {true, true, true}, 100, 1e-10, "test", ft);
    const Eigen::Matrix<double, 3, 2> T = fit::full::albedo_bound_map();
    const Eigen::Vector3d c0(0, lam, 0);
    for (int c = 0; c < 3; ++c) {
      const Eigen::Vector2d e = (T.transpose() * q.A[c] * T).ldlt().solve(T.transpose() * q.A[c] * (q.xs[c] - c0));
      const Eigen::Vector3d on = T * e + c0;
      EXPECT_TRUE(fit::full::at_albedo_bound(st[c].x, lam)) << c;
      EXPECT_NEAR(st[c].x.lb - st[c].x.ls, lam, 1e-12) << c;
      EXPECT_LT((vec(st[c].x) - on).norm(), 1e-6) << c << ": ended at " << vec(st[c].x).transpose() << ", the bound's minimum "
                                                   << on.transpose();
      // Not the free minimum's projection (sigma and g held, beta lowered onto the bound).
      const Eigen::Vector3d projected(q.xs[c](0), q.xs[c](0) + lam, q.xs[c](2));
      EXPECT_GT((on - projected).norm(), 1e-3) << c << ": the case does not tell the two apart";
    }
  }
}

// The reported covariance as docs/FULL_TRANSPORT.md documents it (a guard of the formula, not an
// independent oracle of it): off the bound the free one, H^-1 cross_cost / dof and H^-1 mc H^-1;
// at the bound, in every direction, the bound's plus 0.34 of the free one's excess over it - 0.34
// the variance of a normal censored at its mean, 1/2 - 1/(2 pi), which is checked against
// simulated censored normals.
TEST(InnerSolve, TheErrorAtTheBoundIsTheBoundsPlusTheCensoredShareOfTheRest) {
  std::mt19937 rng(5);
  LmState s;
  s.at.H = spd(rng, 50);
  const Eigen::Matrix3d B = spd(rng, 5);
  s.at.mc = 1e-3 * B;
  s.at.cross_cost = 2.0;
  const size_t pixels = 203;  // dof 200: data variance 0.01
  s.x = {std::log(0.01), std::log(0.01), 0.2};
  s.lam = 0;
  const auto at = fit::full::estimate_covariance(s, pixels);
  s.x.lb = std::log(0.009);
  const auto off = fit::full::estimate_covariance(s, pixels);
  const Eigen::Matrix3d Hi = s.at.H.inverse();
  EXPECT_LT((off.data - 0.01 * Hi).norm(), 1e-12 * Hi.norm());
  EXPECT_LT((off.mc - Hi * s.at.mc * Hi).norm(), 1e-12 * (Hi * s.at.mc * Hi).norm());
  const Eigen::Matrix<double, 3, 2> T = fit::full::albedo_bound_map();
  const Eigen::Matrix3d P = T * (T.transpose() * s.at.H * T).inverse() * T.transpose();
  const double share = 0.5 - 0.5 / std::acos(-1.0);
  std::normal_distribution<double> n;
  {  // the share against a simulated normal censored at its mean: var max(z, 0)
    double m = 0, m2 = 0;
    constexpr int kDraws = 400000;
    for (int k = 0; k < kDraws; ++k) {
      const double y = std::max(n(rng), 0.0);
      m += y / kDraws, m2 += y * y / kDraws;
    }
    EXPECT_NEAR(m2 - m * m, share, 3 * 0.0012) << "its standard error ~1.2e-3 at 4e5 draws";
  }
  for (int k = 0; k < 200; ++k) {
    const Eigen::Vector3d v(n(rng), n(rng), n(rng));
    const double bound = v.dot(P * v), free = v.dot(Hi * v), reported = v.dot(at.data * v) / 0.01;
    EXPECT_NEAR(reported, bound + share * (free - bound), 1e-10 * free) << k;
    const double bound_mc = v.dot(P * s.at.mc * P * v), free_mc = v.dot(Hi * s.at.mc * Hi * v);
    EXPECT_NEAR(v.dot(at.mc * v), bound_mc + share * (free_mc - bound_mc), 1e-10 * free_mc) << k;
  }
}

}  // namespace
}  // namespace dilute
