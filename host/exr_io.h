// OpenEXR images: float32 RGB out (atomically); RGB in, half or float.
#pragma once
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "forward_model.h"

namespace dilute {

// `std_error` (optional): the image's standard error, written as the channels se.R, se.G, se.B;
// `comments`: a string attribute "comments" in the header (what was simulated and why);
// `effects`: the attribute kEffectsAttribute (what a rendering holds, e.g. "single,multiple").
void write_rgb_exr(const std::string& path, const RgbImage& image, const RgbImage* std_error = nullptr,
                   const std::string& comments = "", const std::string& effects = "");

// `dilute render` says which effects its image holds ("single", "direct", "multiple", comma
// separated), so that `dilute fit --transport auto` does not fit higher orders into a rendering
// that has none. A photograph has no such attribute: it holds every order.
inline constexpr const char* kEffectsAttribute = "dilute:effects";

// Throws InputError naming the file (missing, not an EXR, no R/G/B channels...).
// `warnings` (optional) receives what loads but may mislead (half floats below their normal range);
// `effects` (optional) the image's kEffectsAttribute if it has a valid one (one it cannot read
// is ignored, with a warning).
RgbImage read_rgb_exr(const std::string& path, std::vector<std::string>* warnings = nullptr,
                      std::optional<std::string>* effects = nullptr);
// The largest image read (1e8 pixels: 1.2 GB as float RGB), checked before allocating.
constexpr double kMaxImagePixels = 1e8;
// The same from bytes in memory; `origin` names them in errors (the fuzzer's entry point,
// with a smaller bound so that it spends its time on parsing, not on zero-filling planes).
RgbImage read_rgb_exr_bytes(std::span<const uint8_t> bytes, const std::string& origin,
                            double max_pixels = kMaxImagePixels);

}  // namespace dilute
