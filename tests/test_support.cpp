#include "test_support.h"

#include <cmath>

namespace dilute::testing {

vk::Context& context() {
  static vk::Context ctx;
  return ctx;
}

Scene point_scene(double sigma, double beta, double g, std::array<double, 3> source) {
  Scene s;
  s.origin = "test";
  s.source.position_mm = source;
  s.medium = Medium{{sigma, sigma, sigma}, {beta, beta, beta}, {g, g, g}};
  return s;
}

Scene sphere_scene(double sigma, double beta, double g, double radius, std::array<int, 2> samples,
                   std::array<double, 3> source) {
  Scene s = point_scene(sigma, beta, g, source);
  s.source.kind = Source::Kind::Sphere;
  s.source.radius_mm = radius;
  s.source.samples = samples;
  return s;
}

double rel_error(double a, double b) {
  if (a == b) return 0;
  return std::abs(a - b) / std::abs(b);
}

}  // namespace dilute::testing
