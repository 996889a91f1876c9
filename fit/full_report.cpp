#include "full_report.h"

#include <Eigen/Dense>

#include <cmath>
#include <cstdio>

#include "batch_share.h"
#include "monte_carlo.h"

namespace dilute::fit::full {

namespace {

// |g| and higher-order share beyond which the fit is not measured accurate: tested within its
// errors at |g| >= 0.95 only where the higher orders carry at most 8 % (beer, apple juice, wine,
// "outside 1" in the 15-media report); at albedo 0.9, g 0.98 / -0.95 on the 32^2 hard cases up
// to 8 sd off, converged and otherwise unwarned (docs/FULL_TRANSPORT.md, "Hard cases").
constexpr double kTestedG = 0.95, kTestedShareAtG = 0.1;
// The estimate's rms over the best full-photon outer iterate's beyond which the fit warns.
constexpr double kLeftBetter = 1.5;

}  // namespace

void report_channel(int c, const LmState& s, const ChannelEnd& e, size_t pixels, ChannelResult& r,
                    std::vector<std::string>& warnings) {
  r.extinction = s.x.sigma();
  r.scattering = s.x.beta();
  r.g = s.x.g();
  r.iterations = s.iterations;
  r.stopped = s.stopped;
  r.rms_error_percent = rms_percent(s.at);
  r.outer_best_rms_percent = std::isfinite(s.best_rms) ? s.best_rms : 0;
  r.fixed_point_rms_percent = e.fixed_point_rms;
  r.independent_steps_taken = e.steps_taken;
  r.higher_order_share = s.at.share, r.higher_order_share_se = s.at.share_se;
  const bool at_bound = at_albedo_bound(s.x, s.lam);
  const EstimateCovariance ec = estimate_covariance(s, pixels);
  const Eigen::Matrix3d& mc = ec.mc;
  const Eigen::Matrix3d cov = ec.data + ec.mc;
  r.photons_per_evaluation = e.photons;
  const double jac[3] = {r.extinction, r.scattering, 1 - r.g * r.g};
  if (cov.allFinite()) {
    r.sd_extinction = jac[0] * std::sqrt(std::max(cov(0, 0), 0.0));
    r.sd_scattering = jac[1] * std::sqrt(std::max(cov(1, 1), 0.0));
    r.sd_g = jac[2] * std::sqrt(std::max(cov(2, 2), 0.0));
    r.sd_mc_extinction = jac[0] * std::sqrt(std::max(mc(0, 0), 0.0));
    r.sd_mc_scattering = jac[1] * std::sqrt(std::max(mc(1, 1), 0.0));
    r.sd_mc_g = jac[2] * std::sqrt(std::max(mc(2, 2), 0.0));
    r.sd_slope_extinction = jac[0] * std::sqrt(std::max(ec.slope(0, 0), 0.0));
    r.sd_slope_scattering = jac[1] * std::sqrt(std::max(ec.slope(1, 1), 0.0));
    r.sd_slope_g = jac[2] * std::sqrt(std::max(ec.slope(2, 2), 0.0));
  }
  const std::string ch = kChannelName[c];
  // Near g = +-1 the camera's phase factor at a collision ranges over (1 + |g|)^2 / (1 - |g|)^2
  // (~10^4 at 0.98) and its relative variance per collision is (1 + g^2) / (1 - g^2)^3, so a rare
  // collision decides the tally, the batches miss how rare, and the error they report is too
  // small: top_batch_share (batch_share.h) looks for it.
  r.mc_top_batch_share = top_batch_share(s.at.H, s.at.mc_shifts);
  if (r.mc_top_batch_share > kTopBatchShare) {
    char buf[400];
    std::snprintf(buf, sizeof buf, "channel %s: one of the Monte Carlo's batches carries %.0f %% of the variance of its part of the "
                  "error (heavy-tailed, as near g = +-1 where a rare collision decides the higher orders; g here %.3f): the "
                  "reported error is too small and the estimate may be off by more; raise --photons", ch.c_str(),
                  100 * r.mc_top_batch_share, r.g);
    warnings.push_back(buf);
  }
  // A fixed point of the linearised map need not be the real cost's minimum: the iteration can
  // leave a point that fits far better (milk-like own-model seed 15: rms 0.57 % at sigma -1.1 %
  // left for 2.31 % at +7.8 %, reported converged; docs/FULL_TRANSPORT.md). Never above 1.014x
  // on the 45 channels of the 15-media report.
  const auto fits_worse_than = [&](const char* who_passed, double rms, const Params& x, const char* what_it_may_be) {
    if (!std::isfinite(rms) || !(e.fixed_point_rms > kLeftBetter * rms)) return;
    char buf[400];
    std::snprintf(buf, sizeof buf, "channel %s: the estimate fits worse (rms %.3g %%) than a point %s passed (%.3g %% at sigma "
                  "%.5g, beta %.5g mm^-1, g %.4f): it may be %s, off by more than its error", ch.c_str(), e.fixed_point_rms,
                  who_passed, rms, x.sigma(), x.beta(), x.g(), what_it_may_be);
    warnings.push_back(buf);
  };
  fits_worse_than("the full-transport iteration", s.best_rms, s.best_x, "a false fixed point");
  // The same across the two starts: the losing start can have passed a point that fits far
  // better than where either ended (g -0.95 at albedo 0.9, 32^2, fit seed 11: rms 1.55 % near
  // the truth against the winner's 2.94 % at sigma 3x, g +0.90). Since the twentieth session a
  // third solve from that point usually mends it; this warns where that one too ends worse.
  fits_worse_than("the fit's other start", e.other_best_rms, e.other_best_x, "in the wrong basin");
  if (!e.noise_decides.empty()) warnings.push_back(e.noise_decides);
  if (std::abs(r.g) >= kTestedG && s.at.share > kTestedShareAtG) {
    char buf[400];
    std::snprintf(buf, sizeof buf, "channel %s: g %.3f with %.0f %% of the light in higher orders: outside what the full "
                  "transport is tested accurate on (|g| >= %.2f only up to %.0f %%); there its estimate was measured up to "
                  "8 sd off with its error unwarned (docs/FULL_TRANSPORT.md, Hard cases)", ch.c_str(), r.g,
                  100 * s.at.share, kTestedG, 100 * kTestedShareAtG);
    warnings.push_back(buf);
  }
  // Not converged: on the 15-media report the worst failures stopped so (rms at the estimate
  // up to 8x the rms at the truth; docs/FULL_TRANSPORT.md).
  if (r.stopped == kPassedPoint)
    warnings.push_back("channel " + ch + ": the estimate is a point the fit's iteration passed, not where a solve "
                              "ended (it fitted better than their ends at 4x-16x the photons): the fixed point is not "
                              "found at these photons; more --photons");
  if (r.stopped == "iteration limit" || r.stopped == "outer iteration limit")
    warnings.push_back("channel " + ch + ": the full-transport iteration did not converge (" + r.stopped +
                              "): this channel's estimate and its error are not reliable");
  if (s.x.ls >= std::log(kSigmaHi) - 1e-9 || s.x.ls <= std::log(kSigmaLo) + 1e-9)
    warnings.push_back("channel " + ch + ": the extinction ran to the full-transport fit's bound (1e-5 .. 0.2 mm^-1)");
  // The model's Monte Carlo stops a path after max_bounces orders: in a medium thick and white
  // enough what is left then is missing from the model's higher orders, and the fit makes up
  // for it with a biased medium. In the paper's tank at albedo 1 (`dilute simulate`, 2^16
  // photons): at sigma 0.2 mm^-1 (the fit's bound) 0.023 % at g 0 but 1.67 % at g -0.9, 0.53 %
  // at sigma 0.18, g -0.9, 0.05 % at sigma 0.15 (kCappedWarnShare 0.1 %).
  const std::string capped = capped_warning(s.at.energy, ch[0],
                                            MonteCarloSettings{}.max_bounces, "the full model near the estimate");
  if (!capped.empty()) warnings.push_back(capped + ": the estimate is biased by it");
  if (e.step_left)
    warnings.push_back("channel " + ch + ": an independent last step ran beyond the outer iteration's step bound (the "
                              "linear model's reach; too few photons?): not taken - the estimate is the one before it, "
                              "and its error may be too small");
  const double bound = std::exp(s.lam);
  if (at_bound && s.lam == 0)
    warnings.push_back("channel " + ch + ": the albedo ran to its bound 1 (scattering = extinction): the extinction's "
                              "error is one-sided (it is at least the scattering; the data allow it above by about its error); "
                              "its errors are those of an estimate censored at the bound");
  else if (at_bound) {
    char buf[300];
    std::snprintf(buf, sizeof buf, "channel %s: the albedo ran to its bound %.3g: its errors are those of an estimate censored at "
                  "the bound", ch.c_str(), bound);
    warnings.push_back(buf);
  } else if (r.scattering > r.extinction) {
    char buf[500];
    std::snprintf(buf, sizeof buf, "channel %s: the albedo came out above 1 (scattering / extinction %.5f, scattering - extinction "
                  "%.3g mm^-1, extinction's sd %.3g): the estimate is left free past 1 so that a truth at albedo 1 is not "
                  "biased up; a medium's albedo is at most 1 (for rendering take scattering = extinction)", ch.c_str(),
                  r.scattering / r.extinction, r.scattering - r.extinction, r.sd_extinction);
    warnings.push_back(buf);
  }
}

}  // namespace dilute::fit::full
