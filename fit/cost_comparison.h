#pragma once
// Two points' costs compared under the model's own Monte Carlo noise: how the batches move a
// cost, and the cost difference a run at more photons would give, predicted from a run at fewer
// (the full-transport fit's comparisons asked at 4x first; docs/FULL_TRANSPORT.md, "The
// comparisons' Monte Carlo without slopes").

#include <utility>
#include <vector>

namespace dilute::fit {

// How the Monte Carlo's noise enters a cost sum_i w_i (E_i - S_i - M_i)^2, M the batches' mean
// profile interpolated to the pixels.
struct CostNoise {
  std::vector<double> shifts;  // each batch's first-order shift of the cost (their scatter: its standard error); NaN: no photons
  double bias = 0;             // sum w Var(M) estimated from the batches: the cost's expectation less the noise-free cost
};

// gr[b]: d cost / d m_b; qd[b], qo[b]: the cost's quadratic form in the bins' deviations, its
// diagonal and its (b, b + 1) term (2 x the off-diagonal: a pixel's interpolation mixes two
// neighbouring bins); all three of the bins' size. Batches of another size (no photons) are left
// out (their shift NaN); fewer than two used, or no bins: no shifts, bias 0. (M is linear in the bins near their mean: the batches' mean M is the
// mean of their M.)
CostNoise cost_noise_of_batches(const std::vector<double>& gr, const std::vector<double>& qd, const std::vector<double>& qo,
                                const std::vector<std::vector<double>>& batches);

// The difference y - x of two points' costs at the higher photon count predicted from their costs
// and noise at the lower, and the prediction's standard error (0: too few batches to say).
// f: the lower count over the higher. A photon's draws hash (seed, photon id), so the higher
// count's first f of its photons are the lower count's: its difference is f d_low + (1 - f) d_rest
// and its noise bias f times the lower's. The prediction misses by (1 - f)(d_rest - d_low),
// variance (1 - f) V, V that of the lower run's difference (from the batch shifts paired by
// batch, the batches both points have: the two share their random numbers).
std::pair<double, double> predicted_cost_difference(double x_cost, const CostNoise& x, double y_cost, const CostNoise& y, double f);

}  // namespace dilute::fit
