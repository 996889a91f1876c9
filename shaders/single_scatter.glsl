// Single scattering along one line of sight (DESIGN.md §2-3), for a point or a spherical source.
//
// With t = tan(a/2) (a = scattering angle at the source), the line of sight z in [0, D] maps to
// t in [t0, t1] and
//     E = beta I0 exp(-sigma h0) / rho * q,   q = integral exp(-sigma rho (t - t0)) Q(t) dt,
// h0 = |front-face point - source| (the shortest light path), Q = P(a) da/dt for a point source.
// q is what the shaders compute ("reduced" radiance): bounded, smooth, free of under/overflow;
// the closed-form factor in front is applied by the caller.
#include "common.glsl"
#include "phase.glsl"

layout(constant_id = 0) const bool SOURCE_SPHERE = false;
layout(constant_id = 3) const int NODES = 8;
layout(constant_id = 4) const int CONE_N = 1;
layout(constant_id = 5) const int CONE_M = 1;
layout(constant_id = 6) const bool EFFECT_SINGLE = true;
layout(constant_id = 7) const bool EFFECT_DIRECT = false;
layout(constant_id = 8) const bool EMISSION_PROFILE = false;
layout(constant_id = 9) const int CHANNELS = 3;   // 1 when the three channels share sigma and g
layout(constant_id = 10) const int MAX_PANELS = 4096;
layout(constant_id = 11) const bool DERIVATIVES = false;  // dq/dsigma, dq/dg (the fit)

// Bulb radiance relative to its mean, at outward surface normal n: 1 + sum_k e_k mu^k.
REAL emission(REAL nx, REAL ny, REAL nz) {
  if (!EMISSION_PROFILE) return REAL(1);
  REAL mu = nx * P(P_EMISSION_AXIS) + ny * P(P_EMISSION_AXIS + 1) + nz * P(P_EMISSION_AXIS + 2);
  REAL sum = REAL(1), mk = REAL(1);
  for (int k = 0; k < P_EMISSION_TERMS; ++k) {
    mk *= mu;
    sum += P(P_EMISSION_COEF + k) * mk;
  }
  return sum;
}

// Sphere: (d^2 / I0) * integral over the visible cap of L e^{-sigma (t_w - d)} P dw, the
// replacement for P(a) near the bulb, for all channels. u = U - S, d = |u|. With DERIVATIVES
// also its d/dsigma (the e^{sigma (d - t_w)} factor) and d/dg.
void sphere_phase(REAL ux, REAL uy, REAL uz, REAL d, out REAL ph[3], out REAL ph_s[3], out REAL ph_g[3]) {
  REAL r = P(P_RADIUS);
  REAL q2 = (r / d) * (r / d);
  REAL cos_alpha = sqrt(max(REAL(1) - q2, REAL(0)));
  REAL cap = q2 / (REAL(1) + cos_alpha);  // 1 - cos(alpha), alpha = cap half-angle
  REAL vx = -ux / d, vy = -uy / d, vz = -uz / d;  // towards the bulb centre
  // Basis around v with e1 in the plane of v and the camera axis z: the phase then depends on
  // phi through cos(phi) only, and the samples turn with the line of sight about the bulb's
  // z axis, so a symmetric scene gives the same value at (rho, 0) as at any (dx, dy).
  REAL h = sqrt(vx * vx + vy * vy);
  REAL e1x = REAL(1), e1y = REAL(0), e1z = REAL(0), e2x = REAL(0), e2y = REAL(1), e2z = REAL(0);
  if (h > REAL(1e-12)) {
    e1x = -vz * vx / h;
    e1y = -vz * vy / h;
    e1z = h;
    e2x = vy / h;
    e2y = -vx / h;
  }
  REAL sum[3], sum_s[3], sum_g[3];
  for (int c = 0; c < 3; ++c) sum[c] = sum_s[c] = sum_g[c] = REAL(0);
  // One flat loop over (theta_i, phi_j): fewer loop iterations against lavapipe's budget.
  for (int ij = 0; ij < CONE_N * CONE_M; ++ij) {
    ++loop_count;
    int i = ij / CONE_M, j = ij - i * CONE_M;
    REAL vers = cap * P(P_CONE_RULE + i);        // 1 - cos(theta)
    REAL ct = REAL(1) - vers;
    REAL st = sqrt(vers * (REAL(2) - vers));
    REAL disc = max(q2 - st * st, REAL(0));
    REAL tw = d * (ct - sqrt(disc));               // distance to the bulb surface
    REAL cp = P(P_CONE_RULE + 64 + j), sp = P(P_CONE_RULE + 64 + 128 + j);
    REAL wx = ct * vx + st * (cp * e1x + sp * e2x);
    REAL wy = ct * vy + st * (cp * e1y + sp * e2y);
    REAL wz = ct * vz + st * (cp * e1z + sp * e2z);
    // scattering angle between the light's direction (-w) and the camera's (-z): cos a = w_z
    REAL vw = wz > REAL(0) ? (wx * wx + wy * wy) / (REAL(1) + wz) : REAL(1) - wz;
    REAL weight = P(P_CONE_RULE + CONE_N + i);
    if (EMISSION_PROFILE) {
      REAL rr = REAL(1) / r;
      weight *= emission((ux + tw * wx) * rr, (uy + tw * wy) * rr, (uz + tw * wz) * rr);
    }
    for (int c = 0; c < CHANNELS; ++c) {  // e^{-sigma (t_w - d)}, t_w <= d
      REAL dg;
      REAL we = weight * exp_r(channel(c, PC_SIGMA) * (d - tw));
      REAL ph_c = phase_from_versine(c, vw, dg);
      sum[c] += we * ph_c;
      if (DERIVATIVES) {
        sum_s[c] += we * (d - tw) * ph_c;
        sum_g[c] += we * dg;
      }
    }
  }
  // (d^2/(pi r^2)) * cap * (2 pi / M) = 2 / (M (1 + cos alpha))
  REAL norm = REAL(2) / (REAL(CONE_M) * (REAL(1) + cos_alpha));
  for (int c = 0; c < 3; ++c) {
    ph[c] = sum[c] * norm;
    ph_s[c] = sum_s[c] * norm;
    ph_g[c] = sum_g[c] * norm;
  }
}

// Radiance of the bulb's surface seen along a line of sight that hits it at depth zs - w,
// before attenuation: L0 * emission, L0 = I0 / (pi r^2) (a Lambertian sphere's far field).
REAL bulb_radiance(int c, REAL dx, REAL dy, REAL w) {
  REAL r = P(P_RADIUS);
  return channel(c, PC_INTENSITY) * INV_PI / (r * r) * emission(dx / r, dy / r, -w / r);
}

// Q_c(t) of the header comment, for all channels, with (DERIVATIVES) its own d/dsigma and d/dg
// (the sphere's cap attenuation and far-field factor depend on sigma; the point's Q does not).
void single_integrand(REAL t, REAL dx, REAL dy, REAL rho, out REAL qt[3], out REAL qt_s[3], out REAL qt_g[3]) {
  for (int c = 0; c < 3; ++c) qt_s[c] = qt_g[c] = REAL(0);
  if (SOURCE_SPHERE) {
    REAL t2 = t * t;
    REAL d = rho * (REAL(1) + t2) / (REAL(2) * t);
    REAL r = P(P_RADIUS);
    REAL q2 = (r / d) * (r / d);
    bool far = true;
    for (int c = 0; c < CHANNELS; ++c) far = far && q2 < channel(c, PC_FAR_RANGE2);
    if (!far) {
      REAL uz = -rho * (REAL(1) - t2) / (REAL(2) * t);  // z - z_s
      sphere_phase(dx, dy, uz, d, qt, qt_s, qt_g);
      REAL jac = REAL(2) / (REAL(1) + t2);
      for (int c = 0; c < CHANNELS; ++c) {
        qt[c] *= jac;
        qt_s[c] *= jac;
        qt_g[c] *= jac;
      }
      return;
    }
  }
  for (int c = 0; c < CHANNELS; ++c) {
    REAL far = SOURCE_SPHERE ? channel(c, PC_FAR_FACTOR) : REAL(1);
    if (DERIVATIVES) {
      REAL dg;
      REAL ph = phase_dt_with_dg(c, t, dg);
      qt[c] = far * ph;
      qt_g[c] = far * dg;
      if (SOURCE_SPHERE) qt_s[c] = channel(c, PC_FAR_FACTOR_DSIGMA) * ph;
    } else {
      qt[c] = far * phase_dt(c, t);
    }
  }
}

// q for all channels: composite Gauss-Legendre over panels graded so that each spans about
// P_STEP units of  log(t + grade) + sigma rho t / stretch + Legendre oscillations, taking for
// each term the most demanding channel (one grid: the bulb's cap is sampled once per node).
void reduced_single(REAL dx, REAL dy, REAL rho, REAL t0, REAL t1, bool ends_on_bulb, out REAL q[3],
                    out REAL dq_dsigma[3], out REAL dq_dg[3]) {
  REAL tmax = t0, grade = REAL(1), sr_max = REAL(0);
  REAL sr[3];
  for (int c = 0; c < CHANNELS; ++c) {
    sr[c] = channel(c, PC_SIGMA) * rho;
    sr_max = max(sr_max, sr[c]);
    grade = min(grade, channel(c, PC_GRADE));
    tmax = max(tmax, sr[c] > REAL(0) ? min(t1, t0 + P(P_CUTOFF) / sr[c]) : t1);
  }
  REAL step = P(P_STEP);
  REAL exp_density = sr_max / P(P_EXP_STRETCH);
  REAL leg_density = PHASE_LEGENDRE ? REAL(2 * LEGENDRE_TERMS) * P(P_LEGENDRE_DENSITY) : REAL(0);
  for (int c = 0; c < 3; ++c) {
    q[c] = REAL(0);
    dq_dsigma[c] = REAL(0);
    dq_dg[c] = REAL(0);
  }
  REAL a = t0;
  for (int k = 0; k < MAX_PANELS && a < tmax; ++k) {
    ++loop_count;
    REAL density = REAL(1) / (a + grade) + exp_density + leg_density / (REAL(1) + a * a);
    REAL b = a + step / density;
    if (b > tmax - REAL(0.25) * (b - a)) b = tmax;  // no sliver panel at the end
    REAL half_width = REAL(0.5) * (b - a);
    REAL mid = (a - t0) + half_width;  // offsets from t0 keep exp's argument exact near t0
    // A line of sight that ends on the bulb sees the cap open to a hemisphere there, a
    // square-root behaviour in t; t = b - (b - a) s^2 makes the last panel smooth again.
    bool root_end = ends_on_bulb && b >= t1;
    for (int n = 0; n < NODES; ++n) {
      ++loop_count;
      REAL off = mid + half_width * P(P_PANEL_RULE + n);
      REAL w = half_width * P(P_PANEL_RULE + NODES + n);
      if (root_end) {
        REAL sn = REAL(0.5) * (P(P_PANEL_RULE + n) + REAL(1));
        off = (b - t0) - (b - a) * sn * sn;
        w = (b - a) * sn * P(P_PANEL_RULE + NODES + n);
      }
      REAL qt[3], qt_s[3], qt_g[3];
      single_integrand(t0 + off, dx, dy, rho, qt, qt_s, qt_g);
      for (int c = 0; c < CHANNELS; ++c) {
        REAL wa = w * exp_r(-sr[c] * off);
        q[c] += wa * qt[c];
        if (DERIVATIVES) {
          dq_dsigma[c] += wa * (qt_s[c] - rho * off * qt[c]);
          dq_dg[c] += wa * qt_g[c];
        }
      }
    }
    a = b;
  }
  for (int c = CHANNELS; c < 3; ++c) {
    q[c] = q[0];
    dq_dsigma[c] = dq_dsigma[0];
    dq_dg[c] = dq_dg[0];
  }
}

// One line of sight at (dx, dy) from the source: reduced scattering q[c] and, where the line
// hits the bulb, its radiance before attenuation lq[c] and the depth of the hit z_front.
struct LineOfSight {
  REAL rho;
  REAL q[3];
  REAL lq[3];
  REAL z_front;  // < 0 when the line of sight misses the bulb
  REAL dq_dsigma[3];  // with DERIVATIVES only
  REAL dq_dg[3];
};

LineOfSight trace_line(REAL dx, REAL dy) {
  LineOfSight los;
  REAL zs = P(P_SOURCE_Z);
  REAL rho = sqrt(dx * dx + dy * dy);
  REAL r = SOURCE_SPHERE ? P(P_RADIUS) : REAL(0);
  if (SOURCE_SPHERE) rho = max(rho, REAL(1e-6) * r);  // the bulb's axis: smooth there
  los.rho = rho;
  REAL t0 = half_angle_tan(rho, zs);
  REAL t1 = half_angle_tan(rho, zs - P(P_DEPTH));
  los.z_front = REAL(-1);
  REAL w = REAL(0);
  if (SOURCE_SPHERE && rho < r) {
    w = sqrt((r - rho) * (r + rho));
    t1 = rho / (r + w);  // the line of sight ends on the bulb's front surface
    los.z_front = zs - w;
  }
  for (int c = 0; c < 3; ++c) {
    los.q[c] = REAL(0);
    los.lq[c] = REAL(0);
    los.dq_dsigma[c] = REAL(0);
    los.dq_dg[c] = REAL(0);
  }
  if (EFFECT_SINGLE) reduced_single(dx, dy, rho, t0, t1, los.z_front >= REAL(0), los.q, los.dq_dsigma, los.dq_dg);
  if (EFFECT_DIRECT && los.z_front >= REAL(0)) {
    for (int c = 0; c < 3; ++c) los.lq[c] = bulb_radiance(c, dx, dy, w);
  }
  return los;
}
