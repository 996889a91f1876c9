// `dilute sweep validity`: the paper's Fig. 5 - per (extinction, absorption, g), the share of
// the camera's energy (pixels at rho >= the exclusion) that single scattering misses, by the
// Monte Carlo; CSV, and a map with its 5 % contour.
// `dilute sweep accuracy`: the paper's Fig. 8 - per (extinction, g), images synthesised with
// noise and fitted from random starts; the errors of sigma and g.
// Both take --shard I/N (every N-th point from the I-th: a batch scheduler runs the parts on
// many machines, each point's result the same as in the whole run) and `dilute sweep merge`
// joins the parts' CSVs back into the whole run's order.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace CLI {
class App;
}

namespace dilute::cmd {

struct SweepCommand {
  std::string mode;  // "validity", "accuracy" or "merge"
  std::string scene, output, plot, extinction = "0.005:0.06:12", absorption = "0:0.01:11", g = "0.9";
  uint64_t photons = 1 << 20;
  uint32_t seed = 1;
  double exclude_mm = 5;
  int device = -1;
  // accuracy: synthesise (noise), fit from random starts, per (extinction, g)
  std::string noise = "poisson:1e9", method = "lm";
  double albedo = 0.9;
  int seeds = 4;
  std::string shard;                // "I/N", 1 <= I <= N
  std::vector<std::string> inputs;  // merge: the shards' CSVs
};

CLI::App* add_sweep_command(CLI::App& app, SweepCommand& args);
int run_sweep(const SweepCommand& args);

}  // namespace dilute::cmd
