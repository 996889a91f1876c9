// Gauss-Legendre rules in float64 (Newton on the Legendre recurrence): the shaders' panel,
// cone and footprint rules are computed here once and uploaded.
#pragma once
#include <vector>

namespace dilute {

struct QuadratureRule {
  std::vector<double> nodes;    // on [-1, 1]
  std::vector<double> weights;  // sum to 2
};

QuadratureRule gauss_legendre(int n);

}  // namespace dilute
