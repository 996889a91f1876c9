// A radial profile on log-spaced centres (the Monte Carlo's bins) spread over pixels: log-log
// between the two centres around a radius, held inside the first centre, and beyond the last
// extrapolated along the last pair up to the profile's outer edge. Held flat there instead,
// both the fit's model and the benchmark's photographs had too much light near the wall
// (2026-12-14); the rule lives here once.
#pragma once

namespace dilute {

struct LogRadialGrid {
  double u0 = 0;      // log of the first centre's radius (log mm)
  double du = 0;      // spacing of the centres in log radius
  int centres = 0;    // at least 2
  double u_edge = 0;  // log of the outer edge: no extrapolation beyond it
};

// Between centres k0 and k0 + 1 at fraction t: 0 inside the first centre, above 1 beyond the
// last (at most to u_edge).
struct RadialPosition {
  int k0 = 0;
  double t = 0;
};

RadialPosition locate(const LogRadialGrid& grid, double rho_mm);

// The profile's value at t between bin values m0 and m1, and its derivatives in them (d0, d1:
// optional). Log-log where both are positive; linear where one is empty, then with t <= 1 (a
// linear extrapolation could go negative).
double interpolate_log_log(double m0, double m1, double t, double* d0 = nullptr, double* d1 = nullptr);

}  // namespace dilute
