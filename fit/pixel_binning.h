// Averaging k x k blocks of pixels into one: the same photograph seen by a camera with k times
// larger pixels (the forward model averages over a pixel's footprint, so the block mean is
// exactly what that camera records). The full-transport fit holds ~200 bytes per used pixel;
// binning keeps a full-resolution photograph within memory at no cost in the radial profile.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

#include "forward_model.h"
#include "scene.h"

namespace dilute::fit {

struct BinnedImage {
  int factor = 1;              // k
  Scene scene;                 // camera: pixels / k (remainder rows and columns dropped), mm_per_pixel x k
  RgbImage image;              // block means
  std::vector<uint8_t> mask;   // a block is used only if all its pixels are (and its mean is finite)
};

// The smallest k with (used pixels) / k^2 <= max_pixels (1 when they already fit).
int binning_factor(size_t used_pixels, size_t max_pixels);

BinnedImage bin_pixels(const Scene& scene, const RgbImage& image, const std::vector<uint8_t>& mask, int k);

}  // namespace dilute::fit
