// POINTS.csv (header x_mm,y_mm) in; x_mm,y_mm,R,G,B out with full float64 precision.
#pragma once
#include <array>
#include <string>
#include <vector>

#include "scene.h"

namespace dilute {

std::vector<std::array<double, 2>> read_points_csv(const std::string& path);
std::string format_radiance_csv(const std::vector<std::array<double, 2>>& points, const std::vector<Rgb>& values);

}  // namespace dilute
