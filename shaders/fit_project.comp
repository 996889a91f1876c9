#version 450
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_arithmetic : require
// The fit's projection, once per weighting round: the data and weights of every masked pixel
// whose footprint is one sample, projected onto the radial profile's interpolation basis. With
// f_i = I0 e^{-sigma h0(rho_i)} q_i at the profile nodes, such a pixel's model is
// R = sum_a A_a f_{k+a} (A_a = Lagrange weight / rho, geometry only), so for any medium
//     sum w E R = sum_i D_i f_i,   sum w R R' = sum_ij G_ij f_i f'_j,
// D_i = sum w E A_i, G_ij = sum w A_i A_j (band 3): each optimiser step then costs O(bins) on
// the host instead of a pass over the image. Workgroup k owns the pixels whose stencil starts
// at node k (an annulus of centres, enumerated row by row) and writes 48 sums: per channel
// D[4], G[10] (upper triangle of the 4 x 4 block), sum w E^2, count. Pixels with s x s > 1
// footprints (next to the source) are listed for fit_reduce instead.
layout(local_size_x_id = 20) in;
#include "single_scatter.glsl"
#include "footprint.glsl"

layout(constant_id = 12) const int WEIGHTING = 0;  // as fit_reduce.comp

layout(std430, set = 0, binding = 2) readonly buffer MeasuredR { float measured_r[]; };
layout(std430, set = 0, binding = 3) readonly buffer MeasuredG { float measured_g[]; };
layout(std430, set = 0, binding = 4) readonly buffer MeasuredB { float measured_b[]; };
layout(std430, set = 0, binding = 5) readonly buffer Mask { uint mask[]; };
layout(std430, set = 0, binding = 6) writeonly buffer Partial { REAL partial[]; };
layout(std430, set = 0, binding = 7) readonly buffer WeightR { float weight_r[]; };
layout(std430, set = 0, binding = 8) readonly buffer WeightG { float weight_g[]; };
layout(std430, set = 0, binding = 9) readonly buffer WeightB { float weight_b[]; };
// [0]: listed pixels, [1]: unused, [2 + t]: pixel index | (s << 27)
layout(std430, set = 0, binding = 10) buffer Near { uint near_list[]; };

const int SUMS = 16;
const int MAX_SUBGROUPS = 64;
shared REAL by_subgroup[MAX_SUBGROUPS * 3 * SUMS];

float measured(int c, int k) { return c == 0 ? measured_r[k] : c == 1 ? measured_g[k] : measured_b[k]; }
float weight_model(int c, int k) { return c == 0 ? weight_r[k] : c == 1 ? weight_g[k] : weight_b[k]; }

// The stencil start of profile.glsl's interpolate() for a pixel centre at rho (mm); -1 below
// the grid. Must match interpolate() exactly: the same float32 arithmetic.
int stencil_start(REAL rho) {
  float x = (log(float(rho)) - float(P(P_LOG_RHO0))) / float(P(P_LOG_RHO_STEP));
  if (x <= 0.0) return -1;
  return clamp(int(floor(x)) - 1, 0, pc.nbins - 4);
}

void main() {
  const int k = int(gl_WorkGroupID.x);
  const REAL p = P(P_MM_PER_PIXEL), u0 = P(P_LOG_RHO0), du = P(P_LOG_RHO_STEP);
  // Centres of this workgroup's annulus (pixel units), with a margin for float32 rounding.
  REAL r0 = k == 0 ? REAL(0) : exp_r(u0 + REAL(k + 1) * du) * REAL(0.9999) / p;
  REAL r1 = exp_r(u0 + REAL(k == pc.nbins - 4 ? pc.nbins - 1 : k + 2) * du) * REAL(1.0001) / p;
  REAL acc[3 * SUMS];
  for (int q = 0; q < 3 * SUMS; ++q) acc[q] = REAL(0);
  const REAL fx = P(P_SOURCE_FRAC_X), fy = P(P_SOURCE_FRAC_Y);
  // Rows: oy = (j - source_j) + 1/2 - fy within [-r1, r1].
  const REAL jlo = max(REAL(0), floor(REAL(pc.source_j) - REAL(0.5) + fy - r1) - REAL(1));
  const REAL jhi = min(REAL(pc.height - 1), ceil(REAL(pc.source_j) - REAL(0.5) + fy + r1) + REAL(1));
  for (int j = int(jlo) + int(gl_LocalInvocationID.x); j <= int(jhi); j += int(gl_WorkGroupSize.x)) {
    ++loop_count;
    REAL oy = REAL(j - pc.source_j) + (REAL(0.5) - fy);
    REAL b2 = r1 * r1 - oy * oy;
    if (b2 < REAL(0)) continue;
    REAL b = sqrt(b2), a = sqrt(max(r0 * r0 - oy * oy, REAL(0)));
    // ox in [a, b] and [-b, -a] (i = ox + source_i - 1/2 + fx), one pixel of margin each side
    // for rounding; spans that meet (a small) merge, so no pixel is visited twice.
    const REAL shift = REAL(pc.source_i) - REAL(0.5) + fx;
    int r0i = max(0, int(floor(a + shift)) - 1), r1i = min(pc.width - 1, int(ceil(b + shift)) + 1);
    int l0i = max(0, int(floor(-b + shift)) - 1), l1i = min(pc.width - 1, int(ceil(-a + shift)) + 1);
    bool merged = l1i >= r0i - 1;
    for (int side = 0; side < (merged ? 1 : 2); ++side) {
      int i0 = side == 0 ? (merged ? min(l0i, r0i) : l0i) : r0i;
      int i1 = side == 0 ? (merged ? max(l1i, r1i) : l1i) : r1i;
      for (int i = i0; i <= i1; ++i) {
        ++loop_count;
        int idx = j * pc.width + i;
        if ((mask[idx >> 5] & (1u << (idx & 31))) == 0u) continue;
        REAL ox, oyy, near_px;
        pixel_offset(i, j, ox, oyy, near_px);
        REAL rho = p * sqrt(ox * ox + oyy * oyy);
        int start = stencil_start(rho);
        if (start != k && !(start == -1 && k == 0)) continue;  // another workgroup's pixel
        int s = footprint_order(near_px);
        if (s > 1 || start == -1) {  // (below the grid: interpolate()'s own branch, in fit_reduce)
          uint slot = atomicAdd(near_list[0], 1u);
          near_list[2 + slot] = uint(idx) | (uint(s) << 27);
          continue;
        }
        // Lagrange weights at rho within nodes k..k+3, divided by rho (as interpolate()).
        float x = (log(float(rho)) - float(u0)) / float(du);
        REAL f = REAL(x) - REAL(k);
        REAL r = rho * exp_r(-(u0 + (REAL(k) + f) * du)) - REAL(1);
        f += r * (REAL(1) - r * (REAL(0.5) - r / REAL(3))) / du;
        REAL A[4];
        A[0] = -(f - REAL(1)) * (f - REAL(2)) * (f - REAL(3)) / REAL(6) / rho;
        A[1] = f * (f - REAL(2)) * (f - REAL(3)) / REAL(2) / rho;
        A[2] = -f * (f - REAL(1)) * (f - REAL(3)) / REAL(2) / rho;
        A[3] = f * (f - REAL(1)) * (f - REAL(2)) / REAL(6) / rho;
        for (int c = 0; c < 3; ++c) {
          const REAL a = channel(c, PC_FIT_DATA_SCALE);  // (the A are geometry: unscaled)
          REAL e = REAL(measured(c, idx)) * a;
          REAL w = REAL(1);
          if (WEIGHTING != 0) {
            REAL model = max(REAL(weight_model(c, idx)) * a, P(P_FIT_WEIGHT_FLOOR + c));
            w = WEIGHTING == 1 ? REAL(1) / model : REAL(1) / (model * model);
          }
          int o = c * SUMS;
          for (int u = 0; u < 4; ++u) acc[o + u] += w * e * A[u];
          acc[o + 4] += w * A[0] * A[0];
          acc[o + 5] += w * A[0] * A[1];
          acc[o + 6] += w * A[0] * A[2];
          acc[o + 7] += w * A[0] * A[3];
          acc[o + 8] += w * A[1] * A[1];
          acc[o + 9] += w * A[1] * A[2];
          acc[o + 10] += w * A[1] * A[3];
          acc[o + 11] += w * A[2] * A[2];
          acc[o + 12] += w * A[2] * A[3];
          acc[o + 13] += w * A[3] * A[3];
          acc[o + 14] += w * e * e;
          acc[o + 15] += REAL(1);
        }
      }
    }
  }
  for (int q = 0; q < 3 * SUMS; ++q) {
    REAL v = subgroupAdd(acc[q]);
    if (subgroupElect()) by_subgroup[gl_SubgroupID * uint(3 * SUMS) + uint(q)] = v;
  }
  barrier();
  const uint lid = gl_LocalInvocationID.x;
  if (lid < uint(3 * SUMS)) {
    REAL total = REAL(0);
    for (uint sg = 0u; sg < gl_NumSubgroups; ++sg) total += by_subgroup[sg * uint(3 * SUMS) + lid];
    partial[gl_WorkGroupID.x * uint(3 * SUMS) + lid] = total;
  }
  // loop_count: the host checks the budget through fit_reduce's pixels; rows here are few.
}
