#include "result_json.h"

#include <cmath>
#include <cstdio>

#include <nlohmann/json.hpp>

namespace dilute::fit {

std::string result_json(const FitResult& r, const BulbCalibration* cal) {
  using nlohmann::json;
  json channels = json::array();
  const char* names[3] = {"R", "G", "B"};
  for (int c = 0; c < 3; ++c) {
    const ChannelResult& ch = r.channels[c];
    json u = {{"extinction", ch.sd_extinction}, {"scattering", ch.sd_scattering}};
    u["g"] = ch.g_defined ? json(ch.sd_g) : json(nullptr);
    if (r.transport == "full")  // the part of the above that the model's own Monte Carlo adds
      u["monte_carlo"] = {{"extinction", ch.sd_mc_extinction}, {"scattering", ch.sd_mc_scattering}, {"g", ch.sd_mc_g},
                          {"top_batch_share", ch.mc_top_batch_share},
                          {"slope", {{"extinction", ch.sd_slope_extinction}, {"scattering", ch.sd_slope_scattering}, {"g", ch.sd_slope_g}}}};
    json one = {{"name", names[c]},
                        {"extinction", ch.extinction},
                        {"scattering", ch.scattering},
                        {"absorption", std::max(ch.extinction - ch.scattering, 0.0)},
                        {"albedo", ch.extinction > 0 ? ch.scattering / ch.extinction : 0.0},
                        {"g", ch.g_defined ? json(ch.g) : json(nullptr)},
                        {"rms_error_percent", ch.rms_error_percent},
                        {"iterations", ch.iterations},
                        {"stopped", ch.stopped},
                        {"uncertainty", u},
                        {"higher_order_share", ch.higher_order_share ? json(*ch.higher_order_share) : json(nullptr)}};
    if (r.transport == "full") {
      one["monte_carlo_photons_per_evaluation"] = ch.photons_per_evaluation;
      one["outer_best_rms_percent"] = ch.outer_best_rms_percent;
      one["fixed_point_rms_percent"] = ch.fixed_point_rms_percent;
      one["independent_steps_taken"] = ch.independent_steps_taken;
    }
    channels.push_back(one);
  }
  json j = {{"channels", channels},
            {"units", "mm^-1 (extinction, scattering, absorption); g dimensionless"},
            {"method", method_name(r.method)},
            {"transport", r.transport},
            {"transport_why", r.transport_why},
            {"monte_carlo_photons", r.monte_carlo_photons},
            {"weighting", weighting_name(r.weighting)},
            {"pixels_used", r.pixels_used},
            {"binning", r.binning},
            {"reweighting_rounds", r.reweighting_rounds},
            {"evaluations", r.evaluations},
            {"seconds", r.seconds},
            {"warnings", r.warnings}};
  if (r.start_grid) {
    // Non-finite ratios (no finite cost of a sign) are null (said here, not left to the
    // serializer's habit).
    const auto ratios = [](const std::array<double, 3>& v) {
      json a = json::array();
      for (double x : v) a.push_back(std::isfinite(x) ? json(x) : json(nullptr));
      return a;
    };
    const FitResult::StartGrid& sg = *r.start_grid;
    j["start_grid"] = {{"coarse_photons_per_medium", sg.coarse_photons_per_medium},
                       {"other_sign_cost_ratio", ratios(sg.other_sign_cost_ratio)},
                       {"ran_again", sg.ran_again},
                       {"other_sign_cost_ratio_again", sg.ran_again ? ratios(sg.other_sign_cost_ratio_again) : json(nullptr)},
                       {"fine_photons_per_medium", sg.fine_photons_per_medium}};
  }
  if (cal) {
    auto rgb = [](const Rgb& v) { return json::array({v[0], v[1], v[2]}); };
    j["calibration"] = {{"bulb_radiance_water", rgb(cal->water_radiance)},
                        {"bulb_radiance_medium", rgb(cal->medium_radiance)},
                        {"intensity", rgb(cal->intensity)},
                        {"extinction_from_dimming", rgb(cal->sigma_hat)},
                        {"disk_pixels", cal->pixels},
                        {"extinction_from_dimming_predicted",
                         cal->predicted_sigma_hat ? rgb(*cal->predicted_sigma_hat) : json(nullptr)},
                        {"units", "radiance W mm^-2 sr^-1, intensity W/sr, extinction mm^-1 (paper Eq. 3)"}};
  }
  return j.dump(2) + "\n";
}

std::string result_table(const FitResult& r) {
  std::string out = "channel  extinction(mm^-1)      scattering(mm^-1)      g                  rms%   iters\n";
  const char* names[3] = {"R", "G", "B"};
  char buf[400];
  for (int c = 0; c < 3; ++c) {
    const ChannelResult& ch = r.channels[c];
    char g[64];
    if (ch.g_defined) std::snprintf(g, sizeof g, "%.5f+-%.1e", ch.g, ch.sd_g);
    else std::snprintf(g, sizeof g, "%-18s", "undefined");
    std::snprintf(buf, sizeof buf, "%-7s  %.6f+-%.1e  %.6f+-%.1e  %s  %6.3f %5d\n", names[c], ch.extinction, ch.sd_extinction,
                  ch.scattering, ch.sd_scattering, g, ch.rms_error_percent, ch.iterations);
    out += buf;
  }
  std::snprintf(buf, sizeof buf, "method %s, weighting %s, %zu pixels, %d device evaluations in %d weighting rounds, %.2f s\n",
                method_name(r.method), weighting_name(r.weighting), r.pixels_used, r.evaluations, r.reweighting_rounds, r.seconds);
  out += buf;
  if (r.transport == "full") {
    std::snprintf(buf, sizeof buf, "transport full: all orders (%.3g Monte Carlo photons); higher orders carry %.1f %%, %.1f %%, %.1f %% "
                  "of the light at rho >= 5 mm\n", double(r.monte_carlo_photons),
                  100 * r.channels[0].higher_order_share.value_or(0), 100 * r.channels[1].higher_order_share.value_or(0),
                  100 * r.channels[2].higher_order_share.value_or(0));
    out += buf;
    if (r.start_grid && r.start_grid->ran_again) {
      const auto& q = r.start_grid->other_sign_cost_ratio;
      const auto& a = r.start_grid->other_sign_cost_ratio_again;
      // A channel not run again has no second ratio: "-".
      std::array<std::string, 3> again;
      for (int c = 0; c < 3; ++c) {
        char v[32];
        std::snprintf(v, sizeof v, "%.3g", a[c]);
        again[c] = std::isnan(a[c]) ? "-" : v;
      }
      std::snprintf(buf, sizeof buf, "transport full: the start grid ran again at %llu photons per node (the first coarse grid's best "
                    "cost of the other sign of g over its best: R %.3g, G %.3g, B %.3g; again: %s, %s, %s), its finer "
                    "grids at R %llu, G %llu, B %llu\n",
                    static_cast<unsigned long long>(r.start_grid->coarse_photons_per_medium), q[0], q[1], q[2], again[0].c_str(),
                    again[1].c_str(), again[2].c_str(),
                    static_cast<unsigned long long>(r.start_grid->fine_photons_per_medium[0]),
                    static_cast<unsigned long long>(r.start_grid->fine_photons_per_medium[1]),
                    static_cast<unsigned long long>(r.start_grid->fine_photons_per_medium[2]));
      out += buf;
    }
    if (r.binning > 1) {
      std::snprintf(buf, sizeof buf, "transport full: the photograph fitted in blocks of %d x %d pixels (the model's memory)\n",
                    r.binning, r.binning);
      out += buf;
    }
  }
  if (!r.transport_why.empty()) out += "transport " + r.transport + " (auto): " + r.transport_why + "\n";
  for (const auto& w : r.warnings) out += "warning: " + w + "\n";
  return out;
}

std::string calibration_table(const BulbCalibration& c) {
  char buf[512];
  std::snprintf(buf, sizeof buf,
                "water calibration (%zu bulb pixels): I0 = %.6g %.6g %.6g W/sr; extinction from the bulb's dimming "
                "(Eq. 3) = %.6f %.6f %.6f mm^-1\n",
                c.pixels, c.intensity[0], c.intensity[1], c.intensity[2], c.sigma_hat[0], c.sigma_hat[1], c.sigma_hat[2]);
  std::string out = buf;
  if (c.predicted_sigma_hat) {
    const Rgb& s = *c.predicted_sigma_hat;
    std::snprintf(buf, sizeof buf, "  single scattering predicts %.6f %.6f %.6f mm^-1 for the fitted medium\n", s[0], s[1], s[2]);
    out += buf;
  }
  return out;
}

}  // namespace dilute::fit
