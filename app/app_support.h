// Small helpers the command implementations share.
#pragma once
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <initializer_list>
#include <string>

#include "atomic_file.h"
#include "errors.h"
#include "forward_model.h"

namespace dilute::cmd {

// Every floating-point option takes this: CLI11's Range lets NaN through (each comparison is
// false), and an unchecked NaN or inf reached a fit that ran for minutes, or a silent default.
inline const CLI::Validator kFinite(
    [](std::string& s) -> std::string {
      char* end = nullptr;
      const double v = std::strtod(s.c_str(), &end);
      if (end == s.c_str() || !std::isfinite(v)) return "Value " + s + " is not a finite number";
      return "";
    },
    "FINITE");

// The whole text as a number (std::invalid_argument / out_of_range otherwise): std::stod alone
// reads a prefix, so "0.02,10" was 0.02 and "0.5:0.9" 0.5.
inline double whole_number(const std::string& text) {
  size_t used = 0;
  const double v = std::stod(text, &used);
  if (used != text.size()) throw std::invalid_argument("trailing characters");
  return v;
}
inline int whole_int(const std::string& text) {
  size_t used = 0;
  const int v = std::stoi(text, &used);
  if (used != text.size()) throw std::invalid_argument("trailing characters");
  return v;
}

// Refuses, before any work, an output path that cannot be written (check_output_path) or that
// is one of the inputs (inputs are never overwritten).
inline void check_output(const std::string& out, std::initializer_list<std::string> inputs) {
  check_output_path(out);
  std::error_code ec;
  for (const auto& in : inputs)
    if (!in.empty() && std::filesystem::exists(out, ec) && std::filesystem::equivalent(out, in, ec))
      throw Error(kExitUsage, out + ": is an input of this command; refusing to overwrite it");
}

inline void check_camera_size(const std::string& path, const RgbImage& img, const Scene& scene) {
  if (img.width != scene.camera.pixels[0] || img.height != scene.camera.pixels[1])
    throw InputError(path + ": is " + std::to_string(img.width) + " x " + std::to_string(img.height) +
                     " pixels, the scene's camera " + std::to_string(scene.camera.pixels[0]) + " x " +
                     std::to_string(scene.camera.pixels[1]));
}

// A rendering goes to a float32 EXR: radiance beyond its range would be written as inf (refused),
// and below its normal range loses bits until it is 0 (said). The source's units choose the scale.
inline void check_float32_range(const Scene& scene, const RgbImage& img) {
  size_t nonfinite = 0, positive = 0, subnormal = 0;
  for (const auto& ch : img.channel)
    for (float v : ch) {
      if (!std::isfinite(v)) ++nonfinite;
      else if (v > 0) ++positive, subnormal += v < FLT_MIN;
    }
  if (nonfinite > 0)
    throw Error(kExitUsage, scene.origin + ": " + std::to_string(nonfinite) +
                                " pixel values of the rendering exceed float32's range (3.4e38), the EXR's: give the source's "
                                "intensity in smaller units");
  const auto& I = scene.source.intensity;
  const bool shines = std::any_of(I.begin(), I.end(), [](double v) { return v > 0; });
  const bool lit = shines && (scene.effects.direct || scene.effects.multiple ||
                              (scene.effects.single && scene.medium &&
                               std::any_of(scene.medium->scattering.begin(), scene.medium->scattering.end(),
                                           [](double b) { return b > 0; })));
  if (positive == 0 && lit)
    std::fprintf(stderr, "dilute: warning: %s: every pixel of the rendering is 0, its radiance below float32's range (the "
                         "EXR's): larger intensity units lift it, unless the medium absorbs it all\n", scene.origin.c_str());
  else if (subnormal > positive / 100)
    std::fprintf(stderr, "dilute: warning: %s: %d %% of the rendering's positive pixel values lie below float32's normal range "
                         "(1.2e-38), with fewer than 24 bits: give the source's intensity in larger units\n",
                 scene.origin.c_str(), int(std::lround(100.0 * double(subnormal) / double(positive))));
}

}  // namespace dilute::cmd
