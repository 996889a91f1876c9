// The validity map (paper Fig. 5): energy difference over (extinction, absorption), one panel
// per g, its 5 % contour, and the paper's claimed domain for comparison. cairo PNG.
#pragma once
#include <string>
#include <vector>

namespace dilute::cmd {

struct ValidityPoint {
  double extinction, absorption, g, energy_difference, std_error;
};

void write_validity_plot(const std::string& path, const std::vector<ValidityPoint>& points, const std::string& title);

}  // namespace dilute::cmd
