#include "gauss_legendre.h"

#include <cmath>
#include <numbers>

namespace dilute {

namespace {
// P_n(x) and P_n'(x) by the three-term recurrence.
void legendre(int n, double x, double& p, double& dp) {
  double p0 = 1, p1 = x;
  for (int k = 2; k <= n; ++k) {
    double p2 = ((2 * k - 1) * x * p1 - (k - 1) * p0) / k;
    p0 = p1;
    p1 = p2;
  }
  p = n == 0 ? 1 : p1;
  dp = n * (x * p1 - p0) / (x * x - 1);
}
}  // namespace

QuadratureRule gauss_legendre(int n) {
  QuadratureRule rule;
  rule.nodes.resize(n);
  rule.weights.resize(n);
  for (int i = 0; i < n; ++i) {
    double x = std::cos(std::numbers::pi * (i + 0.75) / (n + 0.5));  // Tricomi's initial guess
    double p, dp;
    for (int it = 0; it < 100; ++it) {  // Newton
      legendre(n, x, p, dp);
      double dx = p / dp;
      x -= dx;
      if (std::abs(dx) < 1e-16) break;
    }
    legendre(n, x, p, dp);  // the derivative at the converged node
    rule.nodes[n - 1 - i] = x;
    rule.weights[n - 1 - i] = 2 / ((1 - x * x) * dp * dp);
  }
  return rule;
}

}  // namespace dilute
