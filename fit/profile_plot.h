// The paper's Fig. 10: measured and fitted brightness profiles, radially outward from the
// source, per channel on a log axis, as a PNG (cairo).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "forward_model.h"

namespace dilute::fit {

struct RadialProfile {
  std::vector<double> rho_mm;                // bin centres (mean rho of the bin's pixels)
  std::vector<std::array<double, 3>> value;  // mean radiance per channel
  std::vector<double> pixels;                // pixels in each bin
};

// Mean of `image` over the used pixels in log-spaced rho bins around the scene's source.
RadialProfile radial_profile(const Scene& scene, const RgbImage& image, const std::vector<uint8_t>& mask, int bins = 120);

// Writes the plot atomically; throws OutputError naming the path.
void write_profile_plot(const std::string& path, const RadialProfile& measured, const RadialProfile& fitted,
                        const std::string& title);

}  // namespace dilute::fit
