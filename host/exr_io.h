// OpenEXR images: float32 RGB out (atomically); RGB in, half or float.
#pragma once
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "forward_model.h"

namespace dilute {

// `std_error` (optional): the image's standard error, written as the channels se.R, se.G, se.B;
// `comments`: a string attribute "comments" in the header (what was simulated and why).
void write_rgb_exr(const std::string& path, const RgbImage& image, const RgbImage* std_error = nullptr,
                   const std::string& comments = "");
// Throws InputError naming the file (missing, not an EXR, no R/G/B channels...).
// `warnings` (optional) receives what loads but may mislead (half floats below their normal range).
RgbImage read_rgb_exr(const std::string& path, std::vector<std::string>* warnings = nullptr);
// The largest image read (1e8 pixels: 1.2 GB as float RGB), checked before allocating.
constexpr double kMaxImagePixels = 1e8;
// The same from bytes in memory; `origin` names them in errors (the fuzzer's entry point,
// with a smaller bound so that it spends its time on parsing, not on zero-filling planes).
RgbImage read_rgb_exr_bytes(std::span<const uint8_t> bytes, const std::string& origin,
                            double max_pixels = kMaxImagePixels);

}  // namespace dilute
