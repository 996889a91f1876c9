// The validity map's measure by two independent renderers: the GPU simulator (float32,
// collision next-event estimator, PCG) against bench/peers/track_length_mc (float64, CPU,
// track-length estimator integrated in closed form along each flight, mt19937_64). They
// share no code but the scene parser; they must agree within their standard errors.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "monte_carlo.h"
#include "test_support.h"
#include "track_length_mc.h"

namespace dilute {
namespace {

TEST(CrossCheck, TwoRenderersAgreeOnTheShareSingleScatteringMisses) {
  struct Point {
    double sigma, kappa, g;
  };
  double chi2 = 0;
  const Point pts[] = {{0.0005, 0, 0}, {0.005, 0.002, 0.9}, {0.03, 0, 0.5}, {0.02, 0.019, -0.5}};
  for (const Point& p : pts) {
    Scene s = testing::point_scene(p.sigma, p.sigma - p.kappa, p.g, {150, 150, 125});
    MonteCarloSettings set;
    set.photons = 1 << 20;
    set.bins = 16;
    set.rho_min_mm = 5;
    set.rho_max_mm = 150;
    const MonteCarloProfile gpu = run_monte_carlo(testing::context(), s, set);
    const peers::TrackLengthResult cpu = peers::track_length_mc(s, p.sigma, p.sigma - p.kappa, p.g, 5, 150, 1 << 20, 3);
    const double se = std::hypot(gpu.multiple_fraction_se, cpu.fraction_se);
    const double z = (gpu.multiple_fraction - cpu.fraction) / se;
    chi2 += z * z;
    std::printf("sigma %g kappa %g g %g: GPU %.5f +- %.2g, CPU %.5f +- %.2g (z %.2f)\n", p.sigma, p.kappa, p.g,
                gpu.multiple_fraction, gpu.multiple_fraction_se, cpu.fraction, cpu.fraction_se, z);
    EXPECT_LT(std::abs(z), 4.0) << "sigma " << p.sigma << " kappa " << p.kappa << " g " << p.g;
    EXPECT_LT(se, 0.05 * cpu.fraction) << "the check needs resolving power";
    // The absolute energies agree too (the share could agree with both wrong).
    const double e_gpu = [&] {
      double e = 0;
      for (int b = 0; b < set.bins; ++b) {
        const double r0 = gpu.rho_edges_mm[b], r1 = gpu.rho_edges_mm[b + 1];
        e += gpu.radiance[0][b] * M_PI * (r1 * r1 - r0 * r0);
      }
      return e;
    }();
    EXPECT_NEAR(e_gpu, cpu.single, 4 * cpu.single_se + 0.01 * cpu.single) << "single-scattering energy";
  }
  EXPECT_LT(chi2 / 4, 3.0);
}

}  // namespace
}  // namespace dilute
