// Synthetic photon noise: Poisson counts at the gain (mean and variance), a missing pixel
// (NaN) stays missing instead of becoming a zero the fit would use, same seed same image.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "noise.h"

namespace dilute {
namespace {

TEST(Noise, PoissonHasTheGainsMeanAndVarianceAndKeepsMissingPixels) {
  RgbImage img;
  img.width = 500, img.height = 200;
  for (auto& c : img.channel) c.assign(100000, 2e-3f);
  img.channel[1][123] = std::nanf("");
  img.channel[1][124] = INFINITY;
  RgbImage b = img;
  add_noise(img, parse_noise("poisson:1e5"), 3);  // mean 200 counts
  add_noise(b, parse_noise("poisson:1e5"), 3);
  EXPECT_EQ(img.channel[0], b.channel[0]);
  EXPECT_TRUE(std::isnan(img.channel[1][123]));
  EXPECT_TRUE(std::isinf(img.channel[1][124]));
  double s = 0, s2 = 0;
  for (float v : img.channel[0]) s += v * 1e5, s2 += (v * 1e5) * (v * 1e5);
  const double mean = s / 1e5, var = s2 / 1e5 - mean * mean;
  EXPECT_NEAR(mean, 200, 4 * std::sqrt(200 / 1e5));
  EXPECT_NEAR(var / 200, 1, 0.03);
}

// HDR extremes: counts beyond long long (a 1e25 W/sr scene at a gain of 1e9: the render hung
// in libstdc++'s Poisson) and beyond double (radiance x gain = inf) come back finite and at the
// radiance (the Poisson's spread there, 1/sqrt(counts) < 3e-8, is below float32's rounding); a
// pixel far below one count is 0. (A hang fails by ctest's timeout.)
TEST(Noise, PoissonStaysFiniteAtAnyCount) {
  RgbImage img;
  img.width = 1000, img.height = 10;
  for (auto& c : img.channel) c.assign(10000, 0.0f);
  std::fill(img.channel[0].begin(), img.channel[0].end(), 1e25f);  // 1e34 counts at gain 1e9
  std::fill(img.channel[1].begin(), img.channel[1].end(), 1e-30f);  // 1e-21 counts
  std::fill(img.channel[2].begin(), img.channel[2].end(), 3e38f);   // x 1e300: an infinite count
  RgbImage b = img;
  add_noise(img, parse_noise("poisson:1e9"), 5);
  add_noise(b, parse_noise("poisson:1e300"), 5);
  for (size_t k = 0; k < 10000; ++k) {
    ASSERT_NEAR(img.channel[0][k], 1e25f, 1e25 * 1.2e-7);
    ASSERT_EQ(img.channel[1][k], 0.0f);
    ASSERT_TRUE(std::isfinite(b.channel[2][k]));
    ASSERT_NEAR(b.channel[2][k], 3e38f, 3e38 * 1.2e-7);
  }
}

}  // namespace
}  // namespace dilute
