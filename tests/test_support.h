// Shared by the tests: one Vulkan context for the whole binary, and scene builders.
#pragma once
#include <memory>

#include "scene.h"
#include "vulkan_context.h"

namespace dilute::testing {

vk::Context& context();

// The paper's tank with a point source at `source` and one medium in all three channels.
Scene point_scene(double sigma, double beta, double g, std::array<double, 3> source = {0, 150, 125});
Scene sphere_scene(double sigma, double beta, double g, double radius, std::array<int, 2> samples,
                   std::array<double, 3> source = {150, 150, 125});

// |a - b| / |b|, with 0 when both are 0.
double rel_error(double a, double b);

}  // namespace dilute::testing
