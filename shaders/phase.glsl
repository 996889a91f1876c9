// Phase functions (DESIGN.md §1-2): Henyey-Greenstein in its cancellation-free forms, and the
// paper's truncated Legendre expansion (§4.3). PHASE_LEGENDRE selects one at pipeline creation.
layout(constant_id = 1) const bool PHASE_LEGENDRE = false;
layout(constant_id = 2) const int LEGENDRE_TERMS = 1;

REAL channel(int c, int field) { return P(P_CHANNEL + c * P_CHANNEL_STRIDE + field); }

// (1/4pi) sum_{l<N} (2l+1) g^l P_l(cos a), by the three-term recurrence, and its d/dg
// (sum_l (2l+1) l g^{l-1} P_l / 4pi; dead code, removed by the compiler, where unused).
REAL legendre_phase(int c, REAL cosa, out REAL dphase_dg) {
  REAL g = channel(c, PC_G);
  REAL p_prev = REAL(1), p = cosa, gl = REAL(1);
  REAL sum = REAL(1), dsum = REAL(0);
  if (LEGENDRE_TERMS > 1) { gl = g; sum += REAL(3) * g * cosa; dsum = REAL(3) * cosa; }
  // Four recurrence steps per loop iteration, written out (lavapipe's loop budget, common.glsl).
#define LEGENDRE_STEP(M)                                                               \
  if ((M) < LEGENDRE_TERMS - 1) {                                                      \
    REAL p_next = (REAL(2 * (M) + 1) * cosa * p - REAL(M) * p_prev) / REAL((M) + 1); \
    dsum += REAL((2 * (M) + 3) * ((M) + 1)) * gl * p_next;                             \
    gl *= g;                                                                           \
    sum += REAL(2 * (M) + 3) * gl * p_next;                                            \
    p_prev = p;                                                                        \
    p = p_next;                                                                        \
  }
  for (int l = 1; l < LEGENDRE_TERMS - 1; l += 4) {
    ++loop_count;
    LEGENDRE_STEP(l)
    LEGENDRE_STEP(l + 1)
    LEGENDRE_STEP(l + 2)
    LEGENDRE_STEP(l + 3)
  }
#undef LEGENDRE_STEP
  dphase_dg = dsum * INV_4PI;
  return sum * INV_4PI;
}

// Phase per steradian from the versine 1 - cos a. HG denominator as (1-g)^2 + 2g(1 - cos a).
// With its derivative in g (the fit), D = (1-g)^2 + 2 g v: P (-2g/(1-g^2) - 3/2 (2v - 2(1-g))/D).
REAL phase_from_versine(int c, REAL versine, out REAL dphase_dg) {
  if (PHASE_LEGENDRE) return legendre_phase(c, REAL(1) - versine, dphase_dg);
  REAL g = channel(c, PC_G), omg = channel(c, PC_ONE_MINUS_G), opg = channel(c, PC_ONE_PLUS_G);
  REAL den = omg * omg + REAL(2) * g * versine;
  REAL ph = omg * opg * INV_4PI / (den * sqrt(den));
  dphase_dg = ph * (REAL(-2) * g / (omg * opg) - REAL(3) * (versine - omg) / den);
  return ph;
}

// P(a) da/dt with t = tan(a/2): for HG, (1-g^2)/(2pi) sqrt(1+t^2) / ((1-g)^2 + (1+g)^2 t^2)^{3/2}.
REAL phase_dt(int c, REAL t) {
  REAL t2 = t * t;
  if (PHASE_LEGENDRE) {
    REAL unused;
    return legendre_phase(c, (REAL(1) - t2) / (REAL(1) + t2), unused) * REAL(2) / (REAL(1) + t2);
  }
  REAL omg = channel(c, PC_ONE_MINUS_G);
  REAL opg = channel(c, PC_ONE_PLUS_G);
  REAL den = omg * omg + opg * opg * t2;
  return omg * opg * INV_2PI * sqrt(REAL(1) + t2) / (den * sqrt(den));
}

// phase_dt and its d/dg (the fit). HG: F (-2g / (1 - g^2) - 3/2 dD/dg / D),
// D = (1-g)^2 + (1+g)^2 t^2. Legendre: one recurrence gives both.
REAL phase_dt_with_dg(int c, REAL t, out REAL dphase_dg) {
  REAL t2 = t * t;
  if (PHASE_LEGENDRE) {
    REAL jac = REAL(2) / (REAL(1) + t2), dg;
    REAL ph = legendre_phase(c, (REAL(1) - t2) / (REAL(1) + t2), dg) * jac;
    dphase_dg = dg * jac;
    return ph;
  }
  REAL g = channel(c, PC_G), omg = channel(c, PC_ONE_MINUS_G), opg = channel(c, PC_ONE_PLUS_G);
  REAL den = omg * omg + opg * opg * t2;
  REAL f = omg * opg * INV_2PI * sqrt(REAL(1) + t2) / (den * sqrt(den));
  dphase_dg = f * (REAL(-2) * g / (omg * opg) - REAL(3) * (opg * t2 - omg) / den);
  return f;
}
