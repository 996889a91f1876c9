// The full-transport fit's model (fit/full_transport.cpp drives it): per pixel the analytic
// single scattering (the GPU forward model) plus the higher orders from the radial Monte Carlo,
// linearised at an iterate along the Monte Carlo's own paths (its tangents), and the start grid
// over (sigma, albedo, g) that the fit begins from. Internal to the fit; its own header so that
// the model's pieces are tested on their own (tests/full_model_test.cpp).
#pragma once
#include <Eigen/Dense>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <memory>
#include <utility>
#include <vector>

#include "cost_comparison.h"
#include "errors.h"
#include "estimator.h"
#include "forward_model.h"
#include "full_transport.h"
#include "monte_carlo.h"

namespace dilute::fit::full {

inline constexpr const char* kChannelName[3] = {"R", "G", "B"};
inline constexpr int kBins = 64;  // the radial Monte Carlo's most bins
// Beyond sigma ~ 0.2 mm^-1 a photon in a 300 mm tank bounces (sigma L)^2 ~ 10^3 times: the
// Monte Carlo inside every iteration would take minutes; such media are not dilute.
inline constexpr double kSigmaLo = 1e-5, kSigmaHi = 0.2, kAtanhMax = 2.646652412362246;  // atanh 0.99: |g| <= 0.99
inline constexpr double kShareRho = 5;  // mm: the validity map's measure of the higher orders' share

// Optimiser coordinates: log sigma, log beta, atanh g.
struct Params {
  double ls = 0, lb = 0, t = 0;
  double sigma() const { return std::exp(ls); }
  double beta() const { return std::exp(lb); }
  double g() const { return std::tanh(t); }
};

// lam: log of the largest albedo beta / sigma the estimator may reach (FullTransportOptions::max_albedo).
inline Params clamp(Params p, double lam = 0) {
  p.ls = std::clamp(p.ls, std::log(kSigmaLo), std::log(kSigmaHi));
  // beta <= sigma: the Monte Carlo cannot continue past albedo 1 (in a thick tank its orders
  // diverge), and a model whose single scattering grows with beta while its higher orders stay
  // at albedo 1 sent milk-like fits wandering to beta 1.6 sigma (the outer iteration limit).
  // Far below sigma the scattering is invisible anyway. lam > 0 (an experiment, dilute tanks
  // only): the estimator free across albedo 1, so that it is not censored where a truth sits on
  // it (docs/FULL_TRANSPORT.md, "Milk (lowfat)'s bias taken apart").
  p.lb = std::clamp(p.lb, p.ls + std::log(1e-6), p.ls + lam);
  p.t = std::clamp(p.t, -kAtanhMax, kAtanhMax);
  return p;
}

// At the bound beta = sigma (clamp sets log beta = log sigma exactly), and the bound's own
// coordinates (log sigma = log beta, atanh g) mapped onto the three: the LM step there works in
// them.
inline bool at_albedo_bound(const Params& p, double lam) { return p.lb >= p.ls + lam - 1e-12; }
inline Eigen::Matrix<double, 3, 2> albedo_bound_map() {
  Eigen::Matrix<double, 3, 2> T;
  T << 1, 0, 1, 0, 0, 1;
  return T;
}

// A medium sampled in itself, or (ref) in a reference medium with likelihood-ratio weights.
inline SweepMedium sweep_medium(double sigma, double beta, double g) { return {sigma, std::min(beta, sigma), g, sigma, g}; }
inline SweepMedium sweep_medium(double sigma, double beta, double g, const Params& ref, double max_albedo) {
  return {sigma, std::min(beta, max_albedo * sigma), g, ref.sigma(), ref.g()};
}

// The used pixels, their radial bins (log-spaced, the Monte Carlo's tent bins) and the log-log
// interpolation between bin centres that spreads a radial profile over them.
struct PixelGeometry {
  std::vector<uint32_t> index;
  std::vector<int> bin, k0;
  std::vector<float> t;
  std::vector<uint8_t> far;  // rho >= kShareRho
  double rho_min = 0, rho_max = 0;
  std::vector<int> count;     // pixels per bin
  std::vector<double> rho;    // mean rho of each bin's pixels
};

// The pixels the model covers: in the mask, within the largest disc on the tank's face around
// the source, not on the source itself. f(pixel index, rho mm); returns how many.
template <class F>
size_t for_each_used_pixel(const Scene& scene, const std::vector<uint8_t>& mask, F f) {
  const auto& cam = scene.camera;
  const auto& sp = scene.source.position_mm;
  const double room = scene.face_disc_radius_mm(), p = cam.mm_per_pixel;
  size_t n = 0;
  for (int j = 0; j < cam.pixels[1]; ++j)
    for (int i = 0; i < cam.pixels[0]; ++i) {
      const size_t k = size_t(j) * cam.pixels[0] + i;
      if (!mask[k]) continue;
      const double r = std::hypot(cam.origin_mm[0] + (i + 0.5) * p - sp[0], cam.origin_mm[1] + (j + 0.5) * p - sp[1]);
      if (r > room || r < 0.25 * p) continue;
      f(k, r);
      ++n;
    }
  if (n < 16) {
    char buf[300];
    std::snprintf(buf, sizeof buf, "the full-transport fit uses pixels within the largest disc on the tank's face around the source "
                  "(radius %.4g mm); the mask leaves %zu there, at least 16 are needed", room, n);
    throw InputError(buf);
  }
  return n;
}

// The radial grid's extent over the used pixels: from just inside the innermost to the disc's edge.
std::array<double, 2> radial_extent(const Scene& scene, double innermost_mm);
PixelGeometry pixel_geometry(const Scene& scene, const std::vector<uint8_t>& mask);

struct ChannelEval {
  // cost: what the inner problem minimises (both halves); mean_cost: with the mean of the
  // halves (the rms); cross_cost: sum w r_even r_odd, free of the model's Monte Carlo noise.
  double cost = HUGE_VAL, mean_cost = HUGE_VAL, cross_cost = 0, ee = 0, share = 0, share_se = 0;
  // mc: the covariance of sum_b g_b dm_b over the Monte Carlo's batches (dm_b: a batch's
  // deviation in bin b); H^-1 mc H^-1 is how its noise, correlated across bins, moves the
  // estimate.
  Eigen::Matrix3d H = Eigen::Matrix3d::Zero(), mc = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  std::vector<Eigen::Vector3d> mc_shifts;  // each batch's sum_b g_b dm_b (mc is their covariance)
  // The part of mc from an independent step's slope (Linear::slope_batches; else zero): the
  // covariance over the slope's batches of the right side's shift, w (r dM' - J dM' dp) summed
  // (dM' a batch's deviation of the slope, dp the step from x0). A wrong slope moves the estimate
  // by its step times the slope's error, so a start's own error leaks through it ("outside 4":
  // one step left ~20 % of its fixed point's error, docs/FULL_TRANSPORT.md).
  Eigen::Matrix3d mc_slope = Eigen::Matrix3d::Zero();
  // How the model's noise enters mean_cost (FullModel::inner_eval's cost_noise): each batch's
  // first-order shift of it, -2 sum w r dM, and its noise bias (fit/cost_comparison.h).
  CostNoise cost_noise;
  // The energy balance of the Monte Carlo the linear model was drawn from (its capped share: the
  // higher orders the model lacks), kept with the evaluation so that the warning at the estimate
  // reads the estimate's own run, not whichever point the model ran last (a comparison's). After
  // an independent last step that run is at the step's start (within the step bound of its end).
  MonteCarloEnergy energy;
};

// 100 sqrt(sum w r^2 / sum w E^2) of an evaluation.
inline double rms_percent(const ChannelEval& e) { return e.ee > 0 ? 100 * std::sqrt(std::max(e.mean_cost, 0.0) / e.ee) : 0; }
// The same from the halves' cross products: free of the model's own Monte Carlo noise in
// expectation (photon noise and misfit only; negative where the misfit is below that noise's
// scatter, then 0). The plain rms adds the model's noise variance, which is smaller where sigma
// and the higher orders are: at 2^16 photons it made a wrong basin (sigma 1/3, g -0.53 against
// +0.6) look better (rms 2.77 % against 3.68 %; 2.31 % against 2.04 % without the noise). Itself
// too noisy to decide by (0-2.6 % between neighbouring outer iterations there), it says where the
// plain rms may be wrong (kSettlePhotons, full_outer_solve.h). docs/FULL_TRANSPORT.md, "The model's noise deciding
// between two basins".
inline double cross_rms_percent(const ChannelEval& e) { return e.ee > 0 ? 100 * std::sqrt(std::max(e.cross_cost, 0.0) / e.ee) : 0; }

// The higher orders linearised at x0 for one channel (FullModel::linearize), from two
// independent halves of the Monte Carlo's batches (even, odd): half h's value goes with the
// other half's slope (see inner_eval).
struct Linear {
  bool valid = false;
  Params x0;
  std::vector<double> m0, se;
  std::vector<std::vector<double>> batches;
  MonteCarloEnergy energy;
  std::array<std::vector<float>, 2> M0;
  std::array<std::array<std::vector<float>, 3>, 2> dM;
  // An independent step's slope (linearize_independent; cleared by set_value): its Monte Carlo's
  // profiles [value, d/d log sigma, log beta, atanh g][bin] and the three slopes' batches
  // [.][batch][bin] (scaled), for how the slope's own noise moves the estimate
  // (ChannelEval::mc_slope).
  std::array<std::vector<double>, 4> slope;
  std::array<std::vector<std::vector<double>>, 3> slope_batches;
};

class FullModel {
 public:
  Linear& linear(int c) { return lin_[c]; }
  // `scene` must outlive the model (a photograph binned for the fit: its binned camera).
  FullModel(vk::Context& ctx, const Scene& scene, Precision precision, const RgbImage& image, const std::vector<uint8_t>& mask,
            Weighting weighting, const FullTransportOptions& ft);

  size_t pixels() const { return geo_.index.size(); }
  // The largest albedo the Monte Carlo may be asked for (ft.max_albedo, raised where the fit
  // frees a channel past albedo 1).
  void set_max_albedo(double a) { max_albedo_ = a; }
  uint64_t photons_used() const { return photons_used_; }
  int evaluations() const { return evaluations_; }

  MonteCarloSettings mc_settings(uint64_t photons) const;

  // tangents: four profiles per medium (MonteCarloSettings::tangents).
  std::vector<MonteCarloProfile> simulate(const std::vector<SweepMedium>& media, uint64_t photons, bool tangents = false);
  std::vector<MonteCarloProfile> simulate(const std::vector<SweepMedium>& media, uint64_t photons, bool tangents, uint32_t seed);

  // Single scattering per unit beta at (sigma_c, g_c), every pixel.
  void render_unit(const std::array<double, 3>& sigma, const std::array<double, 3>& g, RgbImage& out);

  // The outer step: the Monte Carlo at x0 per active channel, with its derivatives in log sigma,
  // log beta and atanh g along the same paths (MonteCarloSettings::tangents), sampled in the
  // channel's reference medium `ref`: the model is one smooth (analytic) function of the medium
  // near it, its fixed point a stationary point of a smooth cost. Kept as a per-pixel linear
  // model M(p) = M0 + dM (p - p0) that inner_eval uses. (Tangents, not differences: the limit
  // of central differences of media sharing the reference - the same variance, no step error -
  // at a third of the seven media's cost; bench/monte_carlo_bench.)
  void linearize(const std::array<Params, 3>& x0, const std::array<Params, 3>& ref, const std::array<bool, 3>& active,
                 uint64_t photons);

  // Half h of the linear model over the used pixels: its value interpolated from the radial
  // profile `value`, its slopes from tangent[1..3] through the interpolation's derivatives in its
  // two bins, taken at tangent[0] (the profile the tangents were drawn with).
  void spread_over_pixels(Linear& L, int h, const std::vector<double>& value, const std::array<std::vector<double>, 4>& tangent) const;
  // Half h's value alone (its slopes left to the caller).
  void spread_value_over_pixels(Linear& L, int h, const std::vector<double>& value) const;

  // The linear model's point, value, its errors and batches (scaled to the channel's intensity).
  static void set_value(Linear& L, const Params& x0, const MonteCarloProfile& p, double scale);

  // The linear model for the last steps (FullTransportOptions::independent_steps): at x0, each
  // medium sampled in itself, its value from one Monte Carlo (seed value_seed) and its slopes
  // from another (slope_seed), both independent of the fit's. Both halves of the value go with
  // the one slope, so no value meets a slope drawn with it, in the step or in its normal matrix.
  void linearize_independent(const std::array<Params, 3>& x0, const std::array<bool, 3>& active, uint64_t photons,
                             uint32_t value_seed, uint32_t slope_seed);

  // The inner problem's cost and Gauss-Newton system at x: exact single scattering (renders),
  // the higher orders from the last linearize(). Smooth and deterministic, so Levenberg-Marquardt
  // descends it without the Monte Carlo's roughness stalling it; with `mc_noise` also how the
  // Monte Carlo's batches move the estimate.
  // Without `jacobian` the cost alone (one render, not five): a Levenberg-Marquardt trial needs
  // its slopes only once accepted, and the render at x is kept for that second call.
  // With `cost_noise` also how the Monte Carlo's batches move mean_cost (ChannelEval::cost_noise).
  std::array<ChannelEval, 3> inner_eval(const std::array<Params, 3>& x, const std::array<bool, 3>& active, bool mc_noise = false,
                                        bool jacobian = true, bool cost_noise = false);

  // The real cost's value at x alone, each medium sampled in itself (the model's linear part
  // left at zero): for comparing two points, which needs no slopes. The value's draws are those
  // of linearize(x, x, ...) - the tangents add tallies, not draws: the same profile and batches
  // bit for bit (checked) - and its Monte Carlo ~0.8x the time (milk-like and g -0.95 media).
  void linearize_value(const std::array<Params, 3>& x0, const std::array<bool, 3>& active, uint64_t photons);

  // The start: the data's radial profile against a coarse (sigma, albedo, g) grid of the full
  // model (a low-photon Monte Carlo of every node in one batched dispatch, single scattering at
  // the bins' mean radii), the albedo scanned finely between its nodes. Per channel the best
  // node of each sign of g (the centred source leaves the sign weakly identified) and the
  // predicted share of higher orders there.
  struct Start {
    std::array<std::array<Params, 2>, 3> x;
    std::array<std::array<double, 2>, 3> cost;
    std::array<double, 3> share{};
    FitResult::StartGrid grid;  // what the grid did (grid_start only)
  };
  // A grid's (sigma, g) node at its best albedo: where, its cost and predicted share there.
  struct GridNode {
    Params x;
    double cost = HUGE_VAL, share = 0;
  };
  using Grid = std::array<std::vector<GridNode>, 3>;  // per channel

  // The lowest-cost node whose g `admit` lets in (the first of equals; none: nullptr).
  static const GridNode* best_node(const std::vector<GridNode>& nodes, const std::function<bool(double)>& admit);

  // Per channel the best node of each sign of g, the better sign first (cost HUGE_VAL: no node
  // of that sign).
  static Start best_of_each_sign(const Grid& grid);

  // grid_search with each channel's own photons (one simulation per photon count: a medium's
  // draws do not depend on which media share it).
  Grid grid_search_each(const std::array<std::vector<double>, 3>& sigmas, const std::array<std::vector<double>, 3>& gs,
                        const std::array<uint64_t, 3>& photons);

  // Per channel the grid sigmas[c] x gs[c] x kAlbedoNodes (channels with the same grid share
  // one simulation).
  Grid grid_search(const std::array<std::vector<double>, 3>& sigmas, const std::array<std::vector<double>, 3>& gs,
                    uint64_t photons);
  // The same over each channel's list of (sigma, g) nodes.
  Grid grid_search(const std::array<std::vector<std::pair<double, double>>, 3>& sgs, uint64_t photons);

  // A coarse grid over dilute media (sigma 1e-4 .. 0.1 mm^-1, g -0.8 .. 0.95), then per channel
  // a finer one around its best node (sigma within 1.8x, g within 0.15): the full model's cost
  // has separate basins 10 % apart in sigma (seen on sea water), which the coarse grid alone
  // cannot tell apart. The second start is a finer grid of its own around the coarse grid's best
  // node of the other sign of g, within that sign: the full model has a basin per sign far apart
  // in sigma and albedo too ("outside 2" photograph 13: the truth's sigma 0.002, albedo 1, g -0.3;
  // the other at sigma 0.004, albedo 0.68, g +0.17, rms 3 % above the truth's), and the first
  // fine grid's nodes of the other sign lie in its own basin (g -0.05 there slid to +0.16).
  Start grid_start();

 private:
  // Per batch: the shift sum_b g_b dm_b of the normal equations' right side (dm_b: the batch's
  // deviation in bin b), and the covariance of their mean over the batches; H^-1 . H^-1 later.
  static Eigen::Matrix3d batch_covariance(const std::vector<Eigen::Vector3d>& gb, const std::vector<std::vector<double>>& batches,
                                          const std::vector<double>& m, std::vector<Eigen::Vector3d>& shift);
  // The same for an independent step's slope batches (L.slope_batches): cs[b] how bin b's three
  // slopes shift the right side.
  static Eigen::Matrix3d slope_batch_covariance(const std::vector<Eigen::Matrix3d>& cs, const Linear& L);

  vk::Context& ctx_;
  const Scene& scene_;
  const FullTransportOptions& ft_;
  double max_albedo_ = ft_.max_albedo;
  PixelGeometry geo_;
  std::unique_ptr<ForwardModel> single_;
  double h_single_ = 1e-4;
  int ref_ = 0;
  std::array<double, 3> scale_{};
  std::array<std::vector<float>, 3> data_;
  std::array<std::vector<double>, 3> profile_, bin_weight_;
  RgbImage r0_, rs_[2], rt_[2];
  bool r0_valid_ = false;  // r0_ holds the unit render at r0_sigma_, r0_g_
  std::array<double, 3> r0_sigma_{}, r0_g_{};
  std::array<Linear, 3> lin_;
  uint64_t photons_used_ = 0;
  int evaluations_ = 0;
};

}  // namespace dilute::fit::full
