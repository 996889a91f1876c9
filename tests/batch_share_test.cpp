// top_batch_share (fit/batch_share.h): the full-transport fit's check that its Monte Carlo
// batches' error is not hiding a heavy tail. Oracles: a closed form (one batch out of line), the
// distribution for normal batch means (what the warning's threshold 0.6 is set against), and
// batch means of the Henyey-Greenstein phase factor toward a fixed direction - the camera tally's
// factor at a collision - which near g = 1 is heavy-tailed (relative variance ~ (1 + g^2) /
// (1 - g^2)^3 per collision).
#include <gtest/gtest.h>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "batch_share.h"

namespace {

using dilute::fit::kTopBatchShare;
using dilute::fit::top_batch_share;

// A Gauss-Newton matrix with strongly correlated parameters (as sigma and beta are).
Eigen::Matrix3d correlated_h() {
  Eigen::Matrix3d L;
  L << 2, 0, 0, 1.8, 0.5, 0, -0.4, 0.3, 0.9;
  return L * L.transpose();
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

TEST(TopBatchShare, OneBatchOutOfLineGivesItsShareExactly) {
  const Eigen::Matrix3d H = correlated_h();
  // Shifts whose estimate shifts H^-1 x are v_b e_0 with v = (15, -1 x 15): centred already, so
  // the share is 15^2 / (15^2 + 15) = 0.9375; the other two parameters do not move.
  std::vector<Eigen::Vector3d> x;
  for (int b = 0; b < 16; ++b) x.push_back(H * Eigen::Vector3d((b == 0 ? 15.0 : -1.0), 0, 0));
  EXPECT_NEAR(top_batch_share(H, x), 0.9375, 1e-12);
  // Equal batches about their mean (+-1): 1/16, whatever H.
  x.clear();
  for (int b = 0; b < 16; ++b) x.push_back(H * Eigen::Vector3d(0, b % 2 ? 1.0 : -1.0, 0));
  EXPECT_NEAR(top_batch_share(H, x), 1.0 / 16, 1e-12);
}

TEST(TopBatchShare, FewerThanFourBatchesSayNothing) {
  const std::vector<Eigen::Vector3d> x = {{1, 0, 0}, {-1, 0, 0}, {5, 0, 0}};
  EXPECT_EQ(top_batch_share(Eigen::Matrix3d::Identity(), x), 0);
  EXPECT_EQ(top_batch_share(Eigen::Matrix3d::Identity(), {}), 0);
}

// 16 normal batch means (the fit's batches): the share's median is 0.27 for one parameter (or
// three moving together) and 0.34 for three independent ones; above the warning's 0.6 0.3 % and
// 0.9 % of the time (10^5 trials each, measured) - the warning is rarely a false alarm on a
// well-behaved Monte Carlo. Here the correlated case in between (0.33, 0.65 %).
TEST(TopBatchShare, NormalBatchesStayBelowTheWarning) {
  const Eigen::Matrix3d H = correlated_h();
  const Eigen::Matrix3d C = H.llt().matrixL();  // batch shifts with covariance ~ H (estimate covariance ~ H^-1)
  std::mt19937_64 rng(12);
  std::normal_distribution<double> z;
  std::vector<double> s;
  int above = 0;
  for (int t = 0; t < 4000; ++t) {
    std::vector<Eigen::Vector3d> x;
    for (int b = 0; b < 16; ++b) x.push_back(C * Eigen::Vector3d(z(rng), z(rng), z(rng)));
    s.push_back(top_batch_share(H, x));
    above += s.back() > kTopBatchShare;
  }
  std::printf("normal batch means: median share %.3f, %.2f %% above %.2f\n", median(s), 100.0 * above / s.size(), kTopBatchShare);
  EXPECT_GT(median(s), 0.25);
  EXPECT_LT(median(s), 0.36);
  EXPECT_LT(above, 60) << "more than 1.5 % of well-behaved runs would be warned";
}

// Batch means of the HG phase factor p(mu) = (1 - g^2) / (1 + g^2 - 2 g mu)^1.5 at cosines mu
// uniform on [-1, 1] (mean 1): at g 0.5 the batches are normal enough; at g 0.98 a rare mu near
// 1 (p up to (1 + g) / (1 - g)^2 ~ 5000) decides a batch, and the check must say so.
TEST(TopBatchShare, HeavyTailedBatchesCrossTheWarning) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-1, 1);
  const auto share_at = [&](double g, int draws) {
    std::vector<double> s;
    for (int t = 0; t < 400; ++t) {
      std::vector<Eigen::Vector3d> x;
      for (int b = 0; b < 16; ++b) {
        double sum = 0;
        for (int k = 0; k < draws; ++k) sum += (1 - g * g) / std::pow(1 + g * g - 2 * g * u(rng), 1.5);
        x.push_back(Eigen::Vector3d(sum / draws, 0, 0));
      }
      s.push_back(top_batch_share(Eigen::Matrix3d::Identity(), x));
    }
    return median(s);
  };
  const double mild = share_at(0.5, 64), heavy = share_at(0.98, 64);
  std::printf("HG phase factor batch means (64 draws each): median share %.3f at g 0.5, %.3f at g 0.98\n", mild, heavy);
  EXPECT_LT(mild, 0.35);
  EXPECT_GT(heavy, kTopBatchShare);
}

}  // namespace
