// Volumetric Monte Carlo of the tank (shaders/monte_carlo.comp): the radiance the camera sees,
// per radial bin or per pixel, split into single (first collision) and multiple (>= 2)
// scattering, with batch-mean standard errors, and the energy balance (escaped through the
// walls, absorbed by the medium, absorbed by the bulb).
#pragma once
#include <array>
#include <atomic>
#include <cmath>
#include <string>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <vector>

#include "scene.h"
#include "vulkan_context.h"

namespace dilute {

struct MonteCarloSettings {
  uint64_t photons = 1 << 20;
  uint32_t seed = 1;
  int channel = 0;            // R, G or B of the scene's medium
  int batches = 16;           // batch means for the standard errors
  int max_bounces = 3000;     // weight still alive there is tallied as `capped`
  int bins = 48;              // radial: log-spaced bins over [rho_min, rho_max], <= 64
  double rho_min_mm = 1, rho_max_mm = 140;
  // Tent bins: bin k is the hat-weighted mean around rho_min e^{k du}, du = log(rho_max /
  // rho_min) / bins (its hat spans the neighbouring centres; the last hat ends at rho_max), a
  // tally continuous in the collision's position (the full-transport fit differentiates it).
  bool tent = false;
  // Forced collisions (shaders/monte_carlo.glsl): no escape or roulette switches a photon's path
  // on and off, so a common-random-numbers run is continuous in the medium. Same expectation.
  bool forced = false;
  // With `forced`: each medium's photons fly and scatter as in its reference medium
  // (SweepMedium::sigma_ref, g_ref) and carry the likelihood ratio of their path in the medium
  // itself. Media that share a reference share their paths exactly, so the result is an
  // analytic (smooth) function of sigma, albedo and g around it: no wiggles from paths that
  // fork as g changes (what the full-transport fit needs at g ~ 0.9). Same expectation; the
  // variance grows as the medium leaves its reference.
  bool reference = false;
  // With `reference`: a sweep's media in consecutive groups of this many (each group sharing its
  // reference) traced along one path in the shader: the path's geometry is computed once for
  // the group, each medium's result bit for bit its own (e.g. the seven media of central
  // differences around a point; tangents are cheaper: docs/MONTE_CARLO.md). 1..8.
  int group = 1;
  // With `reference` (group 1): a sweep returns four profiles per medium - the medium's, then
  // the derivatives of its radiance (and batches) in log sigma, log beta and atanh g, tallied
  // along its paths (the score of each path: the limit of differencing media that share the
  // reference, its variance, none of its step error or cost). Their energy fields are 0.
  bool tangents = false;
  // Where the sampled medium's |g| >= camera_lobe_from_g + 0.05 this percentage of the turns
  // aims around the camera's direction, weighted back (shaders/monte_carlo.glsl, CAMERA_LOBE;
  // ramped in from 0 at |g| = camera_lobe_from_g, below which nothing changes): the camera's
  // tally is heavy-tailed there without it. Same expectation; 0: off. A lower start (0.3..0.95,
  // to a thousandth) buys smaller errors at g 0.6-0.9 for ~20 % more time per photon
  // (bench/monte_carlo_bench BM_CameraLobe); the fit's default stays at 0.9, where it is measured.
  int camera_lobe_percent = 10;
  double camera_lobe_from_g = 0.9;
  // A sweep's media may have beta up to this times sigma (1..1.2): no physical medium does, but
  // the full-transport fit's last steps are free to cross albedo 1 where a truth sits near it
  // (the bound censors the estimator there: docs/FULL_TRANSPORT.md, "The independent last
  // step"). The weights then grow at a collision: in a dilute tank a path still loses more at the
  // walls; where it does not, the sweep is refused as diverged (DivergedError).
  double max_albedo = 1;
  uint64_t photons_per_dispatch = 1 << 18;
  int points_per_dispatch = 4096;  // sweeps: media per dispatch (larger grids run in chunks)
  const std::atomic<bool>* stop = nullptr;                 // set (e.g. by SIGINT): stop after this dispatch
  std::function<void(uint64_t done, uint64_t total)> progress;  // after each dispatch
};

// Energy balance of a run, W (the source emits 4 pi I0 times the emission's mean).
struct MonteCarloEnergy {
  uint64_t photons = 0;  // simulated (fewer than asked if stopped)
  double emitted = 0, escaped = 0, absorbed = 0, capped = 0, bulb = 0;  // bulb: absorbed by the sphere source
  double escaped_se = 0, absorbed_se = 0, bulb_se = 0;
  double seconds = 0;
};

// The share of the emitted energy still in the medium after max_bounces orders (tallied as
// capped): above kCappedWarnShare the higher orders are incomplete, an underestimate (an
// optically thick medium: a random walk of more than ~3000 steps to reach a wall).
inline constexpr double kCappedWarnShare = 1e-3;
inline double capped_share(const MonteCarloEnergy& e) { return e.emitted > 0 ? e.capped / e.emitted : 0.0; }
// The warning line for a channel above kCappedWarnShare ("" below it); `what` lacks the energy.
inline std::string capped_warning(const MonteCarloEnergy& e, char channel, int orders, const std::string& what) {
  if (!(capped_share(e) > kCappedWarnShare)) return "";
  char buf[160];
  std::snprintf(buf, sizeof buf, "channel %c: %.3g %% of the emitted energy was still in the medium after %d scattering orders",
                channel, 100 * capped_share(e), orders);
  return buf + (": " + what + " lacks it (an underestimate; an optically thick medium)");
}

// Where the camera lobe weights the turns (MonteCarloSettings::camera_lobe_percent) the balance
// emitted = escaped + absorbed + bulb + capped holds in expectation only. Off by more than
// kBalanceWarnShare of the emitted energy and kBalanceWarnSe of its standard error, the weights
// are heavy-tailed: where g <= -0.95 keeps a path turning back hundreds of times, each turn a
// lobe turn at the lobe's share with a weight near 0 then, the expectation rests on the rare
// paths that took none (sigma 0.2 mm^-1, albedo 1, g -0.95, 2^16 photons: 1.9e-5 of 12.6 W
// escaped, its standard error 9.4e-6; docs/MONTE_CARLO.md). Without the lobe the balance holds
// per photon and this never fires.
inline constexpr double kBalanceWarnShare = 0.01, kBalanceWarnSe = 3;
inline double balance_miss(const MonteCarloEnergy& e) { return e.emitted - e.escaped - e.absorbed - e.bulb - e.capped; }
inline bool balance_broken(const MonteCarloEnergy& e) {
  const double miss = std::abs(balance_miss(e));
  const double se = std::sqrt(e.escaped_se * e.escaped_se + e.absorbed_se * e.absorbed_se + e.bulb_se * e.bulb_se);
  return e.emitted > 0 && miss > kBalanceWarnShare * e.emitted && miss > kBalanceWarnSe * se;
}
// The warning line for such a channel ("" otherwise); `what` is what the weights make unreliable.
inline std::string balance_warning(const MonteCarloEnergy& e, char channel, const std::string& what) {
  if (!balance_broken(e)) return "";
  char buf[200];
  std::snprintf(buf, sizeof buf, "channel %c: the energy balance misses %.3g %% of the emitted energy: the camera lobe's weights are "
                "heavy-tailed here (|g| near 1 in an optically thick medium), ", channel, 100 * balance_miss(e) / e.emitted);
  return buf + what + " and its standard errors are unreliable (far too low, likely), and more photons mend it only slowly";
}

struct MonteCarloProfile : MonteCarloEnergy {
  std::vector<double> rho_edges_mm;                 // bins + 1 (tent: the centres, bins of them)
  std::array<std::vector<double>, 2> radiance;      // [0] single, [1] multiple: W mm^-2 sr^-1 per bin
  std::array<std::vector<double>, 2> std_error;
  // The multiple scattering of each batch alone ([batch][bin], batches without photons empty):
  // errors of anything computed from several bins, with their correlation (a photon's path
  // crosses many bins).
  std::vector<std::vector<double>> batch_multiple;
  // Over all bins (area-weighted, i.e. energy through the annuli): multiple / (single +
  // multiple), the paper's Fig. 5 measure, with its batch-means (delta-method) error.
  double multiple_fraction = 0, multiple_fraction_se = 0;
};

struct MonteCarloImage : MonteCarloEnergy {
  int width = 0, height = 0, batches = 0;            // batches: fewer than asked where memory is short
  std::array<std::vector<double>, 2> radiance;       // [0] single (empty unless asked), [1] multiple; row-major
  std::array<std::vector<double>, 2> std_error;
};

struct SweepMedium {
  double sigma = 0, beta = 0, g = 0;  // mm^-1, mm^-1, HG
  double sigma_ref = 0, g_ref = 0;    // MonteCarloSettings::reference: the sampling medium (mm^-1, HG)
};

// Symmetric scene (point source, or a sphere whose emission is symmetric about z); the bins
// must lie on the tank's face (annulus areas are exact).
MonteCarloProfile run_monte_carlo(vk::Context& ctx, const Scene& scene, const MonteCarloSettings& settings);

// Many media in one dispatch (a sweep's points; the scene's own medium and settings.channel
// ignored, the source's intensity in settings.channel used): the same photon ids for each, so
// each result is bit for bit that of run_monte_carlo for that medium.
// With settings.tangents four profiles per medium (MonteCarloSettings::tangents).
std::vector<MonteCarloProfile> run_monte_carlo_sweep(vk::Context& ctx, const Scene& scene, const std::vector<SweepMedium>& media,
                                                     const MonteCarloSettings& settings);

// Any scene: the camera's pixels (footprint averages), multiple scattering and, with
// `single_too`, the first order as well. Needs 64-bit integer atomics on the device; refuses
// images whose tallies (pixels x orders x 4 batches or more, 8 bytes each) exceed one buffer.
MonteCarloImage run_monte_carlo_image(vk::Context& ctx, const Scene& scene, const MonteCarloSettings& settings,
                                      bool single_too);

}  // namespace dilute
