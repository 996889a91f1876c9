// The test oracle: single scattering in float64 by globally adaptive Gauss-Kronrod (7-15) in
// the scattering angle a (DESIGN.md §2) - a different variable and a different rule from the
// shaders' graded Gauss-Legendre panels in tan(a/2).
#pragma once
#include <functional>

#include "scene.h"

namespace dilute::reference {

// Integral of f over [a, b] to |error| <= max(rel_tol |I|, abs_tol).
double integrate(const std::function<double(double)>& f, double a, double b, double rel_tol, double abs_tol = 0,
                 int max_intervals = 200000);

struct Channel {
  double sigma = 0, beta = 0, g = 0, intensity = 1;
};

// Phase function per steradian at scattering angle a: HG, or its N-term Legendre truncation.
double phase(const Channel& ch, int legendre_terms, double cos_a, double versine);

// Point source at depth zs in a tank of depth D: radiance at distance rho (mm) from its axis.
double point_radiance(const Channel& ch, int legendre_terms, double zs, double depth, double rho,
                      double rel_tol = 1e-13);

// point_radiance averaged over the annulus r0 <= rho <= r1 (area weights 2 pi rho; Gauss-
// Legendre, 12 nodes): a radial bin of the Monte Carlo.
double point_radiance_annulus(const Channel& ch, int legendre_terms, double zs, double depth, double r0, double r1,
                              double rel_tol = 1e-10);

// A scene's radiance in channel c at offset (dx, dy) mm from the source, for any source and
// the scene's effects ("single", "direct"). Sphere sources integrate the visible cap adaptively.
double scene_radiance(const Scene& scene, int c, double dx, double dy, double rel_tol = 1e-11);

}  // namespace dilute::reference
