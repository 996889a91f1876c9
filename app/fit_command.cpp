#include "fit_command.h"

#include <CLI/CLI.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <unistd.h>

#include "app_support.h"
#include "atomic_file.h"
#include "errors.h"
#include "estimator.h"
#include "exr_io.h"
#include "fit_mask.h"
#include "full_transport.h"
#include "forward_model.h"
#include "profile_plot.h"
#include "result_json.h"
#include "scene.h"
#include "vulkan_context.h"
#include "monte_carlo.h"
#include "water_calibration.h"

namespace dilute::cmd {

namespace {

// Whether single scattering holds at the estimate, in this scene: the Monte Carlo's share of
// the camera's energy at rho >= 5 mm carried by higher orders (the validity map's measure,
// docs/MONTE_CARLO.md); above 5 % the single-scattering fit is biased (docs/BIAS.md).
void check_higher_orders(vk::Context& ctx, const Scene& scene, fit::FitResult& result) {
  if (!scene.symmetric()) return;
  const double room = scene.face_disc_radius_mm();
  const double inner = std::max(5.0, scene.source.kind == Source::Kind::Sphere ? 1.2 * scene.source.radius_mm : 0.0);
  if (!(room > 1.5 * inner)) return;  // the source too close to a side for the measure
  MonteCarloSettings set;
  set.photons = 1 << 18;
  set.bins = 16;
  set.rho_min_mm = inner;
  set.rho_max_mm = room;
  for (int c = 0; c < 3; ++c) {
    auto& ch = result.channels[c];
    if (!(ch.scattering > 0)) continue;
    if (!std::isfinite(ch.extinction) || !std::isfinite(ch.scattering) || !std::isfinite(ch.g)) continue;
    const double sigma = std::clamp(ch.extinction, 1e-7, 10.0);
    set.channel = c;
    MonteCarloProfile mc;
    try {  // a check, not the result: its failure must not lose the fit
      mc = run_monte_carlo_sweep(ctx, scene, {{sigma, std::min(ch.scattering, sigma), std::clamp(ch.g, -0.999, 0.999)}}, set)[0];
    } catch (const Error& e) {
      result.warnings.push_back(std::string("channel ") + "RGB"[c] + ": the higher-order check did not run (" + e.what() + ")");
      continue;
    }
    ch.higher_order_share = mc.multiple_fraction, ch.higher_order_share_se = mc.multiple_fraction_se;
    if (mc.multiple_fraction > 0.05) {
      char buf[300];
      std::snprintf(buf, sizeof buf,
                    "channel %c: at this estimate the Monte Carlo puts %.0f %% of the camera's energy at rho >= %g mm in "
                    "higher orders, which the single-scattering model lacks: fitted to a photograph (all orders), the estimate "
                    "is biased (docs/BIAS.md)",
                    "RGB"[c], 100 * mc.multiple_fraction, inner);
      result.warnings.push_back(buf);
    }
  }
}

}  // namespace

CLI::App* add_fit_command(CLI::App& app, FitCommand& a) {
  auto* f = app.add_subcommand("fit", "Recover extinction, scattering and g per channel from an image");
  f->add_option("image", a.image, "HDR image (OpenEXR, R G B)")->required();
  f->add_option("--scene", a.scene, "Scene JSON: geometry, source, camera; its medium is the start")->required();
  f->add_option("-o,--output", a.output, "RESULT.json (the table is printed either way)");
  f->add_option("--method", a.method, "lm (default), nelder-mead (beta eliminated), paper (Eq. 6-7)")
      ->check(CLI::IsMember({"lm", "nelder-mead", "paper"}));
  f->add_option("--weighting", a.weighting, "poisson (default, photon noise), uniform (paper), relative")
      ->check(CLI::IsMember({"uniform", "poisson", "relative"}));
  f->add_option("--mask", a.mask, "Mask image (EXR or PNG): nonzero pixels (PNG: alpha, else grey) are used");
  f->add_option("--exclude-mm", a.exclude_mm,
                "Ignore pixels within this distance of the source's centre, mm (default: bulb radius + 3 pixels)")
                    ->check(kFinite);
  f->add_option("--water", a.water,
                "Pure-water image of the same set-up: the bulb's radiance gives I0 and sigma-hat (sphere source)");
  f->add_option("--residuals", a.residuals, "Write the residual image (data - fit) to this EXR");
  f->add_option("--plot", a.plot, "Measured and fitted radial profiles per channel, log axis (PNG)");
  f->add_option("--start", a.start,
                "grid: search (sigma, g) on the radial profile first; scene: start at the scene's medium; "
                "water: at sigma-hat from --water")
      ->check(CLI::IsMember({"grid", "scene", "water"}));
  f->add_option("--precision", a.precision, "Shader arithmetic (default fp64)")->check(CLI::IsMember({"fp32", "fp64"}));
  f->add_option("--quality", a.quality, "fast (fp32), balanced (fp64, the default), exact; --precision overrides")
      ->check(CLI::IsMember({"fast", "balanced", "exact"}));
  f->add_option("--transport", a.transport,
                "auto (default): full where the start predicts more than --transport-tolerance of higher orders, single "
                "scattering where not or where the image says it was rendered without them (dilute render's dilute:effects); "
                "single: single scattering; full: all orders, the Monte Carlo inside the fit (docs/FULL_TRANSPORT.md)")
      ->check(CLI::IsMember({"single", "full", "auto"}));
  f->add_option("--photons", a.photons, "Full transport: Monte Carlo photons per medium and evaluation (default 2^21)")
      ->check(CLI::Range(uint64_t(4096), uint64_t(1) << 31));
  f->add_option("--target-error", a.target_error_percent,
                "Full transport: refit each channel at more photons (up to --max-photons) until the model's Monte Carlo part "
                "of its standard error is below this, percent of sigma and beta (of g: this / 100)")
      ->check(CLI::Range(1e-3, 100.0))->check(kFinite);
  f->add_option("--max-photons", a.max_photons,
                "Full transport, --target-error: the most photons per medium and evaluation (default 2^25)")
      ->check(CLI::Range(uint64_t(4096), uint64_t(1) << 31));
  f->add_option("--max-pixels", a.max_pixels,
                "Full transport: above this many used pixels the image is fitted in k x k blocks, the smallest k that fits "
                "(default 2^20: ~200 MB; fewer: faster, the radial profile's detail near the source coarser)")
      ->check(CLI::Range(uint64_t(16), uint64_t(1) << 28));
  f->add_option("--independent-steps", a.independent_steps,
                "Full transport: last solves on Monte Carlos independent of the fit's seed, from its fixed point (default 1; "
                "0: the fixed point, whose value noise meets its own slope - docs/FULL_TRANSPORT.md)")
      ->check(CLI::Range(0, 4));
  f->add_flag("--bounded-albedo", a.bounded_albedo,
              "Full transport: the estimate censored at albedo 1 (default: the last steps free past 1, to 1.1, so that a "
              "truth near 1 is not biased up; an estimate above 1 is warned)");
  f->add_option("--mc-seed", a.mc_seed, "Full transport: the Monte Carlo's seed (the same for every iterate)");
  f->add_option("--transport-tolerance", a.transport_tolerance,
                "Auto: the share of the light at rho >= 5 mm that single scattering may miss (default 0.05)")
      ->check(CLI::Range(1e-6, 1.0))->check(kFinite);
  f->add_option("--device", a.device, "Vulkan device index (see `dilute devices`)");
  f->callback([f, &a] {
    a.precision_given = f->count("--precision") > 0;
    a.transport_given = f->count("--transport") > 0;
  });
  return f;
}

int run_fit(const FitCommand& a) {
  Scene scene = load_scene(a.scene);
  if (scene.effects.multiple || scene.effects.automatic)
    std::fprintf(stderr, "dilute: note: %s: the fit's model is single scattering (and the bulb's direct light); "
                         "the scene's \"multiple\"/\"auto\" effect is not fitted\n", a.scene.c_str());
  scene.effects.multiple = scene.effects.automatic = false;
  const bool sphere = scene.source.kind == Source::Kind::Sphere;
  // Refuse what cannot work before any image is read or device started.
  if (!scene.symmetric())
    throw Error(kExitUsage, a.scene + ": the fit needs a radially symmetric scene (a bulb's emission axis along z)");
  if (a.start == "water" && a.water.empty()) throw Error(kExitUsage, "--start water needs --water WATER.exr");
  if (!a.water.empty() && !sphere)
    throw Error(kExitUsage, a.scene + ": --water needs a sphere source (a point source shows no disk to calibrate on)");
  const double p = scene.camera.mm_per_pixel, r = sphere ? scene.source.radius_mm : 0.0;
  // The fit models scattered light only: the bulb's own disk (direct light) is never fitted.
  if (a.exclude_mm >= 0 && a.exclude_mm < r)
    throw Error(kExitUsage, "--exclude-mm " + std::to_string(a.exclude_mm) + " is inside the bulb (radius " +
                                std::to_string(r) + " mm): its disk is direct light, not scattering");
  // A point's own pixels (their footprints touch it, at distance 0) go with any distance above 0.
  if (!sphere && a.exclude_mm == 0)
    throw Error(kExitUsage, "--exclude-mm 0 would fit the pixels that touch the point source (a rendering holds 0 there, a "
                            "photograph the bulb): give a distance above 0");
  // The default auto, with a method other than Levenberg-Marquardt: single scattering (said in
  // transport_why; the fit's check of what it misses warns where that matters).
  std::string transport_mode = a.transport, why;
  if (!a.transport_given && a.method != "lm") {
    transport_mode = "single";
    why = "--method " + a.method + " fits single scattering only (the full transport is Levenberg-Marquardt's: --method lm)";
  }
  const bool transport = transport_mode != "single";
  if (transport && a.method != "lm")
    throw Error(kExitUsage, "--transport " + a.transport + " fits by Levenberg-Marquardt only (--method " + a.method + ")");
  for (const auto& out : {a.output, a.residuals, a.plot})
    if (!out.empty()) check_output(out, {a.image, a.scene, a.mask, a.water});

  std::vector<std::string> load_warnings;
  std::optional<std::string> rendered;  // the image's dilute:effects: a rendering's own account of what it holds
  RgbImage image = read_rgb_exr(a.image, &load_warnings, &rendered);
  check_camera_size(a.image, image, scene);
  const bool no_higher_orders = rendered && rendered->find("multiple") == std::string::npos;
  if (no_higher_orders && transport_mode == "auto") {
    transport_mode = "single";
    why = a.image + " says it holds no multiple scattering (" + kEffectsAttribute + " \"" + *rendered +
          "\", written by dilute render): fitted with single scattering";
  }
  if (no_higher_orders && transport_mode == "full")
    load_warnings.push_back(a.image + " says it holds no multiple scattering (" + kEffectsAttribute + " \"" + *rendered +
                            "\"): --transport full fits higher orders it does not have");
  std::vector<uint8_t> user;
  if (!a.mask.empty()) user = fit::read_mask(a.mask, scene);
  std::optional<fit::BulbCalibration> cal;
  if (!a.water.empty()) {
    RgbImage water = read_rgb_exr(a.water, &load_warnings);
    check_camera_size(a.water, water, scene);
    cal = fit::calibrate_bulb(scene, water, a.water, image, a.image);
    scene.source.intensity = cal->intensity;  // absolute beta from here on
  }
  const double excl = a.exclude_mm >= 0 ? a.exclude_mm : r + 3 * p;
  fit::MaskReport mask = fit::build_mask(scene, image, a.mask.empty() ? nullptr : &user, excl);
  if (mask.used == 0) throw InputError(a.image + ": no usable pixel (" + mask.summary() + ")");
  if (!scene.medium) scene.medium = Medium{{0.01, 0.01, 0.01}, {0.01, 0.01, 0.01}, {0.5, 0.5, 0.5}};

  vk::Context ctx(a.device < 0 ? std::nullopt : std::optional<uint32_t>(uint32_t(a.device)));
  Precision prec = a.precision == "fp64" ? Precision::FP64 : Precision::FP32;
  QuadratureSettings quad = default_quadrature(prec);
  if (!a.quality.empty()) {
    const QualityPreset preset = *quality_preset(a.quality);
    if (!a.precision_given) prec = preset.precision;
    quad = preset.precision == prec ? preset.quadrature : default_quadrature(prec);
  }
  ForwardModel fm(ctx, scene, prec, quad);
  fit::FitOptions opt;
  opt.method = a.method == "paper"         ? fit::Method::Paper
               : a.method == "nelder-mead" ? fit::Method::NelderMead
                                           : fit::Method::LevenbergMarquardt;
  opt.weighting = a.weighting == "uniform"    ? Weighting::Uniform
                  : a.weighting == "relative" ? Weighting::Relative
                                              : Weighting::Poisson;
  opt.global_start = a.start == "grid";
  if (a.start == "water") {
    Medium m = *scene.medium;
    for (int c = 0; c < 3; ++c) {
      m.extinction[c] = std::max(cal->sigma_hat[c], 1e-5);
      m.scattering[c] = 0.5 * m.extinction[c];
    }
    opt.start = m;
  }
  fit::FitResult result;
  std::optional<fit::RadialProfile> measured_profile;
  try {
    // Without residuals the host image is not needed once it is on the device (the plot's
    // measured profile is taken first): a full-resolution fit holds it once, not twice.
    if (!a.plot.empty()) measured_profile = fit::radial_profile(scene, image, mask.mask);
    const bool keep_image = !a.residuals.empty();
    const bool room = scene.face_disc_radius_mm() > 2 * excl + 3 * p;
    if (transport_mode == "auto" && !room)
      why = "full transport needs a disc on the tank's face around the source for its radial Monte Carlo (this scene's is " +
            std::to_string(scene.face_disc_radius_mm()) + " mm): fitted with single scattering";
    if (transport_mode == "full" || (transport_mode == "auto" && room)) {
      fit::FullTransportOptions ft;
      ft.photons = a.photons;
      ft.seed = a.mc_seed;
      ft.auto_tolerance = transport_mode == "auto" ? a.transport_tolerance : -1;
      ft.target_error_percent = a.target_error_percent;
      ft.max_photons = std::max(a.max_photons, a.photons);
      ft.max_pixels = size_t(a.max_pixels);
      ft.independent_steps = a.independent_steps;
      ft.free_albedo = !a.bounded_albedo;
      if (isatty(STDERR_FILENO))
        ft.progress = [](const std::string& line) { std::fprintf(stderr, "\r\033[K%s", line.c_str()); };
      result = fit::fit_full_transport(fm, image, mask.mask, opt, ft);
      if (ft.progress) std::fprintf(stderr, "\r\033[K");
      why = result.transport_why;
    }
    if (transport_mode != "full" && !(transport_mode == "auto" && room)) result.transport = "single";
    if (result.transport == "single") {
      result = keep_image ? fit::fit_image(fm, image, mask.mask, opt) : fit::fit_image(fm, std::move(image), mask.mask, opt);
      result.transport_why = why;
    }
  } catch (const InputError& e) {
    throw InputError(a.image + ": " + e.what());
  }
  result.warnings.insert(result.warnings.begin(), load_warnings.begin(), load_warnings.end());
  if (result.transport == "single") check_higher_orders(ctx, scene, result);
  if (cal) {
    Medium fitted = *scene.medium;
    for (int c = 0; c < 3; ++c) {
      fitted.extinction[c] = result.channels[c].extinction;
      fitted.scattering[c] = result.channels[c].scattering;
      fitted.g[c] = result.channels[c].g_defined ? result.channels[c].g : 0.0;
    }
    cal->predicted_sigma_hat = fit::predict_sigma_hat(fm, fitted, *cal);
    fit::add_calibration_warnings(result, *cal);
  }
  std::fputs(fit::result_table(result).c_str(), stdout);
  if (cal) std::fputs(fit::calibration_table(*cal).c_str(), stdout);
  std::printf("%s\n", mask.summary().c_str());
  if (!a.output.empty()) write_text_atomically(a.output, fit::result_json(result, cal ? &*cal : nullptr));
  if (a.residuals.empty() && a.plot.empty()) return kExitOk;
  Medium m;
  for (int c = 0; c < 3; ++c) {
    m.extinction[c] = result.channels[c].extinction;
    m.scattering[c] = result.channels[c].scattering;
    m.g[c] = result.channels[c].g_defined ? result.channels[c].g : 0.0;
  }
  RgbImage pred;
  std::vector<uint8_t> shown = mask.mask;  // the pixels the fitted model predicts
  std::string model_name = fit::method_name(opt.method);
  if (result.transport == "full") {
    // Single scattering plus a fresh Monte Carlo of the higher orders at the estimate (the
    // fit's seed; the most photons any channel ended at), over the pixels the full fit used.
    fit::FullTransportOptions ft;
    ft.photons = a.photons;
    for (const auto& ch : result.channels) ft.photons = std::max(ft.photons, ch.photons_per_evaluation);
    ft.seed = a.mc_seed;
    pred = fit::full_transport_prediction(fm, mask.mask, ft, m);
    for (size_t k = 0; k < shown.size(); ++k) shown[k] = shown[k] && std::isfinite(pred.channel[0][k]);
    if (!a.plot.empty()) measured_profile = fit::radial_profile(scene, image, shown);
    model_name += ", full transport";
  } else {
    fm.release_measurement();
    fm.set_medium(m, false);
    pred = fm.render(EvalPath::Auto);
  }
  if (!a.plot.empty())
    fit::write_profile_plot(a.plot, *measured_profile, fit::radial_profile(scene, pred, shown),
                            a.image + ": measured and fitted radial profiles (" + model_name + ")");
  if (a.residuals.empty()) return kExitOk;
  for (int c = 0; c < 3; ++c)
    for (size_t k = 0; k < pred.channel[c].size(); ++k)
      pred.channel[c][k] = shown[k] ? image.channel[c][k] - pred.channel[c][k] : 0.0f;
  write_rgb_exr(a.residuals, pred);
  return kExitOk;
}

}  // namespace dilute::cmd
