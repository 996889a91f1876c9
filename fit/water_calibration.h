// Calibration from a pure-water photograph (DESIGN.md §3, paper Eq. 3): the bulb's disk gives
// its radiance L per channel, hence I0 = pi r^2 L; the same disk seen through the medium is
// dimmed by e^{-sigma z_front}, which gives sigma-hat, the extinction's first guess.
#pragma once
#include <array>
#include <optional>
#include <string>
#include <vector>

#include "forward_model.h"

namespace dilute::fit {

struct BulbCalibration {
  Rgb water_radiance{};   // mean bulb radiance in water over the inner disk, W mm^-2 sr^-1
  Rgb medium_radiance{};  // the same pixels through the medium
  Rgb intensity{};        // far-field intensity I0 = pi r^2 L, W/sr
  Rgb sigma_hat{};        // mm^-1, least squares of -ln(E_medium / E_water) = sigma z_front
  size_t pixels = 0;      // disk pixels used (footprint within 0.8 r of the bulb's axis)
  std::vector<std::array<double, 3>> disk;  // per pixel: centre offset (dx, dy) from the bulb, z_front (mm)
  std::optional<Rgb> predicted_sigma_hat;   // what single scattering predicts for the fitted medium
};

// Needs a sphere source whose disk covers whole pixels. The images must match the camera.
// Throws InputError naming the file for an unusable disk (non-finite, non-positive, clipped).
BulbCalibration calibrate_bulb(const Scene& scene, const RgbImage& water, const std::string& water_path,
                               const RgbImage& medium, const std::string& medium_path);

// The sigma-hat that single scattering predicts for a medium: the disk pixels' model radiance
// (direct + light scattered into their lines of sight) over the bulb's radiance, fitted the same
// way. Eq. 3 ignores that in-scattered light, so even a single-scattering image gives a
// sigma-hat below sigma for a forward-scattering medium.
Rgb predict_sigma_hat(ForwardModel& model, const Medium& medium, const BulbCalibration& calibration);

struct FitResult;
// Measured against predicted sigma-hat: a shortfall is light the single-scattering model
// does not have (multiple scattering, paper §3.4), an excess a calibration mismatch.
void add_calibration_warnings(FitResult& result, const BulbCalibration& calibration);

}  // namespace dilute::fit
