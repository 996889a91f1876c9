// `dilute sweep validity`: the paper's Fig. 5 - per (extinction, absorption, g), the share of
// the camera's energy (pixels at rho >= the exclusion) that single scattering misses, by the
// Monte Carlo; CSV, and a map with its 5 % contour.
// `dilute sweep accuracy`: the paper's Fig. 8 - per (extinction, g), images synthesised with
// noise and fitted from random starts; the errors of sigma and g.
#pragma once
#include <cstdint>
#include <string>

namespace CLI {
class App;
}

namespace dilute::cmd {

struct SweepCommand {
  std::string mode;  // "validity" or "accuracy"
  std::string scene, output, plot, extinction = "0.005:0.06:12", absorption = "0:0.01:11", g = "0.9";
  uint64_t photons = 1 << 20;
  uint32_t seed = 1;
  double exclude_mm = 5;
  int device = -1;
  // accuracy: synthesise (noise), fit from random starts, per (extinction, g)
  std::string noise = "poisson:1e9", method = "lm";
  double albedo = 0.9;
  int seeds = 4;
};

CLI::App* add_sweep_command(CLI::App& app, SweepCommand& args);
int run_sweep(const SweepCommand& args);

}  // namespace dilute::cmd
