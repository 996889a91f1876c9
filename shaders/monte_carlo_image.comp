#version 450
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_shader_atomic_int64 : require
// Volumetric Monte Carlo, per-pixel 64-bit fixed-point tallies (shaders/monte_carlo.glsl).
#define PIXEL_TALLIES 1
#include "monte_carlo.glsl"
