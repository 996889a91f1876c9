// Layout of the parameter buffer shared by the host (C++) and the shaders (GLSL).
// Every value is a REAL (float or double, matching the shader variant); the host fills it in
// float64 and narrows once. Kept as plain indices so one header serves both languages.
#ifndef DILUTE_SHADERS_PARAMS_H
#define DILUTE_SHADERS_PARAMS_H

// Per colour channel c, at P_CHANNEL + c * P_CHANNEL_STRIDE + field.
#define P_CHANNEL 0
#define P_CHANNEL_STRIDE 12
#define PC_SIGMA 0        // extinction, mm^-1
#define PC_BETA 1         // scattering, mm^-1
#define PC_G 2            // Henyey-Greenstein g
#define PC_ONE_MINUS_G 3  // 1 - g, computed in float64 (no cancellation near g = 1)
#define PC_ONE_PLUS_G 4   // 1 + g
#define PC_INTENSITY 5    // source far-field intensity I0, W/sr
#define PC_GRADE 6        // grading scale of the t = tan(a/2) panels: min((1-g)/(1+g), 1)
#define PC_FAR_FACTOR 7   // sphere far field = point with I0 * this (attenuation over the bulb)
#define PC_FAR_RANGE2 8   // sphere: use the far-field form where (r/d)^2 is below this
#define PC_FAR_FACTOR_DSIGMA 9  // d PC_FAR_FACTOR / d sigma, mm (the fit's derivatives)
// The fit's sums: data and weight models x PC_FIT_DATA_SCALE a, the model R x a power of two b
// (so exact; the host divides them out): float32's squares of a dim image's radiance (< ~1e-19)
// would underflow, and 1/model^2 overflow. PC_FIT_SCALED_INTENSITY is I0 b, formed in float64
// (I0 alone may lie beyond float32's range where b brings it back).
#define PC_FIT_DATA_SCALE 10
#define PC_FIT_SCALED_INTENSITY 11

// Geometry (mm).
// The fit: channel c's weight floor times its PC_FIT_DATA_SCALE, at P_FIT_WEIGHT_FLOOR + c
// (scaled in float64: the floor of a dim image lies below float32's range).
#define P_FIT_WEIGHT_FLOOR 36
#define P_SOURCE_X 40
#define P_SOURCE_Y 41
#define P_SOURCE_Z 42
#define P_RADIUS 43        // bulb radius (sphere source), mm
#define P_DEPTH 44         // tank depth D along z, mm
#define P_MM_PER_PIXEL 45
#define P_SOURCE_FRAC_X 46 // source position in pixel units minus its integer part
#define P_SOURCE_FRAC_Y 47

// Quadrature controls.
#define P_STEP 48          // panel size in grading units (smaller = more accurate)
#define P_EXP_STRETCH 49   // panels may span this many e-folds of the attenuation
#define P_CUTOFF 50        // stop integrating after this many e-folds of attenuation
#define P_LEGENDRE_DENSITY 51 // panels per Legendre oscillation scale
#define P_FOOTPRINT_TOL 52 // pixel-footprint averaging tolerance (relative)
#define P_FOOTPRINT_SIGMA 53 // largest extinction of the three channels, mm^-1
#define P_EXCLUDE_RADIUS 54  // point source: pixels whose footprint comes this close are not evaluated
#define P_WEIGHT_FLOOR 55     // fit: weights use max(model, this) (radiance units; the shaders read P_FIT_WEIGHT_FLOOR)
#define P_TANK_W 58          // tank width (x) and height (y), mm
#define P_TANK_H 59

// Radial profile grid: rho_i = exp(P_LOG_RHO0 + i * P_LOG_RHO_STEP).
#define P_LOG_RHO0 56
#define P_LOG_RHO_STEP 57

// Emission profile of the bulb: L(Q) = L0 * (1 + sum_k e_k mu^k), mu = n(Q) . axis.
#define P_EMISSION_AXIS 60  // 3 values
#define P_EMISSION_COEF 64  // up to P_EMISSION_TERMS values
#define P_EMISSION_TERMS 4

// Monte Carlo only (shaders/monte_carlo.comp).
#define P_MC_EMISSION_MEAN 68  // mean of 1 + sum e_k mu^k over the bulb's surface (photon weights)
#define P_MC_ORIGIN_X 69       // camera: x, y of pixel (0, 0)'s corner, mm
#define P_MC_ORIGIN_Y 70
#define P_MC_FIXED_SCALE 71    // per-pixel tallies: value x this, rounded to a 64-bit integer
#define P_MC_PIXELS_X 72       // camera pixels
#define P_MC_PIXELS_Y 73

// Gauss-Legendre rule of the panels on [-1, 1]: nodes then weights (NODES each, <= 32).
#define P_PANEL_RULE 80
// Cone rule over the visible cap: u in [0, 1] nodes then weights (CONE_N each, <= 64),
// then cos(phi_j), sin(phi_j) (CONE_M each, <= 128).
#define P_CONE_RULE 160
// Footprint rules on [-1/2, 1/2] for orders s = 1..16: at P_FOOTPRINT_RULE + s(s-1),
// s nodes then s weights (weights sum to 1).
#define P_FOOTPRINT_RULE 560
#define P_FOOTPRINT_MAX 16
#define P_COUNT (P_FOOTPRINT_RULE + P_FOOTPRINT_MAX * (P_FOOTPRINT_MAX + 1))

#endif
