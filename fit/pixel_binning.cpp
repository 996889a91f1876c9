#include "pixel_binning.h"

#include <cmath>

namespace dilute::fit {

int binning_factor(size_t used_pixels, size_t max_pixels) {
  int k = 1;
  while (used_pixels > max_pixels * size_t(k) * size_t(k)) ++k;
  return k;
}

BinnedImage bin_pixels(const Scene& scene, const RgbImage& image, const std::vector<uint8_t>& mask, int k) {
  BinnedImage b;
  b.factor = k;
  b.scene = scene;
  const int w = image.width, bw = w / k, bh = image.height / k;
  b.scene.camera.pixels = {bw, bh};
  b.scene.camera.mm_per_pixel = scene.camera.mm_per_pixel * k;  // origin unchanged: block (0, 0) starts there
  b.image.width = bw, b.image.height = bh;
  for (auto& ch : b.image.channel) ch.assign(size_t(bw) * bh, 0.0f);
  b.mask.assign(size_t(bw) * bh, 0);
  const double n = double(k) * k;
  for (int J = 0; J < bh; ++J)
    for (int I = 0; I < bw; ++I) {
      bool used = true;
      double sum[3] = {0, 0, 0};
      for (int j = J * k; j < (J + 1) * k && used; ++j)
        for (int i = I * k; i < (I + 1) * k; ++i) {
          const size_t p = size_t(j) * w + i;
          if (!mask[p]) {
            used = false;
            break;
          }
          for (int c = 0; c < 3; ++c) sum[c] += image.channel[c][p];
        }
      const size_t q = size_t(J) * bw + I;
      for (int c = 0; c < 3; ++c) {
        const double m = sum[c] / n;
        b.image.channel[c][q] = used ? float(m) : 0.0f;
        used = used && std::isfinite(m);
      }
      b.mask[q] = used;
    }
  return b;
}

}  // namespace dilute::fit
