// Precision, the parameter buffer and the few math primitives GLSL lacks in float64.
// Compiled twice: once as is (float32) and once with FP64 defined (float64).
#include "params.h"

#ifdef FP64
#define REAL double
#define REAL4 dvec4
#else
#define REAL float
#define REAL4 vec4
#endif

// A uniform buffer, not a storage buffer: every invocation reads the same parameters, and
// lavapipe turns uniform-buffer reads into scalar loads (storage reads become 8-wide gathers).
layout(std140, set = 0, binding = 0) uniform Params { REAL4 P4[(P_COUNT + 3) / 4]; };
#define P(i) P4[(i) >> 2][(i) & 3]

layout(push_constant) uniform Push {
  int width;      // image columns (image paths) or point count (points path)
  int height;     // image rows
  int row0;       // first row of this dispatch (images are dispatched in row bands)
  int nbins;      // radial profile length
  int source_i;   // integer part of the source position in pixels (x)
  int source_j;   // integer part of the source position in pixels (y)
  int pad0;
  int pad1;
} pc;

// Constants spelled twice: a float literal cast to double would keep only float precision.
#ifdef FP64
const double INV_4PI = 0.0795774715459476678844418816862571LF;
const double INV_2PI = 0.159154943091895335768883763372514LF;
const double INV_PI = 0.318309886183790671537767526745029LF;
#else
const float INV_4PI = 0.0795774715459476678844418816862571;
const float INV_2PI = 0.159154943091895335768883763372514;
const float INV_PI = 0.318309886183790671537767526745029;
#endif

#ifdef FP64
// exp for float64 (GLSL has none): Cody-Waite reduction by ln 2, Taylor to r^13.
// |r| <= ln2/2 so the truncation is below 2e-17 relative.
double exp_r(double x) {
  if (x < -708.0LF) return 0.0LF;
  x = min(x, 708.0LF);
  double n = floor(x * 1.44269504088896340736LF + 0.5LF);
  double r = (x - n * 6.93147180369123816490e-01LF) - n * 1.90821492927058770002e-10LF;
  double p = 1.0LF / 6227020800.0LF;
  p = p * r + 1.0LF / 479001600.0LF;
  p = p * r + 1.0LF / 39916800.0LF;
  p = p * r + 1.0LF / 3628800.0LF;
  p = p * r + 1.0LF / 362880.0LF;
  p = p * r + 1.0LF / 40320.0LF;
  p = p * r + 1.0LF / 5040.0LF;
  p = p * r + 1.0LF / 720.0LF;
  p = p * r + 1.0LF / 120.0LF;
  p = p * r + 1.0LF / 24.0LF;
  p = p * r + 1.0LF / 6.0LF;
  p = p * r + 0.5LF;
  p = p * r + 1.0LF;
  p = p * r + 1.0LF;
  return ldexp(p, int(n));
}
#else
float exp_r(float x) { return exp(x); }
#endif

// tan(a/2) for the angle a = atan2(rho, c) (rho > 0), without any trigonometry:
// t = rho / (c + h) for c >= 0, (h - c) / rho otherwise, h = sqrt(rho^2 + c^2).
REAL half_angle_tan(REAL rho, REAL c) {
  REAL h = sqrt(rho * rho + c * c);
  return c >= REAL(0) ? rho / (c + h) : (h - c) / rho;
}

// lavapipe ends every loop of an invocation once their iterations add up to 65535 (gallivm's
// loop limiter: one budget per invocation, silently). The long loops count their iterations
// here so that the host can refuse a result that came near the budget instead of returning a
// wrong number.
int loop_count = 0;
