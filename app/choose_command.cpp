#include "choose_command.h"

#include <CLI/CLI.hpp>
#include <cairo.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <nlohmann/json.hpp>

#include "app_support.h"
#include "atomic_file.h"
#include "errors.h"
#include "exr_io.h"
#include "monte_carlo.h"
#include "png_canvas.h"
#include "scene.h"
#include "vulkan_context.h"
#include "water_calibration.h"

namespace dilute::cmd {

namespace {

struct Volume {
  double ml = 0;
  std::string path;
  Rgb sigma_hat{};
  Rgb departure{};  // sigma-hat / (slope x volume) - 1
  bool linear = false;
};

// Least-squares slope through the origin of sigma-hat against volume over vs[0..n).
Rgb slope_through_origin(const std::vector<Volume>& vs, size_t n) {
  Rgb k{};
  for (int c = 0; c < 3; ++c) {
    double vv = 0, vs_ = 0;
    for (size_t i = 0; i < n; ++i) vv += vs[i].ml * vs[i].ml, vs_ += vs[i].ml * vs[i].sigma_hat[c];
    k[c] = vs_ / vv;
  }
  return k;
}

void write_choose_plot(const std::string& path, const std::vector<Volume>& vs, const Rgb& slope, size_t linear, size_t chosen,
                       const std::string& title) {
  const int W = 900, H = 600, left = 90, right = 30, top = 50, bottom = 70;
  double xmax = 0, ymax = 0;
  for (const auto& v : vs) {
    xmax = std::max(xmax, v.ml);
    for (int c = 0; c < 3; ++c) ymax = std::max({ymax, v.sigma_hat[c], slope[c] * v.ml});
  }
  xmax *= 1.05, ymax *= 1.1;
  auto X = [&](double x) { return left + (W - left - right) * x / xmax; };
  auto Y = [&](double y) { return H - bottom - (H - top - bottom) * y / ymax; };
  PngCanvas canvas(W, H, title);
  cairo_t* cr = canvas.cr();
  cairo_set_source_rgb(cr, 0, 0, 0);
  cairo_set_line_width(cr, 1);
  cairo_rectangle(cr, left, top, W - left - right, H - top - bottom);
  cairo_stroke(cr);
  cairo_set_font_size(cr, 12);
  char buf[64];
  for (int t = 0; t <= 5; ++t) {
    std::snprintf(buf, sizeof buf, "%.3g", xmax * t / 5);
    cairo_move_to(cr, X(xmax * t / 5) - 12, H - bottom + 18);
    cairo_show_text(cr, buf);
    std::snprintf(buf, sizeof buf, "%.3g", ymax * t / 5);
    cairo_move_to(cr, 10, Y(ymax * t / 5) + 4);
    cairo_show_text(cr, buf);
  }
  cairo_move_to(cr, W / 2 - 60, H - 25);
  cairo_show_text(cr, "volume in the tank (ml)");
  cairo_move_to(cr, 10, top - 10);
  cairo_show_text(cr, "sigma-hat (mm^-1)");
  const double colour[3][3] = {{0.85, 0.1, 0.1}, {0.1, 0.6, 0.1}, {0.1, 0.2, 0.85}};
  for (int c = 0; c < 3; ++c) {
    cairo_set_source_rgb(cr, colour[c][0], colour[c][1], colour[c][2]);
    const double dash[] = {6, 4};
    cairo_set_dash(cr, dash, 2, 0);
    cairo_move_to(cr, X(0), Y(0));
    cairo_line_to(cr, X(xmax), Y(slope[c] * xmax));
    cairo_stroke(cr);
    cairo_set_dash(cr, nullptr, 0, 0);
    for (size_t i = 0; i < vs.size(); ++i) {
      cairo_arc(cr, X(vs[i].ml), Y(vs[i].sigma_hat[c]), 4, 0, 2 * M_PI);
      if (i < linear) cairo_fill(cr);
      else cairo_stroke(cr);
      if (i > 0) {
        cairo_move_to(cr, X(vs[i - 1].ml), Y(vs[i - 1].sigma_hat[c]));
        cairo_line_to(cr, X(vs[i].ml), Y(vs[i].sigma_hat[c]));
        cairo_stroke(cr);
      }
    }
  }
  cairo_set_source_rgb(cr, 0, 0, 0);
  cairo_set_line_width(cr, 2);
  double yc = 0;
  for (int c = 0; c < 3; ++c) yc = std::max(yc, vs[chosen].sigma_hat[c]);
  cairo_arc(cr, X(vs[chosen].ml), Y(yc), 11, 0, 2 * M_PI);
  cairo_stroke(cr);
  cairo_set_font_size(cr, 12);
  cairo_move_to(cr, left + 10, top + 18);
  cairo_show_text(cr, "dots: sigma-hat per channel (filled: on the line); dashed: slope of the linear range; ring: recommended");
  canvas.save(path);
}

}  // namespace

CLI::App* add_choose_command(CLI::App& app, ChooseCommand& a) {
  auto* c = app.add_subcommand("choose", "Which concentration to fit: sigma-hat against volume (paper §3.4, Fig. 7)");
  c->add_option("--scene", a.scene, "Scene JSON: tank, sphere source, camera")->required();
  c->add_option("--water", a.water, "Pure-water photograph of the same set-up (EXR)")->required();
  c->add_option("images", a.images, "VOLUME=IMAGE.exr for each concentration (volume of medium in the tank, ml)")->required();
  c->add_option("--tolerance", a.tolerance, "Departure from the line that ends the linear range (default 0.05)")->check(kFinite);
  c->add_option("-o,--output", a.output, "JSON: sigma-hat per volume, the linear range, the recommendation");
  c->add_option("--plot", a.plot, "sigma-hat against volume (PNG)");
  c->add_option("--device", a.device, "Vulkan device index (for the Monte Carlo estimate; see `dilute devices`)");
  return c;
}

int run_choose(const ChooseCommand& a) {
  if (!(a.tolerance > 0 && a.tolerance < 1)) throw Error(kExitUsage, "--tolerance must be in (0, 1)");
  if (a.images.size() < 3) throw Error(kExitUsage, "choose: give at least 3 VOLUME=IMAGE.exr (a line needs 2, its end a third)");
  Scene scene = load_scene(a.scene);
  if (scene.source.kind != Source::Kind::Sphere)
    throw Error(kExitUsage, a.scene + ": choose needs a sphere source (its disk's dimming gives sigma-hat)");
  std::vector<Volume> vs;
  for (const auto& arg : a.images) {
    const auto eq = arg.find('=');
    Volume v;
    try {
      size_t used = 0;
      v.ml = std::stod(arg.substr(0, eq), &used);
      if (eq == std::string::npos || used != eq) throw std::invalid_argument("");
    } catch (const std::exception&) {
      throw Error(kExitUsage, "choose: expected VOLUME=IMAGE.exr, got \"" + arg + "\"");
    }
    if (!(v.ml > 0)) throw Error(kExitUsage, "choose: volume must be positive, got \"" + arg + "\"");
    v.path = arg.substr(eq + 1);
    vs.push_back(v);
  }
  std::sort(vs.begin(), vs.end(), [](const Volume& x, const Volume& y) { return x.ml < y.ml; });
  for (size_t i = 1; i < vs.size(); ++i)
    if (vs[i].ml == vs[i - 1].ml) throw Error(kExitUsage, "choose: volume " + std::to_string(vs[i].ml) + " ml given twice");
  for (const auto& out : {a.output, a.plot})
    if (!out.empty()) {
      check_output(out, {a.scene, a.water});
      for (const auto& v : vs) check_output(out, {v.path});
    }
  const RgbImage water = read_rgb_exr(a.water);
  check_camera_size(a.water, water, scene);
  for (auto& v : vs) {
    const RgbImage img = read_rgb_exr(v.path);
    check_camera_size(v.path, img, scene);
    v.sigma_hat = fit::calibrate_bulb(scene, water, a.water, img, v.path).sigma_hat;
  }
  // The linear range: grow it from the two smallest volumes while the next one stays within
  // the tolerance of the line through the origin fitted to the range so far (all channels).
  size_t linear = 2;
  auto departures = [&](size_t n) {
    const Rgb k = slope_through_origin(vs, n);
    for (auto& v : vs)
      for (int c = 0; c < 3; ++c) v.departure[c] = k[c] > 0 ? v.sigma_hat[c] / (k[c] * v.ml) - 1 : 0;
    return k;
  };
  Rgb slope = departures(linear);
  bool first_two_agree = true;
  for (int c = 0; c < 3; ++c) first_two_agree = first_two_agree && std::abs(vs[1].departure[c]) <= a.tolerance;
  while (linear < vs.size()) {
    bool ok = true;
    for (int c = 0; c < 3; ++c) ok = ok && std::abs(vs[linear].departure[c]) <= a.tolerance;
    if (!ok) break;
    slope = departures(++linear);
  }
  for (size_t i = 0; i < vs.size(); ++i) vs[i].linear = i < linear;
  const size_t chosen = linear - 1;
  // What the Monte Carlo says of multiple scattering away from the bulb at the chosen sigma-hat
  // (kappa = 0, the worst case; g unknown before the fit: 0 and 0.9).
  vk::Context ctx(a.device < 0 ? std::nullopt : std::optional<uint32_t>(uint32_t(a.device)));
  const double room = scene.face_disc_radius_mm();
  const double inner = std::max(5.0, 1.2 * scene.source.radius_mm);
  double sigma_max = 0;
  for (int c = 0; c < 3; ++c) sigma_max = std::max(sigma_max, vs[chosen].sigma_hat[c]);
  sigma_max = std::min(sigma_max, 10.0);  // the Monte Carlo's range (a sigma-hat that large is no dilution anyway)
  nlohmann::json share = nlohmann::json::object();
  if (room > 1.5 * inner && sigma_max > 0) {
    Scene probe = scene;
    probe.source.emission.coefficients.clear();
    MonteCarloSettings set;
    set.photons = 1 << 18;
    set.bins = 16;
    set.rho_min_mm = inner;
    set.rho_max_mm = room;
    const auto mc = run_monte_carlo_sweep(ctx, probe, {{sigma_max, sigma_max, 0.0}, {sigma_max, sigma_max, 0.9}}, set);
    share["g_0"] = mc[0].multiple_fraction;
    share["g_0.9"] = mc[1].multiple_fraction;
    share["rho_min_mm"] = inner;
  }
  nlohmann::json out;
  out["scene"] = a.scene;
  out["water"] = a.water;
  out["tolerance"] = a.tolerance;
  out["slope_mm-1_per_ml"] = {slope[0], slope[1], slope[2]};
  for (const auto& v : vs)
    out["volumes"].push_back({{"volume_ml", v.ml},
                              {"image", v.path},
                              {"sigma_hat_mm-1", {v.sigma_hat[0], v.sigma_hat[1], v.sigma_hat[2]}},
                              {"departure_from_line", {v.departure[0], v.departure[1], v.departure[2]}},
                              {"linear", v.linear}});
  out["linear_up_to_ml"] = vs[chosen].ml;
  out["recommended"] = {{"volume_ml", vs[chosen].ml}, {"image", vs[chosen].path}};
  out["multiple_share_at_recommended"] = share;
  char bend[160] = " (every image: none shows the bend; more volumes would find it)";
  if (linear < vs.size()) {
    int c = 0;  // the channel that left the line furthest
    for (int k = 1; k < 3; ++k)
      if (std::abs(vs[linear].departure[k]) > std::abs(vs[linear].departure[c])) c = k;
    std::snprintf(bend, sizeof bend, ", and lies %.0f %% %s it (%c) at %g ml", 100 * std::abs(vs[linear].departure[c]),
                  vs[linear].departure[c] < 0 ? "below" : "above", "RGB"[c], vs[linear].ml);
  }
  char why[700];
  std::snprintf(why, sizeof why, "sigma-hat is linear in volume (within %g %%) up to %g ml%s; recommended: %g ml (%s), the largest volume on the line",
                100 * a.tolerance, vs[chosen].ml, bend, vs[chosen].ml, vs[chosen].path.c_str());
  std::string text = why;
  if (!first_two_agree) text += "; warning: the two smallest volumes already disagree with one line through the origin";
  if (share.contains("g_0") && std::max(share["g_0"].get<double>(), share["g_0.9"].get<double>()) > 0.05) {
    char buf[300];
    std::snprintf(buf, sizeof buf,
                  "; at its sigma-hat %.3g mm^-1 the Monte Carlo puts multiple scattering at %.0f-%.0f %% of the energy at "
                  "rho >= %g mm (kappa 0, g 0-0.9): linearity of sigma-hat does not make single scattering valid away from the bulb",
                  sigma_max, 100 * std::min(share["g_0"].get<double>(), share["g_0.9"].get<double>()),
                  100 * std::max(share["g_0"].get<double>(), share["g_0.9"].get<double>()), inner);
    text += buf;
  }
  out["why"] = text;
  std::printf("%-10s %-40s %-36s %s\n", "volume_ml", "image", "sigma-hat R G B (mm^-1)", "off the line (G)");
  for (const auto& v : vs)
    std::printf("%-10g %-40s %.4g %.4g %.4g %+8.1f %%%s\n", v.ml, v.path.c_str(), v.sigma_hat[0], v.sigma_hat[1], v.sigma_hat[2],
                100 * v.departure[1], v.linear ? "" : "  (off)");
  std::printf("%s\n", text.c_str());
  if (!a.output.empty()) write_text_atomically(a.output, out.dump(2) + "\n");
  if (!a.plot.empty()) write_choose_plot(a.plot, vs, slope, linear, chosen, a.scene + ": sigma-hat against volume");
  return kExitOk;
}

}  // namespace dilute::cmd
