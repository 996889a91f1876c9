// Multiple scattering in `dilute render`: the scene's "multiple" effect by the per-pixel Monte
// Carlo, and the "auto" decision of whether it matters at the requested tolerance.
#pragma once
#include <array>
#include <cstdint>
#include <string>

#include "forward_model.h"
#include "scene.h"
#include "vulkan_context.h"

namespace dilute::cmd {

struct MultipleOptions {
  uint64_t photons = uint64_t(1) << 22;  // per channel
  uint32_t seed = 1;
  double tolerance = 0.05;    // "auto": share of the energy single scattering may miss
  double exclude_mm = 5;      // "auto": the share counts rho >= this (the paper's measure)
  uint64_t probe_photons = uint64_t(1) << 18;
};

struct EffectsDecision {
  bool multiple = false;
  std::array<double, 3> share{}, share_se{};  // per channel: multiple / all orders at rho >= exclude_mm
  std::string why;                            // one line for the terminal and the EXR header
};

// "auto": a quick radial Monte Carlo per channel; multiple runs where the share, plus twice its
// standard error, exceeds the tolerance (erring towards simulating it).
EffectsDecision decide_multiple(vk::Context& ctx, const Scene& scene, const MultipleOptions& options);

// Adds all orders >= 2 to `image` (per pixel, per channel; equal channels share a run) and
// returns their standard error. Progress on a terminal; throws exit 130 on SIGINT.
RgbImage add_multiple_scattering(vk::Context& ctx, const Scene& scene, RgbImage& image, const MultipleOptions& options);

}  // namespace dilute::cmd
