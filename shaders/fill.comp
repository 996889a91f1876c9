#version 450
#extension GL_GOOGLE_include_directive : require
// Radial path: symmetric scenes depend on (x, y) only through rho, so the reduced profile q(rho)
// is integrated once (points.comp on a log-spaced rho grid) and every footprint sample here only
// interpolates it (4-point Lagrange in log rho) - no line integral per pixel.
layout(local_size_x_id = 20) in;  // workgroup size: a specialization constant (host: kWorkgroup)
#include "single_scatter.glsl"
#include "footprint.glsl"

layout(std430, set = 0, binding = 1) readonly buffer Profile { REAL profile[]; };  // 8 per bin

REAL profile_at(int bin, int c) { return profile[8 * bin + c]; }

void interpolate(REAL rho, out REAL q[3]) {
  // Index arithmetic in float32: GLSL has no float64 log; a 1e-7 relative error in the
  // position is far below what a float32 output pixel can show.
  float x = (log(float(rho)) - float(P(P_LOG_RHO0))) / float(P(P_LOG_RHO_STEP));
  int n = pc.nbins;
  if (x <= 0.0) {  // below the grid (only the sphere's axis): E is flat there, q ~ rho
    for (int c = 0; c < 3; ++c) q[c] = profile_at(0, c) * rho / exp_r(P(P_LOG_RHO0));
    return;
  }
  int k = clamp(int(floor(x)) - 1, 0, n - 4);
  REAL f = REAL(x - float(k));  // in [0, 3]: position among nodes k..k+3
  REAL w0 = -(f - REAL(1)) * (f - REAL(2)) * (f - REAL(3)) / REAL(6);
  REAL w1 = f * (f - REAL(2)) * (f - REAL(3)) / REAL(2);
  REAL w2 = -f * (f - REAL(1)) * (f - REAL(3)) / REAL(2);
  REAL w3 = f * (f - REAL(1)) * (f - REAL(2)) / REAL(6);
  for (int c = 0; c < 3; ++c)
    q[c] = w0 * profile_at(k, c) + w1 * profile_at(k + 1, c) + w2 * profile_at(k + 2, c) + w3 * profile_at(k + 3, c);
}

void accumulate_sample(REAL dx, REAL dy, REAL weight, inout REAL e[3]) {
  REAL r = SOURCE_SPHERE ? P(P_RADIUS) : REAL(0);
  REAL rho = sqrt(dx * dx + dy * dy);
  if (SOURCE_SPHERE) rho = max(rho, REAL(1e-6) * r);
  REAL q[3], lq[3];
  for (int c = 0; c < 3; ++c) {
    q[c] = REAL(0);
    lq[c] = REAL(0);
  }
  if (EFFECT_SINGLE) interpolate(rho, q);
  REAL z_front = REAL(-1);
  if (SOURCE_SPHERE && rho < r) {
    REAL w = sqrt((r - rho) * (r + rho));
    z_front = P(P_SOURCE_Z) - w;
    if (EFFECT_DIRECT)
      for (int c = 0; c < 3; ++c) lq[c] = bulb_radiance(c, dx, dy, w);
  }
  finish_radiance(rho, q, lq, z_front, e, weight);
}

void main() { shade_pixel(); }
