#include "full_transport_report.h"

#include <cairo.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "all_orders.h"
#include "atomic_file.h"
#include "errors.h"
#include "estimator.h"
#include "fit_mask.h"
#include "forward_model.h"
#include "full_transport.h"
#include "material_catalogue.h"
#include "png_canvas.h"
#include "scene.h"
#include "vulkan_context.h"

namespace dilute::bench {

namespace {

struct Case {
  std::string name;
  Medium medium;
};

Medium uniform_medium(double s, double k, double g) { return Medium{{s, s, s}, {s - k, s - k, s - k}, {g, g, g}}; }

// Eleven Table 1 media at their listed dilutions (two milks, espresso, soy milk, a wine, a
// beer, two juices, two shampoos, sea water) and four outside the table.
std::vector<Case> cases(const FullReportOptions& o) {
  std::vector<std::string> table =
      o.quick ? std::vector<std::string>{"Mission Bay Surface Water (1-2 hours)"}
              : std::vector<std::string>{"Milk (lowfat)", "Milk (regular)", "Coffee (espresso)", "Soy Milk (lowfat)", "Wine (chardonnay)",
                                         "Beer (yuengling)", "Apple Juice", "White Grapefruit Juice", "Shampoo (balancing)",
                                         "Head & Shoulders", "Mission Bay Surface Water (1-2 hours)"};
  std::vector<Case> outside = {{"outside 1: sigma 0.0005, g 0.95", uniform_medium(0.0005, 0, 0.95)},
                               {"outside 2: sigma 0.002, g -0.3", uniform_medium(0.002, 0, -0.3)},
                               {"outside 3: sigma 0.01, kappa 0.005, g 0.5", uniform_medium(0.01, 0.005, 0.5)},
                               {"outside 4: sigma 0.05, kappa 0.045, g 0.8", uniform_medium(0.05, 0.045, 0.8)}};
  if (o.quick) outside.resize(0);
  std::vector<Case> out;
  auto table_case = [](const std::string& n) {
    const Material& m = find_material(table1(), n);
    return Case{n + " (Table 1 dilution)", at_fraction(m, measured_fraction(m)).medium()};
  };
  if (!o.media.empty()) {
    for (const auto& n : o.media) {
      bool found = false;
      for (const auto& c : outside)
        if (c.name.rfind(n, 0) == 0) out.push_back(c), found = true;
      if (!found) out.push_back(table_case(n));
    }
    return out;
  }
  for (const auto& n : table) out.push_back(table_case(n));
  for (const auto& c : outside) out.push_back(c);
  return out;
}

// The disc the fits leave out around the source: --exclude-mm, or 3 pixels.
double excluded_mm(const FullReportOptions& o, const Scene& scene) {
  return o.exclude_mm >= 0 ? o.exclude_mm : 3 * scene.camera.mm_per_pixel;
}

Scene tank(const FullReportOptions& o) {
  Scene scene = load_scene(std::string(DILUTE_SOURCE_DIR) + "/examples/tank_centre.json");
  scene.camera.pixels = {o.pixels, o.pixels};
  scene.camera.mm_per_pixel = 300.0 / o.pixels;
  const double excl = excluded_mm(o, scene);
  // Above 0: the point's own pixel (rendered 0) is never fitted.
  if (!(excl > 0 && excl < 0.25 * 300))
    throw Error(kExitUsage, "--exclude-mm " + std::to_string(excl) + " must be above 0 and below 75 mm (the tank's inner half)");
  if (o.sphere_radius_mm > 0) {
    // The bulb inside the disc every report's mask leaves out around the source: the fitted
    // pixels see the medium, not the bulb.
    if (o.sphere_radius_mm >= excl)
      throw Error(kExitUsage, "--sphere-radius must be below the disc the report leaves out around the source (" + std::to_string(excl) +
                                  " mm here; --exclude-mm, default 3 pixels)");
    scene.source.kind = Source::Kind::Sphere;
    scene.source.radius_mm = o.sphere_radius_mm;
    scene.source.samples = {8, 8};
  }
  return scene;
}

Precision fit_precision(const FullReportOptions& o) { return o.fp32 ? Precision::FP32 : Precision::FP64; }

std::string source_name(const Scene& scene) {
  if (scene.source.kind == Source::Kind::Point) return "point source";
  char buf[80];
  std::snprintf(buf, sizeof buf, "sphere source r %.3g mm (%d x %d cap samples)", scene.source.radius_mm, scene.source.samples[0],
                scene.source.samples[1]);
  return buf;
}

double since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

struct Photo {
  RgbImage image;
  std::vector<uint8_t> mask;
};

Photo photograph(vk::Context& ctx, const Scene& scene, const Medium& truth, uint64_t photons, uint32_t mc_seed, uint64_t noise_seed,
                 double exclude_mm) {
  Photo p;
  p.image = all_orders_image(ctx, scene, truth, photons, mc_seed);
  expose(p.image, noise_seed);
  p.mask = fit::build_mask(scene, p.image, nullptr, exclude_mm).mask;
  return p;
}

// |sigma error| against the share of higher orders, single-scattering and full-transport fits.
void write_plot(const std::string& path, const std::vector<std::array<double, 4>>& pts, const std::string& source) {
  // pts: share, |error| single, |error| full, sd full (relative)
  const int W = 900, H = 600, left = 90, right = 30, top = 50, bottom = 70;
  PngCanvas canvas(W, H, "Full-transport and single-scattering fits of all-orders photographs");
  cairo_t* cr = canvas.cr();
  const double ly0 = -5, ly1 = 1;
  auto X = [&](double x) { return left + (W - left - right) * std::clamp(x, 0.0, 1.0); };
  auto Y = [&](double e) { return top + (H - top - bottom) * (ly1 - std::clamp(std::log10(std::max(e, 1e-5)), ly0, ly1)) / (ly1 - ly0); };
  cairo_set_source_rgb(cr, 0, 0, 0);
  cairo_set_line_width(cr, 1);
  cairo_rectangle(cr, left, top, W - left - right, H - top - bottom);
  cairo_stroke(cr);
  cairo_set_font_size(cr, 12);
  char buf[64];
  for (int t = 0; t <= 10; t += 2) {
    std::snprintf(buf, sizeof buf, "%d %%", t * 10);
    cairo_move_to(cr, X(t / 10.0) - 12, H - bottom + 18);
    cairo_show_text(cr, buf);
  }
  for (int e = int(ly0); e <= int(ly1); ++e) {
    std::snprintf(buf, sizeof buf, "1e%d", e);
    cairo_set_source_rgb(cr, 0, 0, 0);
    cairo_move_to(cr, 40, Y(std::pow(10.0, e)) + 4);
    cairo_show_text(cr, buf);
    cairo_set_source_rgba(cr, 0, 0, 0, e == -2 ? 0.5 : 0.15);
    cairo_move_to(cr, left, Y(std::pow(10.0, e)));
    cairo_line_to(cr, W - right, Y(std::pow(10.0, e)));
    cairo_stroke(cr);
  }
  cairo_set_source_rgb(cr, 0, 0, 0);
  cairo_move_to(cr, W / 2 - 200, H - 25);
  cairo_show_text(cr, "share of the light at rho >= 5 mm in higher orders (full fit's estimate)");
  cairo_move_to(cr, 10, top - 10);
  cairo_show_text(cr, ("|sigma error| (relative); bars: the full fit's reported standard error; line: 1 %; " + source).c_str());
  for (const auto& p : pts) {
    cairo_set_source_rgb(cr, 0.85, 0.1, 0.1);
    cairo_arc(cr, X(p[0]), Y(p[1]), 3.5, 0, 2 * M_PI);
    cairo_fill(cr);
    cairo_set_source_rgb(cr, 0.1, 0.2, 0.85);
    cairo_move_to(cr, X(p[0]), Y(std::max(p[2] - p[3], 1e-5)));
    cairo_line_to(cr, X(p[0]), Y(p[2] + p[3]));
    cairo_stroke(cr);
    cairo_arc(cr, X(p[0]), Y(p[2]), 3.5, 0, 2 * M_PI);
    cairo_fill(cr);
  }
  const char* names[2] = {"single-scattering fit", "full-transport fit"};
  const double colour[2][3] = {{0.85, 0.1, 0.1}, {0.1, 0.2, 0.85}};
  for (int k = 0; k < 2; ++k) {
    cairo_set_source_rgb(cr, colour[k][0], colour[k][1], colour[k][2]);
    cairo_move_to(cr, left + 12, top + 18 + 16 * k);
    cairo_show_text(cr, names[k]);
  }
  canvas.save(path);
}

}  // namespace

int run_full_transport(const FullReportOptions& o) {
  vk::Context ctx;
  Scene scene = tank(o);
  const auto list = cases(o);
  std::string csv =
      "medium,channel,share,sigma_true,beta_true,g_true,single_sigma_err,single_beta_err,single_g_err,single_seconds,"
      "full_sigma,full_beta,full_g,full_sigma_err,full_beta_err,full_g_err,sd_sigma,sd_beta,sd_g,sd_mc_sigma,sd_mc_beta,sd_mc_g,"
      "full_rms_percent,full_seconds,full_evaluations,full_photons,within,final_photons,mc_top_batch_share,outer_best_rms_percent,"
      "grid_photons_per_node,grid_ran_again,sd_slope_sigma,sd_slope_beta,sd_slope_g\n";
  std::vector<std::array<double, 4>> pts;
  std::printf("%dx%d camera, photographs %.3g photons per channel, fit %.3g photons per medium and evaluation, %s, fit in %s, "
              "rho < %.3g mm left out\n", o.pixels, o.pixels, double(o.truth_photons), double(o.photons), source_name(scene).c_str(),
              o.fp32 ? "float32" : "float64", excluded_mm(o, scene));
  std::printf("%-44s %s %6s | %-22s | %-40s | %s\n", "medium", "ch", "share", "single: sigma beta g err", "full: sigma beta g err (sd)",
              "time single / full");
  int n = 0, pass = 0, pass1sd = 0;
  std::array<int, 3> within1{}, within2{};  // per parameter (sigma, beta, g): |error| <= 1 and 2 reported sd
  char buf[1000];
  for (size_t i = 0; i < list.size(); ++i) {
    const Medium& truth = list[i].medium;
    scene.medium = truth;
    const size_t at = i + size_t(o.first_index);  // the seeds' index
    Photo ph = photograph(ctx, scene, truth, o.truth_photons, 100 + uint32_t(at), 7 + at, excluded_mm(o, scene));
    ForwardModel fm(ctx, scene, fit_precision(o), default_quadrature(fit_precision(o)));
    const uint32_t fit_seed = o.seed_per_medium ? 1 + uint32_t(at) : 1;
    if (o.self) {  // the fit's own model on its seed (which shares the fit's Monte Carlo noise: see full-seeds)
      fit::FullTransportOptions ft;
      ft.photons = o.photons, ft.camera_lobe_from_g = o.lobe_from_g, ft.max_albedo = o.max_albedo;
      ft.independent_steps = o.independent_steps, ft.fixed_point = !o.steps_only, ft.free_albedo = !o.bounded_albedo;
      ft.seed = fit_seed;
      ph.image = fit::full_transport_prediction(fm, ph.mask, ft, truth);
      expose(ph.image, 7 + at);
      for (size_t k = 0; k < ph.mask.size(); ++k) ph.mask[k] = ph.mask[k] && std::isfinite(ph.image.channel[0][k]);
    }
    fit::FitOptions opt;
    auto t0 = std::chrono::steady_clock::now();
    const fit::FitResult single = fit::fit_image(fm, ph.image, ph.mask, opt);
    const double t_single = since(t0);
    fit::FullTransportOptions ft;
    ft.photons = o.photons, ft.camera_lobe_from_g = o.lobe_from_g, ft.max_albedo = o.max_albedo;
    ft.independent_steps = o.independent_steps, ft.fixed_point = !o.steps_only, ft.free_albedo = !o.bounded_albedo;
    ft.seed = fit_seed;
    ft.target_error_percent = o.target_error_percent, ft.max_photons = std::max(o.max_photons, o.photons);
    if (o.verbose) ft.progress = [](const std::string& l) { std::fprintf(stderr, "%s\n", l.c_str()); };
    t0 = std::chrono::steady_clock::now();
    const fit::FitResult full = fit::fit_full_transport(fm, ph.image, ph.mask, opt, ft);
    const double t_full = since(t0);
    for (int c = 0; c < 3; ++c) {
      const auto& s = single.channels[c];
      const auto& f = full.channels[c];
      const double es[3] = {s.extinction / truth.extinction[c] - 1, s.scattering / truth.scattering[c] - 1, s.g - truth.g[c]};
      const double ef[3] = {f.extinction / truth.extinction[c] - 1, f.scattering / truth.scattering[c] - 1, f.g - truth.g[c]};
      const double sd[3] = {f.sd_extinction / truth.extinction[c], f.sd_scattering / truth.scattering[c], f.sd_g};
      const double tol[3] = {0.01, 0.01, 0.01};
      bool ok = true, ok1 = true;
      for (int k = 0; k < 3; ++k) {
        ok = ok && std::abs(ef[k]) <= std::max(tol[k], 2 * sd[k]);
        ok1 = ok1 && std::abs(ef[k]) <= std::max(tol[k], sd[k]);
        within1[k] += std::abs(ef[k]) <= sd[k];
        within2[k] += std::abs(ef[k]) <= 2 * sd[k];
      }
      ++n, pass += ok, pass1sd += ok1;
      const double share = f.higher_order_share.value_or(0);
      std::printf("%-44s %c  %5.1f%% | %+6.1f%% %+6.1f%% %+6.3f | %+6.2f%% (%.2f) %+6.2f%% (%.2f) %+6.3f (%.3f) %s | %.1f / %.1f s\n",
                  list[i].name.c_str(), "RGB"[c], 100 * share, 100 * es[0], 100 * es[1], es[2], 100 * ef[0], 100 * sd[0], 100 * ef[1],
                  100 * sd[1], ef[2], sd[2], ok ? "ok" : "MISS", t_single, t_full);
      std::snprintf(buf, sizeof buf,
                    "\"%s\",%c,%.4g,%.6g,%.6g,%.4g,%.4g,%.4g,%.4g,%.2f,%.6g,%.6g,%.5g,%.4g,%.4g,%.4g,%.3g,%.3g,%.3g,%.3g,%.3g,%.3g,%.3g,%.1f,%d,%.4g,%d,%llu,%.3f,%.3g,%llu,%d,%.3g,%.3g,%.3g\n",
                    list[i].name.c_str(), "RGB"[c], share, truth.extinction[c], truth.scattering[c], truth.g[c], es[0], es[1], es[2],
                    t_single, f.extinction, f.scattering, f.g, ef[0], ef[1], ef[2], sd[0], sd[1], sd[2],
                    f.sd_mc_extinction / truth.extinction[c], f.sd_mc_scattering / truth.scattering[c], f.sd_mc_g,
                    f.rms_error_percent, t_full, full.evaluations, double(full.monte_carlo_photons), int(ok),
                    (unsigned long long)f.photons_per_evaluation, f.mc_top_batch_share, f.outer_best_rms_percent,
                    (unsigned long long)(full.start_grid ? full.start_grid->coarse_photons_per_medium : 0),
                    int(full.start_grid && full.start_grid->ran_again), f.sd_slope_extinction / truth.extinction[c],
                    f.sd_slope_scattering / truth.scattering[c], f.sd_slope_g);
      csv += buf;
      pts.push_back({share, std::abs(es[0]), std::abs(ef[0]), sd[0]});
    }
    for (const auto& w : full.warnings) std::printf("  warning: %s\n", w.c_str());
    if (full.start_grid) {  // what the start grid cost: its photons, and why
      const auto& q = full.start_grid->other_sign_cost_ratio;
      std::printf("  start grid: %llu photons per node%s (the other sign of g's best cost over the better's: %.3g %.3g %.3g); "
                  "the fit's Monte Carlo %.3g photons in all\n", (unsigned long long)full.start_grid->coarse_photons_per_medium,
                  full.start_grid->ran_again ? ", run again" : "", q[0], q[1], q[2], double(full.monte_carlo_photons));
    }
    // At the fit's final photons (the largest of the channels'): the model's own noise is in
    // both rms, so the truth's is comparable with the estimate's only at the estimate's photons.
    fit::FullTransportOptions at_truth = ft;
    for (const auto& f : full.channels) at_truth.photons = std::max(at_truth.photons, f.photons_per_evaluation);
    const auto rms_truth = fit::full_transport_rms(fm, ph.image, ph.mask, opt, at_truth, truth);
    std::printf("  the full model's rms at the truth: %.3f %.3f %.3f %% at %.3g photons (at the estimate: %.3f %.3f %.3f %% at %.3g %.3g "
                "%.3g)\n", rms_truth[0], rms_truth[1], rms_truth[2], double(at_truth.photons), full.channels[0].rms_error_percent,
                full.channels[1].rms_error_percent, full.channels[2].rms_error_percent, double(full.channels[0].photons_per_evaluation),
                double(full.channels[1].photons_per_evaluation), double(full.channels[2].photons_per_evaluation));
    for (int c = 0; c < 3; ++c)
      std::printf("  %c: %d iterations (%s), rms %.3f %%, sd from the fit's Monte Carlo: sigma %.2g, beta %.2g, g %.2g "
                  "(largest batch's share of its variance %.2f)\n", "RGB"[c], full.channels[c].iterations,
                  full.channels[c].stopped.c_str(), full.channels[c].rms_error_percent, full.channels[c].sd_mc_extinction,
                  full.channels[c].sd_mc_scattering, full.channels[c].sd_mc_g, full.channels[c].mc_top_batch_share);
    std::fflush(stdout);
  }
  std::printf("full fit within max(1 %% / 0.01, 2 sd): %d of %d channels; within max(1 %% / 0.01, 1 sd): %d\n", pass, n, pass1sd);
  // Honest Gaussian errors leave 68 % within 1 sd, 95 % within 2.
  std::printf("within 1 / 2 reported sd (honest: 68 / 95 %%): sigma %d / %d, beta %d / %d, g %d / %d of %d (fit seed %s)\n", within1[0],
              within2[0], within1[1], within2[1], within1[2], within2[2], n, o.seed_per_medium ? "per medium" : "1 for all");
  if (!o.out_dir.empty()) {
    write_text_atomically(o.out_dir + "/full.csv", csv);
    write_plot(o.out_dir + "/full.png", pts, source_name(scene));
    std::printf("wrote %s/full.csv and %s/full.png\n", o.out_dir.c_str(), o.out_dir.c_str());
  }
  return kExitOk;
}

// Over seeds k: a new photograph (its Monte Carlo seed and its photon noise) and a new seed for
// the fit's own Monte Carlo; the spread of the estimates against the mean reported error.
int run_full_transport_seeds(const FullReportOptions& o) {
  vk::Context ctx;
  Scene scene = tank(o);
  FullReportOptions one = o;
  if (one.media.empty()) one.media = {"Mission Bay Surface Water (1-2 hours)"};
  one.media.resize(1);
  const Case cs = cases(one)[0];
  scene.medium = cs.medium;
  ForwardModel fm(ctx, scene, fit_precision(o), default_quadrature(fit_precision(o)));
  std::vector<std::array<std::array<double, 12>, 3>> runs;  // per seed, channel: sigma, beta, g, sd x3, sd_mc x3, sd_slope x3
  std::string csv =
      "seed,channel,sigma,beta,g,sd_sigma,sd_beta,sd_g,sd_mc_sigma,sd_mc_beta,sd_mc_g,stopped,seconds,final_photons,grid_photons_per_node,"
      "grid_ran_again,sd_slope_sigma,sd_slope_beta,sd_slope_g";
  // --rms-check: is the estimate the better fit than the truth? The full model's rms at both,
  // each sampled in itself, with the fit's own seed at its final photons and with an
  // independent seed at 4x them (nearer the noise-free cost).
  if (o.rms_check) csv += ",rms_estimate_own,rms_truth_own,rms_estimate_indep,rms_truth_indep";
  csv += "\n";
  char buf[400];
  std::printf("%s, %dx%d, photographs %.3g photons, fit %.3g photons, %d seeds (varying: %s), %s, fit in %s, rho < %.3g mm left out\n", cs.name.c_str(),
              o.pixels, o.pixels, double(o.truth_photons), double(o.photons), o.seeds, o.vary.c_str(), source_name(scene).c_str(),
              o.fp32 ? "float32" : "float64", excluded_mm(o, scene));
  for (int k = o.first_index; k < o.first_index + o.seeds; ++k) {
    const int kp = o.vary == "fit" ? 0 : k, kf = o.vary == "photo" ? 0 : k;
    Photo ph = photograph(ctx, scene, cs.medium, o.truth_photons, 1000 + uint32_t(kp), 5000 + uint64_t(kp), excluded_mm(o, scene));
    fit::FullTransportOptions ft;
    ft.photons = o.photons, ft.camera_lobe_from_g = o.lobe_from_g, ft.max_albedo = o.max_albedo;
    ft.independent_steps = o.independent_steps, ft.fixed_point = !o.steps_only, ft.free_albedo = !o.bounded_albedo;
    ft.seed = 2000 + uint32_t(kf);
    if (o.self || o.self_independent) {
      // The fit's own model at the truth, with photon noise: its seed (--self; the photograph
      // then shares the fit's Monte Carlo noise, which the halves' pairing assumes it does not),
      // or an independent seed at --truth-photons (--self-independent: the fit's estimator alone,
      // no difference of method between photograph and model).
      fit::FullTransportOptions at = ft;
      if (o.self_independent) at.seed = ft.seed + 100000, at.photons = o.truth_photons;
      ph.image = fit::full_transport_prediction(fm, ph.mask, at, cs.medium);
      expose(ph.image, 5000 + uint64_t(kp));
      for (size_t i = 0; i < ph.mask.size(); ++i) ph.mask[i] = ph.mask[i] && std::isfinite(ph.image.channel[0][i]);
    }
    ft.target_error_percent = o.target_error_percent, ft.max_photons = std::max(o.max_photons, o.photons);
    if (o.verbose) ft.progress = [](const std::string& l) { std::fprintf(stderr, "%s\n", l.c_str()); };
    const auto t0 = std::chrono::steady_clock::now();
    fit::FitOptions fo;
    if (o.start_at_truth) {
      fo.start = cs.medium, fo.global_start = false;
      if (o.start_offset.size() == 3)
        for (int c = 0; c < 3; ++c) {
          fo.start->extinction[c] *= std::exp(o.start_offset[0]), fo.start->scattering[c] *= std::exp(o.start_offset[1]);
          fo.start->g[c] = std::tanh(std::atanh(fo.start->g[c]) + o.start_offset[2]);
        }
    }
    const fit::FitResult r = fit::fit_full_transport(fm, ph.image, ph.mask, fo, ft);
    const double secs = since(t0);
    std::array<std::array<double, 3>, 4> rms{};  // [estimate own, truth own, estimate indep, truth indep][channel]
    if (o.rms_check) {
      Medium est = cs.medium;
      fit::FullTransportOptions at = ft;
      at.target_error_percent = -1, at.progress = nullptr;
      for (int c = 0; c < 3; ++c) {
        est.extinction[c] = r.channels[c].extinction, est.scattering[c] = r.channels[c].scattering, est.g[c] = r.channels[c].g;
        at.photons = std::max(at.photons, r.channels[c].photons_per_evaluation);
        // An estimate freed past albedo 1 is sampled as such (bounded at 1, its Monte Carlo
        // would be the albedo-1 medium's beside its own single scattering: rms +30 %).
        at.max_albedo = std::clamp(r.channels[c].scattering / r.channels[c].extinction, at.max_albedo, 1.2);
      }
      rms[0] = fit::full_transport_rms(fm, ph.image, ph.mask, fo, at, est);
      rms[1] = fit::full_transport_rms(fm, ph.image, ph.mask, fo, at, cs.medium);
      at.photons = std::min<uint64_t>(4 * at.photons, uint64_t(1) << 31), at.seed = ft.seed + 7777;
      rms[2] = fit::full_transport_rms(fm, ph.image, ph.mask, fo, at, est);
      rms[3] = fit::full_transport_rms(fm, ph.image, ph.mask, fo, at, cs.medium);
    }
    std::array<std::array<double, 12>, 3> row;
    for (int c = 0; c < 3; ++c) {
      const auto& ch = r.channels[c];
      row[c] = {ch.extinction, ch.scattering, ch.g, ch.sd_extinction, ch.sd_scattering, ch.sd_g, ch.sd_mc_extinction, ch.sd_mc_scattering,
                ch.sd_mc_g, ch.sd_slope_extinction, ch.sd_slope_scattering, ch.sd_slope_g};
      std::snprintf(buf, sizeof buf, "%d,%c,%.7g,%.7g,%.6g,%.4g,%.4g,%.4g,%.4g,%.4g,%.4g,%s,%.1f,%llu,%llu,%d,%.4g,%.4g,%.4g\n", k, "RGB"[c], row[c][0],
                    row[c][1], row[c][2], row[c][3], row[c][4], row[c][5], row[c][6], row[c][7], row[c][8], ch.stopped.c_str(), secs,
                    (unsigned long long)ch.photons_per_evaluation,
                    (unsigned long long)(r.start_grid ? r.start_grid->coarse_photons_per_medium : 0),
                    int(r.start_grid && r.start_grid->ran_again), row[c][9], row[c][10], row[c][11]);
      csv += buf;
      if (o.rms_check) {
        csv.pop_back();
        std::snprintf(buf, sizeof buf, ",%.5g,%.5g,%.5g,%.5g\n", rms[0][c], rms[1][c], rms[2][c], rms[3][c]);
        csv += buf;
      }
    }
    runs.push_back(row);
    std::printf("seed %2d: sigma %.6f %.6f %.6f  beta %.6f %.6f %.6f  g %.4f %.4f %.4f  (%.1f s)\n", k, row[0][0], row[1][0], row[2][0],
                row[0][1], row[1][1], row[2][1], row[0][2], row[1][2], row[2][2], secs);
    for (const auto& w : r.warnings)
      if (w.rfind("channel ", 0) == 0) std::printf("  warning: %s\n", w.c_str());
    std::fflush(stdout);
  }
  if (runs.size() < 2) {  // one seed (a regression check of a given draw): no spread to compare
    if (!o.out_dir.empty()) {
      write_text_atomically(o.out_dir + "/full_seeds.csv", csv);
      std::printf("one seed, no spread; wrote %s/full_seeds.csv\n", o.out_dir.c_str());
    }
    return kExitOk;
  }
  // ratio_without_slope: the spread against the reported error less its slope part (what the
  // error read before the slope's noise was in it).
  std::string summary = "channel,parameter,truth,mean,spread_sd,mean_reported_sd,mean_reported_sd_mc,ratio,bias_in_sd,"
                        "mean_reported_sd_slope,ratio_without_slope\n";
  const char* pname[3] = {"sigma", "beta", "g"};
  std::printf("%-8s %-6s %12s %12s %12s %12s %12s %7s %9s %12s %9s\n", "channel", "param", "truth", "mean", "spread sd", "reported sd",
              "(its MC part)", "ratio", "bias/sd", "(slope part)", "ratio w/o");
  for (int c = 0; c < 3; ++c)
    for (int p = 0; p < 3; ++p) {
      const double truth = p == 0 ? cs.medium.extinction[c] : p == 1 ? cs.medium.scattering[c] : cs.medium.g[c];
      double m = 0, v = 0, rep = 0, rep_mc = 0, rep_slope = 0;
      for (const auto& r : runs)
        m += r[c][p] / runs.size(), rep += r[c][3 + p] * r[c][3 + p] / runs.size(), rep_mc += r[c][6 + p] * r[c][6 + p] / runs.size(),
            rep_slope += r[c][9 + p] * r[c][9 + p] / runs.size();
      for (const auto& r : runs) v += (r[c][p] - m) * (r[c][p] - m) / (runs.size() - 1);
      const double spread = std::sqrt(v), reported = std::sqrt(rep), reported_mc = std::sqrt(rep_mc);
      const double without = std::sqrt(std::max(rep - rep_slope, 0.0));
      std::printf("%-8c %-6s %12.6g %12.6g %12.4g %12.4g %12.4g %7.2f %+9.2f %12.4g %9.2f\n", "RGB"[c], pname[p], truth, m, spread,
                  reported, reported_mc, spread / reported, (m - truth) / reported, std::sqrt(rep_slope), spread / without);
      std::snprintf(buf, sizeof buf, "%c,%s,%.7g,%.7g,%.4g,%.4g,%.4g,%.3f,%.3f,%.4g,%.3f\n", "RGB"[c], pname[p], truth, m, spread, reported,
                    reported_mc, spread / reported, (m - truth) / reported, std::sqrt(rep_slope), spread / without);
      summary += buf;
    }
  if (!o.out_dir.empty()) {
    write_text_atomically(o.out_dir + "/full_seeds.csv", csv);
    write_text_atomically(o.out_dir + "/full_seeds_summary.csv", summary);
    std::printf("wrote %s/full_seeds.csv and %s/full_seeds_summary.csv\n", o.out_dir.c_str(), o.out_dir.c_str());
  }
  return kExitOk;
}

}  // namespace dilute::bench
