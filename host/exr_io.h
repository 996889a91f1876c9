// OpenEXR images: float32 RGB out (atomically); RGB in, half or float.
#pragma once
#include <string>

#include "forward_model.h"

namespace dilute {

void write_rgb_exr(const std::string& path, const RgbImage& image);
// Throws InputError naming the file (missing, not an EXR, no R/G/B channels...).
RgbImage read_rgb_exr(const std::string& path);

}  // namespace dilute
