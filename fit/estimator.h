// Recovering sigma, beta, g per colour channel from one image (DESIGN.md §4): the optimisers
// run on the host and consume the device's per-iteration sums (ForwardModel::reduce).
#pragma once
#include <array>
#include <optional>
#include <string>
#include <vector>

#include "forward_model.h"

namespace dilute::fit {

enum class Method { LevenbergMarquardt, NelderMead, Paper };
const char* method_name(Method m);
const char* weighting_name(Weighting w);

struct FitOptions {
  Method method = Method::LevenbergMarquardt;
  Weighting weighting = Weighting::Poisson;
  std::optional<Medium> start;  // default: the scene's medium, else sigma 0.01, g 0.5
  double tolerance = 1e-10;     // on the step in (log sigma, atanh g) units
  // Nelder-Mead: on the simplex's size, same units. Its cost EE - ER^2/RR cancels to ~1e-16 of
  // EE, which resolves the coordinates to ~1e-8 only; a smaller simplex wanders in rounding
  // (answers within ~3e-7 either way, at 20 % fewer evaluations).
  double simplex_tolerance = 1e-8;
  int max_iterations = 200;
  bool global_start = true;     // (sigma, g) grid on the radial profile before the optimiser
};

struct ChannelResult {
  double extinction = 0, scattering = 0, g = 0;  // mm^-1, mm^-1, -
  bool g_defined = true;                          // false for a pure absorber (beta = 0)
  double rms_error_percent = 0;                   // 100 sqrt(sum w r^2 / sum w E^2)
  int iterations = 0;
  double sd_extinction = 0, sd_scattering = 0, sd_g = 0;  // from (J^T W J)^-1 chi^2/(n - 3)
  std::string stopped;                                    // why the optimiser stopped
  // The Monte Carlo's share of higher orders at the estimate (rho >= 5 mm), when computed.
  std::optional<double> higher_order_share, higher_order_share_se;
  // Full transport: the part of the sd above that the model's own Monte Carlo noise adds.
  double sd_mc_extinction = 0, sd_mc_scattering = 0, sd_mc_g = 0;
  // Full transport: of sd_mc, the part from the independent last step's slope (its noise times
  // the step taken and the residual); 0 without an independent step.
  double sd_slope_extinction = 0, sd_slope_scattering = 0, sd_slope_g = 0;
  uint64_t photons_per_evaluation = 0;  // full transport: the Monte Carlo's at the estimate, per medium
  // Full transport: the largest share one Monte Carlo batch has of the variance of sd_mc (0.27
  // typical for normal batch means; above 0.6 the fit warns that the error is not reliable).
  double mc_top_batch_share = 0;
  // Full transport: the lowest rms the outer iteration met at full photons (the estimate's
  // fixed point's rms above 1.5x it is warned: a possible false fixed point).
  double outer_best_rms_percent = 0;
  // Full transport: the rms at the outer iteration's fixed point, before the independent last
  // steps (FullTransportOptions::independent_steps; rms_error_percent is at the estimate, on the
  // last step's Monte Carlo).
  double fixed_point_rms_percent = 0;
  int independent_steps_taken = 0;  // full transport: of FullTransportOptions::independent_steps (one off its reach is not)
};

struct FitResult {
  std::array<ChannelResult, 3> channels;
  Method method = Method::LevenbergMarquardt;
  Weighting weighting = Weighting::Poisson;
  size_t pixels_used = 0;
  int binning = 1;  // full transport: pixels averaged binning x binning before the fit (pixels_used counts the blocks)
  double seconds = 0;
  int reweighting_rounds = 0;
  int evaluations = 0;  // device evaluations (each: profile + reduction over every masked pixel)
  std::vector<std::string> warnings;
  std::string transport = "single";  // the model fitted: "single" scattering or "full" (all orders)
  std::string transport_why;         // --transport auto: why that one
  uint64_t monte_carlo_photons = 0;  // full transport: photons simulated in all
  // Full transport from its start grid (none: a given start): the photons per node its last
  // coarse grid ran at (the close channels' nodes run again: 4x), and per channel the first coarse grid's best cost of the other sign of g
  // over its best (not finite: a sign without a finite cost). Where a channel's is below the
  // close-to-call bar that channel's grids ran again at more photons (ran_again: some channel's
  // did; of its coarse grid the nodes near either sign's best), and other_sign_cost_ratio_again
  // is that grid's (NaN for a channel not run again). fine_photons_per_medium: per channel the
  // finer grid's around the first start (2x the coarse grid's; the other sign's finer grid at
  // half that), at the higher photons only for a channel that was close.
  struct StartGrid {
    uint64_t coarse_photons_per_medium = 0;
    std::array<double, 3> other_sign_cost_ratio{};
    bool ran_again = false;
    std::array<double, 3> other_sign_cost_ratio_again{};
    std::array<uint64_t, 3> fine_photons_per_medium{};
  };
  std::optional<StartGrid> start_grid;
};

// Where a fit without the global start begins: options.start, else the scene's medium, else
// sigma 0.01, g 0.5 (both transports: `--start scene` means the same in each).
Medium start_medium(const FitOptions& options, const Scene& scene);

// The image and mask (1 = use) must match the model's camera.
FitResult fit_image(ForwardModel& model, const RgbImage& image, const std::vector<uint8_t>& mask, const FitOptions& options);
// The same, freeing the host image once it is on the device and its start profile taken: a
// full-resolution fit then holds the image once, not twice (6000 x 4000: 288 MB less).
FitResult fit_image(ForwardModel& model, RgbImage&& image, const std::vector<uint8_t>& mask, const FitOptions& options);

}  // namespace dilute::fit
