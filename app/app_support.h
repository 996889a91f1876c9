// Small helpers the command implementations share.
#pragma once
#include <CLI/CLI.hpp>

#include <cmath>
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

}  // namespace dilute::cmd
