// Synthetic photon noise: Poisson counts at the gain (mean and variance), a missing pixel
// (NaN) stays missing instead of becoming a zero the fit would use, same seed same image.
#include <gtest/gtest.h>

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

}  // namespace
}  // namespace dilute
