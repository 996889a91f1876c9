// The Monte Carlo's body, shared by monte_carlo.comp (radial bins) and monte_carlo_image.comp
// (per-pixel tallies).
// Volumetric Monte Carlo in the tank (DESIGN.md §5), float32: photons from a point source or
// a Lambertian sphere's surface, free flights ~ sigma e^{-sigma t}, Henyey-Greenstein
// scattering, absorbing walls and bulb, weights multiplied by the albedo at each collision
// (absorption tallied), Russian roulette below 1e-3, a bounce cap. Next-event estimation to
// the orthographic camera: a collision at U with direction w and weight W adds
// W * albedo * P(g, angle(w, -z)) * e^{-sigma z_U} (zero where the bulb hides U) to the
// radial bin - or, with IMAGE, the pixel - of U (the host divides by the area and the photon
// count), per order (1: single, >= 2: multiple).
// Bit-for-bit reproducible: a photon's random numbers start at a hash of (seed, photon id)
// and step a 32-bit PCG state (docs/MONTE_CARLO.md: where chains overlap); radial bins are
// summed per invocation over a fixed block of PER_INVOCATION photons into its own slot (no atomics) and the host adds the slots in block order; pixels are
// summed in 64-bit fixed point with integer atomics (integer addition is exact and
// commutative). So the output depends on neither the dispatch size nor the scheduling.
// The media come from the Points buffer, one per row of workgroups: a sweep's points run in
// one dispatch, all with the same photon ids (common random numbers: a point's result is bit
// for bit that of its own run). Images take one point.
#extension GL_EXT_control_flow_attributes : require
layout(local_size_x_id = 20) in;
#include "common.glsl"

layout(constant_id = 0) const int BINS = 48;  // <= 64 (1 with IMAGE: unused)
layout(constant_id = 1) const int MAX_BOUNCES = 3000;  // x PER_INVOCATION within lavapipe's loop budget
layout(constant_id = 2) const int PER_INVOCATION = 16;
layout(constant_id = 3) const bool SPHERE = false;      // photons leave a sphere's surface
#ifdef PIXEL_TALLIES  // monte_carlo_image.comp: tally per pixel instead of per radial bin
const bool IMAGE = true;
#else
const bool IMAGE = false;
#endif
layout(constant_id = 5) const bool TALLY_SINGLE = true; // IMAGE: also the first order (else multiple only)
layout(constant_id = 6) const int BATCHES = 16;         // IMAGE: batch-mean images
// Radial: each collision shared between the two nearest bin centres (integer positions on the
// log-rho grid) by linear weights, so a tally is continuous in the collision's position and a
// common-random-numbers Monte Carlo is continuous in the medium (the full-transport fit
// differentiates it); off, each bin counts its own annulus.
layout(constant_id = 7) const bool TENT = false;
// Forced collisions: a flight never leaves the tank - the photon's weight takes the chance of
// colliding before the wall (the rest is tallied as escaped) and the distance is drawn from the
// exponential truncated at the wall. Escapes and roulette then no longer switch a photon's whole future on and off as the
// medium changes: with common random numbers the result is continuous in sigma, albedo and g
// (what the full-transport fit differentiates). A photon ends below 1e-6 of its weight
// (tallied as capped) instead of by roulette. The bulb still absorbs discontinuously.
layout(constant_id = 8) const bool FORCED = false;
// With FORCED: flights and turns are drawn in the point's reference medium (sigma_r, g_r) and
// the weight takes the likelihood ratio of each (the medium's density over the reference's).
// Points with one reference share their paths exactly, so the result is analytic in sigma,
// albedo and g near it (with common random numbers alone a path forks as g changes: at
// g ~ 0.9 the tally wiggles on a scale of ~0.005 in g).
layout(constant_id = 9) const bool REFERENCE = false;
// REFERENCE: GROUP points (sharing one reference) per workgroup row, traced along one path -
// the path's geometry (flights, turns, exits, bins) once for all of them; the result of each is
// bit for bit its own run's. 1 otherwise.
layout(constant_id = 10) const int GROUP = 1;
// REFERENCE (GROUP 1): besides the medium's tallies, their derivatives in log sigma, log beta
// and atanh g along the same paths - the limit of differencing media that share the reference
// (the same variance), without their cost or the step's error. Each tally's derivative is the
// tally times the path's score, the sum of d log(factor) over its flights, collisions and turns.
layout(constant_id = 11) const bool TANGENTS = false;
const int SETS = TANGENTS ? 4 : GROUP;  // tally sets per workgroup row: media, or value + 3 tangents
// The camera lobe: where the sampled medium's |g| >= LOBE_FROM + 0.05, this percentage of the
// turns draws the new direction from the phase function around the camera's direction (-z)
// instead of around the photon's (ramped in from 0 at |g| = LOBE_FROM, so that the paths stay
// continuous in the reference's g), and every turn's weight takes HG(v) / q, q the mixture's
// density. The next-event tally's phase factor towards the camera reaches (1 + |g|) / (4 pi
// (1 - |g|)^2) (~4 000 per sr at g 0.98) for a photon moving that way, and the relative variance
// of the tally per collision grows as (1 + g^2) / (1 - g^2)^3 (31 600 at 0.98, 264 at 0.9, 76 at
// 0.85); with the lobe, photons reach that direction often and with weights that keep the tally
// bounded (by the turn's own HG over the lobe's share). Same expectation. One draw decides the
// lobe and the turn (no extra draw): below LOBE_FROM nothing changes, bit for bit.
layout(constant_id = 12) const int CAMERA_LOBE = 0;
// Where the ramp starts (MonteCarloSettings::camera_lobe_from_g); it ends 0.05 above.
layout(constant_id = 13) const int LOBE_FROM_PERMILLE = 900;  // LOBE_FROM in thousandths


// Per invocation: [order 0..1][bin], escaped, absorbed, bounce-capped, hit the bulb (2 BINS + 4).
layout(std430, set = 0, binding = 1) writeonly buffer Tally { float tally[]; };
#ifdef PIXEL_TALLIES
// [batch][order slot][pixel], fixed point (64-bit integers only in this variant: a device
// without 64-bit atomics still runs the radial one).
layout(std430, set = 0, binding = 2) buffer Pixels { int64_t pixels[]; };
#endif
// Per point (workgroup row y): sigma, albedo, g, 1 - g, 1 + g, then the reference's sigma, g,
// 1 - g, 1 + g (the point's own without REFERENCE; all from float64 on the host).
layout(std430, set = 0, binding = 3) readonly buffer Points { float points[]; };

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

// The media simulated (GROUP of them) and the one sampled.
float sigma_[GROUP], albedo_[GROUP], g_[GROUP], omg_[GROUP], opg_[GROUP];
float sigr_ = 0.0, gr_ = 0.0, omgr_ = 1.0, opgr_ = 1.0;
void load_medium() {
  [[unroll]] for (int m = 0; m < GROUP; ++m) {
    int k = 9 * (int(gl_GlobalInvocationID.y) * GROUP + m);
    sigma_[m] = points[k], albedo_[m] = points[k + 1], g_[m] = points[k + 2], omg_[m] = points[k + 3], opg_[m] = points[k + 4];
  }
  int k = 9 * int(gl_GlobalInvocationID.y) * GROUP;  // the group's reference: the host checks they share it
  sigr_ = points[k + 5], gr_ = points[k + 6], omgr_ = points[k + 7], opgr_ = points[k + 8];
}

// Distance from x along unit d to the box [0,W] x [0,H] x [0,D].
// (No loop: lavapipe's loop budget counts every iteration; see common.glsl.)
float axis_exit(float x, float d, float hi) { return d > 0.0 ? (hi - x) / d : d < 0.0 ? -x / d : 1e30; }
float exit_distance(vec3 x, vec3 d) {
  float t = min(axis_exit(x.x, d.x, par(P_TANK_W)), min(axis_exit(x.y, d.y, par(P_TANK_H)), axis_exit(x.z, d.z, par(P_DEPTH))));
  return max(t, 0.0);
}

// Distance from x (outside) along unit d to the bulb, 1e30 if the ray misses it.
float bulb_distance(vec3 x, vec3 d, vec3 centre, float r) {
  vec3 m = x - centre;
  float b = dot(m, d), c = dot(m, m) - r * r;
  if (b >= 0.0) return 1e30;  // moving away
  float disc = b * b - c;
  if (disc <= 0.0) return 1e30;
  return max(c / (-b + sqrt(disc)), 0.0);  // the near root, without cancellation
}

vec3 isotropic() {
  float z = 2.0 * uniform01() - 1.0, phi = 6.283185307179586 * uniform01();
  float s = sqrt(max(0.0, 1.0 - z * z));
  return vec3(s * cos(phi), s * sin(phi), z);
}

// The direction at versine v = 1 - cos theta from d, azimuth uniform.
vec3 turn(vec3 d, float v) {
  float ct = 1.0 - v, st = sqrt(max(0.0, v * (2.0 - v))), phi = 6.283185307179586 * uniform01();
  vec3 a = abs(d.z) < 0.9 ? vec3(0, 0, 1) : vec3(1, 0, 0);
  vec3 e1 = normalize(cross(a, d));
  vec3 e2 = cross(d, e1);
  return normalize(ct * d + st * (cos(phi) * e1 + sin(phi) * e2));
}

// HG sampling (of the sampled medium's g) in the versine: 1 - cos = (f - (1-g)) (f + (1-g)) / 2g
// with f = (1-g^2) / (1-g+2gu), no cancellation as g -> 1 (the forward peak's angles stay
// resolved). REFERENCE: each weight takes HG(g, v) / HG(g_r, v), HG(g, v) ~ (1-g)(1+g) /
// ((1-g)^2 + 2 g v)^1.5.
vec3 score_ = vec3(0.0);  // TANGENTS: d log(weight) / d(log sigma, log beta, atanh g) so far

// d log HG(g, v) / d atanh g of medium m at versine v: -2g + 3 (1-g^2) ((1-g) - v) / ((1-g)^2 + 2gv).
float dlog_hg(int m, float v) {
  return -2.0 * g_[m] + 3.0 * omg_[m] * opg_[m] * (omg_[m] - v) / (omg_[m] * omg_[m] + 2.0 * g_[m] * v);
}

// The product of the lobe's factors 1 / mix so far (log): a sampling factor, not a physical
// one, so the weight floor below is applied to the weight without it (a photon turned towards
// the camera carries a tiny weight and large tallies).
float log_lobe_ = 0.0;

vec3 scatter(vec3 d, inout float w[GROUP]) {
  float g = gr_, omg = omgr_, opg = opgr_;
  const float g0 = 0.001 * float(LOBE_FROM_PERMILLE);
  float eps = 0.01 * float(CAMERA_LOBE) * clamp((abs(g) - g0) / 0.05, 0.0, 1.0);
  bool lobe = eps > 0.0;
  float u = uniform01(), v;
  // u < eps: the lobe, with u / eps the turn's draw; else (u - eps) / (1 - eps) (both in (0, 1]).
  bool to_camera = lobe && u <= eps;
  if (lobe) u = to_camera ? u / eps : max((u - eps) / (1.0 - eps), 1.0 / 16777216.0);
  if (abs(g) < 1e-4) v = 2.0 - 2.0 * u;  // isotropic: cos uniform on [-1, 1]
  else {
    float f = omg * opg / (omg + 2.0 * g * u);
    v = clamp((f - omg) * (f + omg) / (2.0 * g), 0.0, 2.0);
  }
  vec3 next = turn(to_camera ? vec3(0.0, 0.0, -1.0) : d, v);
  // vs: the turn's versine (from d), vc: the new direction's from the camera's.
  float vs = to_camera ? clamp(1.0 - dot(d, next), 0.0, 2.0) : v;
  if (lobe) {
    float vc = to_camera ? v : clamp(1.0 + next.z, 0.0, 2.0);
    // q / HG_r(vs) = (1 - eps) + eps HG_r(vc) / HG_r(vs)
    float a = (omg * omg + 2.0 * g * vs) / (omg * omg + 2.0 * g * vc);
    float mix = (1.0 - eps) + eps * a * sqrt(a);
    [[unroll]] for (int m = 0; m < GROUP; ++m) w[m] /= mix;
    log_lobe_ -= log(mix);
  }
  if (REFERENCE)
    [[unroll]] for (int m = 0; m < GROUP; ++m) {
      float q = (omg * omg + 2.0 * g * vs) / (omg_[m] * omg_[m] + 2.0 * g_[m] * vs);
      w[m] *= (omg_[m] * opg_[m]) / (omg * opg) * q * sqrt(q);
    }
  if (TANGENTS) score_.z += dlog_hg(0, vs);
  return next;
}

// HG per steradian of medium m towards the camera (-z) from direction d: 1 - cos = 1 + d.z.
float hg_to_camera(int m, vec3 d) {
  float den = omg_[m] * omg_[m] + 2.0 * g_[m] * (1.0 + d.z);
  return omg_[m] * opg_[m] * 0.07957747154594767 / (den * sqrt(den));
}

// 1 + sum e_k mu^k at the bulb's surface normal n (the photon's weight, with the mean).
float emission_weight(vec3 n) {
  float mu = dot(n, vec3(par(P_EMISSION_AXIS), par(P_EMISSION_AXIS + 1), par(P_EMISSION_AXIS + 2)));
  float sum = 1.0, mk = 1.0;
  for (int k = 0; k < P_EMISSION_TERMS; ++k) {
    mk *= mu;
    sum += par(P_EMISSION_COEF + k) * mk;
  }
  return sum / par(P_MC_EMISSION_MEAN);
}

float acc[2 * BINS * SETS];  // [medium or tangent][order 0..1][bin]
float escaped[GROUP], absorbed[GROUP], capped[GROUP], bulb[GROUP];
int batch = 0;

#ifdef PIXEL_TALLIES
void tally_pixel(vec3 x, int order, float value) {
  if (!TALLY_SINGLE && order == 1) return;
  float p = par(P_MM_PER_PIXEL);
  float fi = floor((x.x - par(P_MC_ORIGIN_X)) / p), fj = floor((x.y - par(P_MC_ORIGIN_Y)) / p);
  int w = int(par(P_MC_PIXELS_X)), h = int(par(P_MC_PIXELS_Y));
  if (fi < 0.0 || fj < 0.0 || fi >= float(w) || fj >= float(h)) return;
  const int slots = TALLY_SINGLE ? 2 : 1;
  int slot = TALLY_SINGLE ? min(order, 2) - 1 : 0;
  int index = ((batch * slots + slot) * h + int(fj)) * w + int(fi);
  // Dithered rounding (a hash of the photon's state, not a draw from it): unbiased however
  // small a contribution is against the fixed point's unit.
  float dither = float(pcg(rng ^ 0x68E31DA4u) >> 8) * (1.0 / 16777216.0);
  atomicAdd(pixels[index], int64_t(value * par(P_MC_FIXED_SCALE) + dither));
}

#endif

// One photon's path, with the weight of each of the GROUP media along it (GROUP > 1 only with
// REFERENCE, where the path is the reference's: every draw below is the same for all of them,
// so each medium's tallies are bit for bit those of its own run). A medium whose photon has
// ended carries weight 0: adding its zero tallies changes nothing.
// A path is walked a flight at a time (step_photon) from the state below, so that main can
// start an invocation's next photon as soon as its last one ends (see there).
vec3 x_, d_;       // position (mm), direction
float w_[GROUP];   // each medium's weight
int order_;        // collisions so far
vec3 src_;         // the source's centre (mm)
float r_ = 0.0, u0_ = 0.0, du_ = 1.0;  // the sphere's radius (mm), the log-rho bins' origin and step
void load_source() {
  src_ = vec3(par(P_SOURCE_X), par(P_SOURCE_Y), par(P_SOURCE_Z));
  r_ = SPHERE ? par(P_RADIUS) : 0.0;
  u0_ = par(P_LOG_RHO0), du_ = par(P_LOG_RHO_STEP);
}
void start_photon(uint id) {
  // The seed's key is mixed in after the id is hashed: xor-ed into the raw ids it maps [0, N)
  // onto one aligned block of states, the same block for any two keys that agree above their
  // log2 N low bits - two seeds then ran the same photons, permuted (fit seeds 2006 and 2022
  // gave one estimate at 2^23 photons; tests/monte_carlo_test.cpp, ...SeedsWhoseKeysShare...).
  rng = pcg(pcg(id) ^ pcg(uint(pc.pad0) ^ pcg(uint(pc.pad1) + 0x9E3779B9u)));
  const vec3 src = src_;
  const float r = r_;
  vec3 x = src, d = isotropic();
  float w0 = 1.0;
  if (SPHERE) {  // a point of the surface, uniform; its Lambertian (cosine) direction
    vec3 n = d;
    x = src + r * n;
    w0 = emission_weight(n);
    d = turn(n, 1.0 - sqrt(uniform01()));
  }
  x_ = x, d_ = d;
  [[unroll]] for (int m = 0; m < GROUP; ++m) w_[m] = w0;
  score_ = vec3(0.0);
  log_lobe_ = 0.0;
  order_ = 0;
}

// One flight and collision of the photon; false where it has ended.
bool step_photon() {
  if (order_ >= MAX_BOUNCES) {  // still alive at the bounce cap
    [[unroll]] for (int m = 0; m < GROUP; ++m) capped[m] += w_[m];
    return false;
  }
  const vec3 src = src_;
  const float u0 = u0_, du = du_, r = r_;
  vec3 x = x_, d = d_;
  float w[GROUP];
  [[unroll]] for (int m = 0; m < GROUP; ++m) w[m] = w_[m];
  int order = order_;
  float wall = exit_distance(x, d);
  float t;
  if (FORCED) {
    // The chance pr of colliding before the wall in the sampled medium (the reference with
    // REFERENCE, else the medium itself); t from its truncated exponential. Each medium's
    // weight: its own chance p of colliding (the rest tallied as escaped) and, with REFERENCE,
    // the ratio sigma e^{-sigma t} / (sigma_r e^{-sigma_r t}) over pr / p.
    float sr = REFERENCE ? sigr_ : sigma_[0], swr = sr * wall;
    float pr = swr < 1e-3 ? swr * (1.0 - 0.5 * swr) : 1.0 - exp(-swr);
    if (!(pr > 0.0)) {
      [[unroll]] for (int m = 0; m < GROUP; ++m) escaped[m] += w[m];
      return false;
    }
    [[unroll]] for (int m = 0; m < GROUP; ++m) {
      float sw = sigma_[m] * wall;
      float p = REFERENCE ? (sw < 1e-3 ? sw * (1.0 - 0.5 * sw) : 1.0 - exp(-sw)) : pr;
      escaped[m] += w[m] * (1.0 - p);
    }
    float up = uniform01() * pr;
    t = (up < 1e-3 ? up * (1.0 + 0.5 * up) : -log(1.0 - up)) / sr;
    t = min(t, wall * 0.999999);
    [[unroll]] for (int m = 0; m < GROUP; ++m)
      if (w[m] != 0.0) w[m] *= REFERENCE ? pr * (sigma_[m] / sr) * exp(-(sigma_[m] - sr) * t) : pr;
    if (TANGENTS) score_.x += 1.0 - sigma_[0] * t;  // d log(sigma e^{-sigma t}) / d log sigma
  } else {
    t = sigma_[0] > 0.0 ? -log(uniform01()) / sigma_[0] : 1e30;
  }
  if (SPHERE) {
    float tb = bulb_distance(x, d, src, r);
    if (tb < wall && t >= tb) {
      [[unroll]] for (int m = 0; m < GROUP; ++m) bulb[m] += w[m];
      return false;
    }
  }
  if (t >= wall) {
    [[unroll]] for (int m = 0; m < GROUP; ++m) escaped[m] += w[m];
    return false;
  }
  x += t * d;
  ++order;
  float rho = length(x.xy - src.xy);
  bool hidden = SPHERE && rho < r && x.z > src.z;  // the bulb stands between U and the camera
  if (!hidden) {
#ifdef PIXEL_TALLIES
    tally_pixel(x, order, w[0] * albedo_[0] * hg_to_camera(0, d) * exp(-sigma_[0] * x.z));  // GROUP 1
#else
    float b = (log(max(rho, 1e-30)) - u0) / du;
    float k = floor(b), tk = b - k;
    float value[8];  // SETS <= 8 (the host refuses larger groups)
    [[unroll]] for (int m = 0; m < GROUP; ++m) value[m] = w[m] * albedo_[m] * hg_to_camera(m, d) * exp(-sigma_[m] * x.z);
    if (TANGENTS) {  // the value's own factors: albedo (beta / sigma), the camera's phase, e^{-sigma z}
      value[1] = value[0] * (score_.x - 1.0 - sigma_[0] * x.z);
      value[2] = value[0] * (score_.y + 1.0);
      value[3] = value[0] * (score_.z + dlog_hg(0, 1.0 + d.z));
    }
    [[unroll]] for (int m = 0; m < SETS; ++m) {
      int o = (2 * m + min(order, 2) - 1) * BINS;
      if (TENT) {
        if (k >= 0.0 && k < float(BINS)) acc[o + int(k)] += (1.0 - tk) * value[m];
        if (k >= -1.0 && k < float(BINS - 1)) acc[o + int(k) + 1] += tk * value[m];
      } else if (b >= 0.0 && b < float(BINS)) {
        acc[o + int(b)] += value[m];
      }
    }
#endif
  }
  bool alive = false;
  [[unroll]] for (int m = 0; m < GROUP; ++m) {
    absorbed[m] += w[m] * (1.0 - albedo_[m]);
    w[m] *= albedo_[m];
    // FORCED: no roulette (its kill switches a path off as the weight crosses the threshold):
    // a photon ends below 1e-6 of its weight, a bias of that order.
    if (FORCED && w[m] < 1e-6 && (log_lobe_ == 0.0 || log(w[m]) - log_lobe_ < log(1e-6))) capped[m] += w[m], w[m] = 0.0;
    alive = alive || w[m] != 0.0;
  }
  if (TANGENTS) score_ += vec3(-1.0, 1.0, 0.0);  // the albedo beta / sigma
  if (FORCED) {
    if (!alive) return false;
  } else if (w[0] < 1e-3 && (log_lobe_ == 0.0 || log(w[0]) - log_lobe_ < log(1e-3))) {  // Russian roulette (GROUP 1): survive with 1/10 at weight x 10 (unbiased)
    if (uniform01() > 0.1) return false;
    w[0] *= 10.0;
  }
  d = scatter(d, w);
  x_ = x, d_ = d, order_ = order;
  [[unroll]] for (int m = 0; m < GROUP; ++m) w_[m] = w[m];
  return true;
}

void main() {
  uint gid = gl_GlobalInvocationID.x;
  // pc.width: photons in this dispatch; pc.row0: id of its first (low word), pc.pad1: high
  // word; pc.height: the batch of this dispatch's first block (IMAGE).
  if (int(gid) * PER_INVOCATION >= pc.width) return;
  batch = int((uint(pc.height) + gid) % uint(BATCHES));
  load_medium();
  load_source();
  for (int k = 0; k < 2 * BINS * SETS; ++k) acc[k] = 0.0;
  [[unroll]] for (int m = 0; m < GROUP; ++m) escaped[m] = absorbed[m] = capped[m] = bulb[m] = 0.0;
  // The invocation's photons one after another in one loop of flights: a lane whose photon
  // ends starts its next at the next iteration. (Nested - a loop over photons around one over
  // flights - the lanes of a SIMD group, in lockstep on lavapipe, each waited at every photon
  // for the group's longest path: 12-17 % of the start grid's time and ~7 % of a linearisation's
  // at albedo 0.999, measured 2026-12-24.) Each photon's draws and adds are the same, in the
  // same order: the result is bit for bit the nested loop's. Iterations: the flights plus one
  // per photon, within lavapipe's loop budget (MAX_BOUNCES x PER_INVOCATION).
  const int first = int(gid) * PER_INVOCATION, n = min(PER_INVOCATION, pc.width - first);
  int j = 0;
  start_photon(uint(pc.row0) + uint(first));
  for (int it = 0; it < PER_INVOCATION * (MAX_BOUNCES + 1); ++it) {
    ++loop_count;
    if (!step_photon()) {
      if (++j >= n) break;
      start_photon(uint(pc.row0) + uint(first + j));
    }
  }
  const int stride = 2 * BINS + 4;
  // Output p's slots follow output p-1's (pc.nbins: invocations per output); row y holds
  // outputs y SETS .. y SETS + SETS - 1 (its media, or its medium and the three tangents, whose
  // energy scalars are 0).
  [[unroll]] for (int m = 0; m < SETS; ++m) {
    int slot = (int(gl_GlobalInvocationID.y) * SETS + m) * pc.nbins + int(gid);
    if (!IMAGE)
      for (int k = 0; k < 2 * BINS; ++k) tally[slot * stride + k] = acc[2 * BINS * m + k];
    bool own = m < GROUP;
    tally[slot * stride + 2 * BINS] = own ? escaped[min(m, GROUP - 1)] : 0.0;
    tally[slot * stride + 2 * BINS + 1] = own ? absorbed[min(m, GROUP - 1)] : 0.0;
    tally[slot * stride + 2 * BINS + 2] = own ? capped[min(m, GROUP - 1)] : 0.0;
    tally[slot * stride + 2 * BINS + 3] = own ? bulb[min(m, GROUP - 1)] : 0.0;
  }
}
