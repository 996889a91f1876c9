// The full-transport fit's outer solve (fit/full_transport.cpp runs its stages): a start's
// fixed-point iteration over the full model linearised at its iterate (full_model.h), each step an
// inner Levenberg-Marquardt solve (full_inner_solve.h); the real cost at a state; and the
// comparison of two ends, at more photons where the model's own noise may be ordering them.
#pragma once
#include <Eigen/Dense>

#include <array>
#include <cstdint>
#include <string>
#include <tuple>
#include <vector>

#include "full_inner_solve.h"
#include "full_model.h"

namespace dilute::fit::full {

// The second start stops at a full-photon outer iteration where its rms there, and its inner
// solve's at the step's end, are above this times the first start's converged rms: its
// basin plainly fits worse (the other sign of g
// of a forward-scattering medium, e.g. Head & Shoulders G at g -0.93: 2.75 % against 0.93 %,
// 2.46 % once converged), so its remaining outer iterations (~70 % of its solve) buy nothing.
// The two basins of "outside 2" (docs/FULL_TRANSPORT.md, "A second basin") are 3 % apart, and an
// iterate there is within 10 % of its converged rms by that iteration.
inline constexpr double kAbandonRms = 1.5;
// Two ends this far apart (log sigma or atanh g) may lie in different basins; where the rms and the
// rms without the model's noise (cross_rms_percent) order them differently, both are evaluated
// again at kSettlePhotons x the photons (its noise variance 1/16) and that decides.
inline constexpr double kApartBasins = 0.1;
inline constexpr uint64_t kSettlePhotons = 16;
inline constexpr uint64_t kMaxPhotons = uint64_t(1) << 31;  // per medium and evaluation (the CLI's range)

// The Anderson (multisecant) step from the last of the iterates xs, whose residuals F(x) - x are
// fs (at least two of each): x + f - (dX + dF) gamma, gamma the least-squares solution of
// dF gamma = f over the differences of consecutive iterates and residuals. For an affine F and
// three independent differences it is F's fixed point (tests/full_outer_solve_test.cpp).
Eigen::Vector3d anderson_step(const std::vector<Eigen::Vector3d>& xs, const std::vector<Eigen::Vector3d>& fs);

class OuterSolve {
 public:
  OuterSolve(FullModel& fm, const FullTransportOptions& ft);
  OuterSolve(const OuterSolve&) = delete;  // inner_ holds `this`
  OuterSolve& operator=(const OuterSolve&) = delete;

  // Outer iterations: the Monte Carlo linearised at the iterate (an eighth of the photons, at
  // least 2^16, for the first three; then all), the inner problem solved exactly by
  // Levenberg-Marquardt on the renders, until the outer step is below 2e-4 at full photons.
  //
  // A fixed-point iteration, not a descent on the real cost: that cost wiggles (false minima a
  // few thousandths apart in g where g ~ 0.9) and a trust region on it stops in the first one;
  // the linearised model follows the trend across them. The step is bounded (0.3 in log sigma
  // and atanh g, 0.5 in log beta) since the linearisation holds near x only.
  //
  // The map x -> (inner solution at the linearisation at x) contracts slowly along the
  // sigma-beta valley (measured on sea water: ~0.9 per outer iteration; 20 plain iterations
  // stop 1-3 % short, and where they stop depends on the seed). It is deterministic (common
  // random numbers), so Anderson acceleration (a multisecant step over the last kAnderson
  // iterates, restarted when the photon count changes) finds its fixed point in a few steps.
  // photons: the final stage's; the first `coarse_outers` run at coarse_ (none when refining
  // an estimate at more photons: it is already near).
  //
  // follow (the --target-error refits, which start at an estimate): each channel's reference
  // starts afresh at its start and keeps following the iterate — once more where the iteration
  // settles farther than kRefMove from a spent reference or leaves it by kRunaway (at most
  // kMaxRecentres times) — and an Anderson step against the plain one restarts the secants.
  // Measured on beer (docs/FULL_TRANSPORT.md, "Beer B"): its refit at 2^26 had kept the 2^21
  // stage's spent reference, 0.15 in log sigma (R) from its start, and its B channel settled 0.3
  // in atanh g from its reference fitting worse than the truth. Not in the first fit: at 2^21 the
  // model's noise moves the fixed point farther than kRefMove (beer B's g by 0.04 in atanh g), a
  // following reference random-walks there, and over the 15 media it was worse (beer B beta +109 %
  // against +16 %, "outside 1" R and G no longer converging).
  // abandon_above (rms %, per channel; a second start): a channel whose rms at a full-photon
  // outer iteration and its inner solve's rms there are both above it, which has fitted within
  // it at none before, and which is no longer travelling, stops there (LmState::abandoned).
  void solve(std::array<LmState, 3>& st, const std::array<bool, 3>& active, const std::string& label, uint64_t photons,
             int coarse_outers, bool follow, const std::array<double, 3>* abandon_above = nullptr);

  // The real cost (the Monte Carlo at full photons at the point itself) of each channel's state.
  void final_eval(std::array<LmState, 3>& st, const std::array<bool, 3>& active, uint64_t photons);

  // Which of two ends wins, per channel of `active`: y where it fits better by the rms at
  // ft.photons. Where the two lie apart (kApartBasins: maybe in different basins) and the noise-free rms
  // (cross_rms_percent) orders them the other way, the model's own noise may be deciding: both
  // are evaluated again at kSettlePhotons x the photons, each sampled in itself, and the rms there
  // decides (asked first at kSettleFirst x, and decided there where the outcome is plain);
  // where the two still disagree there, the fit warns. Their `at` stays at ft.photons.
  // `force`: those channels are compared at the higher photons whatever the two orders say (a
  // best point, sampled in itself, against ends sampled in their references: the plain rms
  // would not compare like with like).
  std::array<bool, 3> decide(const std::array<LmState, 3>& x, const std::array<LmState, 3>& y, const std::array<bool, 3>& active,
                             const std::array<bool, 3>& force = {});

  // The inner problem (FullModel::inner_eval, its cost and Gauss-Newton system alone), for run_lm.
  const Eval& inner() const { return inner_; }

  // Per channel: where the two basins' order is the model's noise's (a warning: decide sets it, the fit reports it).
  std::array<std::string, 3> noise_decides;

 private:
  // A state's value-only cost at `photons`, each point sampled in itself (settled_evals_ first).
  void settle_eval(std::array<LmState, 3>& st, const std::array<bool, 3>& active, uint64_t photons);

  FullModel& fm_;
  const FullTransportOptions& ft_;
  uint64_t coarse_;  // the first outer iterations' photons
  Eval inner_;
  std::array<bool, 3> settled_{};  // a channel whose basins the model's noise ordered: its later comparisons at more photons too
  // Per channel: the points already evaluated for a comparison at more photons (photons, point,
  // evaluation). A winner can be compared more than once - with the other start's end, a best
  // point, the third solve's end - and the same point, seed and photons give the same numbers
  // (~30 s a time at 2^25 photons on the g -0.95 hard case).
  std::array<std::vector<std::tuple<uint64_t, Params, ChannelEval>>, 3> settled_evals_;
};

}  // namespace dilute::fit::full
