#include "cost_comparison.h"

#include <cmath>

namespace dilute::fit {

CostNoise cost_noise_of_batches(const std::vector<double>& gr, const std::vector<double>& qd, const std::vector<double>& qo,
                                const std::vector<std::vector<double>>& batches) {
  CostNoise out;
  const size_t bins = gr.size();
  if (bins == 0) return out;
  std::vector<double> mean(bins, 0.0);
  int n = 0;
  for (const auto& bm : batches)
    if (bm.size() == bins) {
      for (size_t b = 0; b < bins; ++b) mean[b] += bm[b];
      ++n;
    }
  if (n < 2) return out;
  for (double& v : mean) v /= n;
  double q = 0;
  out.shifts.assign(batches.size(), std::nan(""));
  for (size_t k = 0; k < batches.size(); ++k) {
    const auto& bm = batches[k];
    if (bm.size() != bins) continue;
    double s = 0;
    for (size_t b = 0; b < bins; ++b) {
      const double d = bm[b] - mean[b];
      s += gr[b] * d;
      q += qd[b] * d * d + (b + 1 < bins ? qo[b] * d * (bm[b + 1] - mean[b + 1]) : 0.0);
    }
    out.shifts[k] = s;
  }
  out.bias = q / (double(n) * (n - 1));
  return out;
}

std::pair<double, double> predicted_cost_difference(double x_cost, const CostNoise& x, double y_cost, const CostNoise& y, double f) {
  const double d = y_cost - x_cost - (1 - f) * (y.bias - x.bias);
  if (y.shifts.size() != x.shifts.size()) return {d, 0.0};
  // The batches both points have (a batch is paired with its own: common random numbers).
  std::vector<double> diff;
  for (size_t k = 0; k < x.shifts.size(); ++k)
    if (std::isfinite(x.shifts[k]) && std::isfinite(y.shifts[k])) diff.push_back(y.shifts[k] - x.shifts[k]);
  const size_t n = diff.size();
  if (n < 2) return {d, 0.0};
  double mean = 0, var = 0;
  for (double v : diff) mean += v / double(n);
  for (double v : diff) var += std::pow(v - mean, 2) / (double(n - 1) * double(n));
  return {d, std::sqrt(var * (1 - f))};
}

}  // namespace dilute::fit
