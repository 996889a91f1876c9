// Peer (c): the shaders' integrand (point source, HG, t = tan(a/2) form with graded
// Gauss-Legendre panels) as a native CPU kernel, vectorised across lines of sight and run on
// all cores: the practical limit of this machine's CPUs. Bench only.
#pragma once
#include <vector>

namespace dilute::peers {

struct NativeLines {
  std::vector<double> t0, sigma_rho;  // per line: tan(a0/2) and sigma rho
  double g = 0.9, step = 1.0;
  int panels = 32;  // fixed, so each line costs panels * 8 evaluations
};

// q per line, in float32 or float64 arithmetic; threads = 0: all hardware threads.
std::vector<double> native_q_float(const NativeLines& lines, int threads = 0);
std::vector<double> native_q_double(const NativeLines& lines, int threads = 0);
constexpr int kNativeNodes = 8;

}  // namespace dilute::peers
