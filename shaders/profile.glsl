// The radial profile (points.comp's output on a log-spaced rho grid) and its interpolation.
layout(std430, set = 0, binding = 1) readonly buffer Profile { REAL profile[]; };  // 14 per bin (points.comp)

REAL profile_at(int bin, int c) { return profile[14 * bin + c]; }


// Where rho falls on the profile's grid: the stencil's first node and its four weights, or
// (below the grid) the scale q ~ rho. Found once per footprint sample, used for each column.
struct Stencil {
  int k;        // nodes k..k+3; -1: below the grid
  REAL w[4];    // Lagrange weights (below the grid: w[0] = rho / rho0)
};

Stencil stencil_at(REAL rho) {
  Stencil st;
  // The bin from a float32 log; the position within the stencil in full precision from the
  // distance to its first node (a float32 position alone cost ~1e-6 of the value, whatever
  // the number of bins: docs/PERFORMANCE.md).
  float x = (log(float(rho)) - float(P(P_LOG_RHO0))) / float(P(P_LOG_RHO_STEP));
  int n = pc.nbins;
  if (x <= 0.0) {  // below the grid (only the sphere's axis): E is flat there, q ~ rho
    st.k = -1;
    st.w[0] = rho / exp_r(P(P_LOG_RHO0));
    st.w[1] = st.w[2] = st.w[3] = REAL(0);
    return st;
  }
  int k = clamp(int(floor(x)) - 1, 0, n - 4);
  // f0 from float32, then one Newton step on ln(rho) in REAL: r = rho e^{-y0} - 1 ~ 1e-6,
  // ln(1 + r) = r - r^2/2 + r^3/3 leaves O(r^4).
  REAL f = REAL(x) - REAL(k);  // in [0, 3]: position among nodes k..k+3
  REAL r = rho * exp_r(-(P(P_LOG_RHO0) + (REAL(k) + f) * P(P_LOG_RHO_STEP))) - REAL(1);
  f += r * (REAL(1) - r * (REAL(0.5) - r / REAL(3))) / P(P_LOG_RHO_STEP);
  st.k = k;
  st.w[0] = -(f - REAL(1)) * (f - REAL(2)) * (f - REAL(3)) / REAL(6);
  st.w[1] = f * (f - REAL(2)) * (f - REAL(3)) / REAL(2);
  st.w[2] = -f * (f - REAL(1)) * (f - REAL(3)) / REAL(2);
  st.w[3] = f * (f - REAL(1)) * (f - REAL(2)) / REAL(6);
  return st;
}

// Profile quantity at column `first` (0: q, 8: dq/dsigma, 11: dq/dg) for the three channels.
void interpolate(Stencil st, int first, out REAL q[3]) {
  if (st.k < 0) {
    for (int c = 0; c < 3; ++c) q[c] = profile_at(0, first + c) * st.w[0];
    return;
  }
  const int k = st.k;
  for (int c = 0; c < 3; ++c)
    q[c] = st.w[0] * profile_at(k, first + c) + st.w[1] * profile_at(k + 1, first + c) +
           st.w[2] * profile_at(k + 2, first + c) + st.w[3] * profile_at(k + 3, first + c);
}

void interpolate(REAL rho, int first, out REAL q[3]) { interpolate(stencil_at(rho), first, q); }
