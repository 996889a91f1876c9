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
constexpr int kPerInvocation = 16;
constexpr int kScalars = 4;  // escaped, absorbed, capped, bulb

// Mean of 1 + sum e_k mu^k over the sphere (mu uniform on [-1, 1]): odd powers vanish.
double emission_mean(const Emission& e) {
  double m = 1;
  for (size_t k = 0; k < e.coefficients.size(); ++k)
    if ((k + 1) % 2 == 0) m += e.coefficients[k] / double(k + 2);
  return m;
}

// Largest 1 + sum |e_k| / mean: the largest photon weight.
double emission_max_weight(const Emission& e) {
  double m = 1;
  for (double c : e.coefficients) m += std::abs(c);
  return m / emission_mean(e);
}

void check_settings(const Scene& scene, const MonteCarloSettings& s) {
  // The photon's seed hashes a 31-bit id with the dispatch's high word by xor: past 2^31 photons
  // two ranges could start from the same states (repeated photons), so they are refused.
  if (s.photons == 0 || s.photons > (uint64_t(1) << 31))
    throw Error(kExitUsage, "photons must be 1..2^31 (asked " + std::to_string(s.photons) + ")");
  if (s.batches < 2 || s.batches > 256) throw Error(kExitUsage, "Monte Carlo: batches must be 2..256");
  if (s.channel < 0 || s.channel > 2) throw Error(kExitInternal, "Monte Carlo: channel must be 0..2");
  if (s.reference && !s.forced) throw Error(kExitInternal, "Monte Carlo: reference sampling needs forced collisions");
  if (s.group < 1 || s.group > 8 || (s.group > 1 && !s.reference))
    throw Error(kExitInternal, "Monte Carlo: a group of 2..8 media on one path needs reference sampling (1 otherwise)");
  if (s.tangents && (!s.reference || s.group != 1))
    throw Error(kExitInternal, "Monte Carlo: tangents need reference sampling and one medium per path");
  // Above 1/2 most turns would aim at the camera (and at 100 % the mixture drops the phase function).
  if (s.camera_lobe_percent < 0 || s.camera_lobe_percent > 50)
    throw Error(kExitInternal, "Monte Carlo: camera_lobe_percent must be 0..50");
  if (!(s.camera_lobe_from_g >= 0.3 && s.camera_lobe_from_g <= 0.95))
    throw Error(kExitInternal, "Monte Carlo: camera_lobe_from_g must be 0.3..0.95");
  if (!(s.max_albedo >= 1 && s.max_albedo <= 1.2)) throw Error(kExitInternal, "Monte Carlo: max_albedo must be 1..1.2");
  if (scene.source.emission.coefficients.size() > P_EMISSION_TERMS)
    throw Error(kExitUsage, scene.origin + ": the Monte Carlo takes at most 4 emission coefficients");
}

// Per batch (block index mod batches): the per-invocation scalars (and radial bins), photons.
struct BatchSums {
  std::vector<std::vector<double>> sums;
  std::vector<double> photons;
  int used() const {
    int n = 0;
    for (double p : photons) n += p > 0;
    return n;
  }
  // Batch-means estimate of the mean of value(k) over batches with photons, and its error.
  void mean_se(const std::function<double(int)>& value, double& mean, double& se) const {
    const int n = used();
    double sum = 0, sum2 = 0;
    for (size_t k = 0; k < photons.size(); ++k)
      if (photons[k] > 0) {
        const double v = value(int(k));
        sum += v, sum2 += v * v;
      }
    mean = n ? sum / n : 0;
    se = n > 1 ? std::sqrt(std::max(sum2 / n - mean * mean, 0.0) / (n - 1)) : HUGE_VAL;
  }
};

// sigma, albedo, g, 1 - g, 1 + g per point, then the sampling medium's sigma, g, 1 - g, 1 + g
// (the medium's own unless `reference`), as the shader reads them.
std::vector<float> point_values(const std::vector<SweepMedium>& media, bool reference) {
  std::vector<float> v;
  for (const auto& m : media) {
    const double albedo = m.sigma > 0 ? m.beta / m.sigma : 0.0;
    const double sr = reference ? m.sigma_ref : m.sigma, gr = reference ? m.g_ref : m.g;
    for (double x : {m.sigma, albedo, m.g, 1 - m.g, 1 + m.g, sr, gr, 1 - gr, 1 + gr}) v.push_back(float(x));
  }
  return v;
}

// Runs the shader over all photons for every point (one workgroup row each), dispatch by
// dispatch; `extra` is bound at binding 2 (the per-pixel tallies).
std::vector<BatchSums> dispatch_all(vk::Context& ctx, const Scene& scene, const MonteCarloSettings& s,
                                    const std::vector<double>& P, const std::vector<SweepMedium>& media, int bins, bool image,
                                    bool single_too, int batches, vk::Buffer& extra, uint64_t& done) {
  vk::Buffer params(ctx, (P.size() + 3) / 4 * 4 * sizeof(float));
  for (size_t i = 0; i < P.size(); ++i) params.as<float>()[i] = float(P[i]);
  const std::vector<float> pv = point_values(media, s.reference);
  vk::Buffer points(ctx, pv.size() * sizeof(float));
  points.write(std::span<const float>(pv));
  // Outputs: a tally set per medium, or (tangents) four per medium; rows: a workgroup row per
  // group of media.
  const int sets = image ? 1 : s.tangents ? 4 : s.group;
  const uint32_t rows = uint32_t(media.size() / (image ? 1 : s.group));
  const int npoints = int(rows) * sets;
  const int stride = 2 * bins + kScalars;
  // Photons per point and dispatch: whole blocks of kPerInvocation photons (the last may be
  // short), so a block - and the float sum in it - is the same however the work is split;
  // the tallies of all points together stay within 64 MiB.
  const uint64_t budget_slots = (uint64_t(64) << 20) / (uint64_t(stride) * sizeof(float) * npoints);
  const uint64_t asked = std::max<uint64_t>(kPerInvocation, s.photons_per_dispatch / kPerInvocation * kPerInvocation);
  const uint64_t per_dispatch = std::max<uint64_t>(kPerInvocation, std::min(asked, budget_slots * kPerInvocation));
  const size_t slots = (per_dispatch + kPerInvocation - 1) / kPerInvocation;
  vk::Buffer tally(ctx, slots * npoints * stride * sizeof(float));
  const bool sphere = scene.source.kind == Source::Kind::Sphere;
  vk::Pipeline pipe(ctx, shader_spirv(image ? ShaderId::MonteCarloImage : ShaderId::MonteCarlo, Precision::FP32), 4,
                    {{0, bins}, {1, s.max_bounces}, {2, kPerInvocation}, {3, sphere}, {5, single_too}, {6, batches},
                     {7, !image && s.tent}, {8, s.forced}, {9, s.reference}, {10, image ? 1 : s.group},
                     {11, !image && s.tangents}, {12, s.camera_lobe_percent},
                     {13, int32_t(std::lround(1000 * s.camera_lobe_from_g))}, {20, kWorkgroup}},
                    sizeof(Push));
  vk::Buffer* bufs[] = {&params, &tally, &extra, &points};
  pipe.bind(bufs);
  std::vector<BatchSums> out(npoints, BatchSums{std::vector<std::vector<double>>(batches, std::vector<double>(stride, 0.0)),
                                                std::vector<double>(batches, 0.0)});
  done = 0;
  while (done < s.photons) {
    if (s.stop && s.stop->load()) break;
    const uint64_t lo = done & 0x7fffffffu, hi = done >> 31;
    const uint64_t n = std::min({per_dispatch, s.photons - done, (uint64_t(1) << 31) - lo});
    const uint64_t first_block = done / kPerInvocation;
    const uint32_t invocations = uint32_t((n + kPerInvocation - 1) / kPerInvocation);
    Push push{int32_t(n), int32_t(first_block % uint64_t(batches)), int32_t(lo), int32_t(invocations), 0, 0, int32_t(s.seed),
              int32_t(hi)};
    ctx.run([&](VkCommandBuffer cb) { pipe.record(cb, &push, (invocations + kWorkgroup - 1) / kWorkgroup, rows); });
    auto t = tally.as<float>();
    for (int q = 0; q < npoints; ++q)
      for (uint32_t v = 0; v < invocations; ++v) {
        const int batch = int((first_block + v) % uint64_t(batches));
        const size_t slot = size_t(q) * invocations + v;
        for (int k = image ? 2 * bins : 0; k < stride; ++k) out[q].sums[batch][k] += t[slot * stride + k];
        out[q].photons[batch] += double(std::min<uint64_t>(kPerInvocation, n - uint64_t(v) * kPerInvocation));
      }
    done += n;
    if (s.progress) s.progress(done, s.photons);
  }
  return out;
}

// The scene's parameters (geometry; the media travel in the Points buffer).
std::vector<double> scene_params(const Scene& scene) {
  std::vector<double> P = build_params(scene, Medium{}, default_quadrature(Precision::FP32));
  P[P_MC_EMISSION_MEAN] = emission_mean(scene.source.emission);
  return P;
}

SweepMedium channel_medium(const Scene& scene, int c) {
  const Medium& m = scene.require_medium();
  return {m.extinction[c], m.scattering[c], m.g[c]};
}

void fill_energy(MonteCarloEnergy& e, const Scene& scene, const MonteCarloSettings& s, const BatchSums& b, int offset,
                 double seconds) {
  e.emitted = 4 * std::numbers::pi * scene.source.intensity[s.channel];
  if (scene.source.kind == Source::Kind::Sphere) e.emitted *= emission_mean(scene.source.emission);
  auto scalar = [&](int i) { return [&, i](int k) { return e.emitted * b.sums[k][offset + i] / b.photons[k]; }; };
  double unused;
  b.mean_se(scalar(0), e.escaped, e.escaped_se);
  b.mean_se(scalar(1), e.absorbed, e.absorbed_se);
  b.mean_se(scalar(2), e.capped, unused);
  b.mean_se(scalar(3), e.bulb, e.bulb_se);
  e.seconds = seconds;
}

double since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

namespace {

MonteCarloProfile profile_from_sums(const Scene& scene, const MonteCarloSettings& s, const BatchSums& b, uint64_t done,
                                    double u0, double du) {
  MonteCarloProfile out;
  out.photons = done;
  for (int k = 0; k <= (s.tent ? s.bins - 1 : s.bins); ++k) out.rho_edges_mm.push_back(std::exp(u0 + k * du));
  if (done == 0) return out;
  fill_energy(out, scene, s, b, 2 * s.bins, 0);
  const double power = out.emitted;
  for (int o = 0; o < 2; ++o) {
    out.radiance[o].assign(s.bins, 0.0);
    out.std_error[o].assign(s.bins, 0.0);
    for (int i = 0; i < s.bins; ++i) {
      // Tent: the hat's area, 2 pi e^{2c} du 2 (cosh 2du - 1) / (2du)^2 around centre c.
      const double r0 = std::exp(u0 + i * du), r1 = std::exp(u0 + (i + 1) * du), a = 2 * du;
      const double area = s.tent ? 2 * std::numbers::pi * r0 * r0 * du * 2 * (std::cosh(a) - 1) / (a * a)
                                 : std::numbers::pi * (r1 * r1 - r0 * r0);
      b.mean_se([&](int k) { return power * b.sums[k][o * s.bins + i] / (b.photons[k] * area); }, out.radiance[o][i],
                out.std_error[o][i]);
    }
  }
  out.batch_multiple.assign(s.batches, {});
  for (int k = 0; k < s.batches; ++k) {
    if (b.photons[k] == 0) continue;
    for (int i = 0; i < s.bins; ++i) {
      const double r0 = std::exp(u0 + i * du), r1 = std::exp(u0 + (i + 1) * du), a = 2 * du;
      const double area = s.tent ? 2 * std::numbers::pi * r0 * r0 * du * 2 * (std::cosh(a) - 1) / (a * a)
                                 : std::numbers::pi * (r1 * r1 - r0 * r0);
      out.batch_multiple[k].push_back(power * b.sums[k][s.bins + i] / (b.photons[k] * area));
    }
  }
  // Ratio of means over the batches, error by the delta method with the batch covariance.
  const int used = b.used();
  std::vector<double> M(s.batches, 0.0), T(s.batches, 0.0);
  double Mbar = 0, Tbar = 0;
  for (int k = 0; k < s.batches; ++k) {
    if (b.photons[k] == 0) continue;
    for (int i = 0; i < s.bins; ++i) {
      M[k] += b.sums[k][s.bins + i] / b.photons[k];
      T[k] += (b.sums[k][i] + b.sums[k][s.bins + i]) / b.photons[k];
    }
    Mbar += M[k] / used, Tbar += T[k] / used;
  }
  out.multiple_fraction = Tbar > 0 ? Mbar / Tbar : 0;
  double v = 0;
  for (int k = 0; k < s.batches; ++k)
    if (b.photons[k] > 0) {
      const double d = M[k] - out.multiple_fraction * T[k];
      v += d * d / (used - 1);
    }
  out.multiple_fraction_se = Tbar > 0 && used > 1 ? std::sqrt(v / used) / Tbar : HUGE_VAL;
  return out;
}

}  // namespace

std::vector<MonteCarloProfile> run_monte_carlo_sweep(vk::Context& ctx, const Scene& scene, const std::vector<SweepMedium>& media,
                                                     const MonteCarloSettings& s) {
  const auto t0 = std::chrono::steady_clock::now();
  check_settings(scene, s);
  if (!scene.symmetric())
    throw Error(kExitUsage, scene.origin + ": radial Monte Carlo bins need a scene symmetric about the source's z line");
  if (s.bins < 1 || s.bins > 64 || !(s.rho_min_mm > 0) || !(s.rho_max_mm > s.rho_min_mm))
    throw Error(kExitUsage, "Monte Carlo: bins 1..64, 0 < rho_min < rho_max");
  if (media.empty()) throw Error(kExitUsage, "Monte Carlo sweep: no medium");
  if (s.points_per_dispatch < 1 || s.points_per_dispatch > 65535)
    throw Error(kExitInternal, "Monte Carlo sweep: points_per_dispatch must be 1..65535");
  for (const auto& m : media)
    if (!(m.sigma >= 0 && m.beta >= 0 && m.beta <= s.max_albedo * m.sigma && std::abs(m.g) < 1 && m.sigma <= 10)) {
      char buf[160];
      std::snprintf(buf, sizeof buf, "Monte Carlo: a medium needs 0 <= beta <= %g sigma, sigma <= 10 mm^-1 and |g| < 1", s.max_albedo);
      throw Error(kExitUsage, buf);
    }
  if (s.reference)
    for (const auto& m : media)
      if (!(m.sigma_ref > 0 && m.sigma_ref <= 10 && std::abs(m.g_ref) < 1))
        throw Error(kExitInternal, "Monte Carlo: a reference medium needs 0 < sigma_ref <= 10 mm^-1 and |g_ref| < 1");
  // Float32 in the shader: a group shares the reference as the shader reads it (its first's
  // sigma_r, g_r, 1 - g_r, 1 + g_r).
  if (media.size() % size_t(s.group) != 0) throw Error(kExitInternal, "Monte Carlo sweep: media must fill whole groups");
  for (size_t i = 0; i < media.size(); ++i) {
    const SweepMedium& first = media[i / s.group * s.group];
    if (float(media[i].sigma_ref) != float(first.sigma_ref) || float(media[i].g_ref) != float(first.g_ref) ||
        float(1 - media[i].g_ref) != float(1 - first.g_ref) || float(1 + media[i].g_ref) != float(1 + first.g_ref))
      throw Error(kExitInternal, "Monte Carlo sweep: the media of a group must share their reference");
  }
  std::vector<double> P = scene_params(scene);
  // Tent: centres at u0 + k du, k < bins, the last hat ending at rho_max.
  const double u0 = std::log(s.rho_min_mm), du = (std::log(s.rho_max_mm) - u0) / s.bins;
  P[P_LOG_RHO0] = u0;
  P[P_LOG_RHO_STEP] = du;
  vk::Buffer unused(ctx, 16);
  // Chunks of points (a workgroup row each; the tally budget is shared by a dispatch's points).
  // Every point sees the same photon ids whatever its chunk, so the results do not depend on it.
  std::vector<MonteCarloProfile> out;
  const size_t per_chunk = std::max<size_t>(size_t(s.points_per_dispatch) / s.group, 1) * s.group;  // whole groups
  for (size_t first = 0; first < media.size(); first += per_chunk) {
    const std::vector<SweepMedium> chunk(media.begin() + first, media.begin() + std::min(media.size(), first + per_chunk));
    uint64_t done = 0;
    const std::vector<BatchSums> b = dispatch_all(ctx, scene, s, P, chunk, s.bins, false, true, s.batches, unused, done);
    for (const auto& sums : b) out.push_back(profile_from_sums(scene, s, sums, done, u0, du));
    if (s.stop && s.stop->load()) break;
  }
  out.resize(media.size() * (s.tangents ? 4 : 1));  // stopped: the points not reached are empty (photons 0)
  // Above albedo 1 a path gains at each collision: where it loses less at the walls (a thick
  // medium) its weight grows until the bounce limit, to infinity in float32. Refused rather than
  // returned (only then: below 1 the weights cannot grow).
  bool past_one = false;
  for (const auto& m : media) past_one = past_one || m.beta > m.sigma;
  if (past_one)
    for (const auto& p : out)
      for (const auto& r : p.radiance)
        for (double v : r)
          if (!std::isfinite(v))
            throw DivergedError("Monte Carlo: the higher orders diverged at albedo above 1 (a medium too thick for it; "
                                    "max_albedo > 1 is for dilute tanks)");
  const double seconds = since(t0);
  for (auto& p : out) p.seconds = seconds;
  return out;
}

MonteCarloProfile run_monte_carlo(vk::Context& ctx, const Scene& scene, const MonteCarloSettings& s) {
  return run_monte_carlo_sweep(ctx, scene, {channel_medium(scene, s.channel)}, s)[0];
}

MonteCarloImage run_monte_carlo_image(vk::Context& ctx, const Scene& scene, const MonteCarloSettings& s, bool single_too) {
  const auto t0 = std::chrono::steady_clock::now();
  check_settings(scene, s);
  if (!ctx.info().int64_atomics)
    throw Error(kExitNoDevice, "Vulkan device " + ctx.info().name +
                                   " has no 64-bit integer buffer atomics: per-pixel Monte Carlo images need them");
  const int w = scene.camera.pixels[0], h = scene.camera.pixels[1];
  const uint64_t npix = uint64_t(w) * uint64_t(h);
  const int slots = single_too ? 2 : 1;
  const uint64_t per_batch = npix * slots * sizeof(int64_t);
  const uint64_t limit = ctx.info().max_storage_buffer_range;
  const int batches = int(std::min<uint64_t>(uint64_t(s.batches), limit / per_batch));
  if (batches < 4)
    throw Error(kExitUsage, scene.origin + ": camera " + std::to_string(w) + " x " + std::to_string(h) +
                                " is too large for per-pixel Monte Carlo tallies (4 batches need " +
                                std::to_string(4 * per_batch >> 20) + " MiB; the device's buffer limit is " +
                                std::to_string(limit >> 20) + " MiB)");
  std::vector<double> P = scene_params(scene);
  P[P_MC_ORIGIN_X] = scene.camera.origin_mm[0];
  P[P_MC_ORIGIN_Y] = scene.camera.origin_mm[1];
  P[P_MC_PIXELS_X] = w;
  P[P_MC_PIXELS_Y] = h;
  // Fixed point: the largest possible contribution (the phase's peak x the largest weight)
  // maps to 2^36, leaving 2^27 such contributions per pixel and batch before overflow.
  const double g = std::abs(scene.require_medium().g[s.channel]);
  const double peak = (1 + g) / (4 * std::numbers::pi * (1 - g) * (1 - g)) *
                      (scene.source.kind == Source::Kind::Sphere ? emission_max_weight(scene.source.emission) : 1.0);
  const double scale = std::ldexp(1.0, 36) / peak;
  P[P_MC_FIXED_SCALE] = scale;
  vk::Buffer pixels(ctx, per_batch * batches);
  std::memset(pixels.data(), 0, pixels.size());
  uint64_t done = 0;
  const BatchSums b = dispatch_all(ctx, scene, s, P, {channel_medium(scene, s.channel)}, 1, true, single_too, batches, pixels, done)[0];
  MonteCarloImage out;
  out.width = w, out.height = h, out.batches = batches, out.photons = done;
  if (done == 0) return out;
  fill_energy(out, scene, s, b, 2, 0);
  const double p = scene.camera.mm_per_pixel;
  const auto tallies = pixels.as<int64_t>();
  for (int64_t v : tallies)
    if (v < 0 || v > (int64_t(1) << 62))
      throw Error(kExitInternal, "Monte Carlo: a per-pixel tally overflowed its 64-bit fixed point");
  for (int o = 2 - slots; o < 2; ++o) {
    const int slot = single_too ? o : 0;
    out.radiance[o].assign(npix, 0.0);
    out.std_error[o].assign(npix, 0.0);
    for (uint64_t i = 0; i < npix; ++i)
      b.mean_se([&](int k) {
        return out.emitted * double(tallies[(uint64_t(k) * slots + slot) * npix + i]) / (scale * b.photons[k] * p * p);
      }, out.radiance[o][i], out.std_error[o][i]);
  }
  out.seconds = since(t0);
  return out;
}

}  // namespace dilute
