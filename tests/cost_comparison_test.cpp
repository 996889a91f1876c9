// fit/cost_comparison.h: the full-transport fit's comparisons of two points asked at fewer photons
// first. Oracles: the noise bias against the sample variance of the pixels' interpolated model
// (an identity), and the predicted difference at more photons against that run itself, simulated
// with nested photons (the higher count's first share is the lower count's: what the Monte
// Carlo's (seed, photon id) draws give) and common random numbers between the two points.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "cost_comparison.h"

namespace {

using dilute::fit::cost_noise_of_batches;
using dilute::fit::CostNoise;
using dilute::fit::predicted_cost_difference;

// Pixels between neighbouring bins, each with its weight and its share a of bin k (1 - a of k + 1).
struct Pixel {
  int k;
  double a, w;
};

TEST(CostComparison, TheNoiseBiasIsTheSampleVarianceOfThePixelsModel) {
  const int bins = 6, batches = 9;
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<Pixel> pixels;
  for (int i = 0; i < 40; ++i) pixels.push_back({int(u(rng) * (bins - 1)), u(rng), 0.5 + u(rng)});
  std::vector<std::vector<double>> m(batches, std::vector<double>(bins));
  for (auto& bm : m)
    for (double& v : bm) v = 1 + u(rng);
  std::vector<double> gr(bins, 0.0), qd(bins, 0.0), qo(bins, 0.0);
  for (const Pixel& p : pixels) {
    qd[p.k] += p.w * p.a * p.a, qd[p.k + 1] += p.w * (1 - p.a) * (1 - p.a), qo[p.k] += 2 * p.w * p.a * (1 - p.a);
    gr[p.k] += p.w * p.a, gr[p.k + 1] += p.w * (1 - p.a);  // the cost sum w M's slope (any gr will do)
  }
  // Directly: sum over pixels of w times the variance of the batches' mean of the pixel's M.
  double want = 0;
  std::vector<double> mean_shift(batches, 0.0);
  for (const Pixel& p : pixels) {
    std::vector<double> M(batches);
    double mean = 0;
    for (int k = 0; k < batches; ++k) M[k] = p.a * m[k][p.k] + (1 - p.a) * m[k][p.k + 1], mean += M[k] / batches;
    double var = 0;
    for (int k = 0; k < batches; ++k) var += (M[k] - mean) * (M[k] - mean) / (batches - 1);
    want += p.w * var / batches;
    for (int k = 0; k < batches; ++k) mean_shift[k] += p.w * (M[k] - mean);
  }
  const CostNoise got = cost_noise_of_batches(gr, qd, qo, m);
  EXPECT_NEAR(got.bias, want, 1e-12 * want);
  ASSERT_EQ(got.shifts.size(), size_t(batches));
  for (int k = 0; k < batches; ++k) EXPECT_NEAR(got.shifts[k], mean_shift[k], 1e-12 * std::abs(want) + 1e-12);
  // A batch without photons is left out (its shift NaN, the rest as for the eight alone); with
  // fewer than two nothing is said.
  auto eight = m;
  eight.erase(eight.begin() + 4);
  const CostNoise of_eight = cost_noise_of_batches(gr, qd, qo, eight);
  m[4].clear();
  const CostNoise left_out = cost_noise_of_batches(gr, qd, qo, m);
  ASSERT_EQ(left_out.shifts.size(), size_t(batches));
  EXPECT_TRUE(std::isnan(left_out.shifts[4]));
  for (int k = 0; k < batches - 1; ++k) EXPECT_EQ(left_out.shifts[k + (k >= 4)], of_eight.shifts[k]) << k;
  EXPECT_EQ(left_out.bias, of_eight.bias);
  EXPECT_NE(of_eight.bias, got.bias);
  const CostNoise one = cost_noise_of_batches(gr, qd, qo, {m[0], {}});
  EXPECT_TRUE(one.shifts.empty());
  EXPECT_EQ(one.bias, 0.0);
  // The prediction pairs a batch with its own: a batch one point lacks is left out of both.
  CostNoise x = got, y = got;
  for (double& v : y.shifts) v *= 1.5;
  y.shifts[2] = std::nan("");
  x.shifts[6] = std::nan("");
  std::vector<double> diff;
  for (int k = 0; k < batches; ++k)
    if (k != 2 && k != 6) diff.push_back(0.5 * got.shifts[k]);
  double mean = 0, var = 0;
  for (double v : diff) mean += v / diff.size();
  for (double v : diff) var += (v - mean) * (v - mean) / ((diff.size() - 1.0) * diff.size());
  const auto [d, se] = predicted_cost_difference(1.0, x, 2.0, y, 0.25);
  EXPECT_DOUBLE_EQ(d, 1.0);  // the same bias in both: nothing to take off
  EXPECT_NEAR(se, std::sqrt(0.75 * var), 1e-12 * se);
}

// Two points x, y whose Monte Carlos share their random numbers (correlation rho per batch), y's
// noisier (its noise bias larger, so the prediction must take the bias's shrinkage off), the
// noise correlated across bins (a photon's path reaches many). The lower run: 16 batches; the
// higher: the lower's photons and (1 - f) / f times as many new ones. Over many draws the
// prediction's miss must be centred and its spread what the standard error says.
TEST(CostComparison, PredictsTheDifferenceAtMorePhotonsWithinItsStandardError) {
  const int bins = 48, batches = 16, draws = 4000;
  const double sigma = 0.01, tau = 5 * sigma, rho = 0.8, y_noise = std::sqrt(2.0);
  std::mt19937_64 rng(11);
  std::normal_distribution<double> n01;
  std::vector<double> mx(bins), my(bins), data(bins), shape(bins);
  for (int b = 0; b < bins; ++b) {
    mx[b] = 1.0 / (1 + 0.05 * b);
    my[b] = mx[b] * (1 + 0.004 * std::cos(0.3 * b));  // fits a little differently from x
    data[b] = mx[b] + tau * n01(rng);                 // the photograph, fixed: the fit conditions on it
    shape[b] = std::exp(-0.04 * b);
  }
  // One batch's deviation for both points: per-bin noise plus a part common to all bins.
  const auto batch_noise = [&](double scale, std::vector<double>& ex, std::vector<double>& ey) {
    const double ux = n01(rng), uy = rho * ux + std::sqrt(1 - rho * rho) * n01(rng);
    for (int b = 0; b < bins; ++b) {
      const double vx = n01(rng), vy = rho * vx + std::sqrt(1 - rho * rho) * n01(rng);
      ex[b] = scale * (0.6 * ux * shape[b] + 0.8 * vx);
      ey[b] = y_noise * scale * (0.6 * uy * shape[b] + 0.8 * vy);
    }
  };
  const auto cost = [&](const std::vector<double>& M) {
    double c = 0;
    for (int b = 0; b < bins; ++b) c += (data[b] - M[b]) * (data[b] - M[b]);
    return c;
  };
  for (const double f : {0.25, 0.5}) {
    double sum_miss = 0, sum_miss2 = 0, sum_se2 = 0, sum_bias_step = 0;
    for (int t = 0; t < draws; ++t) {
      // The lower run's batches (each batch mean's per-bin sd sigma * sqrt(batches), its run's mean's
      // sigma, at bin 0; less further out, where the part common to all bins fades).
      std::vector<std::vector<double>> bx(batches, std::vector<double>(bins)), by = bx;
      std::vector<double> ex(bins), ey(bins), Mx(bins, 0.0), My(bins, 0.0);
      for (int k = 0; k < batches; ++k) {
        batch_noise(sigma * std::sqrt(double(batches)), ex, ey);
        for (int b = 0; b < bins; ++b) bx[k][b] = mx[b] + ex[b], by[k][b] = my[b] + ey[b];
        for (int b = 0; b < bins; ++b) Mx[b] += bx[k][b] / batches, My[b] += by[k][b] / batches;
      }
      // The cost's slope and quadratic form at the lower run's mean (what the fit evaluates).
      std::vector<double> grx(bins), gry(bins), qd(bins, 1.0), qo(bins, 0.0);
      for (int b = 0; b < bins; ++b) grx[b] = -2 * (data[b] - Mx[b]), gry[b] = -2 * (data[b] - My[b]);
      const CostNoise nx = cost_noise_of_batches(grx, qd, qo, bx), ny = cost_noise_of_batches(gry, qd, qo, by);
      const auto [d, se] = predicted_cost_difference(cost(Mx), nx, cost(My), ny, f);
      // The higher run: the lower's photons (share f) and the rest's, whose mean has variance
      // sigma^2 f / (1 - f).
      batch_noise(sigma * std::sqrt(f / (1 - f)), ex, ey);
      std::vector<double> Hx(bins), Hy(bins);
      for (int b = 0; b < bins; ++b)
        Hx[b] = f * Mx[b] + (1 - f) * (mx[b] + ex[b]), Hy[b] = f * My[b] + (1 - f) * (my[b] + ey[b]);
      const double miss = cost(Hy) - cost(Hx) - d;
      ASSERT_GT(se, 0);
      sum_miss += miss, sum_miss2 += miss * miss, sum_se2 += se * se;
      sum_bias_step += (1 - f) * (ny.bias - nx.bias);
    }
    const double mean = sum_miss / draws, var = sum_miss2 / draws - mean * mean, se_rms = std::sqrt(sum_se2 / draws);
    std::printf("f %.2f: miss mean %.3g (%.3f se), spread / se %.3f; the bias's shrinkage %.3f se\n", f, mean, mean / se_rms,
                std::sqrt(var) / se_rms, sum_bias_step / draws / se_rms);
    // The shrinkage taken off matters here (leaving it would centre the miss ~0.7 se off) ...
    EXPECT_GT(sum_bias_step / draws / se_rms, 0.3) << f;
    // ... and with it the miss is centred and spread as said, within 3 of their own sd over
    // 4000 draws (the mean's 0.016 se; the spread ratio's ~1.15 %, of it 0.3 % the se's own
    // noise). Second-order terms (the cost's quadratic part, the slope's own noise) are not in
    // the se; measured here they are within that (0.990). The test does not resolve the
    // variance's n(n - 1) from n^2 (3 %).
    EXPECT_LT(std::abs(mean / se_rms), 0.05) << f;
    EXPECT_GT(std::sqrt(var) / se_rms, 0.965) << f;
    EXPECT_LT(std::sqrt(var) / se_rms, 1.035) << f;
  }
}

}  // namespace
