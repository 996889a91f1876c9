// The image shaders' output: three float planes, the list of pixels left to the host, and the
// per-pixel loop over footprint samples (each shader defines accumulate_sample).
#include "footprint.glsl"

layout(std430, set = 0, binding = 2) writeonly buffer ImageR { float image_r[]; };
layout(std430, set = 0, binding = 3) writeonly buffer ImageG { float image_g[]; };
layout(std430, set = 0, binding = 4) writeonly buffer ImageB { float image_b[]; };

void store_pixel(int index, REAL e[3]) {
  image_r[index] = float(e[0]);
  image_g[index] = float(e[1]);
  image_b[index] = float(e[2]);
}

// Radiance from a line of sight's reduced values: beta I0 e^{-sigma h0} q / rho + direct.
void finish_radiance(REAL rho, REAL q[3], REAL lq[3], REAL z_front, inout REAL e[3], REAL weight) {
  REAL h0 = sqrt(rho * rho + P(P_SOURCE_Z) * P(P_SOURCE_Z));
  for (int c = 0; c < 3; ++c) {
    REAL sigma = channel(c, PC_SIGMA);
    REAL v = channel(c, PC_BETA) * channel(c, PC_INTENSITY) * exp_r(-sigma * h0) * q[c] / rho;
    if (z_front >= REAL(0)) v += lq[c] * exp_r(-sigma * z_front);
    e[c] += weight * v;
  }
}

// Pixels a shader leaves to the host: their footprint samples are traced by points.comp.
// [0]: listed pixels, [1]: largest loop count, [2 + k]: pixel index | (s << 27).
layout(std430, set = 0, binding = 5) buffer Status { uint status[]; };

void list_pixel(int index, int s) {
  uint slot = atomicAdd(status[0], 1u);
  status[2 + slot] = uint(index) | (uint(s) << 27);
}

// Whether a sphere's footprint meets the bulb's rim, where the profile has a kink (radial
// interpolation is not trusted within `margin` relative of r).
bool meets_rim(REAL ox, REAL oy, REAL near_px, REAL margin) {
  if (!SOURCE_SPHERE) return false;
  REAL p = P(P_MM_PER_PIXEL), r = P(P_RADIUS);
  return near_px * p <= r * (REAL(1) + margin) && far_px(ox, oy) * p >= r * (REAL(1) - margin);
}

// Each image shader defines how one footprint sample adds to the pixel.
void accumulate_sample(REAL dx, REAL dy, REAL weight, inout REAL e[3]);

void shade_pixel() {
  int i = int(gl_GlobalInvocationID.x);
  int j = pc.row0 + int(gl_GlobalInvocationID.y);
  if (i >= pc.width || j >= pc.height) return;
  REAL ox, oy, near_px;
  pixel_offset(i, j, ox, oy, near_px);
  REAL e[3];
  for (int c = 0; c < 3; ++c) e[c] = REAL(0);
  REAL p = P(P_MM_PER_PIXEL);
  // A point source's own pixel diverges like 1/rho: it is masked, never evaluated.
  if (SOURCE_SPHERE || near_px * p >= P(P_EXCLUDE_RADIUS)) {
    int s = footprint_order(near_px);
    // The profile's stencil spans 3 bins: near the rim the host traces the samples instead.
    if (meets_rim(ox, oy, near_px, REAL(4) * P(P_LOG_RHO_STEP))) {
      list_pixel(j * pc.width + i, s);
      store_pixel(j * pc.width + i, e);
      return;
    }
    for (int a = 0; a < s; ++a) {
      for (int b = 0; b < s; ++b) {
        REAL dx = (ox + footprint_node(s, a)) * p;
        REAL dy = (oy + footprint_node(s, b)) * p;
        if (over_tank(dx, dy)) accumulate_sample(dx, dy, footprint_weight(s, a) * footprint_weight(s, b), e);
      }
    }
  }
  store_pixel(j * pc.width + i, e);
}
