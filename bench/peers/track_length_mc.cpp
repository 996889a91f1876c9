#include "track_length_mc.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <numbers>
#include <random>
#include <stdexcept>
#include <thread>
#include <vector>

namespace dilute::peers {

namespace {

using Vec = std::array<double, 3>;
constexpr double kPi = std::numbers::pi;

double hg(double g, double cos_a) {
  const double den = 1 + g * g - 2 * g * cos_a;
  return (1 - g * g) / (4 * kPi * den * std::sqrt(den));
}

// Integral of e^{-sigma (z0 + s dz)} over s in [u, v].
double exp_integral(double sigma, double z0, double dz, double u, double v) {
  if (v <= u) return 0;
  const double k = sigma * dz;
  const double head = std::exp(-sigma * (z0 + dz * u));
  if (std::abs(k * (v - u)) < 1e-12) return head * (v - u);
  return head * -std::expm1(-k * (v - u)) / k;
}

// Roots of a s^2 + 2 b s + c = r^2 (a > 0); false when the line stays outside the circle.
bool circle(double a, double b, double c, double r, double& lo, double& hi) {
  const double disc = b * b - a * (c - r * r);
  if (disc <= 0) return false;
  const double q = std::sqrt(disc);
  lo = (-b - q) / a, hi = (-b + q) / a;
  return true;
}

// Integral over [0, t] of e^{-sigma z(s)} where rho0 <= rho(s) <= rho1 (rho about (cx, cy)).
double annulus_track(const Vec& x, const Vec& d, double t, double sigma, double cx, double cy, double r0, double r1) {
  const double px = x[0] - cx, py = x[1] - cy;
  const double a = d[0] * d[0] + d[1] * d[1], b = px * d[0] + py * d[1], c = px * px + py * py;
  if (a < 1e-300) {  // parallel to z: rho constant along the flight
    const double rho = std::sqrt(c);
    return rho >= r0 && rho <= r1 ? exp_integral(sigma, x[2], d[2], 0, t) : 0;
  }
  double o_lo, o_hi;
  if (!circle(a, b, c, r1, o_lo, o_hi)) return 0;
  o_lo = std::max(o_lo, 0.0), o_hi = std::min(o_hi, t);
  if (o_hi <= o_lo) return 0;
  double i_lo, i_hi;
  if (!circle(a, b, c, r0, i_lo, i_hi)) return exp_integral(sigma, x[2], d[2], o_lo, o_hi);
  // [o_lo, o_hi] minus (i_lo, i_hi)
  return exp_integral(sigma, x[2], d[2], o_lo, std::min(o_hi, i_lo)) + exp_integral(sigma, x[2], d[2], std::max(o_lo, i_hi), o_hi);
}

double exit_distance(const Vec& x, const Vec& d, const std::array<double, 3>& size) {
  double t = HUGE_VAL;
  for (int k = 0; k < 3; ++k) {
    if (d[k] > 0) t = std::min(t, (size[k] - x[k]) / d[k]);
    else if (d[k] < 0) t = std::min(t, -x[k] / d[k]);
  }
  return std::max(t, 0.0);
}

// HG: cos theta by the inverse CDF in float64, then rotate d.
Vec scatter(const Vec& d, double g, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u01(0, 1);
  double ct;
  const double u = u01(rng);
  if (std::abs(g) < 1e-6) ct = 1 - 2 * u;
  else {
    const double f = (1 - g * g) / (1 + g - 2 * g * u);
    ct = std::clamp((1 + g * g - f * f) / (2 * g), -1.0, 1.0);
  }
  const double st = std::sqrt(std::max(0.0, 1 - ct * ct)), phi = 2 * kPi * u01(rng);
  // Orthonormal frame about d (Frisvad's construction, as in many path tracers).
  Vec e1, e2;
  if (d[2] < -0.9999999) {
    e1 = {0, -1, 0}, e2 = {-1, 0, 0};
  } else {
    const double a = 1 / (1 + d[2]), b = -d[0] * d[1] * a;
    e1 = {1 - d[0] * d[0] * a, b, -d[0]};
    e2 = {b, 1 - d[1] * d[1] * a, -d[1]};
  }
  Vec n;
  for (int k = 0; k < 3; ++k) n[k] = ct * d[k] + st * (std::cos(phi) * e1[k] + std::sin(phi) * e2[k]);
  const double len = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
  for (double& v : n) v /= len;
  return n;
}

struct Batch {
  double single = 0, multiple = 0;
};

Batch run_batch(const Scene& s, double sigma, double beta, double g, double r0, double r1, uint64_t photons, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u01(0, 1);
  const auto& src = s.source.position_mm;
  const auto& size = s.tank.size_mm;
  const double albedo = sigma > 0 ? beta / sigma : 0;
  Batch out;
  for (uint64_t p = 0; p < photons; ++p) {
    Vec x = src;
    const double cz = 2 * u01(rng) - 1, phi = 2 * kPi * u01(rng), sz = std::sqrt(std::max(0.0, 1 - cz * cz));
    Vec d = {sz * std::cos(phi), sz * std::sin(phi), cz};
    double w = 1;
    for (int order = 0; order < 100000; ++order) {
      const double wall = exit_distance(x, d, size);
      const double flight = sigma > 0 ? -std::log(1 - u01(rng)) / sigma : HUGE_VAL;
      const double t = std::min(flight, wall);
      // Light scattered towards the camera anywhere along this flight: the (order+1)-th scattering.
      const double score = w * beta * hg(g, -d[2]) * annulus_track(x, d, t, sigma, src[0], src[1], r0, r1);
      (order == 0 ? out.single : out.multiple) += score;
      if (flight >= wall) break;
      for (int k = 0; k < 3; ++k) x[k] += t * d[k];
      w *= albedo;
      if (w < 1e-4) {  // roulette
        if (u01(rng) > 0.1) break;
        w *= 10;
      }
      d = scatter(d, g, rng);
    }
  }
  return out;
}

}  // namespace

TrackLengthResult track_length_mc(const Scene& scene, double sigma, double beta, double g, double r0, double r1, uint64_t photons,
                                  uint64_t seed, int threads) {
  const auto t0 = std::chrono::steady_clock::now();
  constexpr int kBatches = 16;
  if (scene.source.kind != Source::Kind::Point || photons < kBatches || !(r1 > r0 && r0 >= 0))
    throw std::invalid_argument("track_length_mc: a point source, at least 16 photons, 0 <= rho0 < rho1");
  std::vector<Batch> batches(kBatches);
  const uint64_t per = photons / kBatches;
  std::vector<std::thread> pool;
  for (int t = 0; t < std::max(1, threads); ++t)
    pool.emplace_back([&, t] {
      for (int b = t; b < kBatches; b += std::max(1, threads))
        batches[b] = run_batch(scene, sigma, beta, g, r0, r1, per, seed * 1000003 + uint64_t(b));
    });
  for (auto& th : pool) th.join();
  const double power = 4 * kPi * scene.source.intensity[0];
  TrackLengthResult r;
  r.photons = per * kBatches;
  std::vector<double> S(kBatches), M(kBatches);
  for (int b = 0; b < kBatches; ++b) S[b] = power * batches[b].single / double(per), M[b] = power * batches[b].multiple / double(per);
  auto mean_se = [&](const std::vector<double>& v, double& mean, double& se) {
    double s1 = 0, s2 = 0;
    for (double x : v) s1 += x, s2 += x * x;
    mean = s1 / kBatches;
    se = std::sqrt(std::max(s2 / kBatches - mean * mean, 0.0) / (kBatches - 1));
  };
  mean_se(S, r.single, r.single_se);
  mean_se(M, r.multiple, r.multiple_se);
  const double T = r.single + r.multiple;
  r.fraction = T > 0 ? r.multiple / T : 0;
  double v = 0;
  for (int b = 0; b < kBatches; ++b) {
    const double dv = M[b] - r.fraction * (S[b] + M[b]);
    v += dv * dv / (kBatches - 1);
  }
  r.fraction_se = T > 0 ? std::sqrt(v / kBatches) / T : HUGE_VAL;
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

}  // namespace dilute::peers
