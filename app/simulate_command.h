// `dilute simulate`: the Monte Carlo of a scene (all scattering orders), its radial profile
// split into single and multiple scattering with standard errors, as CSV.
#pragma once
#include <cstdint>
#include <string>

namespace CLI {
class App;
}

namespace dilute::cmd {

struct SimulateCommand {
  std::string scene, output;
  uint64_t photons = 1 << 22;
  uint32_t seed = 1;
  int bins = 48;
  double rho_min_mm = 1, rho_max_mm = 140;
  int device = -1;
};

CLI::App* add_simulate_command(CLI::App& app, SimulateCommand& args);
int run_simulate(const SimulateCommand& args);

}  // namespace dilute::cmd
