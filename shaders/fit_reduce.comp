#version 450
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_arithmetic : require
// The fit's per-iteration work: predict every masked pixel from the radial profile (beta = 1),
// with (DERIVATIVES, single_scatter.glsl's constant) its derivatives in sigma and g, and reduce
// per channel to the weighted sums the host's optimisers need (without DERIVATIVES the sums in
// Rs, Rg stay 0: a simplex does not read them). Nothing per pixel leaves the device; each
// workgroup writes 36 partial sums.
layout(local_size_x_id = 20) in;
#include "single_scatter.glsl"
#include "footprint.glsl"
#include "profile.glsl"

// 0 uniform, 1 Poisson 1/mu, 2 relative 1/mu^2, mu from the weight planes (the model image at
// the estimate of the previous reweighting round: fixed while the optimiser runs, so the
// iterations converge to the maximum-likelihood equations - IRLS).
layout(constant_id = 12) const int WEIGHTING = 0;
// LISTED: only the pixels fit_project.comp listed (footprints of s x s > 1, next to the
// source); the others are in the projection.
layout(constant_id = 13) const bool LISTED = false;

layout(std430, set = 0, binding = 2) readonly buffer MeasuredR { float measured_r[]; };
layout(std430, set = 0, binding = 3) readonly buffer MeasuredG { float measured_g[]; };
layout(std430, set = 0, binding = 4) readonly buffer MeasuredB { float measured_b[]; };
layout(std430, set = 0, binding = 5) readonly buffer Mask { uint mask[]; };  // bit k: pixel k used
layout(std430, set = 0, binding = 6) writeonly buffer Partial { REAL partial[]; };
layout(std430, set = 0, binding = 7) readonly buffer WeightR { float weight_r[]; };
layout(std430, set = 0, binding = 8) readonly buffer WeightG { float weight_g[]; };
layout(std430, set = 0, binding = 9) readonly buffer WeightB { float weight_b[]; };
layout(std430, set = 0, binding = 10) readonly buffer Near { uint near_list[]; };

// Per channel: EE, ER, ERs, ERg, RR, RRs, RRg, RsRs, RsRg, RgRg, max R, count.
const int SUMS = 12;
const int MAX_SUBGROUPS = 64;  // a workgroup of 256 with subgroups of 4 or more
shared REAL by_subgroup[MAX_SUBGROUPS * 3 * SUMS];

float measured(int c, int k) { return c == 0 ? measured_r[k] : c == 1 ? measured_g[k] : measured_b[k]; }
float weight_model(int c, int k) { return c == 0 ? weight_r[k] : c == 1 ? weight_g[k] : weight_b[k]; }

void main() {
  REAL acc[3 * SUMS];
  for (int q = 0; q < 3 * SUMS; ++q) acc[q] = REAL(0);
  const int n = LISTED ? int(near_list[0]) : pc.width * pc.height;
  const int stride = int(gl_NumWorkGroups.x * gl_WorkGroupSize.x);
  const REAL p = P(P_MM_PER_PIXEL), zs = P(P_SOURCE_Z);
  for (int t = int(gl_GlobalInvocationID.x); t < n; t += stride) {
    ++loop_count;
    int k = LISTED ? int(near_list[2 + t] & ((1u << 27) - 1u)) : t;
    if (!LISTED && (mask[k >> 5] & (1u << (k & 31))) == 0u) continue;
    int i = k % pc.width, j = k / pc.width;
    REAL ox, oy, near_px;
    pixel_offset(i, j, ox, oy, near_px);
    int s = footprint_order(near_px);
    REAL R[3], Rs[3], Rg[3];
    for (int c = 0; c < 3; ++c) R[c] = Rs[c] = Rg[c] = REAL(0);
    for (int a = 0; a < s; ++a) {
      for (int b = 0; b < s; ++b) {
        ++loop_count;
        REAL dx = (ox + footprint_node(s, a)) * p, dy = (oy + footprint_node(s, b)) * p;
        if (!over_tank(dx, dy)) continue;
        REAL rho = sqrt(dx * dx + dy * dy);
        REAL h0 = sqrt(rho * rho + zs * zs);
        REAL q[3], qs[3], qg[3];
        const Stencil st = stencil_at(rho);
        interpolate(st, 0, q);
        if (DERIVATIVES) {
          interpolate(st, 8, qs);
          interpolate(st, 11, qg);
        }
        REAL wfp = footprint_weight(s, a) * footprint_weight(s, b);
        for (int c = 0; c < 3; ++c) {
          REAL scale = wfp * channel(c, PC_FIT_SCALED_INTENSITY) * exp_r(-channel(c, PC_SIGMA) * h0) / rho;
          R[c] += scale * q[c];
          if (DERIVATIVES) {
            Rs[c] += scale * (qs[c] - h0 * q[c]);  // d/dsigma of e^{-sigma h0} q
            Rg[c] += scale * qg[c];
          }
        }
      }
    }
    for (int c = 0; c < 3; ++c) {
      const REAL a = channel(c, PC_FIT_DATA_SCALE);
      REAL e = REAL(measured(c, k)) * a;
      REAL w = REAL(1);
      if (WEIGHTING != 0) {
        REAL model = max(REAL(weight_model(c, k)) * a, P(P_FIT_WEIGHT_FLOOR + c));
        w = WEIGHTING == 1 ? REAL(1) / model : REAL(1) / (model * model);
      }
      int o = c * SUMS;
      acc[o + 0] += w * e * e;
      acc[o + 1] += w * e * R[c];
      acc[o + 4] += w * R[c] * R[c];
      if (DERIVATIVES) {
        acc[o + 2] += w * e * Rs[c];
        acc[o + 3] += w * e * Rg[c];
        acc[o + 5] += w * R[c] * Rs[c];
        acc[o + 6] += w * R[c] * Rg[c];
        acc[o + 7] += w * Rs[c] * Rs[c];
        acc[o + 8] += w * Rs[c] * Rg[c];
        acc[o + 9] += w * Rg[c] * Rg[c];
      }
      acc[o + 10] = max(acc[o + 10], R[c]);
      acc[o + 11] += REAL(1);
    }
  }
  // Subgroup reductions, then one barrier: lavapipe runs a barrier by switching every
  // invocation's context, so a tree of barriers per sum cost more than the pixels themselves.
  for (int q = 0; q < 3 * SUMS; ++q) {
    REAL v = q % SUMS == 10 ? subgroupMax(acc[q]) : subgroupAdd(acc[q]);
    if (subgroupElect()) by_subgroup[gl_SubgroupID * uint(3 * SUMS) + uint(q)] = v;
  }
  barrier();
  const uint lid = gl_LocalInvocationID.x;
  if (lid < uint(3 * SUMS)) {
    REAL total = REAL(0);
    for (uint sg = 0u; sg < gl_NumSubgroups; ++sg) {
      REAL v = by_subgroup[sg * uint(3 * SUMS) + lid];
      total = lid % uint(SUMS) == 10u ? max(total, v) : total + v;
    }
    partial[gl_WorkGroupID.x * uint(3 * SUMS) + lid] = total;
  }
}
