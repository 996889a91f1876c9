#include "fit_mask.h"

#include <algorithm>
#include <cmath>

#include "errors.h"
#include "exr_io.h"

namespace dilute::fit {

std::string MaskReport::summary() const {
  return std::to_string(used) + " pixels used; excluded: " + std::to_string(nonfinite) + " non-finite, " +
         std::to_string(negative) + " negative, " + std::to_string(clipped) + " clipped, " + std::to_string(near_source) +
         " near the source, " + std::to_string(outside_tank) + " outside the tank, " + std::to_string(user_excluded) +
         " by the user's mask";
}

MaskReport build_mask(const Scene& scene, const RgbImage& img, const std::vector<uint8_t>* user, double exclude_mm) {
  const auto& cam = scene.camera;
  const size_t n = size_t(img.width) * img.height;
  MaskReport r;
  r.mask.assign(n, 0);
  // Clipped: the channel's maximum repeated on several pixels is a sensor ceiling, not light.
  float clip[3];
  for (int c = 0; c < 3; ++c) {
    float mx = -INFINITY;
    size_t count = 0;
    for (float v : img.channel[c])
      if (std::isfinite(v)) {
        if (v > mx) mx = v, count = 1;
        else if (v == mx) ++count;
      }
    // (symmetric images repeat values in pairs and quads: a ceiling covers many pixels)
    clip[c] = count >= std::max<size_t>(32, img.channel[c].size() / 10000) && mx > 0 ? mx : INFINITY;
  }
  const double p = cam.mm_per_pixel, W = scene.tank.size_mm[0], H = scene.tank.size_mm[1];
  const auto& sp = scene.source.position_mm;
  for (int j = 0; j < img.height; ++j)
    for (int i = 0; i < img.width; ++i) {
      const size_t k = size_t(j) * img.width + i;
      const double x0 = cam.origin_mm[0] + i * p, y0 = cam.origin_mm[1] + j * p;
      bool ok = true;
      bool finite = true, negative = false, clipped = false;
      for (int c = 0; c < 3; ++c) {
        float v = img.channel[c][k];
        finite = finite && std::isfinite(v);
        negative = negative || v < 0;
        clipped = clipped || v >= clip[c];
      }
      if (!finite) ++r.nonfinite, ok = false;
      else if (negative) ++r.negative, ok = false;
      else if (clipped) ++r.clipped, ok = false;
      if (ok && (x0 < 0 || y0 < 0 || x0 + p > W || y0 + p > H)) ++r.outside_tank, ok = false;
      if (ok) {
        const double nx = std::max({x0 - sp[0], sp[0] - (x0 + p), 0.0});
        const double ny = std::max({y0 - sp[1], sp[1] - (y0 + p), 0.0});
        if (std::hypot(nx, ny) < exclude_mm) ++r.near_source, ok = false;
      }
      if (ok && user && !(*user)[k]) ++r.user_excluded, ok = false;
      r.mask[k] = ok;
      r.used += ok;
    }
  return r;
}

std::vector<uint8_t> read_mask(const std::string& path, const Scene& scene) {
  RgbImage m = read_rgb_exr(path);
  if (m.width != scene.camera.pixels[0] || m.height != scene.camera.pixels[1])
    throw InputError(path + ": mask is " + std::to_string(m.width) + " x " + std::to_string(m.height) +
                     " pixels, the scene's camera " + std::to_string(scene.camera.pixels[0]) + " x " +
                     std::to_string(scene.camera.pixels[1]));
  std::vector<uint8_t> out(size_t(m.width) * m.height);
  size_t on = 0;
  for (size_t k = 0; k < out.size(); ++k) {
    out[k] = m.channel[0][k] != 0 || m.channel[1][k] != 0 || m.channel[2][k] != 0;
    on += out[k];
  }
  if (on == 0) throw InputError(path + ": the mask is empty (no nonzero pixel)");
  return out;
}

}  // namespace dilute::fit
