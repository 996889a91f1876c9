// Sensor noise for synthetic images: "gaussian:STD" (additive, in radiance units) or
// "poisson:GAIN" (photon counts N ~ Poisson(GAIN * E), pixel = N / GAIN).
#pragma once
#include <cstdint>
#include <string>

#include "forward_model.h"

namespace dilute {

struct NoiseModel {
  enum class Kind { None, Gaussian, Poisson } kind = Kind::None;
  double parameter = 0;
};

NoiseModel parse_noise(const std::string& spec);  // throws Error(kExitUsage) on a bad spec
// Deterministic for a seed; each row draws from its own stream.
void add_noise(RgbImage& image, const NoiseModel& noise, uint64_t seed);

}  // namespace dilute
