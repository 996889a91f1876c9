#include "full_inner_solve.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace dilute::fit::full {

namespace {

// The inner solve stops where the cost falls (or its quadratic model says it would fall) by less
// than this, relative: a parameter change of ~5e-7 on a cost at rms 1 % (the outer step's
// tolerance is 2e-4).
constexpr double kInnerGain = 1e-9;

}  // namespace

EstimateCovariance estimate_covariance(const LmState& s, size_t pixels) {
  const double dof = std::max(double(pixels) - 3.0, 1.0), data = std::max(s.at.cross_cost, 0.0) / dof;
  const Eigen::Matrix3d Hi = s.at.H.inverse();
  EstimateCovariance free{Hi * data, Hi * s.at.mc * Hi, Hi * s.at.mc_slope * Hi};
  if (!at_albedo_bound(s.x, s.lam)) return free;
  // On the bound the estimator is censored there: a truth on the bound puts about half the
  // estimates on it, so its spread across the bound is that of a normal censored at its mean,
  // whose variance is 1/2 - 1/(2 pi) = 0.34 of the free one; along the bound it is the bound's
  // own (T (T^T H T)^-1 T^T). Reported: bound + 0.34 (free - bound). The free covariance alone
  // over-reported 1.2-1.75x on "outside 1" (albedo 1, 20 seeds); the bound's alone
  // under-reported 7x for a truth just below it (soy milk G, albedo 0.997).
  const Eigen::Matrix<double, 3, 2> T = albedo_bound_map();
  const Eigen::Matrix3d P = T * (T.transpose() * s.at.H * T).inverse() * T.transpose();
  const EstimateCovariance bound{P * data, P * s.at.mc * P, P * s.at.mc_slope * P};
  constexpr double kCensored = 0.5 - 0.5 / 3.14159265358979323846;
  return {bound.data + kCensored * (free.data - bound.data), bound.mc + kCensored * (free.mc - bound.mc),
          bound.slope + kCensored * (free.slope - bound.slope)};
}

bool step_at_bound(const Params& from, const Params& to) {
  return std::abs(to.ls - from.ls) >= kStepLs - 1e-9 || std::abs(to.lb - from.lb) >= kStepLb - 1e-9 ||
         std::abs(to.t - from.t) >= kStepT - 1e-9;
}

bool far_from_reference(const LmState& s, double distance) {
  return !s.has_ref || std::abs(s.x.ls - s.ref.ls) > distance || std::abs(s.x.t - s.ref.t) > distance;
}

void propose(LmState& s) {
  Eigen::Matrix3d M = s.at.H;
  for (int i = 0; i < 3; ++i) M(i, i) += s.lambda * std::max(s.at.H(i, i), 1e-300);
  Eigen::Vector3d d = M.ldlt().solve(s.at.b);
  // A step leading across the bound beta = sigma (or, on it, out of it): the model's minimum on
  // the bound (log beta = log sigma: d = T e + c, c the gap), so that the iteration stops only
  // where the bound's own gradient vanishes. Projecting the free step onto the bound instead
  // stalled milk fits on it at a fixed point that was no minimum (rms at the estimate 4.7 %
  // against 2.4 % at the truth); and below it, where sigma is weakly determined (a thin medium
  // started 10x low: the free step sigma -50 in log, beta +4), clamping beta to the lowered sigma
  // turned the step's rise of beta into a fall, and the fit crept down to a fixed point with rms
  // 72 %, reported converged.
  const double gap = std::max(s.x.ls + s.lam - s.x.lb, 0.0);
  if (d(1) - d(0) > gap) {
    const Eigen::Matrix<double, 3, 2> T = albedo_bound_map();
    const Eigen::Vector3d c(0, gap, 0);
    Eigen::Matrix2d R = T.transpose() * s.at.H * T;
    for (int i = 0; i < 2; ++i) R(i, i) += s.lambda * std::max(R(i, i), 1e-300);
    d = T * R.ldlt().solve(T.transpose() * (s.at.b - s.at.H * c)) + c;
  }
  if (!d.allFinite()) d.setZero();
  for (int i = 0; i < 3; ++i) d(i) = std::clamp(d(i), -1.0, 1.0);
  s.trial = clamp({s.x.ls + d(0), s.x.lb + d(1), s.x.t + d(2)}, s.lam);
  // The quadratic model's decrease of the cost along the step taken (after the clamps).
  const Eigen::Vector3d taken(s.trial.ls - s.x.ls, s.trial.lb - s.x.lb, s.trial.t - s.x.t);
  s.predicted_gain = (2 * s.at.b.dot(taken) - taken.dot(s.at.H * taken)) / s.at.cost;
}

void run_lm(const Eval& eval, std::array<LmState, 3>& st, std::array<bool, 3> active, int max_iterations, double tolerance,
            const std::string& stage, const FullTransportOptions& ft) {
  std::array<Params, 3> at;
  for (int c = 0; c < 3; ++c) at[c] = st[c].x;
  auto e = eval(at, active, true);
  for (int c = 0; c < 3; ++c)
    if (active[c]) st[c].x_rms = rms_percent(e[c]), st[c].x_cross_rms = cross_rms_percent(e[c]), st[c].at = e[c], st[c].done = false, st[c].lambda = 1e-2, st[c].stopped.clear(), propose(st[c]);
  for (int it = 0; it < max_iterations; ++it) {
    std::array<bool, 3> live{};
    bool any = false;
    for (int c = 0; c < 3; ++c) {
      live[c] = active[c] && !st[c].done;
      at[c] = live[c] ? st[c].trial : st[c].x;
      any = any || live[c];
    }
    if (!any) break;
    e = eval(at, live, false);
    std::array<bool, 3> slopes{};  // accepted and going on: their Jacobian at the new x
    bool any_slopes = false;
    for (int c = 0; c < 3; ++c) {
      if (!live[c]) continue;
      LmState& s = st[c];
      ++s.iterations;
      const double step = std::max({std::abs(s.trial.ls - s.x.ls), std::abs(s.trial.lb - s.x.lb), std::abs(s.trial.t - s.x.t)});
      if (e[c].cost < s.at.cost) {
        const double gain = (s.at.cost - e[c].cost) / s.at.cost;
        s.x = s.trial, s.at = e[c];
        s.lambda = std::max(s.lambda / 10, 1e-9);
        if (step < tolerance) s.done = true, s.stopped = "step below tolerance";
        else if (gain < kInnerGain) s.done = true, s.stopped = "cost settled";
        if (!s.done) slopes[c] = any_slopes = true;  // (done: `at` keeps no Jacobian; final_eval makes one)
      } else {
        // Rejected although the model promised less than the cost's own rounding (float32
        // renders): a larger lambda only shrinks that promise (up to 17 more renders to 1e8).
        const bool settled = s.predicted_gain >= 0 && s.predicted_gain < kInnerGain;
        s.lambda *= 10;
        if (s.lambda > 1e8 || step < tolerance || settled) s.done = true, s.stopped = "no further decrease";
        if (!s.done) propose(s);  // from x, whose Jacobian it has
      }
    }
    if (any_slopes) {
      const auto ej = eval(at, slopes, true);
      for (int c = 0; c < 3; ++c)
        if (slopes[c]) st[c].at = ej[c], propose(st[c]);
    }
    if (ft.progress) {
      char buf[200];
      std::snprintf(buf, sizeof buf, "full transport, %s: iteration %d, sigma %.5g %.5g %.5g mm^-1", stage.c_str(), it + 1,
                    st[0].x.sigma(), st[1].x.sigma(), st[2].x.sigma());
      ft.progress(buf);
    }
  }
  for (int c = 0; c < 3; ++c)
    if (active[c] && !st[c].done) st[c].done = true, st[c].stopped = "iteration limit";
}

}  // namespace dilute::fit::full
