#include "monte_carlo.h"

#include <chrono>
#include <algorithm>
#include <cmath>
#include <functional>
#include <numbers>

#include "errors.h"
#include "forward_model.h"
#include "params.h"
#include "shader_library.h"
#include "vulkan_buffer.h"
#include "vulkan_pipeline.h"

namespace dilute {

namespace {
struct Push {
  int32_t width, height, row0, nbins, source_i, source_j, pad0, pad1;
};
constexpr int kWorkgroup = 256;
}  // namespace

MonteCarloProfile run_monte_carlo(vk::Context& ctx, const Scene& scene, const MonteCarloSettings& s) {
  const auto t0 = std::chrono::steady_clock::now();
  if (scene.source.kind != Source::Kind::Point)
    throw Error(kExitUsage, scene.origin + ": the Monte Carlo simulates a point source so far");
  if (s.photons == 0 || s.photons > (uint64_t(1) << 40))
    throw Error(kExitUsage, "photons must be 1..2^40 (asked " + std::to_string(s.photons) + ")");
  if (s.bins < 1 || s.bins > 64 || !(s.rho_min_mm > 0) || !(s.rho_max_mm > s.rho_min_mm) || s.batches < 2 || s.batches > 256)
    throw Error(kExitUsage, "Monte Carlo: bins 1..64, 0 < rho_min < rho_max, batches 2..256");
  const Medium& m0 = scene.require_medium();
  Medium m;  // the simulated channel in channel 0
  for (int c = 0; c < 3; ++c)
    m.extinction[c] = m0.extinction[s.channel], m.scattering[c] = m0.scattering[s.channel], m.g[c] = m0.g[s.channel];
  std::vector<double> P = build_params(scene, m, default_quadrature(Precision::FP32));
  const double u0 = std::log(s.rho_min_mm), du = (std::log(s.rho_max_mm) - u0) / s.bins;
  P[P_LOG_RHO0] = u0;
  P[P_LOG_RHO_STEP] = du;
  vk::Buffer params(ctx, (P.size() + 3) / 4 * 4 * sizeof(float));
  for (size_t i = 0; i < P.size(); ++i) params.as<float>()[i] = float(P[i]);
  constexpr int kPerInvocation = 16;
  const int stride = 2 * s.bins + 3;
  // Dispatches are whole blocks of kPerInvocation photons (the last may be short), so a block
  // - and the float sum in it - is the same however the work is split.
  const uint64_t per_dispatch = std::max<uint64_t>(kPerInvocation, s.photons_per_dispatch / kPerInvocation * kPerInvocation);
  const size_t slots = (per_dispatch + kPerInvocation - 1) / kPerInvocation;
  vk::Buffer tally(ctx, slots * stride * sizeof(float));
  vk::Pipeline pipe(ctx, shader_spirv(ShaderId::MonteCarlo, Precision::FP32), 2,
                    {{0, s.bins}, {1, s.max_bounces}, {2, kPerInvocation}, {20, kWorkgroup}}, sizeof(Push));
  vk::Buffer* bufs[] = {&params, &tally};
  pipe.bind(bufs);
  // Per batch (block index mod batches): bins x orders, escaped, absorbed, capped; photons.
  std::vector<std::vector<double>> sums(s.batches, std::vector<double>(stride, 0.0));
  std::vector<double> batch_photons(s.batches, 0.0);
  uint64_t done = 0;
  while (done < s.photons) {
    if (s.stop && s.stop->load()) break;
    const uint64_t lo = done & 0x7fffffffu, hi = done >> 31;
    const uint64_t n = std::min({per_dispatch, s.photons - done, (uint64_t(1) << 31) - lo});
    Push push{int32_t(n), 1, int32_t(lo), s.bins, 0, 0, int32_t(s.seed), int32_t(hi)};
    const uint32_t invocations = uint32_t((n + kPerInvocation - 1) / kPerInvocation);
    ctx.run([&](VkCommandBuffer cb) { pipe.record(cb, &push, (invocations + kWorkgroup - 1) / kWorkgroup, 1); });
    auto t = tally.as<float>();
    for (uint32_t v = 0; v < invocations; ++v) {
      const uint64_t block = done / kPerInvocation + v;
      const int batch = int(block % uint64_t(s.batches));
      for (int k = 0; k < stride; ++k) sums[batch][k] += t[size_t(v) * stride + k];
      batch_photons[batch] += double(std::min<uint64_t>(kPerInvocation, n - uint64_t(v) * kPerInvocation));
    }
    done += n;
    if (s.progress) s.progress(done, s.photons);
  }
  MonteCarloProfile out;
  out.photons = done;
  for (int b = 0; b <= s.bins; ++b) out.rho_edges_mm.push_back(std::exp(u0 + b * du));
  if (done == 0) return out;
  const double power = 4 * std::numbers::pi * scene.source.intensity[s.channel];
  out.emitted = power;
  int used = 0;  // batches with photons (a stopped run may leave some empty)
  for (int k = 0; k < s.batches; ++k) used += batch_photons[k] > 0;
  auto mean_se = [&](const std::function<double(int)>& value, double& mean, double& se) {
    double sum = 0, sum2 = 0;
    for (int k = 0; k < s.batches; ++k)
      if (batch_photons[k] > 0) {
        const double v = value(k);
        sum += v, sum2 += v * v;
      }
    mean = sum / used;
    se = used > 1 ? std::sqrt(std::max(sum2 / used - mean * mean, 0.0) / (used - 1)) : HUGE_VAL;
  };
  for (int o = 0; o < 2; ++o) {
    out.radiance[o].assign(s.bins, 0.0);
    out.std_error[o].assign(s.bins, 0.0);
    for (int b = 0; b < s.bins; ++b) {
      const double r0 = out.rho_edges_mm[b], r1 = out.rho_edges_mm[b + 1];
      const double area = std::numbers::pi * (r1 * r1 - r0 * r0);
      mean_se([&](int k) { return power * sums[k][o * s.bins + b] / (batch_photons[k] * area); }, out.radiance[o][b],
              out.std_error[o][b]);
    }
  }
  {
    // Ratio of means over the batches, error by the delta method with the batch covariance.
    std::vector<double> M(s.batches, 0.0), T(s.batches, 0.0);
    double Mbar = 0, Tbar = 0;
    for (int k = 0; k < s.batches; ++k) {
      if (batch_photons[k] == 0) continue;
      for (int b = 0; b < s.bins; ++b) {
        M[k] += sums[k][s.bins + b] / batch_photons[k];
        T[k] += (sums[k][b] + sums[k][s.bins + b]) / batch_photons[k];
      }
      Mbar += M[k] / used, Tbar += T[k] / used;
    }
    out.multiple_fraction = Tbar > 0 ? Mbar / Tbar : 0;
    double v = 0;
    for (int k = 0; k < s.batches; ++k)
      if (batch_photons[k] > 0) {
        const double d = M[k] - out.multiple_fraction * T[k];
        v += d * d / (used - 1);
      }
    out.multiple_fraction_se = Tbar > 0 && used > 1 ? std::sqrt(v / used) / Tbar : HUGE_VAL;
  }
  const int e = 2 * s.bins;
  mean_se([&](int k) { return power * sums[k][e] / batch_photons[k]; }, out.escaped, out.escaped_se);
  mean_se([&](int k) { return power * sums[k][e + 1] / batch_photons[k]; }, out.absorbed, out.absorbed_se);
  double unused;
  mean_se([&](int k) { return power * sums[k][e + 2] / batch_photons[k]; }, out.capped, unused);
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

}  // namespace dilute
