// The `dilute` command line: parses arguments, calls host/ and fit/, maps errors to exit codes.
#include <CLI/CLI.hpp>

#include <csignal>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>

#include "app_support.h"
#include "atomic_file.h"
#include "choose_command.h"
#include "fit_command.h"
#include "interrupt.h"
#include "multiple_scattering.h"
#include "simulate_command.h"
#include "sweep_command.h"
#include "errors.h"
#include "exr_io.h"
#include "forward_model.h"
#include "material_catalogue.h"
#include "noise.h"
#include "points_csv.h"
#include "scene.h"
#include "vulkan_context.h"

namespace {

using namespace dilute;
using cmd::check_output;

struct DeviceOption {
  int index = -1;
  std::optional<uint32_t> get() const { return index < 0 ? std::nullopt : std::optional<uint32_t>(uint32_t(index)); }
};

// "300", "0.5": a scene length as written (no trailing zeros).
std::string fmt_number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

Precision parse_precision(const std::string& s) { return s == "fp64" ? Precision::FP64 : Precision::FP32; }
EvalPath parse_path(const std::string& s) {
  return s == "radial" ? EvalPath::Radial : s == "pixel" ? EvalPath::Pixel : EvalPath::Auto;
}

int cmd_devices() {
  for (const auto& d : vk::list_devices())
    std::printf("%u: %s (%s; %s; float64 %s; max storage buffer %.0f MiB; subgroup %u)\n", d.index, d.name.c_str(),
                d.type.c_str(), d.driver.c_str(), d.float64 ? "yes" : "no",
                double(d.max_storage_buffer_range) / (1 << 20), d.subgroup_size);
  return kExitOk;
}

}  // namespace

int main(int argc, char** argv) {
  // A file-size limit (ulimit -f) then fails the write with EFBIG, reported like a full disk,
  // instead of killing the process mid-file.
  std::signal(SIGXFSZ, SIG_IGN);
  cmd::install_interrupt_handlers();
  CLI::App app{"dilute: scattering properties of liquids from one HDR photograph of a diluted sample"};
  app.require_subcommand(1);
  DeviceOption device;
  std::string precision = "fp32", path = "auto", quality;

  auto* devices = app.add_subcommand("devices", "List the Vulkan devices");

  std::string scene_path, points_path, out_path;
  auto* model = app.add_subcommand("model", "Evaluate the forward model at listed points");
  model->add_option("scene", scene_path, "Scene JSON")->required();
  model->add_option("--points", points_path, "CSV with header x_mm,y_mm")->required();
  model->add_option("-o,--output", out_path, "Output CSV x_mm,y_mm,R,G,B (stdout without)");

  std::string render_scene, render_out, noise_spec = "none";
  uint64_t seed = 1;
  auto* render = app.add_subcommand("render", "Render the camera's image of a scene to OpenEXR");
  render->add_option("scene", render_scene, "Scene JSON")->required();
  render->add_option("-o,--output", render_out, "Output EXR (float32 R, G, B)")->required();
  render->add_option("--noise", noise_spec, "gaussian:STD or poisson:GAIN");
  render->add_option("--seed", seed, "Noise seed (and the Monte Carlo's)");
  cmd::MultipleOptions multiple;
  render->add_option("--photons", multiple.photons,
                     "Photons per channel for the \"multiple\" effect (default 2^22); writes its standard error as se.R, se.G, se.B");
  render->add_option("--multiple-tolerance", multiple.tolerance,
                     "\"effects\": \"auto\": simulate multiple scattering where it is more than this share of the energy at "
                     "rho >= 5 mm (default 0.05)")->check(cmd::kFinite);

  // Accuracy knobs (docs/PERFORMANCE.md); unset ones keep the precision's defaults.
  std::optional<int> q_nodes, q_bins;
  std::optional<double> q_step, q_cutoff, q_footprint, q_far, q_legendre;
  cmd::FitCommand fit_args;
  auto* fitcmd = cmd::add_fit_command(app, fit_args);
  cmd::SimulateCommand sim_args;
  auto* simcmd = cmd::add_simulate_command(app, sim_args);
  cmd::SweepCommand sweep_args;
  auto* sweepcmd = cmd::add_sweep_command(app, sweep_args);
  cmd::ChooseCommand choose_args;
  auto* choosecmd = cmd::add_choose_command(app, choose_args);

  // dilute material list|show|mix|save
  auto* material = app.add_subcommand("material", "The paper's 40 measured media (Table 1) and your own");
  material->require_subcommand(1);
  auto* mat_list = material->add_subcommand("list", "List the catalogue");
  std::string mat_name, mat_format = "json", mat_unit = "mm", save_result, save_catalogue;
  std::vector<std::string> mix_parts;
  std::optional<double> mat_volume, mat_fraction;
  bool mat_undiluted = false;
  auto* mat_show = material->add_subcommand("show", "One medium at a concentration");
  mat_show->add_option("name", mat_name, "Name or unique prefix (case-insensitive)")->required();
  auto* mat_mix = material->add_subcommand("mix", "Undiluted media mixed by volume parts, then diluted (paper Eq. 9-10)");
  mat_mix->add_option("parts", mix_parts, "NAME:PARTS ...")->required();
  for (auto* sub : {mat_show, mat_mix}) {
    sub->add_option("--volume-ml", mat_volume, "Volume V in the 23-litre tank (fraction V / 23 l)")->check(cmd::kFinite);
    sub->add_option("--fraction", mat_fraction, "Volume fraction of the undiluted medium")->check(cmd::kFinite);
    sub->add_option("--format", mat_format, "json, pbrt (pbrt-v4) or mitsuba (Mitsuba 3)")->check(CLI::IsMember({"json", "pbrt", "mitsuba"}));
    sub->add_option("--unit", mat_unit, "Scene length unit for pbrt/mitsuba scale: mm, cm or m")->check(CLI::IsMember({"mm", "cm", "m"}));
  }
  mat_show->add_flag("--undiluted", mat_undiluted, "Fraction 1");
  auto* mat_save = material->add_subcommand("save", "Add a fit result (RESULT.json) to your catalogue");
  mat_save->add_option("result", save_result, "RESULT.json from dilute fit")->required();
  mat_save->add_option("--name", mat_name, "Name to use it by")->required();
  mat_save->add_option("--volume-ml", mat_volume, "Volume of medium in the 23-litre tank when photographed")->check(cmd::kFinite);
  mat_save->add_option("--catalogue", save_catalogue, "Catalogue file (default $DILUTE_MATERIALS or ~/.config/dilute/materials.json)");

  for (auto* sub : {model, render}) {
    sub->add_option("--panel-nodes", q_nodes, "Gauss-Legendre nodes per panel (1..32)")->group("Accuracy");
    sub->add_option("--panel-step", q_step, "Panel size in grading units (smaller: more accurate)")->group("Accuracy")
        ->check(cmd::kFinite);
    sub->add_option("--cutoff", q_cutoff, "Stop after this many e-folds of attenuation")->group("Accuracy")->check(cmd::kFinite);
    sub->add_option("--legendre-density", q_legendre, "Panels per Legendre oscillation scale")->group("Accuracy")
        ->check(cmd::kFinite);
    sub->add_option("--footprint-tol", q_footprint, "Pixel footprint averaging tolerance")->group("Accuracy")
        ->check(cmd::kFinite);
    sub->add_option("--far-tol", q_far, "Sphere: far-field switch tolerance (0: always the cap)")->group("Accuracy")
        ->check(cmd::kFinite);
    sub->add_option("--radial-bins", q_bins, "Radial profile length (radial path)")->group("Accuracy");
    sub->add_option("--precision", precision, "Shader arithmetic (default fp32)")->check(CLI::IsMember({"fp32", "fp64"}));
    sub->add_option("--quality", quality, "fast (fp32), balanced (fp64), exact: presets from the accuracy-vs-time front; "
                                          "--precision and the accuracy knobs override")
        ->check(CLI::IsMember({"fast", "balanced", "exact"}));
    sub->add_option("--path", path, "radial: one profile for symmetric scenes; pixel: every pixel")
        ->check(CLI::IsMember({"auto", "radial", "pixel"}));
  }
  for (auto* sub : {devices, model, render}) sub->add_option("--device", device.index, "Vulkan device index (see `dilute devices`)");

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);  // --help
    std::fprintf(stderr, "dilute: %s (see --help)\n", e.what());
    return kExitUsage;
  }

  // --quality picks precision and settings; an explicit --precision or knob wins.
  auto chosen_precision = [&](CLI::App* sub) {
    if (!quality.empty() && sub->count("--precision") == 0) return quality_preset(quality)->precision;
    return parse_precision(precision);
  };
  auto quadrature = [&](Precision p) {
    QuadratureSettings q = default_quadrature(p);
    if (!quality.empty() && quality_preset(quality)->precision == p) q = quality_preset(quality)->quadrature;
    if (q_nodes) q.panel_nodes = *q_nodes;
    if (q_bins) q.radial_bins = *q_bins;
    if (q_step) q.panel_step = *q_step;
    if (q_cutoff) q.cutoff = *q_cutoff;
    if (q_footprint) q.footprint_tol = *q_footprint;
    if (q_far) q.far_tol = *q_far;
    if (q_legendre) q.legendre_density = *q_legendre;
    return q;
  };
  try {
    if (devices->parsed()) return cmd_devices();
    if (model->parsed()) {
      Scene scene = load_scene(scene_path);
      if (scene.effects.multiple || scene.effects.automatic)
        std::fprintf(stderr, "dilute: note: model evaluates the analytic effects (single, direct) at points; the scene's "
                             "\"multiple\"/\"auto\" is rendered by `dilute render` (Monte Carlo) only\n");
      auto points = read_points_csv(points_path);
      // The line integral is the slab's: off the tank's face it would give a number for no
      // medium (the renderer's footprints count 0 there).
      const auto& tank = scene.tank.size_mm;
      for (const auto& pt : points)
        if (!(pt[0] >= 0 && pt[0] <= tank[0] && pt[1] >= 0 && pt[1] <= tank[1]))
          throw InputError(points_path + ": point (" + std::to_string(pt[0]) + ", " + std::to_string(pt[1]) +
                           ") mm lies off the tank's face (0.." + fmt_number(tank[0]) + " x 0.." + fmt_number(tank[1]) +
                           " mm): no medium on its line of sight");
      if (!out_path.empty()) check_output(out_path, {scene_path, points_path});
      vk::Context ctx(device.get());
      Precision prec = chosen_precision(model);
      ForwardModel fm(ctx, scene, prec, quadrature(prec));
      for (const auto& note : fm.notes()) std::fprintf(stderr, "dilute: note: %s\n", note.c_str());
      std::vector<Rgb> values;
      try {
        values = fm.radiance_at(points, parse_path(path));
      } catch (const InputError& e) {
        throw InputError(points_path + ": " + e.what());  // which file holds the bad point
      }
      std::string csv = format_radiance_csv(points, values);
      if (out_path.empty()) std::fwrite(csv.data(), 1, csv.size(), stdout);
      else write_text_atomically(out_path, csv);
      return kExitOk;
    }
    if (render->parsed()) {
      Scene scene = load_scene(render_scene);
      NoiseModel noise = parse_noise(noise_spec);
      check_output(render_out, {render_scene});
      vk::Context ctx(device.get());
      if (!(multiple.photons >= 1 && multiple.photons <= (uint64_t(1) << 31)))
        throw Error(kExitUsage, "--photons must be 1..2^31");
      if (!(multiple.tolerance > 0 && multiple.tolerance < 1)) throw Error(kExitUsage, "--multiple-tolerance must be in (0, 1)");
      multiple.seed = uint32_t(seed);
      std::string comments;
      if (scene.effects.automatic) {
        scene.require_medium();
        const cmd::EffectsDecision d = cmd::decide_multiple(ctx, scene, multiple);
        scene.effects.multiple = d.multiple;
        comments = d.why;
        std::fprintf(stderr, "dilute: %s\n", d.why.c_str());
      }
      RgbImage img;
      if (scene.effects.single || scene.effects.direct) {  // the analytic parts
        Precision prec = chosen_precision(render);
        ForwardModel fm(ctx, scene, prec, quadrature(prec));
        for (const auto& note : fm.notes()) std::fprintf(stderr, "dilute: note: %s\n", note.c_str());
        img = fm.render(parse_path(path));
      } else {
        scene.require_medium();
        img.width = scene.camera.pixels[0], img.height = scene.camera.pixels[1];
        for (auto& ch : img.channel) ch.assign(size_t(img.width) * img.height, 0.0f);
      }
      std::optional<RgbImage> se;
      if (scene.effects.multiple) se = cmd::add_multiple_scattering(ctx, scene, img, multiple);
      cmd::check_float32_range(scene, img);
      add_noise(img, noise, seed);
      for (const auto& ch : img.channel)  // finite before: any non-finite value now is the noise's
        if (std::any_of(ch.begin(), ch.end(), [](float v) { return !std::isfinite(v); }))
          throw Error(kExitUsage, "--noise " + noise_spec + ": the noisy image exceeds float32's range (3.4e38), the EXR's");
      std::string effects;  // what this image holds (kEffectsAttribute): the fit's auto transport reads it
      for (const auto& [on, name] : {std::pair{scene.effects.single, "single"}, std::pair{scene.effects.direct, "direct"},
                                     std::pair{scene.effects.multiple, "multiple"}})
        if (on) effects += (effects.empty() ? "" : ",") + std::string(name);
      write_rgb_exr(render_out, img, se ? &*se : nullptr, comments, effects);
      return kExitOk;
    }
    if (material->parsed()) {
      auto all = catalogue();
      if (mat_list->parsed()) {
        std::printf("%-42s %12s %14s\n", "name", "volume", "fraction");
        for (const auto& m : all) {
          std::string vol = m.volume ? (std::to_string(*m.volume).substr(0, std::to_string(*m.volume).find('.') + 3) + " " + m.volume_unit) : "undiluted";
          std::printf("%-42s %12s %14.6g%s\n", m.name.c_str(), vol.c_str(), measured_fraction(m), m.user ? "  (yours)" : "");
        }
        std::printf("tsp, tbsp and cup are US customary units (4.929, 14.787, 236.588 ml); fraction = V / 23 l\n");
        return kExitOk;
      }
      if (mat_save->parsed()) {
        const std::string path = save_catalogue.empty() ? user_catalogue_path() : save_catalogue;
        save_fit_result(save_result, mat_name, mat_volume, path);
        std::printf("saved \"%s\" to %s\n", mat_name.c_str(), path.c_str());
        return kExitOk;
      }
      auto fraction_of = [&](double measured) {
        if (int(bool(mat_volume)) + int(bool(mat_fraction)) + int(mat_undiluted) > 1)
          throw Error(kExitUsage, "give one of --volume-ml, --fraction, --undiluted");
        if (mat_volume) {
          if (!(*mat_volume > 0 && *mat_volume <= kTankLitres * 1000)) throw Error(kExitUsage, "--volume-ml must be in (0, 23000]");
          return *mat_volume / (kTankLitres * 1000);
        }
        if (mat_fraction) {
          if (!(*mat_fraction > 0 && *mat_fraction <= 1)) throw Error(kExitUsage, "--fraction must be in (0, 1]");
          return *mat_fraction;
        }
        return mat_undiluted ? 1.0 : measured;
      };
      MediumDescription d;
      if (mat_show->parsed()) {
        const Material& m = find_material(all, mat_name);
        d = at_fraction(m, fraction_of(measured_fraction(m)));
      } else {
        std::vector<std::pair<const Material*, double>> parts;
        for (const auto& p : mix_parts) {
          auto colon = p.rfind(':');
          if (colon == std::string::npos) throw Error(kExitUsage, "mix: expected NAME:PARTS, got \"" + p + "\"");
          double parts_v;
          try {
            parts_v = cmd::whole_number(p.substr(colon + 1));
          } catch (const std::exception&) {
            throw Error(kExitUsage, "mix: \"" + p.substr(colon + 1) + "\" is not a number of parts");
          }
          parts.push_back({&find_material(all, p.substr(0, colon)), parts_v});
        }
        d = mix(parts, fraction_of(1.0));
      }
      const double scale = mat_unit == "m" ? 1000 : mat_unit == "cm" ? 10 : 1;
      std::string out = mat_format == "pbrt" ? to_pbrt(d, scale, mat_unit) : mat_format == "mitsuba" ? to_mitsuba(d, scale, mat_unit) : to_json(d);
      std::fputs(out.c_str(), stdout);
      return kExitOk;
    }
    if (fitcmd->parsed()) return cmd::run_fit(fit_args);
    if (simcmd->parsed()) return cmd::run_simulate(sim_args);
    if (sweepcmd->parsed()) return cmd::run_sweep(sweep_args);
    if (choosecmd->parsed()) return cmd::run_choose(choose_args);
  } catch (const Error& e) {
    std::fprintf(stderr, "dilute: %s\n", e.what());
    return e.code;
  } catch (const std::bad_alloc&) {
    std::fprintf(stderr, "dilute: out of host memory (a smaller image, grid or photon count needs less); nothing written\n");
    return kExitInternal;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "dilute: internal error: %s\n", e.what());
    return kExitInternal;
  }
  return kExitOk;
}
