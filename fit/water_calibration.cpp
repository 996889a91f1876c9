#include "water_calibration.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "errors.h"

namespace dilute::fit {

namespace {
// The largest half float: an HDR merge saved as half clips there (a float channel may hold
// more: a bulb in camera units above 65504 is not clipped).
constexpr float kHalfMax = 65504.0f;
bool at_half_ceiling(const RgbImage& img, int c, float v) { return img.half[c] && v >= kHalfMax; }
}  // namespace

BulbCalibration calibrate_bulb(const Scene& scene, const RgbImage& water, const std::string& water_path,
                               const RgbImage& medium, const std::string& medium_path) {
  if (scene.source.kind != Source::Kind::Sphere)
    throw Error(kExitUsage, scene.origin + ": --water needs a sphere source (a point source shows no disk to calibrate on)");
  const auto& cam = scene.camera;
  for (const auto* img : {&water, &medium})
    if (img->width != cam.pixels[0] || img->height != cam.pixels[1])
      throw InputError((img == &water ? water_path : medium_path) + ": is " + std::to_string(img->width) + " x " +
                       std::to_string(img->height) + " pixels, the scene's camera " + std::to_string(cam.pixels[0]) +
                       " x " + std::to_string(cam.pixels[1]));
  const double p = cam.mm_per_pixel, r = scene.source.radius_mm;
  const auto& sp = scene.source.position_mm;
  // Inner disk: away from the limb, where the pixel straddles the rim and the halo.
  const double inner = 0.8 * r;
  BulbCalibration cal;
  Rgb sum_w{}, sum_m{}, zz{}, zl{};
  const int i0 = std::max(0, int(std::floor((sp[0] - inner - cam.origin_mm[0]) / p)));
  const int i1 = std::min(cam.pixels[0] - 1, int(std::ceil((sp[0] + inner - cam.origin_mm[0]) / p)));
  const int j0 = std::max(0, int(std::floor((sp[1] - inner - cam.origin_mm[1]) / p)));
  const int j1 = std::min(cam.pixels[1] - 1, int(std::ceil((sp[1] + inner - cam.origin_mm[1]) / p)));
  for (int j = j0; j <= j1; ++j)
    for (int i = i0; i <= i1; ++i) {
      const double x0 = cam.origin_mm[0] + i * p - sp[0], y0 = cam.origin_mm[1] + j * p - sp[1];
      const double fx = std::max(std::abs(x0), std::abs(x0 + p)), fy = std::max(std::abs(y0), std::abs(y0 + p));
      if (std::hypot(fx, fy) > inner) continue;
      const size_t k = size_t(j) * cam.pixels[0] + i;
      const double rho = std::hypot(x0 + 0.5 * p, y0 + 0.5 * p);
      const double z_front = sp[2] - std::sqrt(r * r - rho * rho);  // depth of the bulb's front surface
      for (int c = 0; c < 3; ++c) {
        const float w = water.channel[c][k], m = medium.channel[c][k];
        if (!std::isfinite(w) || !(w > 0) || at_half_ceiling(water, c, w))
          throw InputError(water_path + ": bulb pixel (" + std::to_string(i) + ", " + std::to_string(j) + ") is " +
                           (std::isfinite(w) ? (w > 0 ? "clipped" : "not positive") : "not finite") +
                           ": the water image must show the bulb unclipped");
        if (!std::isfinite(m) || !(m > 0) || at_half_ceiling(medium, c, m))
          throw InputError(medium_path + ": bulb pixel (" + std::to_string(i) + ", " + std::to_string(j) + ") is " +
                           (std::isfinite(m) ? (m > 0 ? "clipped" : "not positive") : "not finite") +
                           ": the bulb must be seen through the medium for --water");
        sum_w[c] += w, sum_m[c] += m;
        const double l = -std::log(double(m) / double(w));
        zz[c] += z_front * z_front, zl[c] += z_front * l;
      }
      cal.disk.push_back({x0 + 0.5 * p, y0 + 0.5 * p, z_front});
      ++cal.pixels;
    }
  if (cal.pixels == 0)
    throw InputError(water_path + ": the bulb (radius " + std::to_string(r) + " mm) covers no whole pixel of " +
                     std::to_string(p) + " mm inside 0.8 of its radius; --water needs a resolved bulb");
  for (int c = 0; c < 3; ++c) {
    cal.water_radiance[c] = sum_w[c] / double(cal.pixels);
    cal.medium_radiance[c] = sum_m[c] / double(cal.pixels);
    cal.intensity[c] = std::numbers::pi * r * r * cal.water_radiance[c];
    cal.sigma_hat[c] = std::max(0.0, zl[c] / zz[c]);
  }
  return cal;
}

}  // namespace dilute::fit

#include "estimator.h"

namespace dilute::fit {

Rgb predict_sigma_hat(ForwardModel& model, const Medium& m, const BulbCalibration& cal) {
  const Scene& sc = model.scene();
  const double r = sc.source.radius_mm, zs = sc.source.position_mm[2];
  std::vector<std::array<double, 2>> offsets;
  for (const auto& d : cal.disk) offsets.push_back({d[0], d[1]});
  model.set_medium(m, false);
  const auto lines = model.trace(offsets);
  Rgb zz{}, zl{}, out{};
  for (size_t k = 0; k < lines.size(); ++k) {
    const double rho = std::max(std::hypot(cal.disk[k][0], cal.disk[k][1]), 1e-6 * r), z = cal.disk[k][2];
    for (int c = 0; c < 3; ++c) {
      const double L = sc.source.intensity[c] / (std::numbers::pi * r * r);
      const double scattered =
          m.scattering[c] * sc.source.intensity[c] * std::exp(-m.extinction[c] * std::hypot(rho, zs)) * lines[k].q[c] / rho;
      const double ratio = std::exp(-m.extinction[c] * z) + scattered / L;
      zz[c] += z * z, zl[c] -= z * std::log(ratio);
    }
  }
  for (int c = 0; c < 3; ++c) out[c] = std::max(0.0, zl[c] / zz[c]);
  return out;
}

void add_calibration_warnings(FitResult& result, const BulbCalibration& cal) {
  if (!cal.predicted_sigma_hat) return;
  const char* names[3] = {"R", "G", "B"};
  for (int c = 0; c < 3; ++c) {
    const double want = (*cal.predicted_sigma_hat)[c];
    if (!(want > 0)) continue;
    const double ratio = cal.sigma_hat[c] / want;
    char buf[480];
    if (ratio < 0.95) {
      std::snprintf(buf, sizeof buf,
                    "channel %s: the bulb's dimming gives extinction %.5g mm^-1, %.0f %% below what single scattering "
                    "predicts for the fit (%.5g): more light reaches the camera than the model has - multiple "
                    "scattering (paper §3.4: the concentration may be too high)",
                    names[c], cal.sigma_hat[c], 100 * (1 - ratio), want);
      result.warnings.push_back(buf);
    } else if (ratio > 1.05) {
      std::snprintf(buf, sizeof buf,
                    "channel %s: the bulb's dimming gives extinction %.5g mm^-1, %.0f %% above what the fit predicts "
                    "(%.5g): check that the water image shows the same bulb at the same exposure",
                    names[c], cal.sigma_hat[c], 100 * (ratio - 1), want);
      result.warnings.push_back(buf);
    }
  }
}

}  // namespace dilute::fit
