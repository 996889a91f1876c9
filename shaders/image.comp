#version 450
#extension GL_GOOGLE_include_directive : require
// Per-pixel path: every pixel integrates its own line of sight. Works for any scene (e.g. a
// bulb with a non-uniform emission profile). Pixels whose footprint needs s x s > 1 samples
// (near the source, or large sigma p) are listed instead, and their samples are traced as
// separate invocations by points.comp: one invocation never carries s^2 line integrals
// (lavapipe's per-invocation loop budget, common.glsl).
layout(local_size_x_id = 20) in;  // workgroup size: a specialization constant (host: kWorkgroup)
#include "single_scatter.glsl"
#include "image_out.glsl"

void main() {
  int i = int(gl_GlobalInvocationID.x);
  int j = pc.row0 + int(gl_GlobalInvocationID.y);
  if (i >= pc.width || j >= pc.height) return;
  int index = j * pc.width + i;
  REAL ox, oy, near_px;
  pixel_offset(i, j, ox, oy, near_px);
  REAL e[3];
  for (int c = 0; c < 3; ++c) e[c] = REAL(0);
  REAL p = P(P_MM_PER_PIXEL);
  // A point source's own pixel diverges like 1/rho: it is masked, never evaluated.
  if (SOURCE_SPHERE || near_px * p >= P(P_EXCLUDE_RADIUS)) {
    int s = footprint_order(near_px);
    if (s > 1) {
      list_pixel(index, s);
    } else {
      REAL dx = ox * p, dy = oy * p;
      if (over_tank(dx, dy)) {
        LineOfSight los = trace_line(dx, dy);
        finish_radiance(los.rho, los.q, los.lq, los.z_front, e, REAL(1));
        atomicMax(status[1], uint(loop_count));
      }
    }
  }
  store_pixel(index, e);
}
