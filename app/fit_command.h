// `dilute fit`: its options and its run (image + scene [+ water] -> table, RESULT.json, plot).
#pragma once
#include <cstdint>
#include <optional>
#include <string>

namespace CLI {
class App;
}

namespace dilute::cmd {

struct FitCommand {
  std::string image, scene, output, method = "lm", weighting = "poisson", mask, residuals, plot, water;
  std::string start = "grid", precision = "fp64", quality;
  std::string transport = "auto";  // single | full | auto (issue 8)
  bool transport_given = false;     // --transport on the command line (else the default auto)
  uint64_t photons = uint64_t(1) << 21;  // full transport: per medium and evaluation
  uint32_t mc_seed = 1;
  double target_error_percent = -1;            // full transport: refit at more photons until met
  uint64_t max_photons = uint64_t(1) << 25;
  uint64_t max_pixels = uint64_t(1) << 20;  // full transport: binned k x k above this many used pixels
  int independent_steps = 1;    // full transport: last steps on independent Monte Carlos (0: the fixed point)
  bool bounded_albedo = false;  // full transport: the estimate censored at albedo 1 (else free past it to 1.1)
  double transport_tolerance = 0.05;  // auto: share of higher orders single scattering may miss
  double exclude_mm = -1;  // < 0: default (the bulb's radius, if any, + 3 pixels)
  int device = -1;
  bool precision_given = false;
};

CLI::App* add_fit_command(CLI::App& app, FitCommand& args);
int run_fit(const FitCommand& args);

}  // namespace dilute::cmd
