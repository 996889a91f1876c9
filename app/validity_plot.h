// The validity map (paper Fig. 5): energy difference over (extinction, absorption), one panel
// per g, its 5 % contour, and the paper's claimed domain for comparison. cairo PNG.
#pragma once
#include <string>
#include <vector>

namespace dilute::cmd {

struct ValidityPoint {
  double extinction, absorption, g, energy_difference, std_error;
  // The Monte Carlo's figure is not to be trusted here (energy left in the medium at the bounce
  // cap, or the camera lobe's energy balance broken: host/monte_carlo.h): the map crosses it out.
  bool unreliable = false;
};

// The map's axes and legend: x and y are a point's extinction and absorption fields (a sweep
// over other quantities fills them with its own), one panel per g.
struct MapStyle {
  std::string x_label = "extinction sigma (mm^-1)", y_label = "absorption kappa (mm^-1)";
  std::string legend = "colour: energy single scattering misses (0 white .. 100 % dark red, linear); black: 5 % contour; "
                       "blue dashed: the paper's claimed valid domain; grey: kappa >= sigma";
  double full_scale = 1;       // value drawn darkest
  double contour = 0.05;       // <= 0: none
  bool paper_domain = true;    // the dashed sigma < 0.04, kappa < 0.004 box
};

void write_validity_plot(const std::string& path, const std::vector<ValidityPoint>& points, const std::string& title,
                         const MapStyle& style = {});

}  // namespace dilute::cmd
