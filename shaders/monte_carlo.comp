#version 450
#extension GL_GOOGLE_include_directive : require
// Volumetric Monte Carlo, radial bins (shaders/monte_carlo.glsl).
#include "monte_carlo.glsl"
