// Peer (a): what a user would write instead of dilute - the single-scattering line integral
// of a point source as a plain float64 loop along the line of sight z with a fixed composite
// Simpson rule, the phase function in cos(a), no change of variable. Templated on the number
// type so that Ceres can differentiate it (peer b). Bench only.
#pragma once
#include <cmath>
#include <numbers>

namespace dilute::peers {

struct LineGeometry {
  double rho;        // distance of the line of sight from the source's z axis, mm
  double source_z;   // source depth, mm
  double depth;      // tank depth, mm
};

// Radiance of one line of sight: beta I0 int e^{-sigma (d + z)} P(g, a) / d^2 dz over [0, D],
// d = distance to the source, cos a = (z_s - z) / d. `intervals` must be even.
template <class T>
T scalar_radiance(const T& sigma, const T& beta, const T& g, double intensity, const LineGeometry& L, int intervals) {
  using std::exp;
  using std::sqrt;
  const double h = L.depth / intervals;
  T sum = T(0.0);
  const T one_minus_g2 = 1.0 - g * g, one_plus_g2 = 1.0 + g * g;
  for (int k = 0; k <= intervals; ++k) {
    const double z = k * h, w = (k == 0 || k == intervals) ? 1.0 : (k % 2 ? 4.0 : 2.0);
    const double d2 = L.rho * L.rho + (z - L.source_z) * (z - L.source_z), d = std::sqrt(d2);
    const double cos_a = (L.source_z - z) / d;
    const T den = one_plus_g2 - 2.0 * g * cos_a;
    const T phase = one_minus_g2 / (4.0 * std::numbers::pi * den * sqrt(den));
    sum += w * exp(-sigma * (d + z)) * phase / d2;
  }
  return beta * intensity * sum * (h / 3.0);
}

}  // namespace dilute::peers
