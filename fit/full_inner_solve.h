// The full-transport fit's inner problem (fit/full_transport.cpp): Levenberg-Marquardt on the
// full model linearised at an outer iterate (full_model.h), per channel in lockstep, its state
// between outer iterations, and the estimate's covariance from the solve's end.
#pragma once
#include <Eigen/Dense>

#include <array>
#include <functional>
#include <string>

#include "full_model.h"

namespace dilute::fit::full {

// The reference follows the iterate when it leaves it by more than this in log sigma or atanh
// g: the likelihood ratios' variance grows with the distance (per flight ~ the distance
// squared, compounded over the tens of flights of a high-albedo medium).
inline constexpr double kRefMove = 0.03;
inline constexpr double kStepLs = 0.3, kStepLb = 0.5, kStepT = 0.3;  // the outer step's bound

struct LmState {
  Params x, trial;
  Params ref;  // the Monte Carlo's reference medium (sampling) for this state's outer iterations
  bool has_ref = false;
  int references = 0;
  int recentres = 0;      // of them, at a fixed point far from the last (kMaxRecentres, full_outer_solve.cpp)
  bool recentre = false;  // the next outer iteration moves the reference to the iterate
  ChannelEval at;
  double lambda = 1e-2;
  bool done = false;
  int iterations = 0;
  std::string stopped;
  bool abandoned = false;  // a second start stopped early: its basin fits plainly worse (kAbandonRms, full_outer_solve.h)
  double predicted_gain = HUGE_VAL;          // the trial's relative decrease of the cost, by the quadratic model
  double x_rms = 0;                         // % : the real rms at x, the last inner solve's start
  double x_cross_rms = 0;                   // % : the same without the model's own Monte Carlo noise (cross_rms_percent)
  double best_rms = HUGE_VAL;               // % : the lowest x_rms of this solve's full-photon outers
  double best_cross_rms = HUGE_VAL;         // % : x_cross_rms there
  Params best_x;                            // where it was
  double lam = 0;                           // log of the largest albedo (FullTransportOptions::max_albedo)
};

// The estimate's covariance in (log sigma, log beta, atanh g), in two parts. Photon noise:
// (J^T W J)^-1 chi^2 / (n - 3), chi^2 from the product of the halves' residuals (the model's
// own Monte Carlo noise cancels in it, so it is not counted twice). The model's Monte Carlo
// noise propagated through the normal equations from its batches: H^-1 Cov(sum_b g_b dm_b) H^-1.
// At the bound beta = sigma: between the bound's own and the free problem's (full_inner_solve.cpp).
// slope: the part of mc from an independent step's slope (ChannelEval::mc_slope).
struct EstimateCovariance {
  Eigen::Matrix3d data, mc, slope;
};
EstimateCovariance estimate_covariance(const LmState& s, size_t pixels);

// Whether the outer step from `from` to `to` is at its bound in any coordinate: the iteration is
// still travelling, not settling.
bool step_at_bound(const Params& from, const Params& to);

// Whether the iterate has left its Monte Carlo reference by more than `distance` (or has none).
bool far_from_reference(const LmState& s, double distance = kRefMove);

// The Levenberg-Marquardt trial from s.x at s.lambda (s.trial, s.predicted_gain).
void propose(LmState& s);

// Levenberg-Marquardt on the channels in `active`, in lockstep (one Monte Carlo dispatch for
// all of them per step), at `photons` per medium. Eval(x, active, jacobian): without jacobian
// the cost alone (a trial's; its slopes are asked for, at the same x, once it is accepted).
using Eval = std::function<std::array<ChannelEval, 3>(const std::array<Params, 3>&, const std::array<bool, 3>&, bool)>;

void run_lm(const Eval& eval, std::array<LmState, 3>& st, std::array<bool, 3> active, int max_iterations, double tolerance,
            const std::string& stage, const FullTransportOptions& ft);

}  // namespace dilute::fit::full
