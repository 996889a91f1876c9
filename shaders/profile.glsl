// The radial profile (points.comp's output on a log-spaced rho grid) and its interpolation.
layout(std430, set = 0, binding = 1) readonly buffer Profile { REAL profile[]; };  // 14 per bin (points.comp)

REAL profile_at(int bin, int c) { return profile[14 * bin + c]; }


// Profile quantity at column `first` (0: q, 8: dq/dsigma, 11: dq/dg) for the three channels.
void interpolate(REAL rho, int first, out REAL q[3]) {
  // Index arithmetic in float32: GLSL has no float64 log; a 1e-7 relative error in the
  // position is far below what a float32 output pixel can show.
  float x = (log(float(rho)) - float(P(P_LOG_RHO0))) / float(P(P_LOG_RHO_STEP));
  int n = pc.nbins;
  if (x <= 0.0) {  // below the grid (only the sphere's axis): E is flat there, q ~ rho
    for (int c = 0; c < 3; ++c) q[c] = profile_at(0, first + c) * rho / exp_r(P(P_LOG_RHO0));
    return;
  }
  int k = clamp(int(floor(x)) - 1, 0, n - 4);
  REAL f = REAL(x - float(k));  // in [0, 3]: position among nodes k..k+3
  REAL w0 = -(f - REAL(1)) * (f - REAL(2)) * (f - REAL(3)) / REAL(6);
  REAL w1 = f * (f - REAL(2)) * (f - REAL(3)) / REAL(2);
  REAL w2 = -f * (f - REAL(1)) * (f - REAL(3)) / REAL(2);
  REAL w3 = f * (f - REAL(1)) * (f - REAL(2)) / REAL(6);
  for (int c = 0; c < 3; ++c)
    q[c] = w0 * profile_at(k, first + c) + w1 * profile_at(k + 1, first + c) + w2 * profile_at(k + 2, first + c) +
           w3 * profile_at(k + 3, first + c);
}


