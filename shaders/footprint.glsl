// A pixel's value is the average radiance over its p x p footprint (DESIGN.md §1), by an s x s
// Gauss-Legendre rule whose order s grows only where the radiance bends within the footprint:
// near the source (1/rho) and for large sigma p (exponential fall-off).
const int FOOTPRINT_MAX = P_FOOTPRINT_MAX;

// near_px: distance from the source to the footprint's nearest point, in pixels.
int footprint_order(REAL near_px) {
  REAL tol = P(P_FOOTPRINT_TOL);
  REAL z = REAL(1) + REAL(2) * near_px;               // singularity at rho = 0, in half-widths
  REAL ellipse2 = (z + sqrt(z * z - REAL(1)));
  ellipse2 *= ellipse2;
  REAL x = REAL(0.5) * P(P_FOOTPRINT_SIGMA) * P(P_MM_PER_PIXEL);
  REAL e_sing = REAL(2), e_exp = REAL(1);
  for (int s = 1; s < FOOTPRINT_MAX; ++s) {
    e_sing /= ellipse2;
    e_exp *= x * x / REAL((2 * s - 1) * (2 * s));
    if (e_sing <= tol && e_exp <= tol) return s;
  }
  return FOOTPRINT_MAX;
}

REAL footprint_node(int s, int k) { return P(P_FOOTPRINT_RULE + s * (s - 1) + k); }
REAL footprint_weight(int s, int k) { return P(P_FOOTPRINT_RULE + s * (s - 1) + s + k); }

// Pixel (i, j) relative to the source, in pixels, at the centre; and the near distance.
void pixel_offset(int i, int j, out REAL ox, out REAL oy, out REAL near_px) {
  ox = REAL(i - pc.source_i) + (REAL(0.5) - P(P_SOURCE_FRAC_X));
  oy = REAL(j - pc.source_j) + (REAL(0.5) - P(P_SOURCE_FRAC_Y));
  REAL nx = max(abs(ox) - REAL(0.5), REAL(0));
  REAL ny = max(abs(oy) - REAL(0.5), REAL(0));
  near_px = sqrt(nx * nx + ny * ny);
}

// Whether a footprint sample (offset from the source, mm) lies over the tank's x-y face.
bool over_tank(REAL dx, REAL dy) {
  REAL x = P(P_SOURCE_X) + dx, y = P(P_SOURCE_Y) + dy;
  return x >= REAL(0) && x <= P(P_TANK_W) && y >= REAL(0) && y <= P(P_TANK_H);
}

// Distance from the source to the footprint's farthest point, in pixels.
REAL far_px(REAL ox, REAL oy) {
  REAL fx = abs(ox) + REAL(0.5), fy = abs(oy) + REAL(0.5);
  return sqrt(fx * fx + fy * fy);
}
