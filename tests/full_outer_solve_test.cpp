// The full-transport fit's outer solve on its own (fit/full_outer_solve.h), on a photograph of
// the full model. The comparison of two ends (decide, final_eval): the truth against a point far
// from it, decided at 4x the photons where the outcome is plain, its evaluations kept for the next
// comparison of the same points; and finite at the fit's bounds in float32, where the fit's own
// tests run it only in float64 and at g -0.95. The fixed-point iteration (solve): its end against
// its map's fixed point found without it, and the second start's early stop at a later outer
// iteration (its whole use runs in the fit's tests, full_transport_test).
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "full_fit_support.h"
#include "full_outer_solve.h"
#include "test_support.h"

namespace dilute {
namespace {

using fit::full::FullModel;
using fit::full::LmState;
using fit::full::OuterSolve;
using fit::full::Params;
using testing::context;
using testing::kAll;
using testing::kTruth;
using testing::params;


// The photograph, its model and outer solve at `photons`, the progress lines kept in `said`.
struct Comparison {
  Comparison(Precision precision, uint64_t photons)
      : u(testing::photograph(kTruth)), ft(with(u.ft, photons, said)),
        fm(context(), u.scene, precision, u.image, u.mask, Weighting::Poisson, ft), outer(fm, ft) {}
  static fit::FullTransportOptions with(fit::FullTransportOptions ft, uint64_t photons, std::vector<std::string>& said) {
    ft.photons = photons;
    ft.progress = [&said](const std::string& l) { said.push_back(l); };
    return ft;
  }
  std::vector<std::string> said;  // before ft, whose progress writes to it
  testing::Photograph u;
  fit::FullTransportOptions ft;
  FullModel fm;
  OuterSolve outer;
};

std::array<LmState, 3> states(const std::array<Params, 3>& x) {
  std::array<LmState, 3> st;
  for (int c = 0; c < 3; ++c) st[c].x = x[c];
  return st;
}

// kTruth moved by (log sigma, log beta, atanh g) in every channel.
std::array<Params, 3> off_truth(double ls, double lb, double t) {
  std::array<Params, 3> x;
  for (int c = 0; c < 3; ++c) {
    x[c] = params(kTruth.extinction[c], kTruth.scattering[c], kTruth.g[c]);
    x[c].ls += ls, x[c].lb += lb, x[c].t += t;
  }
  return x;
}

// The truth against a point apart from it in every channel (sigma 1.5x, g +0.2 in atanh),
// compared whatever the two orders say (`force`): the truth wins in every channel, plainly (at
// 4x, "decided there"), and no channel is warned as decided by the model's noise. Asked again,
// the same points at the same photons: the same outcome from the kept evaluations, no Monte Carlo
// run (the photon count unchanged).
TEST(OuterSolve, TheTruthWinsAComparisonWithAPointFarFromIt) {
  Comparison k(Precision::FP64, 1 << 13);
  const std::array<Params, 3> truth = off_truth(0, 0, 0), far = off_truth(std::log(1.5), std::log(1.5), 0.2);
  auto x = states(truth), y = states(far);
  k.outer.final_eval(x, kAll, k.ft.photons);
  k.outer.final_eval(y, kAll, k.ft.photons);
  const auto y_wins = k.outer.decide(x, y, kAll, kAll);
  int decided_at_4x = 0;
  for (const auto& l : k.said) {
    std::printf("%s\n", l.c_str());
    decided_at_4x += l.find("decided there") != std::string::npos;
  }
  for (int c = 0; c < 3; ++c) {
    EXPECT_FALSE(y_wins[c]) << c;
    EXPECT_TRUE(k.outer.noise_decides[c].empty()) << k.outer.noise_decides[c];
  }
  EXPECT_EQ(decided_at_4x, 3);
  const uint64_t photons = k.fm.photons_used();
  EXPECT_EQ(k.outer.decide(x, y, kAll, kAll), y_wins);
  EXPECT_EQ(k.fm.photons_used(), photons) << "the same comparison ran its Monte Carlo again";
}

// Two points at the fit's bounds per channel (R sigma 0.2 mm^-1, g -0.99; G sigma 1e-5, g +0.99;
// B albedo 1e-6), float32 renders: their evaluation and comparison at 4x-16x the photons say only
// finite numbers (every rms in the comparisons' lines), and the verdict is the lower cost at the
// photons its line names (4x where decided there, else 16x; a guard of decide's last rule).
TEST(OuterSolve, ComparesPointsAtTheFitsBoundsInFloat32) {
  Comparison k(Precision::FP32, 1 << 12);
  std::array<Params, 3> p = {params(0.2, 0.1998, -0.99), params(1e-5, 1e-5, 0.99), params(0.01, 1e-8, 0.0)};
  for (auto& q : p) q = fit::full::clamp(q);
  std::array<Params, 3> r = p;
  r[0].ls -= 0.15, r[0].lb -= 0.15, r[1].t -= 0.2, r[2].ls += 0.15;  // other points within the bounds
  for (auto& q : r) q = fit::full::clamp(q);
  auto x = states(p), y = states(r);
  k.outer.final_eval(x, kAll, k.ft.photons);
  k.outer.final_eval(y, kAll, k.ft.photons);
  for (int c = 0; c < 3; ++c)
    for (const LmState* s : {&x[c], &y[c]})
      EXPECT_TRUE(std::isfinite(s->at.mean_cost) && std::isfinite(s->at.cross_cost) && s->at.H.allFinite()) << c;
  const auto y_wins = k.outer.decide(x, y, kAll, kAll);
  int compared = 0;
  for (const auto& l : k.said) {
    std::printf("%s\n", l.c_str());
    if (l.find("two ends apart") == std::string::npos) continue;
    ++compared;
    EXPECT_EQ(l.find("nan"), std::string::npos) << l;
    EXPECT_EQ(l.find("inf"), std::string::npos) << l;
  }
  EXPECT_EQ(compared, 3);
  // The winner by the comparison's own photons: the same points' evaluations at the photons the
  // lines name, asked of the model directly.
  for (int c = 0; c < 3; ++c) {
    const std::string tag = std::string("channel ") + "RGB"[c] + ":";
    for (const auto& l : k.said)
      if (l.find(tag) != std::string::npos && l.find("two ends apart") != std::string::npos) {
        const bool at_16x = l.find("decided there") == std::string::npos;
        const uint64_t n = (at_16x ? 16 : 4) * k.ft.photons;
        std::array<bool, 3> one{};
        one[c] = true;
        std::array<Params, 3> px = p, py = r;
        k.fm.linearize_value(px, one, n);
        const double cx = k.fm.inner_eval(px, one, false, false)[c].mean_cost;
        k.fm.linearize_value(py, one, n);
        const double cy = k.fm.inner_eval(py, one, false, false)[c].mean_cost;
        EXPECT_EQ(y_wins[c], cy < cx) << c;
      }
  }
}

// The fixed-point iteration's end (OuterSolve::solve) against its map's fixed point found
// without it: from the end, the plain map (the Monte Carlo linearised at the iterate in the end's
// reference, the inner problem solved) iterated until it stops moving - no Anderson step, no step
// bound, no reference move. From a start 0.25 off in log sigma and log beta and 0.2 in atanh g
// (travelling through three coarse outer iterations and up to five reference moves) every channel
// reports its outer step below tolerance and lies within a hundredth of its reported standard
// error of that fixed point (measured: 4e-4 at most): the stop leaves nothing that matters beside
// the estimate's own error. This map contracts fast (its steps shrink ~10x per iteration near the
// end), so the Anderson steps are not what it checks (with their sign flipped it passes, checked;
// the step itself is checked on an affine map below); with the stop's 2e-4 made 2e-2 it fails
// (0.011 sd). Sea water's slow valley (~0.9 per
// iteration, 64^2) is not reproduced by a 2^16-photon photograph at 32^2 (rms 5-11 %).
TEST(OuterSolve, EndsAtTheFixedPointOfItsMap) {
  Comparison k(Precision::FP64, 1 << 16);
  const std::array<Params, 3> start = off_truth(0.25, 0.25, 0.2);
  auto st = states(start);
  k.outer.solve(st, kAll, "solve", k.ft.photons, 3, false);
  auto fixed = st;
  double last = HUGE_VAL;
  for (int it = 0; it < 100 && last > 1e-9; ++it) {
    std::array<Params, 3> x, ref;
    for (int c = 0; c < 3; ++c) x[c] = fixed[c].x, ref[c] = fixed[c].ref;
    k.fm.linearize(x, ref, kAll, k.ft.photons);
    fit::full::run_lm(k.outer.inner(), fixed, kAll, k.ft.max_iterations, 1e-8, "plain map", k.ft);
    last = 0;
    for (int c = 0; c < 3; ++c)
      last = std::max({last, std::abs(fixed[c].x.ls - x[c].ls), std::abs(fixed[c].x.lb - x[c].lb), std::abs(fixed[c].x.t - x[c].t)});
  }
  ASSERT_LE(last, 1e-9) << "the plain map did not settle";
  k.outer.final_eval(st, kAll, k.ft.photons);
  for (int c = 0; c < 3; ++c) {
    EXPECT_EQ(st[c].stopped, "outer step below tolerance") << c;
    EXPECT_GE(st[c].references, 1) << c;
    const auto cov = fit::full::estimate_covariance(st[c], k.fm.pixels());
    const Eigen::Matrix3d v = cov.data + cov.mc;
    const double d[3] = {st[c].x.ls - fixed[c].x.ls, st[c].x.lb - fixed[c].x.lb, st[c].x.t - fixed[c].x.t};
    for (int i = 0; i < 3; ++i) {
      std::printf("channel %d, coordinate %d: the end %.3g from the fixed point, %.3g of its sd %.3g\n", c, i, d[i],
                  std::abs(d[i]) / std::sqrt(v(i, i)), std::sqrt(v(i, i)));
      EXPECT_LE(std::abs(d[i]), 0.01 * std::sqrt(v(i, i))) << c << " " << i;
    }
  }
}

// The second start's early stop (solve's abandon_above) at a later outer iteration: R starts a
// tenth of its sigma, so its first full-photon outer iterations travel (their steps at the step
// bound) and must not stop; G and B start near the truth. With a bar no rms meets, G and B stop
// at the first full-photon outer iteration and R at the first one off its step bound, after
// every line it printed before showed a step at the bound; without a bar none stops.
TEST(OuterSolve, AStartStopsEarlyOnlyOnceItNoLongerTravels) {
  Comparison k(Precision::FP64, 1 << 14);
  std::array<Params, 3> start = off_truth(0.05, 0.05, -0.05);
  start[0].ls -= std::log(10.0), start[0].lb -= std::log(10.0);
  constexpr int kCoarse = 3;
  const std::array<double, 3> bar{1e-6, 1e-6, 1e-6};
  auto st = states(start);
  k.outer.solve(st, kAll, "second", k.ft.photons, kCoarse, false, &bar);
  std::array<int, 3> stopped_at{}, travelled{};
  for (const auto& l : k.said) {
    int outer = 0;
    char ch = 0;
    double s0, b0, g0, s1, b1, g1;
    if (std::sscanf(l.c_str(), "full transport, second, outer %d, channel %c: from sigma %lf beta %lf g %lf to sigma %lf beta %lf g %lf",
                    &outer, &ch, &s0, &b0, &g0, &s1, &b1, &g1) == 8) {
      const int c = int(std::string("RGB").find(ch));
      if (outer <= kCoarse) continue;
      EXPECT_EQ(stopped_at[c], 0) << "a line after the stop: " << l;
      // Printed to 5 digits: a step at its bound reads within 1e-3 of it.
      const bool at_bound = std::abs(std::log(s1 / s0)) > fit::full::kStepLs - 1e-3 ||
                            std::abs(std::log(b1 / b0)) > fit::full::kStepLb - 1e-3 ||
                            std::abs(std::atanh(g1) - std::atanh(g0)) > fit::full::kStepT - 1e-3;
      EXPECT_TRUE(at_bound) << "a full-photon outer iteration off its step bound went on: " << l;
      ++travelled[c];
    }
    const size_t a = l.find(": abandoned at ");
    if (a != std::string::npos) {
      const int c = int(std::string("RGB").find(l[a - 1]));
      ASSERT_EQ(std::sscanf(l.c_str() + l.find("(outer "), "(outer %d)", &stopped_at[c]), 1) << l;
    }
  }
  for (int c = 0; c < 3; ++c) {
    std::printf("channel %d: stopped at outer %d after %d travelling full-photon outer iterations\n", c, stopped_at[c], travelled[c]);
    EXPECT_TRUE(st[c].abandoned) << c;
    EXPECT_EQ(stopped_at[c], kCoarse + 1 + travelled[c]) << c;
  }
  EXPECT_EQ(travelled[1], 0);
  EXPECT_EQ(travelled[2], 0);
  EXPECT_GE(travelled[0], 2) << "R did not travel: the test's start is too near";

  Comparison free(Precision::FP64, 1 << 14);
  const std::array<double, 3> none{HUGE_VAL, HUGE_VAL, HUGE_VAL};
  auto sf = states(start);
  free.outer.solve(sf, kAll, "second", free.ft.photons, kCoarse, false, &none);
  for (int c = 0; c < 3; ++c) EXPECT_FALSE(sf[c].abandoned) << c;
}

// The Anderson step (anderson_step, solve's acceleration) against an affine map's fixed point in
// closed form: F(x) = A x + b, A's eigenvalues 0.9 (a slow valley, as sea water's sigma-beta one),
// 0.5 and -0.3 in a rotated basis. Iterated as solve iterates (a plain step first, then Anderson's
// over the secants so far), the fourth iterate is the fixed point to rounding (three independent
// differences span the space), where the plain iteration is still about half its start's
// distance off. (Two equal iterates, a zero secant, give no finite step; solve checks for that
// and keeps the plain one.)
TEST(OuterSolve, TheAndersonStepFindsAnAffineMapsFixedPoint) {
  const Eigen::Matrix3d Q = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, -1).normalized()).toRotationMatrix();
  const Eigen::Matrix3d A = Q * Eigen::Vector3d(0.9, 0.5, -0.3).asDiagonal() * Q.transpose();
  const Eigen::Vector3d b(0.3, -0.2, 0.1), start(1, 1, 1);
  const Eigen::Matrix3d I_minus_A = Eigen::Matrix3d::Identity() - A;
  const Eigen::Vector3d fixed = I_minus_A.partialPivLu().solve(b);
  const auto F = [&](const Eigen::Vector3d& x) -> Eigen::Vector3d { return A * x + b; };
  std::vector<Eigen::Vector3d> xs, fs;
  Eigen::Vector3d x = start, plain = start;
  for (int k = 0; k < 4; ++k) {
    xs.push_back(x), fs.push_back(F(x) - x);
    x = xs.size() < 2 ? Eigen::Vector3d(xs.back() + fs.back()) : fit::full::anderson_step(xs, fs);
    plain = F(plain);
  }
  std::printf("after 4 iterations: Anderson %.3g, plain %.3g from the fixed point (the start %.3g)\n", (x - fixed).norm(),
              (plain - fixed).norm(), (start - fixed).norm());
  EXPECT_LT((x - fixed).norm(), 1e-12 * (start - fixed).norm());
}

}  // namespace
}  // namespace dilute
