// The full-transport fit's report of a channel's estimate (fit/full_transport.cpp runs the
// stages that reach it): its values, its errors (estimate_covariance) and its warnings.
#pragma once
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "estimator.h"
#include "full_inner_solve.h"
#include "full_model.h"

namespace dilute::fit::full {

// LmState::stopped of an estimate that is a best point no solve from it improved on.
inline constexpr const char* kPassedPoint = "a best point (the solves' ends fitted worse at 4x-16x the photons)";

// What the fit's stages leave of a channel beside its state.
struct ChannelEnd {
  double fixed_point_rms = 0;        // % : the fixed point's, before the independent steps (the false-fixed-point check's)
  uint64_t photons = 0;              // the channel's Monte Carlo photons per evaluation
  int steps_taken = 0;               // independent last steps taken
  bool step_left = false;            // a step left the linear model's reach: not taken
  double other_best_rms = HUGE_VAL;  // % : the losing start's best full-photon point (HUGE_VAL: none)
  Params other_best_x;
  std::string noise_decides;  // OuterSolve::noise_decides: the two basins' order was the model's noise's
};

// Channel c's result from its state s: the estimate, its errors over `pixels` used pixels, and
// its warnings (appended to `warnings`).
void report_channel(int c, const LmState& s, const ChannelEnd& e, size_t pixels, ChannelResult& r,
                    std::vector<std::string>& warnings);

}  // namespace dilute::fit::full
