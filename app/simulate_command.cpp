#include "simulate_command.h"

#include <CLI/CLI.hpp>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstdio>

#include "app_support.h"
#include "atomic_file.h"
#include "errors.h"
#include "interrupt.h"
#include "monte_carlo.h"
#include "scene.h"
#include "vulkan_context.h"

namespace dilute::cmd {

CLI::App* add_simulate_command(CLI::App& app, SimulateCommand& a) {
  auto* s = app.add_subcommand("simulate", "Monte Carlo of all scattering orders: radial profile of single and multiple scattering (CSV)");
  s->add_option("scene", a.scene, "Scene JSON (point source)")->required();
  s->add_option("-o,--output", a.output, "Output CSV (stdout without)");
  s->add_option("--photons", a.photons, "Photons per channel (default 2^22; at most 2^31)");
  s->add_option("--seed", a.seed, "Seed: same seed, same output, bit for bit");
  s->add_option("--bins", a.bins, "Log-spaced radial bins (1..64)");
  s->add_option("--rho-min-mm", a.rho_min_mm, "Inner edge of the first bin, mm")->check(kFinite);
  s->add_option("--rho-max-mm", a.rho_max_mm, "Outer edge of the last bin, mm (the annuli must lie on the tank's face)")
      ->check(kFinite);
  s->add_option("--device", a.device, "Vulkan device index (see `dilute devices`)");
  return s;
}

int run_simulate(const SimulateCommand& a) {
  Scene scene = load_scene(a.scene);
  const Medium& m = scene.require_medium();
  if (!a.output.empty()) check_output(a.output, {a.scene});
  // The annuli's areas are exact only where they lie on the tank's face.
  const double room = scene.face_disc_radius_mm();
  if (a.rho_max_mm > room) {
    char buf[400];
    std::snprintf(buf, sizeof buf,
                  "%s: --rho-max-mm %g reaches past the tank's face: its source is %g mm from the nearest side wall (the "
                  "annuli are centred on the source; lower --rho-max-mm or centre the source, as examples/tank_centre.json)",
                  a.scene.c_str(), a.rho_max_mm, room);
    throw Error(kExitUsage, buf);
  }
  vk::Context ctx(a.device < 0 ? std::nullopt : std::optional<uint32_t>(uint32_t(a.device)));
  MonteCarloSettings set;
  set.photons = a.photons;
  set.seed = a.seed;
  set.bins = a.bins;
  set.rho_min_mm = a.rho_min_mm;
  set.rho_max_mm = a.rho_max_mm;
  InterruptScope interrupt;
  set.stop = &InterruptScope::flag();
  const bool tty = isatty(STDERR_FILENO);
  std::array<MonteCarloProfile, 3> ch;
  for (int c = 0; c < 3 && !InterruptScope::interrupted(); ++c) {
    set.channel = c;
    // Equal channels share one simulation.
    if (c > 0 && m.extinction[c] == m.extinction[0] && m.scattering[c] == m.scattering[0] && m.g[c] == m.g[0] &&
        scene.source.intensity[c] == scene.source.intensity[0]) {
      ch[c] = ch[0];
      continue;
    }
    set.progress = [&](uint64_t done, uint64_t total) {
      if (tty) std::fprintf(stderr, "\rdilute: simulate channel %c: %5.1f %%", "RGB"[c], 100.0 * double(done) / double(total));
    };
    ch[c] = run_monte_carlo(ctx, scene, set);
    if (tty) std::fprintf(stderr, "\n");
  }
  if (InterruptScope::interrupted()) throw Error(ExitCode(130), "interrupted: nothing written");
  interrupt.close();
  std::string csv = "rho_min_mm,rho_max_mm";
  for (const char* c : {"R", "G", "B"})
    csv += std::string(",single_") + c + ",single_" + c + "_se,multiple_" + c + ",multiple_" + c + "_se";
  csv += "\n";
  char buf[128];
  for (int b = 0; b < a.bins; ++b) {
    std::snprintf(buf, sizeof buf, "%.9g,%.9g", ch[0].rho_edges_mm[b], ch[0].rho_edges_mm[b + 1]);
    csv += buf;
    for (int c = 0; c < 3; ++c) {
      std::snprintf(buf, sizeof buf, ",%.9g,%.3g,%.9g,%.3g", ch[c].radiance[0][b], ch[c].std_error[0][b], ch[c].radiance[1][b],
                    ch[c].std_error[1][b]);
      csv += buf;
    }
    csv += "\n";
  }
  if (a.output.empty()) std::fwrite(csv.data(), 1, csv.size(), stdout);
  else write_text_atomically(a.output, csv);
  for (int c = 0; c < 3; ++c) {
    const MonteCarloProfile& p = ch[c];
    char bulb[64] = "";
    if (scene.source.kind == Source::Kind::Sphere) std::snprintf(bulb, sizeof bulb, ", by the bulb %.6g +- %.2g", p.bulb, p.bulb_se);
    // The camera lobe reweights the turns: the balance then holds in expectation only.
    const bool lobe = set.camera_lobe_percent > 0 && std::abs(m.g[c]) > set.camera_lobe_from_g;
    std::fprintf(stderr,
                 "dilute: channel %c: %llu photons in %.2f s; of %.6g W emitted: escaped %.6g +- %.2g, absorbed %.6g +- %.2g%s, "
                 "capped %.2g (balance %.2g: %s)\n",
                 "RGB"[c], (unsigned long long)p.photons, p.seconds, p.emitted, p.escaped, p.escaped_se, p.absorbed, p.absorbed_se,
                 bulb, p.capped, balance_miss(p),
                 lobe ? "in expectation only, the camera lobe weights the turns at this |g|" : "per photon, to rounding");
    if (const std::string w = capped_warning(p, "RGB"[c], set.max_bounces, "the multiple-scattering profile"); !w.empty())
      std::fprintf(stderr, "dilute: warning: %s\n", w.c_str());
    if (const std::string w = balance_warning(p, "RGB"[c], "the multiple-scattering profile"); !w.empty())
      std::fprintf(stderr, "dilute: warning: %s\n", w.c_str());
  }
  return kExitOk;
}

}  // namespace dilute::cmd
