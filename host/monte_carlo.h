// Volumetric Monte Carlo of the tank (shaders/monte_carlo.comp): the radiance the camera sees
// per radial bin, split into single (first collision) and multiple (>= 2) scattering, with
// batch-mean standard errors, and the energy balance (escaped through the walls, absorbed).
#pragma once
#include <array>
#include <atomic>
#include <string>
#include <cstdint>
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
  int bins = 48;              // log-spaced radial bins over [rho_min, rho_max], <= 64
  double rho_min_mm = 1, rho_max_mm = 140;
  uint64_t photons_per_dispatch = 1 << 18;
  const std::atomic<bool>* stop = nullptr;                 // set (e.g. by SIGINT): stop after this dispatch
  std::function<void(uint64_t done, uint64_t total)> progress;  // after each dispatch
};

struct MonteCarloProfile {
  std::vector<double> rho_edges_mm;                 // bins + 1
  std::array<std::vector<double>, 2> radiance;      // [0] single, [1] multiple: W mm^-2 sr^-1 per bin
  std::array<std::vector<double>, 2> std_error;
  uint64_t photons = 0;                             // simulated (fewer than asked if stopped)
  double emitted = 0, escaped = 0, absorbed = 0, capped = 0;  // W (source power 4 pi I0)
  double escaped_se = 0, absorbed_se = 0;
  // Over all bins (area-weighted, i.e. energy through the annuli): multiple / (single +
  // multiple), the paper's Fig. 5 measure, with its batch-means (delta-method) error.
  double multiple_fraction = 0, multiple_fraction_se = 0;
  double seconds = 0;
};

// Point source, symmetric scene; bins must lie on the tank's face (annulus areas are exact).
MonteCarloProfile run_monte_carlo(vk::Context& ctx, const Scene& scene, const MonteCarloSettings& settings);

}  // namespace dilute
