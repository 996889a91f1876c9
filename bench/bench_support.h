// Shared by the benchmarks: one Vulkan context, and the paper's tank with a milk-like medium
// seen by a camera over the tank's width.
#pragma once
#include "scene.h"
#include "vulkan_context.h"

namespace dilute::bench {

inline vk::Context& context() {
  static vk::Context ctx;
  return ctx;
}

inline Scene tank_scene(int width, int height, double intensity = 1) {
  Scene s;
  s.origin = "bench";
  s.source.position_mm = {0, 150, 125};
  s.source.intensity = {intensity, intensity, intensity};
  s.medium = Medium{{0.0091, 0.0110, 0.0140}, {0.0089, 0.0107, 0.0136}, {0.90, 0.88, 0.85}};
  s.camera.pixels = {width, height};
  s.camera.mm_per_pixel = 300.0 / width;
  s.camera.origin_mm = {0, 150 - 0.5 * height * s.camera.mm_per_pixel};
  return s;
}

}  // namespace dilute::bench
