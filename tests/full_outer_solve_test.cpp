// The full-transport fit's comparison of two ends on its own (OuterSolve::decide and final_eval,
// fit/full_outer_solve.h; OuterSolve::solve, the fixed-point iteration, runs in the fit's tests,
// full_transport_test): on a photograph of the full model the truth against a point far from it,
// decided at 4x the photons where the outcome is plain, its evaluations kept for the next
// comparison of the same points; and finite at the fit's bounds in float32, where the fit's own
// tests run it only in float64 and at g -0.95.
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

// The truth against a point apart from it in every channel (sigma 1.5x, g +0.2 in atanh),
// compared whatever the two orders say (`force`): the truth wins in every channel, plainly (at
// 4x, "decided there"), and no channel is warned as decided by the model's noise. Asked again,
// the same points at the same photons: the same outcome from the kept evaluations, no Monte Carlo
// run (the photon count unchanged).
TEST(OuterSolve, TheTruthWinsAComparisonWithAPointFarFromIt) {
  Comparison k(Precision::FP64, 1 << 13);
  std::array<Params, 3> truth, far;
  for (int c = 0; c < 3; ++c) {
    truth[c] = params(kTruth.extinction[c], kTruth.scattering[c], kTruth.g[c]);
    far[c] = {truth[c].ls + std::log(1.5), truth[c].lb + std::log(1.5), truth[c].t + 0.2};
  }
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

}  // namespace
}  // namespace dilute
