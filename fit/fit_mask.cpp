#include "fit_mask.h"

#include <algorithm>
#include <cmath>

#include <cairo.h>

#include <cstring>
#include <fstream>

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
      if (ok && scene.pixel_distance_to_source_mm(i, j) < exclude_mm) ++r.near_source, ok = false;
      if (ok && user && !(*user)[k]) ++r.user_excluded, ok = false;
      r.mask[k] = ok;
      r.used += ok;
    }
  return r;
}

namespace {

bool is_png(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  char sig[8] = {};
  in.read(sig, 8);
  return in.gcount() == 8 && std::string(sig, 8) == std::string("\x89PNG\r\n\x1a\n", 8);
}

// PNG: the alpha channel where the image has any transparency, else nonzero grey/colour.
RgbImage read_png_mask(const std::string& path) {
  cairo_surface_t* png = cairo_image_surface_create_from_png(path.c_str());
  const cairo_status_t st = cairo_surface_status(png);
  if (st != CAIRO_STATUS_SUCCESS) {
    cairo_surface_destroy(png);
    throw InputError(path + ": cannot read the PNG mask (" + cairo_status_to_string(st) + ")");
  }
  cairo_surface_flush(png);
  RgbImage m;
  m.width = cairo_image_surface_get_width(png);
  m.height = cairo_image_surface_get_height(png);
  const int stride = cairo_image_surface_get_stride(png);
  const cairo_format_t fmt = cairo_image_surface_get_format(png);
  const unsigned char* data = cairo_image_surface_get_data(png);
  const size_t n = size_t(m.width) * m.height;
  for (auto& c : m.channel) c.assign(n, 0.0f);
  bool transparent = false;
  auto pixel = [&](int i, int j) -> uint32_t {
    const unsigned char* row = data + size_t(j) * stride;
    if (fmt == CAIRO_FORMAT_A8) return uint32_t(row[i]) << 24;
    if (fmt == CAIRO_FORMAT_A1) return ((row[i >> 3] >> (i & 7)) & 1u) ? 0xff000000u : 0u;
    uint32_t v;
    std::memcpy(&v, row + 4 * size_t(i), 4);
    return fmt == CAIRO_FORMAT_RGB24 ? (v | 0xff000000u) : v;
  };
  for (int j = 0; j < m.height && !transparent; ++j)
    for (int i = 0; i < m.width; ++i)
      if ((pixel(i, j) >> 24) != 0xffu) {
        transparent = true;
        break;
      }
  for (int j = 0; j < m.height; ++j)
    for (int i = 0; i < m.width; ++i) {
      const uint32_t v = pixel(i, j);
      m.channel[0][size_t(j) * m.width + i] = transparent ? float(v >> 24) : float(v & 0xffffffu);
    }
  cairo_surface_destroy(png);
  return m;
}

}  // namespace

std::vector<uint8_t> read_mask(const std::string& path, const Scene& scene) {
  RgbImage m = is_png(path) ? read_png_mask(path) : read_rgb_exr(path);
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
