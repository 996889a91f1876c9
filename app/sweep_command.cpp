#include "sweep_command.h"

#include <CLI/CLI.hpp>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <sstream>

#include "app_support.h"
#include "atomic_file.h"
#include "errors.h"
#include "interrupt.h"
#include "monte_carlo.h"
#include "scene.h"
#include "validity_plot.h"
#include "vulkan_context.h"

namespace dilute::cmd {

namespace {


// "A:B:N" -> N values from A to B; "A" -> one value.
std::vector<double> parse_range(const std::string& option, const std::string& text) {
  std::vector<std::string> parts;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ':')) parts.push_back(item);
  try {
    if (parts.size() == 1) return {std::stod(parts[0])};
    if (parts.size() == 3) {
      const double a = std::stod(parts[0]), b = std::stod(parts[1]);
      const int n = std::stoi(parts[2]);
      if (n >= 2 && n <= 200 && b > a) {
        std::vector<double> v;
        for (int k = 0; k < n; ++k) v.push_back(a + (b - a) * k / (n - 1));
        return v;
      }
    }
  } catch (const std::exception&) {
  }
  throw Error(kExitUsage, option + " " + text + ": expected A:B:N (B > A, 2 <= N <= 200) or one number");
}

std::vector<double> parse_list(const std::string& option, const std::string& text) {
  std::vector<double> v;
  std::stringstream ss(text);
  std::string item;
  try {
    while (std::getline(ss, item, ',')) v.push_back(std::stod(item));
  } catch (const std::exception&) {
    throw Error(kExitUsage, option + " " + text + ": expected numbers separated by commas");
  }
  for (double g : v)
    if (!(std::abs(g) < 1)) throw Error(kExitUsage, option + " " + text + ": |g| must be below 1");
  if (v.empty()) throw Error(kExitUsage, option + ": no value");
  return v;
}

}  // namespace

CLI::App* add_sweep_command(CLI::App& app, SweepCommand& a) {
  auto* sweep = app.add_subcommand("sweep", "Parameter-space sweeps");
  sweep->require_subcommand(1);
  auto* v = sweep->add_subcommand("validity", "Energy single scattering misses, per (extinction, absorption, g): the paper's Fig. 5");
  v->add_option("--scene", a.scene, "Scene JSON: tank, point source, camera (its medium is ignored)")->required();
  v->add_option("--extinction", a.extinction, "sigma grid A:B:N, mm^-1");
  v->add_option("--absorption", a.absorption, "kappa grid A:B:N, mm^-1 (points with kappa >= sigma, where nothing scatters, are skipped)");
  v->add_option("--g", a.g, "g values, comma separated");
  v->add_option("--photons", a.photons, "Photons per point (default 2^20)");
  v->add_option("--seed", a.seed, "Seed (same seed, same output)");
  v->add_option("--exclude-mm", a.exclude_mm, "Count pixels at rho >= this only (default 5 mm, as the paper's)");
  v->add_option("-o,--output", a.output, "CSV: extinction,absorption,g,energy_difference,std_error")->required();
  v->add_option("--plot", a.plot, "Map with the 5 % contour (PNG)");
  v->add_option("--device", a.device, "Vulkan device index (see `dilute devices`)");
  return sweep;
}

int run_sweep(const SweepCommand& a) {
  Scene scene = load_scene(a.scene);
  const auto sigmas = parse_range("--extinction", a.extinction), kappas = parse_range("--absorption", a.absorption);
  const auto gs = parse_list("--g", a.g);
  for (double s : sigmas)
    if (!(s > 0 && s <= 10)) throw Error(kExitUsage, "--extinction " + a.extinction + ": values must be in (0, 10] mm^-1");
  for (double k : kappas)
    if (!(k >= 0)) throw Error(kExitUsage, "--absorption " + a.absorption + ": values must be >= 0");
  for (const auto& out : {a.output, a.plot})
    if (!out.empty()) check_not_input(out, {a.scene});
  const auto& sp = scene.source.position_mm;
  const double room = std::min({sp[0], sp[1], scene.tank.size_mm[0] - sp[0], scene.tank.size_mm[1] - sp[1]});
  if (!(a.exclude_mm > 0 && a.exclude_mm < 0.5 * room))
    throw Error(kExitUsage, "--exclude-mm must be in (0, " + std::to_string(0.5 * room) + ") for this source position");
  vk::Context ctx(a.device < 0 ? std::nullopt : std::optional<uint32_t>(uint32_t(a.device)));
  MonteCarloSettings set;
  set.photons = a.photons;
  set.seed = a.seed;
  set.bins = 16;
  set.rho_min_mm = a.exclude_mm;
  set.rho_max_mm = room;  // the largest disc on the tank's face (corners are not counted)
  InterruptScope interrupt;
  set.stop = &InterruptScope::flag();
  const bool tty = isatty(STDERR_FILENO);
  std::vector<ValidityPoint> pts;
  size_t total = 0, done = 0;
  for (double s : sigmas)
    for (double k : kappas) total += k < s ? gs.size() : 0;
  for (double g : gs)
    for (double s : sigmas)
      for (double k : kappas) {
        if (k >= s) continue;  // beta = 0: nothing scatters, the measure is undefined
        if (InterruptScope::interrupted()) break;
        scene.medium = Medium{{s, s, s}, {s - k, s - k, s - k}, {g, g, g}};
        MonteCarloProfile mc = run_monte_carlo(ctx, scene, set);
        pts.push_back({s, k, g, mc.multiple_fraction, mc.multiple_fraction_se});
        ++done;
        if (tty) std::fprintf(stderr, "\rdilute: sweep validity: %zu / %zu points", done, total);
      }
  if (tty) std::fprintf(stderr, "\n");
  if (InterruptScope::interrupted()) throw Error(ExitCode(130), "interrupted (SIGINT): nothing written");
  std::string csv = "extinction,absorption,g,energy_difference,std_error\n";
  char buf[160];
  for (const auto& p : pts) {
    std::snprintf(buf, sizeof buf, "%.6g,%.6g,%.6g,%.6g,%.3g\n", p.extinction, p.absorption, p.g, p.energy_difference, p.std_error);
    csv += buf;
  }
  write_text_atomically(a.output, csv);
  if (!a.plot.empty()) {
    std::snprintf(buf, sizeof buf, "%s: energy single scattering misses at rho >= %g mm (%llu photons per point)",
                  a.scene.c_str(), a.exclude_mm, (unsigned long long)a.photons);
    write_validity_plot(a.plot, pts, buf);
  }
  std::fprintf(stderr, "dilute: %zu points written to %s\n", pts.size(), a.output.c_str());
  return kExitOk;
}

}  // namespace dilute::cmd
