#include "radial_interpolation.h"

#include <algorithm>
#include <cmath>

namespace dilute {

RadialPosition locate(const LogRadialGrid& grid, double rho_mm) {
  const double f = (std::log(std::max(rho_mm, 1e-300)) - grid.u0) / grid.du;
  RadialPosition p;
  p.k0 = int(std::clamp(std::floor(f), 0.0, double(grid.centres - 2)));
  const double t_edge = (grid.u_edge - (grid.u0 + p.k0 * grid.du)) / grid.du;
  p.t = std::clamp(f - p.k0, 0.0, std::max(t_edge, 1.0));
  return p;
}

double interpolate_log_log(double m0, double m1, double t, double* d0, double* d1) {
  if (m0 > 0 && m1 > 0) {
    const double v = std::exp((1 - t) * std::log(m0) + t * std::log(m1));
    if (d0) *d0 = (1 - t) * v / m0;
    if (d1) *d1 = t * v / m1;
    return v;
  }
  t = std::min(t, 1.0);
  if (d0) *d0 = 1 - t;
  if (d1) *d1 = t;
  return (1 - t) * m0 + t * m1;
}

}  // namespace dilute
