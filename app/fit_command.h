// `dilute fit`: its options and its run (image + scene [+ water] -> table, RESULT.json, plot).
#pragma once
#include <optional>
#include <string>

namespace CLI {
class App;
}

namespace dilute::cmd {

struct FitCommand {
  std::string image, scene, output, method = "lm", weighting = "poisson", mask, residuals, plot, water;
  std::string start = "grid", precision = "fp64", quality;
  double exclude_mm = -1;  // < 0: default (the bulb's radius, if any, + 3 pixels)
  int device = -1;
  bool precision_given = false;
};

CLI::App* add_fit_command(CLI::App& app, FitCommand& args);
int run_fit(const FitCommand& args);

}  // namespace dilute::cmd
