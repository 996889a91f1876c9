#version 450
#extension GL_GOOGLE_include_directive : require
// Volumetric Monte Carlo in the tank (DESIGN.md §5), float32: photons from a point source,
// free flights ~ sigma e^{-sigma t}, Henyey-Greenstein scattering, absorbing walls, weights
// multiplied by the albedo at each collision (absorption tallied), Russian roulette below
// 1e-3, a bounce cap. Next-event estimation to the orthographic camera: a collision at U with
// direction w and weight W adds W * albedo * P(g, angle(w, -z)) * e^{-sigma z_U} to the radial
// bin of U (the host divides by the bin's area and the photon count), per order (1: single,
// >= 2: multiple). Bit-for-bit reproducible: random numbers are a counter-based hash of (seed,
// photon id, draw), each invocation sums a fixed block of PER_INVOCATION photons in a fixed
// order into its own slot (no atomics), and the host adds the slots in block order; so the
// output depends on neither the dispatch size nor the device's scheduling. Channel 0 of the
// parameters is the one simulated.
layout(local_size_x_id = 20) in;
#include "common.glsl"

layout(constant_id = 0) const int BINS = 48;  // <= 64
layout(constant_id = 1) const int MAX_BOUNCES = 3000;  // x PER_INVOCATION within lavapipe's loop budget
layout(constant_id = 2) const int PER_INVOCATION = 16;

// Per invocation: [order 0..1][bin], escaped, absorbed, bounce-capped (2 BINS + 3 floats).
layout(std430, set = 0, binding = 1) writeonly buffer Tally { float tally[]; };

uint pcg(uint v) {
  uint state = v * 747796405u + 2891336453u;
  uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
  return (word >> 22u) ^ word;
}

uint rng;
float uniform01() {  // (0, 1]
  rng = pcg(rng);
  return (float(rng >> 8) + 1.0) * (1.0 / 16777216.0);
}

float par(int i) { return float(P(i)); }
float ch(int field) { return float(P(P_CHANNEL + field)); }

// Distance from x along unit d to the box [0,W] x [0,H] x [0,D].
// (No loop: lavapipe's loop budget counts every iteration; see common.glsl.)
float axis_exit(float x, float d, float hi) { return d > 0.0 ? (hi - x) / d : d < 0.0 ? -x / d : 1e30; }
float exit_distance(vec3 x, vec3 d) {
  float t = min(axis_exit(x.x, d.x, par(P_TANK_W)), min(axis_exit(x.y, d.y, par(P_TANK_H)), axis_exit(x.z, d.z, par(P_DEPTH))));
  return max(t, 0.0);
}

vec3 isotropic() {
  float z = 2.0 * uniform01() - 1.0, phi = 6.283185307179586 * uniform01();
  float s = sqrt(max(0.0, 1.0 - z * z));
  return vec3(s * cos(phi), s * sin(phi), z);
}

// A new direction at cos theta from d (HG), azimuth uniform.
vec3 scatter(vec3 d, float g) {
  float u = uniform01(), ct;
  if (abs(g) < 1e-4) ct = 2.0 * u - 1.0;
  else {
    float f = (1.0 - g * g) / (1.0 - g + 2.0 * g * u);
    ct = clamp((1.0 + g * g - f * f) / (2.0 * g), -1.0, 1.0);
  }
  float st = sqrt(max(0.0, 1.0 - ct * ct)), phi = 6.283185307179586 * uniform01();
  vec3 a = abs(d.z) < 0.9 ? vec3(0, 0, 1) : vec3(1, 0, 0);
  vec3 e1 = normalize(cross(a, d)), e2 = cross(d, e1);
  return normalize(ct * d + st * (cos(phi) * e1 + sin(phi) * e2));
}

float hg(float g, float cos_a) {
  float den = 1.0 + g * g - 2.0 * g * cos_a;
  return (1.0 - g * g) * 0.07957747154594767 / (den * sqrt(den));
}

float acc[2 * BINS];
float escaped = 0.0, absorbed = 0.0, capped = 0.0;

void trace_photon(uint id) {
  rng = pcg(id ^ pcg(uint(pc.pad0) ^ pcg(uint(pc.pad1) + 0x9E3779B9u)));
  const float sigma = ch(PC_SIGMA), albedo = sigma > 0.0 ? ch(PC_BETA) / sigma : 0.0, g = ch(PC_G);
  const vec3 src = vec3(par(P_SOURCE_X), par(P_SOURCE_Y), par(P_SOURCE_Z));
  const float u0 = par(P_LOG_RHO0), du = par(P_LOG_RHO_STEP);
  vec3 x = src, d = isotropic();
  float w = 1.0;
  int order = 0;
  for (int bounce = 0; bounce < MAX_BOUNCES; ++bounce) {
    ++loop_count;
    float t = sigma > 0.0 ? -log(uniform01()) / sigma : 1e30;
    if (t >= exit_distance(x, d)) {
      escaped += w;
      return;
    }
    x += t * d;
    ++order;
    float rho = length(x.xy - src.xy);
    float b = (log(max(rho, 1e-30)) - u0) / du;
    if (b >= 0.0 && b < float(BINS)) acc[(min(order, 2) - 1) * BINS + int(b)] += w * albedo * hg(g, -d.z) * exp(-sigma * x.z);
    absorbed += w * (1.0 - albedo);
    w *= albedo;
    if (w < 1e-3) {  // Russian roulette: survive with 1/10 at weight x 10 (unbiased)
      if (uniform01() > 0.1) return;
      w *= 10.0;
    }
    d = scatter(d, g);
  }
  capped += w;  // still alive at the bounce cap
}

void main() {
  uint gid = gl_GlobalInvocationID.x;
  // pc.width: photons in this dispatch; pc.row0: id of its first (low word), pc.pad1: high word.
  if (int(gid) * PER_INVOCATION >= pc.width) return;
  for (int k = 0; k < 2 * BINS; ++k) acc[k] = 0.0;
  for (int j = 0; j < PER_INVOCATION; ++j) {
    int local = int(gid) * PER_INVOCATION + j;
    if (local >= pc.width) break;
    trace_photon(uint(pc.row0) + uint(local));
  }
  const int stride = 2 * BINS + 3;
  for (int k = 0; k < 2 * BINS; ++k) tally[int(gid) * stride + k] = acc[k];
  tally[int(gid) * stride + 2 * BINS] = escaped;
  tally[int(gid) * stride + 2 * BINS + 1] = absorbed;
  tally[int(gid) * stride + 2 * BINS + 2] = capped;
}
