// Compiled with -O3 -march=native -ffast-math -fopenmp-simd (bench/CMakeLists.txt): the loop
// over lines is the SIMD loop, exp and sqrt vectorise through glibc's libmvec.
#include "native_kernel.h"

#include <algorithm>
#include <cmath>
#include <thread>

#include <xmmintrin.h>

namespace dilute::peers {

namespace {

// 8-point Gauss-Legendre on [-1, 1].
constexpr double kX[8] = {-0.9602898564975363, -0.7966664774136267, -0.5255324099163290, -0.1834346424956498,
                          0.1834346424956498,  0.5255324099163290,  0.7966664774136267,  0.9602898564975363};
constexpr double kW[8] = {0.1012285362903763, 0.2223810344533745, 0.3137066858999901, 0.3626837833783620,
                          0.3626837833783620, 0.3137066858999901, 0.2223810344533745, 0.1012285362903763};

// Lines in blocks of W lanes; every innermost loop runs over the lanes with no control flow,
// so it compiles to whole-register SIMD (exp, sqrt through libmvec).
template <class R>
void kernel(const NativeLines& L, std::vector<double>& out, size_t begin, size_t end) {
  constexpr int W = 64 / sizeof(R);  // two AVX2 registers per lane array
  // libmvec's exp leaves the vector path for arguments that underflow: keep them above that
  // (e^-80 is below anything the sum can show; the shaders stop at their cutoff instead).
  const R kMinExp = R(sizeof(R) == 4 ? -80 : -700);
  const R g = R(L.g), omg = R(1) - g, opg = R(1) + g, grade = omg / opg, step = R(L.step);
  const R norm = omg * opg / R(2 * M_PI), omg2 = omg * omg, opg2 = opg * opg;
  R x[8], w[8];
  for (int n = 0; n < 8; ++n) x[n] = R(kX[n]), w[n] = R(kW[n]);
  for (size_t i0 = begin; i0 < end; i0 += W) {
    alignas(64) R t0[W], sr[W], a[W], acc[W], hw[W], mid[W];
    for (int l = 0; l < W; ++l) {
      const size_t i = std::min(i0 + l, end - 1);
      t0[l] = R(L.t0[i]), sr[l] = R(L.sigma_rho[i]), a[l] = R(0), acc[l] = R(0);
    }
    for (int k = 0; k < L.panels; ++k) {
#pragma omp simd
      for (int l = 0; l < W; ++l) {
        const R density = R(1) / (t0[l] + a[l] + grade) + sr[l] * R(0.25);
        hw[l] = R(0.5) * step / density;
        mid[l] = a[l] + hw[l];
      }
      for (int n = 0; n < 8; ++n) {
#pragma omp simd
        for (int l = 0; l < W; ++l) {
          const R off = mid[l] + hw[l] * x[n], t = t0[l] + off, t2 = t * t;
          const R den = omg2 + opg2 * t2;
          acc[l] += hw[l] * w[n] * std::exp(std::max(-sr[l] * off, kMinExp)) * norm * std::sqrt(R(1) + t2) / (den * std::sqrt(den));
        }
      }
#pragma omp simd
      for (int l = 0; l < W; ++l) a[l] += R(2) * hw[l];
    }
    for (int l = 0; l < W && i0 + l < end; ++l) out[i0 + l] = double(acc[l]);
  }
}

template <class R>
std::vector<double> run(const NativeLines& L, int threads) {
  const size_t n = L.t0.size();
  std::vector<double> out(n);
  const int t = threads > 0 ? threads : int(std::max(1u, std::thread::hardware_concurrency()));
  std::vector<std::thread> pool;
  for (int k = 0; k < t; ++k)
    pool.emplace_back([&, k] {
      // Flush denormals to zero, as the GPU drivers (and lavapipe) do: float32 exp(-x) of the
      // far tail is denormal and costs ~100x per operation otherwise.
      _mm_setcsr(_mm_getcsr() | 0x8040);
      kernel<R>(L, out, n * k / t, n * (k + 1) / t);
    });
  for (auto& th : pool) th.join();
  return out;
}

}  // namespace

std::vector<double> native_q_float(const NativeLines& L, int threads) { return run<float>(L, threads); }
std::vector<double> native_q_double(const NativeLines& L, int threads) { return run<double>(L, threads); }

}  // namespace dilute::peers
