#version 450
#extension GL_GOOGLE_include_directive : require
// Radial path: symmetric scenes depend on (x, y) only through rho, so the reduced profile q(rho)
// is integrated once (points.comp on a log-spaced rho grid) and every footprint sample here only
// interpolates it (4-point Lagrange in log rho) - no line integral per pixel.
layout(local_size_x_id = 20) in;  // workgroup size: a specialization constant (host: kWorkgroup)
#include "single_scatter.glsl"
#include "image_out.glsl"
#include "profile.glsl"

void accumulate_sample(REAL dx, REAL dy, REAL weight, inout REAL e[3]) {
  REAL r = SOURCE_SPHERE ? P(P_RADIUS) : REAL(0);
  REAL rho = sqrt(dx * dx + dy * dy);
  if (SOURCE_SPHERE) rho = max(rho, REAL(1e-6) * r);
  REAL q[3], lq[3];
  for (int c = 0; c < 3; ++c) {
    q[c] = REAL(0);
    lq[c] = REAL(0);
  }
  if (EFFECT_SINGLE) interpolate(rho, 0, q);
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
