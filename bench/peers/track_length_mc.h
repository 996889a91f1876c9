// A second, independent renderer for the validity map (issue 7): a CPU Monte Carlo in
// float64 with a *track-length* estimator - every flight scores the camera's in-scattering
// integrated analytically along its whole length (the annulus crossings of a line in closed
// form), where the GPU simulator scores next events at sampled collisions. Different
// estimator, precision, random numbers (std::mt19937_64) and code; the same physics (point
// source, HG, absorbing walls, the camera along -z). Bench and tests only.
#pragma once
#include <cstdint>

#include "scene.h"

namespace dilute::peers {

struct TrackLengthResult {
  double single = 0, multiple = 0;         // energy through the annulus, W sr^-1 (radiance x area)
  double single_se = 0, multiple_se = 0;
  double fraction = 0, fraction_se = 0;    // multiple / (single + multiple), batch means
  uint64_t photons = 0;
  double seconds = 0;
};

// Point source of the scene (its intensity channel 0), annulus rho0 <= rho <= rho1 about the
// source's z line (on the tank's face). 16 batches, each its own generator: reproducible.
TrackLengthResult track_length_mc(const Scene& scene, double sigma, double beta, double g, double rho0_mm, double rho1_mm,
                                  uint64_t photons, uint64_t seed, int threads = 2);

}  // namespace dilute::peers
