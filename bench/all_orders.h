// Synthetic all-orders photographs of the tank for the issue-8 reports: the analytic single
// scattering plus the Monte Carlo's higher orders, and the photon noise of a good exposure.
#pragma once
#include <cstdint>

#include "forward_model.h"
#include "scene.h"
#include "vulkan_context.h"

namespace dilute::bench {

// Poisson noise at an exposure where the median lit pixel collects 1e4 photo-electrons (1 %).
void expose(RgbImage& img, uint64_t seed);
// Multiple scattering (orders >= 2) alone, from the radial Monte Carlo (forced collisions, each
// channel its own seed; 64 log bins from 2.7 pixels to the largest disc on the face, interpolated
// log-log at the pixel centres); NaN beyond it.
RgbImage multiple_only_image(vk::Context& ctx, Scene scene, const Medium& m, uint64_t photons, uint32_t seed);
// The float64 single scattering (and the bulb) plus multiple_only_image.
RgbImage all_orders_image(vk::Context& ctx, Scene scene, const Medium& m, uint64_t photons, uint32_t seed);

}  // namespace dilute::bench
