// `dilute choose` (paper §3.4, Fig. 7): which concentration to fit. Each volume's photograph
// gives sigma-hat from the bulb's dimming against a pure-water photograph (Eq. 3); sigma is
// proportional to volume (Eq. 8), so sigma-hat is linear in volume while single scattering
// describes the bulb's line of sight, and falls below the line when multiple scattering adds
// light there. The command finds where it stops being linear, recommends the largest volume
// still on the line (the best signal while the paper's rule holds), says what the Monte Carlo
// predicts for multiple scattering away from the bulb at that sigma, and plots sigma-hat
// against volume.
#pragma once
#include <string>
#include <vector>

namespace CLI {
class App;
}

namespace dilute::cmd {

struct ChooseCommand {
  std::string scene, water, output, plot;
  std::vector<std::string> images;  // VOLUME=IMAGE.exr, volume in ml
  double tolerance = 0.05;          // relative departure from the line that ends the linear range
  int device = -1;
};

CLI::App* add_choose_command(CLI::App& app, ChooseCommand& args);
int run_choose(const ChooseCommand& args);

}  // namespace dilute::cmd
