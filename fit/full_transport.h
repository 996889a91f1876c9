// The full-transport fit (issue 8): sigma, beta, g per channel from a photograph in which
// light that scattered more than once is not negligible. The model of each pixel is the
// analytic single scattering (the GPU forward model, per pixel) plus all higher orders from
// the radial Monte Carlo (shaders/monte_carlo.glsl) run at the current estimate inside the
// optimiser, with one seed for every iterate and its paths drawn in a reference medium near
// the iterate (the model is then a smooth, deterministic function of the parameters), and
// differentiated along those paths (the Monte Carlo's tangents). Why this method and what it
// costs: docs/FULL_TRANSPORT.md.
#pragma once
#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "estimator.h"

namespace dilute::fit {

struct FullTransportOptions {
  uint64_t photons = uint64_t(1) << 21;        // per medium and evaluation in the final stage
  uint64_t start_photons = uint64_t(1) << 14;  // per medium of the start's (sigma, albedo, g) grid
  uint32_t seed = 1;                           // the Monte Carlo's: the same for every iterate
  int max_iterations = 30;                     // per inner Levenberg-Marquardt solve (one per outer iteration)
  // "auto": above 0, the fit runs only where the start's predicted share of higher orders
  // (rho >= 5 mm) exceeds this in some channel; otherwise it returns with `transport` "single"
  // and no estimate, and the caller fits single scattering.
  double auto_tolerance = -1;
  // Above 0: after the fit at `photons`, a channel whose Monte Carlo part of the standard error
  // of sigma or beta exceeds this (percent; of g: this / 100) is refitted from its estimate at
  // more photons (the factor its error asks for, rounded up to a power of 2, at least 4), until
  // it is met or `max_photons` is reached (a warning then). The photon noise's part is the
  // data's: more photons in the model do not reduce it.
  double target_error_percent = -1;
  uint64_t max_photons = uint64_t(1) << 25;
  // Used pixels above this: the photograph is fitted binned k x k (the smallest k that fits;
  // FitResult::binning), ~200 bytes per pixel held: 2^20 ~ 200 MB.
  size_t max_pixels = size_t(1) << 20;
  // The Monte Carlo's camera lobe starts its ramp at this |g| (MonteCarloSettings::camera_lobe_from_g):
  // lower buys smaller errors at g 0.6-0.9 for ~20 % more time per photon; 0.9 is what the
  // report and the tests measure.
  double camera_lobe_from_g = 0.9;
  // The largest albedo beta / sigma the estimate may reach (1..1.2; the Monte Carlo follows,
  // MonteCarloSettings::max_albedo): an experiment (dilute-bench --max-albedo), for dilute tanks
  // only - where a path loses less at the walls than albedo > 1 adds, the orders diverge. 1: the
  // physical bound for the fixed point (free_albedo frees the last steps past it; freeing the
  // fixed point too showed its own pull: docs/FULL_TRANSPORT.md, "The independent last step").
  double max_albedo = 1;
  // With max_albedo 1 and independent_steps > 0: the independent steps' estimate is free past
  // albedo 1 (up to 1.1; the fixed point stays bounded), so that a truth at or near albedo 1 (the
  // milks: 0.9994-0.9998) is not biased up by the bound's censoring - sigma +0.4 of its error, a
  // third to a half of the draws on the bound. The estimate may then have beta > sigma (warned).
  // false: censored at 1.
  bool free_albedo = true;
  // The estimate: this many last inner solves from the fit's fixed point, each on a linear model
  // whose value and slopes come from two further Monte Carlos at the estimate, independent of the
  // fit's seed, of each other and of the earlier steps' (~1.2 outer iterations' time each). At
  // the fixed point the model's value noise meets its own slope (the noise's derivative, drawn
  // with it), a second-order pull on the estimate: milk (lowfat) G's sigma -2.8 % at the fixed
  // point, -0.3 % after one step (docs/FULL_TRANSPORT.md, "The independent last step"). 0: the
  // fixed point (the fits before the fifteenth session).
  int independent_steps = 1;
  bool fixed_point = true;  // false: no fixed-point iteration, the independent steps from the start alone (a diagnostic)
  // Where the two starts' winner ends fitting more than 1.2x worse (rms) than the best point
  // either start passed, or where such a point in another basin fits better without the model's
  // noise and wins the comparison at 16x the photons (settle_basins), a third solve from that
  // point (kept if it ends fitting better). false: the winner stands - warned as possibly in the
  // wrong basin above 1.5x (a diagnostic: that warning's test draw).
  bool solve_from_other_best = true;
  // Two ends in different basins that the rms and the rms without the model's noise order
  // differently are compared again at 16x the photons, each sampled in itself; false: the rms at
  // the fit's photons decides (a diagnostic, as above).
  bool settle_basins = true;
  std::function<void(const std::string&)> progress;  // one line per stage and iteration
};

// The scene must be symmetric about the source's z line (the Monte Carlo's radial bins).
// Pixels beyond the largest disc on the tank's face around the source are not used (the walls
// break the symmetry there). The weighting is applied with the data's radial profile as the
// weight model (no reweighting rounds).
FitResult fit_full_transport(ForwardModel& model, const RgbImage& image, const std::vector<uint8_t>& mask, const FitOptions& o,
                             const FullTransportOptions& ft);

// The full model's rms error (percent, as FitResult's) of each channel at a given medium, with
// the options' photons and seed: a diagnostic (is the truth a better fit than the estimate?).
std::array<double, 3> full_transport_rms(ForwardModel& model, const RgbImage& image, const std::vector<uint8_t>& mask,
                                         const FitOptions& o, const FullTransportOptions& ft, const Medium& medium);

// The full model's image at a medium (the used pixels of `mask`; others NaN): single scattering
// per pixel plus the Monte Carlo's higher orders with the options' photons and seed.
RgbImage full_transport_prediction(ForwardModel& model, const std::vector<uint8_t>& mask, const FullTransportOptions& ft,
                                   const Medium& medium);

}  // namespace dilute::fit
