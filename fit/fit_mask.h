// Which pixels the fit uses: finite, non-negative, unclipped, away from the source, fully
// over the tank, and where the user's mask (if any) is nonzero.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "forward_model.h"

namespace dilute::fit {

struct MaskReport {
  std::vector<uint8_t> mask;  // 1 = used
  size_t used = 0, nonfinite = 0, negative = 0, clipped = 0, near_source = 0, outside_tank = 0, user_excluded = 0;
  std::string summary() const;
};

// exclude_mm: pixels whose footprint comes closer than this to the source (the bulb's disk and
// halo) are not used; user: nullptr or one byte per pixel (nonzero = use).
MaskReport build_mask(const Scene& scene, const RgbImage& image, const std::vector<uint8_t>* user, double exclude_mm);

// A user mask image: EXR (nonzero in any channel = use) or PNG (alpha where the image has
// transparency, else nonzero colour). Must match the camera.
std::vector<uint8_t> read_mask(const std::string& path, const Scene& scene);

}  // namespace dilute::fit
