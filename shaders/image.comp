#version 450
#extension GL_GOOGLE_include_directive : require
// Per-pixel path: every footprint sample of every pixel integrates its own line of sight.
// Works for any scene (e.g. a bulb with a non-uniform emission profile).
layout(local_size_x = 64) in;
#include "single_scatter.glsl"
#include "footprint.glsl"

void accumulate_sample(REAL dx, REAL dy, REAL weight, inout REAL e[3]) {
  LineOfSight los = trace_line(dx, dy);
  finish_radiance(los.rho, los.q, los.lq, los.z_front, e, weight);
}

void main() { shade_pixel(); }
