#version 450
#extension GL_GOOGLE_include_directive : require
// Lines of sight at listed offsets (dx, dy) from the source. Used for `dilute model --points`
// (per-pixel path) and for the radial profile (offsets (rho_i, 0)).
// Output per point: q[0..2], lq[0..2], z_front, loop count, dq/dsigma[0..2], dq/dg[0..2]
// (14 REALs; the derivatives only with DERIVATIVES); the host applies the closed-form
// factors in float64, so a float32 evaluation keeps its accuracy over any dynamic range.
layout(local_size_x_id = 20) in;  // workgroup size: a specialization constant (host: kWorkgroup)
#include "single_scatter.glsl"

layout(std430, set = 0, binding = 1) readonly buffer Offsets { REAL offsets[]; };
layout(std430, set = 0, binding = 2) writeonly buffer Lines { REAL lines[]; };

void main() {
  int i = pc.row0 + int(gl_GlobalInvocationID.x);  // row0: first point of this dispatch
  if (i >= pc.width) return;
  LineOfSight los = trace_line(offsets[2 * i], offsets[2 * i + 1]);
  for (int c = 0; c < 3; ++c) {
    lines[14 * i + c] = los.q[c];
    lines[14 * i + 3 + c] = los.lq[c];
  }
  lines[14 * i + 6] = los.z_front;
  lines[14 * i + 7] = REAL(loop_count);
  for (int c = 0; c < 3; ++c) {
    lines[14 * i + 8 + c] = los.dq_dsigma[c];
    lines[14 * i + 11 + c] = los.dq_dg[c];
  }
}
