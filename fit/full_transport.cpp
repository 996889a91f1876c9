#include "full_transport.h"

#include <Eigen/Dense>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <tuple>
#include <vector>

#include "batch_share.h"
#include "cost_comparison.h"
#include "errors.h"
#include "monte_carlo.h"
#include "pixel_binning.h"
#include "radial_interpolation.h"

namespace dilute::fit {

namespace {

const char* kChannelName[3] = {"R", "G", "B"};
constexpr int kBins = 64;  // the radial Monte Carlo's most bins
// Beyond sigma ~ 0.2 mm^-1 a photon in a 300 mm tank bounces (sigma L)^2 ~ 10^3 times: the
// Monte Carlo inside every iteration would take minutes; such media are not dilute.
constexpr double kSigmaLo = 1e-5, kSigmaHi = 0.2, kAtanhMax = 2.646652412362246;  // atanh 0.99: |g| <= 0.99
// The reference follows the iterate when it leaves it by more than this in log sigma or atanh
// g: the likelihood ratios' variance grows with the distance (per flight ~ the distance
// squared, compounded over the tens of flights of a high-albedo medium).
constexpr double kRefMove = 0.03;
// At most kMaxReferences moves per start: the cap is against a random walk of the reference at
// the fixed point (below), not against the approach to it, so a move while the iterate travels
// (its last outer step, plain or Anderson's, at the step's bound) does not count. Wine R at
// 2^21, started 14x low in sigma, had spent its five moves on the way up and stopped at the
// outer limit at sigma -4.8 %, its reference frozen at a quarter of the truth's sigma. Counting
// an Anderson jump as travel can follow it to a bad point (the float32 hard case at 2^16, fit
// seed 18: a reference at rms 89 %, a fixed point at sigma +58 %, warned only as a false fixed
// point); the plain step alone as travel failed seed 8 as badly (docs/FULL_TRANSPORT.md,
// "A far start").
constexpr int kMaxReferences = 5;
constexpr double kStepLs = 0.3, kStepLb = 0.5, kStepT = 0.3;  // the outer step's bound
// In a --target-error refit (below, `follow`) the reference keeps following the iterate: once
// more where the iteration settles farther than kRefMove from a spent reference, or where it has
// left it by kRunaway, at most kMaxRecentres times.
constexpr int kMaxRecentres = 3;
constexpr double kRunaway = 3 * kRefMove;
// |g| and higher-order share beyond which the fit is not measured accurate: tested within its
// errors at |g| >= 0.95 only where the higher orders carry at most 8 % (beer, apple juice, wine,
// "outside 1" in the 15-media report); at albedo 0.9, g 0.98 / -0.95 on the 32^2 hard cases up
// to 8 sd off, converged and otherwise unwarned (docs/FULL_TRANSPORT.md, "Hard cases").
constexpr double kTestedG = 0.95, kTestedShareAtG = 0.1;
// The estimate's rms over the best full-photon outer iterate's beyond which the fit warns.
constexpr double kLeftBetter = 1.5;
// How far past albedo 1 the independent steps' estimate may go (FullTransportOptions::free_albedo):
// several of its errors at 2^21 photons on the milks, where it was measured (docs/FULL_TRANSPORT.md).
constexpr double kFreeAlbedo = 1.1;
constexpr double kShareRho = 5;  // mm: the validity map's measure of the higher orders' share
// The second start stops at a full-photon outer iteration where its rms there, and its inner
// solve's at the step's end, are above this times the first start's converged rms: its
// basin plainly fits worse (the other sign of g
// of a forward-scattering medium, e.g. Head & Shoulders G at g -0.93: 2.75 % against 0.93 %,
// 2.46 % once converged), so its remaining outer iterations (~70 % of its solve) buy nothing.
// The two basins of "outside 2" (docs/FULL_TRANSPORT.md, "A second basin") are 3 % apart, and an
// iterate there is within 10 % of its converged rms by that iteration.
constexpr double kAbandonRms = 1.5;
// A third solve where the two starts' winner ends fitting worse than this times the better of
// the two starts' best full-photon points (both rms, %).
constexpr double kSolveAgain = 1.2;
// Two ends this far apart (log sigma or atanh g) may lie in different basins; where the rms and the
// rms without the model's noise (cross_rms_percent) order them differently, both are evaluated
// again at kSettlePhotons x the photons (its noise variance 1/16) and that decides.
constexpr double kApartBasins = 0.1;
constexpr uint64_t kSettlePhotons = 16;
// The comparison at kSettlePhotons x is asked first at kSettleFirst x the photons (a quarter of
// its Monte Carlo), and decided there where its outcome is plain: the difference of the two
// costs, its noise bias's shrinkage to kSettlePhotons taken off (ChannelEval::cost_noise), more
// than kSettleZ standard errors of that prediction (both Monte Carlos' batches paired: common
// random numbers), and the rms without the model's noise ordering the two the same way.
// Measured against running both: 10 of 23 comparisons decided at 4x, all as 16x did; the
// prediction's misses 1.1 standard errors rms (docs/FULL_TRANSPORT.md, "The comparisons' Monte
// Carlo").
constexpr uint64_t kSettleFirst = 4;
constexpr double kSettleZ = 3;
// LmState::stopped of an estimate that is a best point no solve from it improved on.
constexpr const char* kPassedPoint = "a best point (the solves' ends fitted worse at 4x-16x the photons)";
// The second start's coarse node is at least this far in g from the first start: the basin at
// g -0.1 of a medium at g 0.3 (albedo 0.9) reached g +0.05 (docs/FULL_TRANSPORT.md, "A basin
// that straddles g = 0").
constexpr double kOtherSideG = 0.25;
// Where a channel's coarse-grid best of the other sign of g costs less than this times its best,
// the grid cannot tell the signs apart at its photons: it is run again at kGridAgainPhotons x
// them. A 2 x 2 binned 32^2 rendering (sigma 0.02, g 0.6; fit seed 2) had 1.15x at 2^14 photons,
// its g 0.0 node the other sign's best, and both starts ended at g -0.52, sigma -66 % even at
// 2^21; at 4x the grid put g 0.5 first (docs/FULL_TRANSPORT.md, "The start grid's signs too
// close to call"). On the 15-media report the ratio was 1.02 once (milk (regular)) and 2.1 or
// more elsewhere.
constexpr double kGridSignsClose = 1.5;
constexpr uint64_t kGridAgainPhotons = 4;
// Of a close channel's coarse grid, the (sigma, g) nodes run again: those within this factor of
// their sign's best cost at the first photons. The truth's nodes in the case above were 2.0x
// their sign's best (8.26e-6, 8.04e-6 against g 0.0's 4.08e-6) and first at 4x; 4x keeps 2-32
// of the 130 nodes on the hard-case tests' channels.
constexpr double kGridAgainKeep = 4;
// The inner solve stops where the cost falls (or its quadratic model says it would fall) by less
// than this, relative: a parameter change of ~5e-7 on a cost at rms 1 % (the outer step's
// tolerance is 2e-4).
constexpr double kInnerGain = 1e-9;
constexpr int kMaxOuter = 20;  // outer iterations (Monte Carlo linearisations) per start
constexpr int kAnderson = 3;   // the outer iteration's Anderson acceleration: secants kept
constexpr uint64_t kMaxPhotons = uint64_t(1) << 31;  // per medium and evaluation (the CLI's range)

// Optimiser coordinates: log sigma, log beta, atanh g.
struct Params {
  double ls = 0, lb = 0, t = 0;
  double sigma() const { return std::exp(ls); }
  double beta() const { return std::exp(lb); }
  double g() const { return std::tanh(t); }
};

// lam: log of the largest albedo beta / sigma the estimator may reach (FullTransportOptions::max_albedo).
Params clamp(Params p, double lam = 0) {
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
bool at_albedo_bound(const Params& p, double lam) { return p.lb >= p.ls + lam - 1e-12; }
Eigen::Matrix<double, 3, 2> albedo_bound_map() {
  Eigen::Matrix<double, 3, 2> T;
  T << 1, 0, 1, 0, 0, 1;
  return T;
}

// A medium sampled in itself, or (ref) in a reference medium with likelihood-ratio weights.
SweepMedium sweep_medium(double sigma, double beta, double g) { return {sigma, std::min(beta, sigma), g, sigma, g}; }
SweepMedium sweep_medium(double sigma, double beta, double g, const Params& ref, double max_albedo) {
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
std::array<double, 2> radial_extent(const Scene& scene, double innermost_mm) {
  return {0.999 * innermost_mm, scene.face_disc_radius_mm()};
}

PixelGeometry pixel_geometry(const Scene& scene, const std::vector<uint8_t>& mask) {
  PixelGeometry g;
  std::vector<double> rho;
  double lo = HUGE_VAL;
  for_each_used_pixel(scene, mask, [&](size_t k, double r) {
    g.index.push_back(uint32_t(k));
    rho.push_back(r);
    lo = std::min(lo, r);
  });
  const auto extent = radial_extent(scene, lo);
  g.rho_min = extent[0], g.rho_max = extent[1];
  const double u0 = std::log(g.rho_min), du = (std::log(g.rho_max) - u0) / kBins;
  g.count.assign(kBins, 0);
  g.rho.assign(kBins, 0.0);
  const LogRadialGrid grid{u0, du, kBins, std::log(g.rho_max)};
  for (double r : rho) {
    // Tent bins (MonteCarloSettings::tent): centre k at u0 + k du; a pixel's data bin is its
    // nearest centre, its model the log-log interpolation between the two around it.
    const double f = (std::log(r) - u0) / du;
    const int b = std::clamp(int(std::lround(f)), 0, kBins - 1);
    g.bin.push_back(b);
    ++g.count[b];
    g.rho[b] += r;
    // Beyond the last centre (the outermost bin's width, 7 % of the disc's area at 64^2)
    // extrapolated up to rho_max (t = 2): held there, the fit raised sigma to darken the wall.
    const RadialPosition at = locate(grid, r);
    g.k0.push_back(at.k0);
    g.t.push_back(float(at.t));
    g.far.push_back(r >= kShareRho);
  }
  for (int b = 0; b < kBins; ++b)
    if (g.count[b]) g.rho[b] /= g.count[b];
  return g;
}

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
  // How the model's noise enters mean_cost (FullModel::inner_eval's cost_noise): each batch's
  // first-order shift of it, -2 sum w r dM, and its noise bias (fit/cost_comparison.h).
  CostNoise cost_noise;
  // The energy balance of the Monte Carlo the linear model was drawn from (its capped share: the
  // higher orders the model lacks), kept with the evaluation so that the warning at the estimate
  // reads the estimate's own run, not whichever point the model ran last (a comparison's). After
  // an independent last step that run is at the step's start (within the step bound of its end).
  MonteCarloEnergy energy;
};

struct LmState {
  Params x, trial;
  Params ref;  // the Monte Carlo's reference medium (sampling) for this state's outer iterations
  bool has_ref = false;
  int references = 0;
  int recentres = 0;      // of them, at a fixed point far from the last (kMaxRecentres)
  bool recentre = false;  // the next outer iteration moves the reference to the iterate
  ChannelEval at;
  double lambda = 1e-2;
  bool done = false;
  int iterations = 0;
  std::string stopped;
  bool abandoned = false;  // a second start stopped early: its basin fits plainly worse (kAbandonRms)
  double predicted_gain = HUGE_VAL;          // the trial's relative decrease of the cost, by the quadratic model
  double x_rms = 0;                         // % : the real rms at x, the last inner solve's start
  double x_cross_rms = 0;                   // % : the same without the model's own Monte Carlo noise (cross_rms_percent)
  double best_rms = HUGE_VAL;               // % : the lowest x_rms of this solve's full-photon outers
  double best_cross_rms = HUGE_VAL;         // % : x_cross_rms there
  Params best_x;                            // where it was
  double lam = 0;                           // log of the largest albedo (FullTransportOptions::max_albedo)
};

// 100 sqrt(sum w r^2 / sum w E^2) of an evaluation.
double rms_percent(const ChannelEval& e) { return e.ee > 0 ? 100 * std::sqrt(std::max(e.mean_cost, 0.0) / e.ee) : 0; }
// The same from the halves' cross products: free of the model's own Monte Carlo noise in
// expectation (photon noise and misfit only; negative where the misfit is below that noise's
// scatter, then 0). The plain rms adds the model's noise variance, which is smaller where sigma
// and the higher orders are: at 2^16 photons it made a wrong basin (sigma 1/3, g -0.53 against
// +0.6) look better (rms 2.77 % against 3.68 %; 2.31 % against 2.04 % without the noise). Itself
// too noisy to decide by (0-2.6 % between neighbouring outer iterations there), it says where the
// plain rms may be wrong (kSettlePhotons). docs/FULL_TRANSPORT.md, "The model's noise deciding
// between two basins".
double cross_rms_percent(const ChannelEval& e) { return e.ee > 0 ? 100 * std::sqrt(std::max(e.cross_cost, 0.0) / e.ee) : 0; }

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
};

// The mean over the used batches of one parity (all used batches if that parity has none).
std::vector<double> half_mean(const std::vector<std::vector<double>>& batches, int parity, const std::vector<double>& all) {
  std::vector<double> m(all.size(), 0.0);
  int n = 0;
  for (size_t k = 0; k < batches.size(); ++k)
    if (int(k % 2) == parity && batches[k].size() == all.size()) {
      for (size_t b = 0; b < all.size(); ++b) m[b] += batches[k][b];
      ++n;
    }
  if (n == 0) return all;
  for (double& v : m) v /= n;
  return m;
}

class FullModel {
 public:
  Linear& linear(int c) { return lin_[c]; }
  // `scene` must outlive the model (a photograph binned for the fit: its binned camera).
  FullModel(vk::Context& ctx, const Scene& scene, Precision precision, const RgbImage& image, const std::vector<uint8_t>& mask,
            Weighting weighting, const FullTransportOptions& ft)
      : ctx_(ctx), scene_(scene), ft_(ft), geo_(pixel_geometry(scene_, mask)) {
    // The scattered light alone: the bulb's own disk is outside the mask.
    Scene s = scene_;
    s.effects.direct = false;
    s.effects.multiple = s.effects.automatic = false;
    if (!s.medium) s.medium = Medium{{0.01, 0.01, 0.01}, {0.01, 0.01, 0.01}, {0.5, 0.5, 0.5}};
    single_ = std::make_unique<ForwardModel>(ctx_, s, precision, default_quadrature(precision));
    h_single_ = precision == Precision::FP64 ? 1e-4 : 2e-3;
    ref_ = int(std::max_element(scene_.source.intensity.begin(), scene_.source.intensity.end()) - scene_.source.intensity.begin());
    for (int c = 0; c < 3; ++c) {
      if (!(scene_.source.intensity[c] > 0))
        throw InputError(std::string("the full-transport fit needs a positive source intensity in every channel (") + kChannelName[c] +
                         " has " + std::to_string(scene_.source.intensity[c]) + ")");
      scale_[c] = scene_.source.intensity[c] / scene_.source.intensity[ref_];
    }
    // Data and weights: the weight model is the data's own radial profile (bin means over
    // hundreds of pixels: no small-count bias, and nothing to reweight).
    double top = 0;
    for (int c = 0; c < 3; ++c) {
      data_[c].resize(geo_.index.size());
      profile_[c].assign(kBins, 0.0);
      for (size_t i = 0; i < geo_.index.size(); ++i) {
        data_[c][i] = image.channel[c][geo_.index[i]];
        profile_[c][geo_.bin[i]] += data_[c][i];
        top = std::max(top, double(data_[c][i]));
      }
      for (int b = 0; b < kBins; ++b)
        if (geo_.count[b]) profile_[c][b] /= geo_.count[b];
    }
    const double floor = 1e-6 * top;
    for (int c = 0; c < 3; ++c) {
      bin_weight_[c].assign(kBins, 0.0);
      for (int b = 0; b < kBins; ++b) {
        const double mu = std::max(profile_[c][b], floor);
        bin_weight_[c][b] = weighting == Weighting::Uniform ? 1.0 : weighting == Weighting::Poisson ? 1 / mu : 1 / (mu * mu);
      }
    }
  }

  size_t pixels() const { return geo_.index.size(); }
  // The largest albedo the Monte Carlo may be asked for (ft.max_albedo, raised where the fit
  // frees a channel past albedo 1).
  void set_max_albedo(double a) { max_albedo_ = a; }
  uint64_t photons_used() const { return photons_used_; }
  int evaluations() const { return evaluations_; }

  MonteCarloSettings mc_settings(uint64_t photons) const {
    MonteCarloSettings s;
    s.photons = photons;
    s.seed = ft_.seed;
    s.bins = kBins;
    s.rho_min_mm = geo_.rho_min;
    s.rho_max_mm = geo_.rho_max;
    s.channel = ref_;
    s.tent = true;
    s.forced = true;
    s.reference = true;
    s.camera_lobe_from_g = ft_.camera_lobe_from_g;
    s.max_albedo = max_albedo_;
    return s;
  }

  // tangents: four profiles per medium (MonteCarloSettings::tangents).
  std::vector<MonteCarloProfile> simulate(const std::vector<SweepMedium>& media, uint64_t photons, bool tangents = false) {
    return simulate(media, photons, tangents, ft_.seed);
  }
  std::vector<MonteCarloProfile> simulate(const std::vector<SweepMedium>& media, uint64_t photons, bool tangents, uint32_t seed) {
    photons_used_ += photons * media.size();
    MonteCarloSettings s = mc_settings(photons);
    s.seed = seed;
    s.tangents = tangents;
    return run_monte_carlo_sweep(ctx_, scene_, media, s);
  }

  // Single scattering per unit beta at (sigma_c, g_c), every pixel.
  void render_unit(const std::array<double, 3>& sigma, const std::array<double, 3>& g, RgbImage& out) {
    Medium m;
    for (int c = 0; c < 3; ++c) m.extinction[c] = m.scattering[c] = sigma[c], m.g[c] = g[c];
    single_->set_medium(m);
    single_->render(EvalPath::Auto, out);
    for (int c = 0; c < 3; ++c)
      for (float& v : out.channel[c]) v = float(v / sigma[c]);
  }

  // The outer step: the Monte Carlo at x0 per active channel, with its derivatives in log sigma,
  // log beta and atanh g along the same paths (MonteCarloSettings::tangents), sampled in the
  // channel's reference medium `ref`: the model is one smooth (analytic) function of the medium
  // near it, its fixed point a stationary point of a smooth cost. Kept as a per-pixel linear
  // model M(p) = M0 + dM (p - p0) that inner_eval uses. (Tangents, not differences: the limit
  // of central differences of media sharing the reference - the same variance, no step error -
  // at a third of the seven media's cost; bench/monte_carlo_bench.)
  void linearize(const std::array<Params, 3>& x0, const std::array<Params, 3>& ref, const std::array<bool, 3>& active,
                 uint64_t photons) {
    std::vector<SweepMedium> media;
    for (int c = 0; c < 3; ++c)
      if (active[c]) media.push_back(sweep_medium(x0[c].sigma(), x0[c].beta(), x0[c].g(), ref[c], max_albedo_));
    const auto mc = simulate(media, photons, true);
    size_t next = 0;
    for (int c = 0; c < 3; ++c) {
      if (!active[c]) continue;
      std::array<std::array<std::vector<double>, 4>, 2> m;  // [half][value, d/d log sigma, d/d log beta, d/d atanh g][bin]
      for (int k = 0; k < 4; ++k)
        for (int h = 0; h < 2; ++h) {
          m[h][k] = half_mean(mc[next + k].batch_multiple, h, mc[next + k].radiance[1]);
          for (double& v : m[h][k]) v *= scale_[c];
        }
      Linear& L = lin_[c];
      set_value(L, x0[c], mc[next], scale_[c]);
      next += 4;
      for (int h = 0; h < 2; ++h) spread_over_pixels(L, h, m[h][0], m[h]);
      L.valid = true;
    }
  }

  // Half h of the linear model over the used pixels: its value interpolated from the radial
  // profile `value`, its slopes from tangent[1..3] through the interpolation's derivatives in its
  // two bins, taken at tangent[0] (the profile the tangents were drawn with).
  void spread_over_pixels(Linear& L, int h, const std::vector<double>& value, const std::array<std::vector<double>, 4>& tangent) const {
    spread_value_over_pixels(L, h, value);
    const size_t n = geo_.index.size();
    for (auto& d : L.dM[h]) d.resize(n);
    for (size_t i = 0; i < n; ++i) {
      const int k0 = geo_.k0[i];
      double d0, d1;
      interpolate_log_log(tangent[0][k0], tangent[0][k0 + 1], geo_.t[i], &d0, &d1);
      for (int j = 0; j < 3; ++j) L.dM[h][j][i] = d0 * tangent[1 + j][k0] + d1 * tangent[1 + j][k0 + 1];
    }
  }
  // Half h's value alone (its slopes left to the caller).
  void spread_value_over_pixels(Linear& L, int h, const std::vector<double>& value) const {
    const size_t n = geo_.index.size();
    L.M0[h].resize(n);
    for (size_t i = 0; i < n; ++i) L.M0[h][i] = interpolate_log_log(value[geo_.k0[i]], value[geo_.k0[i] + 1], geo_.t[i]);
  }

  // The linear model's point, value, its errors and batches (scaled to the channel's intensity).
  static void set_value(Linear& L, const Params& x0, const MonteCarloProfile& p, double scale) {
    L.x0 = x0;
    L.m0 = p.radiance[1];
    L.se = p.std_error[1];
    L.batches = p.batch_multiple;
    L.energy = static_cast<const MonteCarloEnergy&>(p);
    for (double& v : L.m0) v *= scale;
    for (double& v : L.se) v *= scale;
    for (auto& bm : L.batches)
      for (double& v : bm) v *= scale;
  }

  // The linear model for the last steps (FullTransportOptions::independent_steps): at x0, each
  // medium sampled in itself, its value from one Monte Carlo (seed value_seed) and its slopes
  // from another (slope_seed), both independent of the fit's. Both halves of the value go with
  // the one slope, so no value meets a slope drawn with it, in the step or in its normal matrix.
  void linearize_independent(const std::array<Params, 3>& x0, const std::array<bool, 3>& active, uint64_t photons,
                             uint32_t value_seed, uint32_t slope_seed) {
    std::vector<SweepMedium> media;
    for (int c = 0; c < 3; ++c)
      if (active[c]) media.push_back(sweep_medium(x0[c].sigma(), x0[c].beta(), x0[c].g(), x0[c], max_albedo_));
    const auto value = simulate(media, photons, false, value_seed);
    const auto slope = simulate(media, photons, true, slope_seed);
    size_t next = 0;
    for (int c = 0; c < 3; ++c) {
      if (!active[c]) continue;
      std::array<std::vector<double>, 2> v;  // [half][bin]
      for (int h = 0; h < 2; ++h) {
        v[h] = half_mean(value[next].batch_multiple, h, value[next].radiance[1]);
        for (double& q : v[h]) q *= scale_[c];
      }
      // [value, d/d log sigma, log beta, atanh g][bin]: all the slope's batches (its value only
      // for the interpolation's weights, so that the slopes owe nothing to the value's draw)
      std::array<std::vector<double>, 4> d;
      for (int j = 0; j < 4; ++j) {
        d[j] = slope[4 * next + j].radiance[1];
        for (double& q : d[j]) q *= scale_[c];
      }
      Linear& L = lin_[c];
      set_value(L, x0[c], value[next], scale_[c]);
      ++next;
      for (int h = 0; h < 2; ++h) spread_over_pixels(L, h, v[h], d);
      L.valid = true;
    }
  }

  // The inner problem's cost and Gauss-Newton system at x: exact single scattering (renders),
  // the higher orders from the last linearize(). Smooth and deterministic, so Levenberg-Marquardt
  // descends it without the Monte Carlo's roughness stalling it; with `mc_noise` also how the
  // Monte Carlo's batches move the estimate.
  // Without `jacobian` the cost alone (one render, not five): a Levenberg-Marquardt trial needs
  // its slopes only once accepted, and the render at x is kept for that second call.
  // With `cost_noise` also how the Monte Carlo's batches move mean_cost (ChannelEval::cost_noise).
  std::array<ChannelEval, 3> inner_eval(const std::array<Params, 3>& x, const std::array<bool, 3>& active, bool mc_noise = false,
                                        bool jacobian = true, bool cost_noise = false) {
    ++evaluations_;
    std::array<double, 3> sig, gg;
    for (int c = 0; c < 3; ++c) sig[c] = x[c].sigma(), gg[c] = x[c].g();
    if (!(r0_valid_ && sig == r0_sigma_ && gg == r0_g_)) {
      render_unit(sig, gg, r0_);
      r0_valid_ = true, r0_sigma_ = sig, r0_g_ = gg;
    }
    for (int k = 0; k < 2 && jacobian; ++k) {
      const double h = k ? -h_single_ : h_single_;
      std::array<double, 3> s1 = sig, g1 = gg;
      for (int c = 0; c < 3; ++c) s1[c] = std::exp(x[c].ls + h), g1[c] = std::tanh(x[c].t + h);
      render_unit(s1, gg, rs_[k]);
      render_unit(sig, g1, rt_[k]);
    }
    std::array<ChannelEval, 3> out;
    for (int c = 0; c < 3; ++c) {
      if (!active[c] || !lin_[c].valid) continue;
      const Linear& L = lin_[c];
      const Eigen::Vector3d dp(x[c].ls - L.x0.ls, x[c].lb - L.x0.lb, x[c].t - L.x0.t);
      ChannelEval& e = out[c];
      e.cost = e.mean_cost = 0;
      const double beta = x[c].beta();
      const RgbImage& R0 = r0_;
      std::vector<Eigen::Vector3d> gb(mc_noise ? kBins : 0, Eigen::Vector3d::Zero());
      // cost_noise: d mean_cost / d m_b, and the quadratic form (diagonal, bin b with b + 1) of
      // sum w dM^2 in the bins' deviations.
      std::vector<double> gr(cost_noise ? kBins : 0, 0.0), qd(gr.size(), 0.0), qo(gr.size(), 0.0);
      double far_m = 0, far_all = 0;
      std::vector<double> far_pixels(kBins, 0.0);
      for (size_t i = 0; i < geo_.index.size(); ++i) {
        const uint32_t p = geo_.index[i];
        const double w = bin_weight_[c][geo_.bin[i]], E = data_[c][i];
        const Eigen::Vector3d Js = jacobian ? Eigen::Vector3d(beta * (rs_[0].channel[c][p] - rs_[1].channel[c][p]) / (2 * h_single_),
                                                              beta * R0.channel[c][p],
                                                              beta * (rt_[0].channel[c][p] - rt_[1].channel[c][p]) / (2 * h_single_))
                                            : Eigen::Vector3d::Zero();
        // Half h's value with the other half's slope: at the fixed point the normal equations
        // pair each half's noise with an independent Jacobian. With one Monte Carlo for both,
        // the slope's noise correlates with the value's (common random numbers), and
        // E[dM^T W eps] = (1/2) d Var(M) / d theta pulls the estimate towards media whose
        // Monte Carlo is less noisy: a bias that more pixels do not shrink.
        std::array<double, 2> r, Mh;
        Eigen::Vector3d Jbar = Eigen::Vector3d::Zero();
        for (int h = 0; h < 2; ++h) {
          const auto& d = L.dM[1 - h];
          Mh[h] = L.M0[h][i] + d[0][i] * dp(0) + d[1][i] * dp(1) + d[2][i] * dp(2);
          r[h] = E - (beta * R0.channel[c][p] + Mh[h]);
          const Eigen::Vector3d J = Js + Eigen::Vector3d(d[0][i], d[1][i], d[2][i]);
          e.cost += 0.5 * w * r[h] * r[h];
          e.H += 0.5 * w * J * J.transpose();
          e.b += 0.5 * w * r[h] * J;
          Jbar += 0.5 * J;
        }
        const double M = 0.5 * (Mh[0] + Mh[1]), pred = beta * R0.channel[c][p] + M, rm = E - pred;
        e.mean_cost += w * rm * rm;
        e.cross_cost += w * r[0] * r[1];  // the halves' noises independent: photon noise and misfit only
        e.ee += w * E * E;
        if (geo_.far[i]) far_m += M, far_all += pred, far_pixels[geo_.bin[i]] += M;
        if (mc_noise) {
          const int k0 = geo_.k0[i];
          double d0, d1;
          interpolate_log_log(L.m0[k0], L.m0[k0 + 1], geo_.t[i], &d0, &d1);
          gb[k0] += w * d0 * Jbar;
          gb[k0 + 1] += w * d1 * Jbar;
        }
        if (cost_noise) {
          const int k0 = geo_.k0[i];
          double d0, d1;
          interpolate_log_log(L.m0[k0], L.m0[k0 + 1], geo_.t[i], &d0, &d1);
          gr[k0] -= 2 * w * rm * d0, gr[k0 + 1] -= 2 * w * rm * d1;
          qd[k0] += w * d0 * d0, qd[k0 + 1] += w * d1 * d1, qo[k0] += 2 * w * d0 * d1;
        }
      }
      e.share = far_all > 0 ? far_m / far_all : 0;
      e.energy = L.energy;
      double v = 0;
      for (int b = 0; b < kBins; ++b)
        if (L.m0[b] > 0) v += std::pow(far_pixels[b] * L.se[b] / L.m0[b], 2);
      e.share_se = far_all > 0 ? std::sqrt(v) / far_all : 0;
      if (mc_noise) e.mc = batch_covariance(gb, L.batches, L.m0, e.mc_shifts);
      if (cost_noise) e.cost_noise = cost_noise_of_batches(gr, qd, qo, L.batches);
    }
    return out;
  }

  // The real cost's value at x alone, each medium sampled in itself (the model's linear part
  // left at zero): for comparing two points, which needs no slopes. The value's draws are those
  // of linearize(x, x, ...) - the tangents add tallies, not draws: the same profile and batches
  // bit for bit (checked) - and its Monte Carlo ~0.8x the time (milk-like and g -0.95 media).
  void linearize_value(const std::array<Params, 3>& x0, const std::array<bool, 3>& active, uint64_t photons) {
    std::vector<SweepMedium> media;
    for (int c = 0; c < 3; ++c)
      if (active[c]) media.push_back(sweep_medium(x0[c].sigma(), x0[c].beta(), x0[c].g(), x0[c], max_albedo_));
    const auto mc = simulate(media, photons, false);
    const size_t n = geo_.index.size();
    size_t next = 0;
    for (int c = 0; c < 3; ++c) {
      if (!active[c]) continue;
      Linear& L = lin_[c];
      set_value(L, x0[c], mc[next], scale_[c]);
      for (int h = 0; h < 2; ++h) {
        std::vector<double> v = half_mean(mc[next].batch_multiple, h, mc[next].radiance[1]);
        for (double& q : v) q *= scale_[c];
        spread_value_over_pixels(L, h, v);
        for (auto& d : L.dM[h]) d.assign(n, 0.0f);
      }
      ++next;
      L.valid = true;
    }
  }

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
  static const GridNode* best_node(const std::vector<GridNode>& nodes, const std::function<bool(double)>& admit) {
    const GridNode* best = nullptr;
    for (const GridNode& n : nodes)
      if (admit(n.x.g()) && (!best || n.cost < best->cost)) best = &n;
    return best;
  }

  // Per channel the best node of each sign of g, the better sign first (cost HUGE_VAL: no node
  // of that sign).
  static Start best_of_each_sign(const Grid& grid) {
    Start st;
    for (int c = 0; c < 3; ++c) {
      const std::array<const GridNode*, 2> best = {best_node(grid[c], [](double g) { return g < 0; }),
                                                   best_node(grid[c], [](double g) { return g >= 0; })};
      const GridNode none;
      const int k = (best[1] ? best[1]->cost : HUGE_VAL) <= (best[0] ? best[0]->cost : HUGE_VAL);
      const GridNode& first = best[k] ? *best[k] : none;
      const GridNode& second = best[1 - k] ? *best[1 - k] : none;
      st.x[c] = {first.x, second.x};
      st.cost[c] = {first.cost, second.cost};
      st.share[c] = first.share;
    }
    return st;
  }

  // grid_search with each channel's own photons (one simulation per photon count: a medium's
  // draws do not depend on which media share it).
  Grid grid_search_each(const std::array<std::vector<double>, 3>& sigmas, const std::array<std::vector<double>, 3>& gs,
                        const std::array<uint64_t, 3>& photons) {
    Grid out;
    for (int c0 = 0; c0 < 3; ++c0) {
      if (std::find(photons.begin(), photons.begin() + c0, photons[c0]) != photons.begin() + c0) continue;
      std::array<std::vector<double>, 3> s, g;
      for (int c = 0; c < 3; ++c)
        if (photons[c] == photons[c0]) s[c] = sigmas[c], g[c] = gs[c];
      Grid part = grid_search(s, g, photons[c0]);
      for (int c = 0; c < 3; ++c)
        if (photons[c] == photons[c0]) out[c] = std::move(part[c]);
    }
    return out;
  }

  // Per channel the grid sigmas[c] x gs[c] x kAlbedoNodes (channels with the same grid share
  // one simulation).
  Grid grid_search(const std::array<std::vector<double>, 3>& sigmas, const std::array<std::vector<double>, 3>& gs,
                    uint64_t photons) {
    std::array<std::vector<std::pair<double, double>>, 3> sg;
    for (int c = 0; c < 3; ++c)
      for (double s : sigmas[c])
        for (double g : gs[c]) sg[c].push_back({s, g});
    return grid_search(sg, photons);
  }
  // The same over each channel's list of (sigma, g) nodes.
  Grid grid_search(const std::array<std::vector<std::pair<double, double>>, 3>& sgs, uint64_t photons) {
    static const std::vector<double> nodes = {0.05, 0.15, 0.3, 0.5, 0.7, 0.85, 0.95, 1.0};  // albedo
    std::vector<SweepMedium> media;
    std::array<size_t, 3> first{};
    for (int c = 0; c < 3; ++c) {
      int same = -1;
      for (int d = 0; d < c; ++d)
        if (sgs[d] == sgs[c]) same = d;
      if (same >= 0) {
        first[c] = first[same];
        continue;
      }
      first[c] = media.size();
      for (const auto& [s, g] : sgs[c])
        for (double w : nodes) media.push_back(sweep_medium(s, w * s, g));
    }
    // Each medium traced alone: tracing a (sigma, g)'s eight albedos along one path
    // (MonteCarloSettings::group, bit for bit the same) is 2x slower (bench/monte_carlo_bench
    // BM_StartGrid): the group walks until its albedo-1 member's weight is spent.
    const auto mc = simulate(media, photons);
    // Single scattering per unit beta and intensity at the non-empty bins' radii.
    std::vector<int> bins;
    std::vector<std::array<double, 2>> pts;
    for (int b = 0; b < kBins; ++b)
      if (geo_.count[b]) bins.push_back(b), pts.push_back({scene_.source.position_mm[0] + geo_.rho[b], scene_.source.position_mm[1]});
    std::vector<double> scan;
    for (int i = 1; i <= 100; ++i) scan.push_back(0.01 * i);
    for (double w : {0.995, 0.998, 0.999}) scan.push_back(w);
    std::sort(scan.begin(), scan.end());
    Grid grid;
    for (int c = 0; c < 3; ++c) {
      const std::vector<std::pair<double, double>>& sg = sgs[c];
      std::vector<std::vector<double>> unit(sg.size());
      for (size_t q = 0; q < sg.size(); q += 3) {
        Medium m;
        for (int k = 0; k < 3; ++k) {
          const auto& [s, g] = sg[std::min(q + k, sg.size() - 1)];
          m.extinction[k] = m.scattering[k] = s, m.g[k] = g;
        }
        single_->set_medium(m);
        const auto rad = single_->radiance_at(pts, EvalPath::Auto);
        for (int k = 0; k < 3 && q + k < sg.size(); ++k)
          for (const auto& v : rad) unit[q + k].push_back(v[k] / (sg[q + k].first * scene_.source.intensity[k]));
      }
      grid[c].resize(sg.size());
      for (size_t q = 0; q < sg.size(); ++q) {
        const auto& [s, g] = sg[q];
        GridNode& node = grid[c][q];
        const size_t base = first[c] + q * nodes.size();
        for (double w : scan) {
          // M(albedo): log-log between nodes (M ~ albedo^2 where second order dominates);
          // below the first node ~ albedo^2.
          size_t j = 0;
          while (j + 2 < nodes.size() && nodes[j + 1] < w) ++j;
          const double t = std::min(std::log(w / nodes[j]) / std::log(nodes[j + 1] / nodes[j]), 1.0);
          double cost = 0, far_m = 0, far_all = 0;
          for (size_t k = 0; k < bins.size(); ++k) {
            const int b = bins[k];
            double mv;
            if (w <= nodes[0]) mv = mc[base].radiance[1][b] * (w / nodes[0]) * (w / nodes[0]);
            else mv = interpolate_log_log(mc[base + j].radiance[1][b], mc[base + j + 1].radiance[1][b], t);
            mv *= scale_[c];
            const double pred = w * s * scene_.source.intensity[c] * unit[q][k] + mv;
            const double r = profile_[c][b] - pred;
            cost += geo_.count[b] * bin_weight_[c][b] * r * r;
            if (geo_.rho[b] >= kShareRho) far_m += geo_.count[b] * mv, far_all += geo_.count[b] * pred;
          }
          if (cost < node.cost) {
            node.cost = cost;
            node.x = clamp({std::log(s), std::log(w * s), std::atanh(g)});
            node.share = far_all > 0 ? far_m / far_all : 0;
          }
        }
      }
    }
    return grid;
  }

  // A coarse grid over dilute media (sigma 1e-4 .. 0.1 mm^-1, g -0.8 .. 0.95), then per channel
  // a finer one around its best node (sigma within 1.8x, g within 0.15): the full model's cost
  // has separate basins 10 % apart in sigma (seen on sea water), which the coarse grid alone
  // cannot tell apart. The second start is a finer grid of its own around the coarse grid's best
  // node of the other sign of g, within that sign: the full model has a basin per sign far apart
  // in sigma and albedo too ("outside 2" photograph 13: the truth's sigma 0.002, albedo 1, g -0.3;
  // the other at sigma 0.004, albedo 0.68, g +0.17, rms 3 % above the truth's), and the first
  // fine grid's nodes of the other sign lie in its own basin (g -0.05 there slid to +0.16).
  Start grid_start() {
    std::vector<double> sigmas, gs = {-0.8, -0.5, -0.2, 0.0, 0.3, 0.5, 0.7, 0.8, 0.9, 0.95};
    for (int i = 0; i <= 12; ++i) sigmas.push_back(1e-4 * std::pow(1000.0, i / 12.0));
    Grid coarse_grid = grid_search({sigmas, sigmas, sigmas}, {gs, gs, gs}, ft_.start_photons);
    Start coarse = best_of_each_sign(coarse_grid);
    const auto sign_ratios = [](const Start& st) {
      std::array<double, 3> r;
      for (int c = 0; c < 3; ++c) r[c] = st.cost[c][1] / st.cost[c][0];
      return r;
    };
    FitResult::StartGrid report;
    report.other_sign_cost_ratio = sign_ratios(coarse);
    const auto& q = report.other_sign_cost_ratio;  // NaN (no finite cost at all) is not close
    const bool close = std::any_of(q.begin(), q.end(), [](double r) { return r < kGridSignsClose; });
    const uint64_t photons = close ? kGridAgainPhotons * ft_.start_photons : ft_.start_photons;
    report.coarse_photons_per_medium = photons, report.ran_again = close;
    // Only the close channels' grids run again (the rest as in a fit with no close channel), and
    // of their coarse grid only the (sigma, g) nodes within kGridAgainKeep x of their sign's best.
    // Until the twenty-ninth session all channels' grids ran again, and all 130 coarse nodes:
    // of a 152 s fit of sea water, a juice and a moderate scatterer (only the last close;
    // tests/full_transport_test.cpp) the coarse grid again took 35 s and the finer grids 102 s.
    std::array<bool, 3> again{};
    std::array<uint64_t, 3> fine_photons;
    for (int c = 0; c < 3; ++c)
      again[c] = q[c] < kGridSignsClose, fine_photons[c] = again[c] ? photons : ft_.start_photons;
    report.other_sign_cost_ratio_again.fill(std::nan(""));
    if (close) {
      std::array<std::vector<std::pair<double, double>>, 3> nodes;
      std::array<std::vector<size_t>, 3> index;
      std::string which;
      for (int c = 0; c < 3; ++c) {
        if (!again[c]) continue;
        std::array<double, 2> best{HUGE_VAL, HUGE_VAL};  // per sign: g < 0, g >= 0
        for (const GridNode& n : coarse_grid[c]) best[n.x.g() >= 0] = std::min(best[n.x.g() >= 0], n.cost);
        for (size_t k = 0; k < coarse_grid[c].size(); ++k) {
          const double b = best[coarse_grid[c][k].x.g() >= 0];
          if (std::isfinite(b) && coarse_grid[c][k].cost <= kGridAgainKeep * b)
            nodes[c].push_back({sigmas[k / gs.size()], gs[k % gs.size()]}), index[c].push_back(k);
        }
        which += std::string(which.empty() ? "" : ", ") + kChannelName[c] + " " + std::to_string(nodes[c].size());
      }
      if (ft_.progress) {
        char buf[300];
        std::snprintf(buf, sizeof buf, "full transport: coarse grid's two signs of g within %.2gx: the close channels' grids again at "
                      "%llux the photons (coarse nodes within %.3gx of their sign's best: %s of %zu)",
                      kGridSignsClose, static_cast<unsigned long long>(kGridAgainPhotons), kGridAgainKeep, which.c_str(),
                      sigmas.size() * gs.size());
        ft_.progress(buf);
      }
      const Grid rerun = grid_search(nodes, photons);
      for (int c = 0; c < 3; ++c)
        for (size_t j = 0; j < index[c].size(); ++j) coarse_grid[c][index[c][j]] = rerun[c][j];
      coarse = best_of_each_sign(coarse_grid);
      const auto r = sign_ratios(coarse);
      for (int c = 0; c < 3; ++c)
        if (again[c]) report.other_sign_cost_ratio_again[c] = r[c];
    }
    if (ft_.progress)
      for (int c = 0; c < 3; ++c) {
        char buf[200];
        std::snprintf(buf, sizeof buf, "full transport: coarse grid %s: sigma %.4g g %.2f cost %.4g; other sign sigma %.4g g %.2f cost %.4g",
                      kChannelName[c], coarse.x[c][0].sigma(), coarse.x[c][0].g(), coarse.cost[c][0], coarse.x[c][1].sigma(),
                      coarse.x[c][1].g(), coarse.cost[c][1]);
        ft_.progress(buf);
      }
    // Around coarse node k of each channel (sigma within 1.78x, g within 0.15 in 9 x 7 nodes at
    // 2x the coarse photons); `other`: the other sign's second start, kept on that node's side of
    // g = 0 and coarser in g (9 x 5 nodes at the coarse photons: a third of the first's Monte
    // Carlo; which basin wins is the full solve's to say, not the grid's). Its sigma steps as
    // fine as the first's (1.155x; 1.33x until the eighteenth session): at g -0.95 (albedo 0.9,
    // 32^2) the 1.33x grid's node began the solve so far from its basin's floor that the early
    // stop ended it, and the fit converged at g +0.90, sigma 3x, unwarned.
    const auto fine_around = [&](const std::array<Params, 3>& centre, bool other) {
      std::array<std::vector<double>, 3> fs, fg;
      const int ns = 4, ng = other ? 2 : 3;
      for (int c = 0; c < 3; ++c) {
        const Params& b = centre[c];
        const double lo = other && b.g() >= 0 ? 0.0 : -0.95, hi = other && b.g() < 0 ? -0.01 : 0.97;
        for (int i = -ns; i <= ns; ++i) fs[c].push_back(std::clamp(b.sigma() * std::pow(1.78, double(i) / ns), kSigmaLo, kSigmaHi));
        for (int i = -ng; i <= ng; ++i) fg[c].push_back(std::clamp(b.g() + 0.05 * i, lo, hi));
        fg[c].erase(std::unique(fg[c].begin(), fg[c].end()), fg[c].end());
      }
      std::array<uint64_t, 3> n = fine_photons;
      if (!other)
        for (auto& v : n) v *= 2;
      return best_of_each_sign(grid_search_each(fs, fg, n));
    };
    for (int c = 0; c < 3; ++c) report.fine_photons_per_medium[c] = 2 * fine_photons[c];
    Start best = fine_around({coarse.x[0][0], coarse.x[1][0], coarse.x[2][0]}, false);
    best.grid = report;
    // The second start's centre: the coarse grid's best node of the other sign than the first
    // start's g (the fine grid's best, which may have crossed g = 0) and at least kOtherSideG
    // from it. Until the nineteenth session the other sign was the coarse node's, at any
    // distance: a medium of albedo 0.9, g 0.3 (float32, 32^2) has a basin at g -0.1 that
    // straddles g = 0, and at fit seeds 10, 14 and 16 both starts began in it (first start
    // g -0.05 / -0.15 / -0.05; the second at g -0.2 from a coarse best of g 0.0, or at g 0.05 /
    // 0.0 from the coarse node g 0.0 of the other sign, which slid to g -0.1): sigma -29 %,
    // unwarned. A coarse best at g <= -0.5 or >= 0.3 gets the same centre as before.
    // The coarse g nodes -0.8 and 0.95 are at least 0.75 from any g of the other sign, so every
    // channel has such a node; one whose cost is not finite (no finite cost on the whole grid)
    // keeps the coarse best as its centre and no second start.
    std::array<Params, 3> centre;
    std::array<bool, 3> has_other{};
    for (int c = 0; c < 3; ++c) {
      const double g1 = best.x[c][0].g();
      const GridNode* n = best_node(coarse_grid[c], [&](double g) { return (g < 0) != (g1 < 0) && std::abs(g - g1) > kOtherSideG - 1e-9; });
      has_other[c] = n && n->cost < HUGE_VAL;
      centre[c] = has_other[c] ? n->x : coarse.x[c][0];
    }
    if (!std::any_of(has_other.begin(), has_other.end(), [](bool b) { return b; })) return best;
    const Start other = fine_around(centre, true);
    for (int c = 0; c < 3; ++c) {
      if (!has_other[c]) continue;
      // The other grid's best (all its nodes have the centre's sign), the better one first.
      best.x[c][1] = other.x[c][0], best.cost[c][1] = other.cost[c][0];
      if (best.cost[c][1] < best.cost[c][0]) {
        std::swap(best.x[c][0], best.x[c][1]);
        std::swap(best.cost[c][0], best.cost[c][1]);
        best.share[c] = other.share[c];
      }
    }
    return best;
  }

 private:
  // Per batch: the shift sum_b g_b dm_b of the normal equations' right side (dm_b: the batch's
  // deviation in bin b), and the covariance of their mean over the batches; H^-1 . H^-1 later.
  static Eigen::Matrix3d batch_covariance(const std::vector<Eigen::Vector3d>& gb, const std::vector<std::vector<double>>& batches,
                                          const std::vector<double>& m, std::vector<Eigen::Vector3d>& shift) {
    shift.clear();
    for (const auto& bm : batches) {
      if (bm.empty()) continue;
      Eigen::Vector3d v = Eigen::Vector3d::Zero();
      for (int b = 0; b < kBins; ++b) v += gb[b] * (bm[b] - m[b]);
      shift.push_back(v);
    }
    Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
    const double n = double(shift.size());
    if (n < 2) return cov;
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (const auto& v : shift) mean += v / n;
    for (const auto& v : shift) cov += (v - mean) * (v - mean).transpose() / ((n - 1) * n);
    return cov;
  }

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

// The estimate's covariance in (log sigma, log beta, atanh g), in two parts. Photon noise:
// (J^T W J)^-1 chi^2 / (n - 3), chi^2 from the product of the halves' residuals (the model's
// own Monte Carlo noise cancels in it, so it is not counted twice). The model's Monte Carlo
// noise propagated through the normal equations from its batches: H^-1 Cov(sum_b g_b dm_b) H^-1.
// At the bound beta = sigma: between the bound's own and the free problem's (below).
struct EstimateCovariance {
  Eigen::Matrix3d data, mc;
};
EstimateCovariance estimate_covariance(const LmState& s, size_t pixels) {
  const double dof = std::max(double(pixels) - 3.0, 1.0), data = std::max(s.at.cross_cost, 0.0) / dof;
  const Eigen::Matrix3d Hi = s.at.H.inverse();
  EstimateCovariance free{Hi * data, Hi * s.at.mc * Hi};
  if (!at_albedo_bound(s.x, s.lam)) return free;
  // On the bound the estimator is censored there: a truth on the bound puts about half the
  // estimates on it, so its spread across the bound is that of a normal censored at its mean,
  // whose variance is 1/2 - 1/(2 pi) = 0.34 of the free one; along the bound it is the bound's
  // own (T (T^T H T)^-1 T^T). Reported: bound + 0.34 (free - bound). The free covariance alone
  // over-reported 1.2-1.75x on "outside 1" (albedo 1, 20 seeds); the bound's alone
  // under-reported 7x for a truth just below it (soy milk G, albedo 0.997).
  const Eigen::Matrix<double, 3, 2> T = albedo_bound_map();
  const Eigen::Matrix3d P = T * (T.transpose() * s.at.H * T).inverse() * T.transpose();
  const EstimateCovariance bound{P * data, P * s.at.mc * P};
  constexpr double kCensored = 0.5 - 0.5 / 3.14159265358979323846;
  return {bound.data + kCensored * (free.data - bound.data), bound.mc + kCensored * (free.mc - bound.mc)};
}

// Whether the outer step from `from` to `to` is at its bound in any coordinate: the iteration is
// still travelling, not settling.
bool step_at_bound(const Params& from, const Params& to) {
  return std::abs(to.ls - from.ls) >= kStepLs - 1e-9 || std::abs(to.lb - from.lb) >= kStepLb - 1e-9 ||
         std::abs(to.t - from.t) >= kStepT - 1e-9;
}

bool far_from_reference(const LmState& s, double distance = kRefMove) {
  return !s.has_ref || std::abs(s.x.ls - s.ref.ls) > distance || std::abs(s.x.t - s.ref.t) > distance;
}

void propose(LmState& s) {
  Eigen::Matrix3d M = s.at.H;
  for (int i = 0; i < 3; ++i) M(i, i) += s.lambda * std::max(s.at.H(i, i), 1e-300);
  Eigen::Vector3d d = M.ldlt().solve(s.at.b);
  // A step leading across the bound beta = sigma (or, on it, out of it): the model's minimum on
  // the bound (log beta = log sigma: d = T e + c, c the gap), so that the iteration stops only
  // where the bound's own gradient vanishes. Projecting the free step onto the bound instead
  // stalled milk fits on it at a fixed point that was no minimum (rms at the estimate 4.7 %
  // against 2.4 % at the truth); and below it, where sigma is weakly determined (a thin medium
  // started 10x low: the free step sigma -50 in log, beta +4), clamping beta to the lowered sigma
  // turned the step's rise of beta into a fall, and the fit crept down to a fixed point with rms
  // 72 %, reported converged.
  const double gap = std::max(s.x.ls + s.lam - s.x.lb, 0.0);
  if (d(1) - d(0) > gap) {
    const Eigen::Matrix<double, 3, 2> T = albedo_bound_map();
    const Eigen::Vector3d c(0, gap, 0);
    Eigen::Matrix2d R = T.transpose() * s.at.H * T;
    for (int i = 0; i < 2; ++i) R(i, i) += s.lambda * std::max(R(i, i), 1e-300);
    d = T * R.ldlt().solve(T.transpose() * (s.at.b - s.at.H * c)) + c;
  }
  if (!d.allFinite()) d.setZero();
  for (int i = 0; i < 3; ++i) d(i) = std::clamp(d(i), -1.0, 1.0);
  s.trial = clamp({s.x.ls + d(0), s.x.lb + d(1), s.x.t + d(2)}, s.lam);
  // The quadratic model's decrease of the cost along the step taken (after the clamps).
  const Eigen::Vector3d taken(s.trial.ls - s.x.ls, s.trial.lb - s.x.lb, s.trial.t - s.x.t);
  s.predicted_gain = (2 * s.at.b.dot(taken) - taken.dot(s.at.H * taken)) / s.at.cost;
}

// Levenberg-Marquardt on the channels in `active`, in lockstep (one Monte Carlo dispatch for
// all of them per step), at `photons` per medium. Eval(x, active, jacobian): without jacobian
// the cost alone (a trial's; its slopes are asked for, at the same x, once it is accepted).
using Eval = std::function<std::array<ChannelEval, 3>(const std::array<Params, 3>&, const std::array<bool, 3>&, bool)>;

void run_lm(const Eval& eval, std::array<LmState, 3>& st, std::array<bool, 3> active, int max_iterations, double tolerance,
            const std::string& stage, const FullTransportOptions& ft) {
  std::array<Params, 3> at;
  for (int c = 0; c < 3; ++c) at[c] = st[c].x;
  auto e = eval(at, active, true);
  for (int c = 0; c < 3; ++c)
    if (active[c]) st[c].x_rms = rms_percent(e[c]), st[c].x_cross_rms = cross_rms_percent(e[c]), st[c].at = e[c], st[c].done = false, st[c].lambda = 1e-2, st[c].stopped.clear(), propose(st[c]);
  for (int it = 0; it < max_iterations; ++it) {
    std::array<bool, 3> live{};
    bool any = false;
    for (int c = 0; c < 3; ++c) {
      live[c] = active[c] && !st[c].done;
      at[c] = live[c] ? st[c].trial : st[c].x;
      any = any || live[c];
    }
    if (!any) break;
    e = eval(at, live, false);
    std::array<bool, 3> slopes{};  // accepted and going on: their Jacobian at the new x
    bool any_slopes = false;
    for (int c = 0; c < 3; ++c) {
      if (!live[c]) continue;
      LmState& s = st[c];
      ++s.iterations;
      const double step = std::max({std::abs(s.trial.ls - s.x.ls), std::abs(s.trial.lb - s.x.lb), std::abs(s.trial.t - s.x.t)});
      if (e[c].cost < s.at.cost) {
        const double gain = (s.at.cost - e[c].cost) / s.at.cost;
        s.x = s.trial, s.at = e[c];
        s.lambda = std::max(s.lambda / 10, 1e-9);
        if (step < tolerance) s.done = true, s.stopped = "step below tolerance";
        else if (gain < kInnerGain) s.done = true, s.stopped = "cost settled";
        if (!s.done) slopes[c] = any_slopes = true;  // (done: `at` keeps no Jacobian; final_eval makes one)
      } else {
        // Rejected although the model promised less than the cost's own rounding (float32
        // renders): a larger lambda only shrinks that promise (up to 17 more renders to 1e8).
        const bool settled = s.predicted_gain >= 0 && s.predicted_gain < kInnerGain;
        s.lambda *= 10;
        if (s.lambda > 1e8 || step < tolerance || settled) s.done = true, s.stopped = "no further decrease";
        if (!s.done) propose(s);  // from x, whose Jacobian it has
      }
    }
    if (any_slopes) {
      const auto ej = eval(at, slopes, true);
      for (int c = 0; c < 3; ++c)
        if (slopes[c]) st[c].at = ej[c], propose(st[c]);
    }
    if (ft.progress) {
      char buf[200];
      std::snprintf(buf, sizeof buf, "full transport, %s: iteration %d, sigma %.5g %.5g %.5g mm^-1", stage.c_str(), it + 1,
                    st[0].x.sigma(), st[1].x.sigma(), st[2].x.sigma());
      ft.progress(buf);
    }
  }
  for (int c = 0; c < 3; ++c)
    if (active[c] && !st[c].done) st[c].done = true, st[c].stopped = "iteration limit";
}

// The photograph in the fit's blocks, or nothing where its used pixels fit ft.max_pixels.
std::optional<BinnedImage> binned_for_fit(const Scene& scene, const RgbImage& image, const std::vector<uint8_t>& mask,
                                          const FullTransportOptions& ft) {
  if (ft.max_pixels < 16) throw Error(kExitUsage, "the full-transport fit needs max_pixels >= 16");
  const size_t used = size_t(std::count_if(mask.begin(), mask.end(), [](uint8_t m) { return m != 0; }));
  const int k = binning_factor(used, ft.max_pixels);
  if (k == 1) return std::nullopt;
  return bin_pixels(scene, image, mask, k);
}

}  // namespace

std::array<double, 3> full_transport_rms(ForwardModel& model, const RgbImage& image, const std::vector<uint8_t>& mask,
                                         const FitOptions& o, const FullTransportOptions& ft, const Medium& medium) {
  // Binned as the fit bins (comparable with its rms, and within the same memory).
  const std::optional<BinnedImage> binned = binned_for_fit(model.scene(), image, mask, ft);
  FullModel fm(model.context(), binned ? binned->scene : model.scene(), model.precision(), binned ? binned->image : image,
               binned ? binned->mask : mask, o.weighting, ft);
  std::array<Params, 3> x;
  for (int c = 0; c < 3; ++c) x[c] = {std::log(medium.extinction[c]), std::log(medium.scattering[c]), std::atanh(medium.g[c])};
  fm.linearize(x, x, {true, true, true}, ft.photons);
  const auto e = fm.inner_eval(x, {true, true, true});
  std::array<double, 3> out;
  for (int c = 0; c < 3; ++c) out[c] = rms_percent(e[c]);
  return out;
}

RgbImage full_transport_prediction(ForwardModel& model, const std::vector<uint8_t>& mask, const FullTransportOptions& ft,
                                   const Medium& medium) {
  // The fit's model at one medium without its per-pixel arrays (~200 bytes a pixel): the output
  // and one render, so that a full-resolution residual image fits where the fit (binned) does.
  const Scene& scene = model.scene();
  double lo = HUGE_VAL;
  for_each_used_pixel(scene, mask, [&](size_t, double r) { lo = std::min(lo, r); });
  const auto extent = radial_extent(scene, lo);
  const int ref = int(std::max_element(scene.source.intensity.begin(), scene.source.intensity.end()) - scene.source.intensity.begin());
  MonteCarloSettings set;  // FullModel::mc_settings, each medium sampled in itself
  set.photons = ft.photons;
  set.seed = ft.seed;
  set.bins = kBins;
  set.rho_min_mm = extent[0], set.rho_max_mm = extent[1];
  set.channel = ref;
  set.tent = set.forced = set.reference = true;
  set.camera_lobe_from_g = ft.camera_lobe_from_g;
  std::vector<SweepMedium> media;
  for (int c = 0; c < 3; ++c) media.push_back(sweep_medium(medium.extinction[c], medium.scattering[c], medium.g[c]));
  const auto mc = run_monte_carlo_sweep(model.context(), scene, media, set);
  Scene s = scene;  // scattered light only, as the fit's (the bulb's own disk is outside the mask)
  s.effects.direct = s.effects.multiple = s.effects.automatic = false;
  s.medium = medium;
  ForwardModel single(model.context(), s, model.precision(), default_quadrature(model.precision()));
  RgbImage out = single.render(EvalPath::Auto);
  std::vector<uint8_t> used(mask.size(), 0);
  const double u0 = std::log(extent[0]), du = (std::log(extent[1]) - u0) / kBins;
  const LogRadialGrid grid{u0, du, kBins, std::log(extent[1])};
  for (int c = 0; c < 3; ++c) {
    const double scale = scene.source.intensity[c] / scene.source.intensity[ref];
    const auto& m = mc[c].radiance[1];
    for_each_used_pixel(scene, mask, [&](size_t k, double r) {
      const RadialPosition at = locate(grid, r);
      out.channel[c][k] = float(out.channel[c][k] + scale * interpolate_log_log(m[at.k0], m[at.k0 + 1], at.t));
      used[k] = 1;
    });
  }
  for (size_t k = 0; k < used.size(); ++k)
    if (!used[k])
      for (auto& ch : out.channel) ch[k] = std::numeric_limits<float>::quiet_NaN();
  return out;
}

FitResult fit_full_transport(ForwardModel& model, const RgbImage& image, const std::vector<uint8_t>& mask, const FitOptions& o,
                             const FullTransportOptions& ft) {
  const auto t0 = std::chrono::steady_clock::now();
  const Scene& scene = model.scene();
  if (!scene.symmetric())
    throw Error(kExitUsage, scene.origin + ": the full-transport fit needs a scene symmetric about the source's z line "
                                           "(its Monte Carlo tallies radial bins)");
  if (o.method != Method::LevenbergMarquardt)
    throw Error(kExitUsage, std::string("the full-transport fit runs Levenberg-Marquardt only (asked ") + method_name(o.method) + ")");
  if (ft.photons < 4096 || ft.start_photons < 256)
    throw Error(kExitUsage, "the full-transport fit needs at least 4096 photons per medium (and 256 for the start)");
  if (ft.photons > kMaxPhotons || (ft.target_error_percent > 0 && ft.max_photons > kMaxPhotons))
    throw Error(kExitUsage, "the full-transport fit takes at most 2^31 photons per medium and evaluation");
  if (!(ft.max_albedo >= 1 && ft.max_albedo <= 1.2)) throw Error(kExitUsage, "the full-transport fit's max_albedo must be 1..1.2");
  if (ft.independent_steps < 0 || ft.independent_steps > 4) throw Error(kExitUsage, "the full-transport fit takes 0..4 independent steps");
  FitResult result;
  result.method = o.method;
  result.weighting = o.weighting;
  result.transport = "full";
  // A full-resolution photograph is fitted binned to at most ft.max_pixels used pixels: the
  // model holds ~200 bytes per pixel (6000 x 4000: 4.5 GB) and renders every pixel five times
  // per step, while the radial profile it fits loses nothing (pixel_binning.h).
  const std::optional<BinnedImage> binned = binned_for_fit(scene, image, mask, ft);
  FullModel fm(model.context(), binned ? binned->scene : scene, model.precision(), binned ? binned->image : image,
               binned ? binned->mask : mask, o.weighting, ft);
  result.binning = binned ? binned->factor : 1;
  result.pixels_used = fm.pixels();
  // The grid's start, or (global_start off) the given one, else the scene's medium: as the
  // single-scattering fit's (`--start scene` had silently run the grid here).
  FullModel::Start start;
  if (o.global_start) {
    if (ft.progress) ft.progress("full transport: start grid (1040 media x " + std::to_string(ft.start_photons) + " photons, then a finer one x " +
                                 std::to_string(2 * ft.start_photons) + " and the other sign of g's x " + std::to_string(ft.start_photons) + ")");
    start = fm.grid_start();
    result.start_grid = start.grid;
  } else {
    const Medium m = start_medium(o, scene);
    for (int c = 0; c < 3; ++c) {
      start.x[c][0] = start.x[c][1] = clamp({std::log(std::max(m.extinction[c], kSigmaLo)), std::log(std::max(m.scattering[c], 1e-12)),
                                             std::atanh(std::clamp(m.g[c], -0.99, 0.99))});
      start.cost[c] = {0, HUGE_VAL};
    }
  }
  if (ft.progress)
    for (int c = 0; c < 3; ++c)
      for (int k = 0; k < 2; ++k) {
        char buf[200];
        std::snprintf(buf, sizeof buf, "full transport: start %s %d: sigma %.4g beta %.4g g %.3f cost %.4g", kChannelName[c], k,
                      start.x[c][k].sigma(), start.x[c][k].beta(), start.x[c][k].g(), start.cost[c][k]);
        ft.progress(buf);
      }
  if (ft.auto_tolerance > 0) {
    if (!o.global_start) {  // a given start: its own share, from one Monte Carlo there
      std::array<Params, 3> x0;
      for (int c = 0; c < 3; ++c) x0[c] = start.x[c][0];
      fm.linearize(x0, x0, {true, true, true}, std::max<uint64_t>(ft.start_photons, uint64_t(1) << 16));
      const auto e = fm.inner_eval(x0, {true, true, true}, false, false);
      for (int c = 0; c < 3; ++c) start.share[c] = e[c].share;
    }
    const double top = *std::max_element(start.share.begin(), start.share.end());
    char buf[300];
    std::snprintf(buf, sizeof buf, "the start predicts %.1f %%, %.1f %%, %.1f %% of the light at rho >= %g mm in higher orders (R, G, B); "
                  "tolerance %.1f %%", 100 * start.share[0], 100 * start.share[1], 100 * start.share[2], kShareRho,
                  100 * ft.auto_tolerance);
    result.transport_why = buf;
    if (top <= ft.auto_tolerance) {
      result.transport = "single";
      result.monte_carlo_photons = fm.photons_used();
      return result;
    }
  }
  // Outer iterations: the Monte Carlo linearised at the iterate (an eighth of the photons, at
  // least 2^16, for the first three; then all), the inner problem solved exactly by
  // Levenberg-Marquardt on the renders, until the outer step is below 2e-4 at full photons.
  const uint64_t coarse = std::max(ft.photons / 8, std::min<uint64_t>(ft.photons, uint64_t(1) << 16));
  const Eval inner = [&](const std::array<Params, 3>& x, const std::array<bool, 3>& act, bool jacobian) {
    return fm.inner_eval(x, act, false, jacobian);
  };
  // A fixed-point iteration, not a descent on the real cost: that cost wiggles (false minima a
  // few thousandths apart in g where g ~ 0.9) and a trust region on it stops in the first one;
  // the linearised model follows the trend across them. The step is bounded (0.3 in log sigma
  // and atanh g, 0.5 in log beta) since the linearisation holds near x only.
  //
  // The map x -> (inner solution at the linearisation at x) contracts slowly along the
  // sigma-beta valley (measured on sea water: ~0.9 per outer iteration; 20 plain iterations
  // stop 1-3 % short, and where they stop depends on the seed). It is deterministic (common
  // random numbers), so Anderson acceleration (a multisecant step over the last kAnderson
  // iterates, restarted when the photon count changes) finds its fixed point in a few steps.
  // photons: the final stage's; the first `coarse_outers` run at `coarse` (none when refining
  // an estimate at more photons: it is already near).
  //
  // follow (the --target-error refits, which start at an estimate): each channel's reference
  // starts afresh at its start and keeps following the iterate — once more where the iteration
  // settles farther than kRefMove from a spent reference or leaves it by kRunaway (at most
  // kMaxRecentres times) — and an Anderson step against the plain one restarts the secants.
  // Measured on beer (docs/FULL_TRANSPORT.md, "Beer B"): its refit at 2^26 had kept the 2^21
  // stage's spent reference, 0.15 in log sigma (R) from its start, and its B channel settled 0.3
  // in atanh g from its reference fitting worse than the truth. Not in the first fit: at 2^21 the
  // model's noise moves the fixed point farther than kRefMove (beer B's g by 0.04 in atanh g), a
  // following reference random-walks there, and over the 15 media it was worse (beer B beta +109 %
  // against +16 %, "outside 1" R and G no longer converging).
  // abandon_above (rms %, per channel; a second start): a channel whose rms at a full-photon
  // outer iteration and its inner solve's rms there are both above it, which has fitted within
  // it at none before, and which is no longer travelling, stops there (LmState::abandoned).
  auto solve = [&](std::array<LmState, 3>& st, const std::array<bool, 3>& active, const std::string& label, uint64_t photons,
                   int coarse_outers, bool follow, const std::array<double, 3>* abandon_above = nullptr) {
    std::array<bool, 3> converged{};
    std::array<std::vector<Eigen::Vector3d>, 3> hx, hf;  // per channel: iterates x_k, residuals F(x_k) - x_k
    std::array<std::optional<Params>, 3> last;            // per channel: the last outer iteration's x
    for (int c = 0; c < 3; ++c)
      if (active[c]) st[c].best_rms = st[c].best_cross_rms = HUGE_VAL, st[c].abandoned = false;
    for (int outer = 0; outer < kMaxOuter; ++outer) {
      std::array<bool, 3> live{};
      bool any = false;
      for (int c = 0; c < 3; ++c) live[c] = active[c] && !converged[c], any = any || live[c];
      if (!any) break;
      std::array<Params, 3> x, ref;
      for (int c = 0; c < 3; ++c) {
        x[c] = st[c].x;
        LmState& q = st[c];
        // A new reference is another map (another noise realisation): its secants restart.
        // After kMaxReferences (moves while travelling not counted) the reference stays: where the
        // model's noise moves the fixed point by more than kRefMove (milk-like media at few
        // photons) a moving reference would random-walk; a fixed one leaves a smooth map with a
        // fixed point, its larger variance reported by the batches.
        // In a refit (`follow`) the reference starts afresh at its start and keeps following;
        // see `follow` above.
        const bool stage = follow && outer == 0;
        if (live[c] && stage) q.references = q.recentres = 0;
        if (live[c] && follow && q.references >= kMaxReferences && !q.recentre && q.recentres < kMaxRecentres &&
            far_from_reference(q, kRunaway))
          q.recentre = true, ++q.recentres;
        const bool travelling = last[c] && step_at_bound(*last[c], q.x);
        const bool travel_move = live[c] && !follow && q.has_ref && travelling && far_from_reference(q);
        if (live[c] && (!q.has_ref || stage || q.recentre || (q.references < kMaxReferences && far_from_reference(q)) || travel_move))
          q.ref = q.x, q.has_ref = true, q.references += !travel_move, q.recentre = false, hx[c].clear(), hf[c].clear();
        if (live[c]) last[c] = q.x;
        ref[c] = q.ref;
      }
      fm.linearize(x, ref, live, outer < coarse_outers ? coarse : photons);
      run_lm(inner, st, live, ft.max_iterations, 1e-8, label + ", outer " + std::to_string(outer + 1), ft);
      for (int c = 0; c < 3; ++c) {
        if (!live[c]) continue;
        // The linearisation is exact at x, so the inner solve's start is the real cost there.
        if (outer >= coarse_outers && st[c].x_rms < st[c].best_rms)
          st[c].best_rms = st[c].x_rms, st[c].best_cross_rms = st[c].x_cross_rms, st[c].best_x = x[c];
        Params& y = st[c].x;
        y = clamp({x[c].ls + std::clamp(y.ls - x[c].ls, -kStepLs, kStepLs), x[c].lb + std::clamp(y.lb - x[c].lb, -kStepLb, kStepLb),
                   x[c].t + std::clamp(y.t - x[c].t, -kStepT, kStepT)}, st[c].lam);
        const Eigen::Vector3d xv(x[c].ls, x[c].lb, x[c].t), f = Eigen::Vector3d(y.ls, y.lb, y.t) - xv;
        // Both the rms at x and the inner solve's (the linear model's at the step's end) above:
        // at g -0.95, albedo 0.9 (32^2, fit seed 16) the second start's first full-photon outer
        // had rms 5.13 % at x against the bar 4.97 %, but its step led to an inner 2.74 %, on the
        // way into the truth's basin (which fits better than the first start's 3.3 %); stopped
        // on x's rms alone, the first start's sigma 5x, g +0.93 stood, unwarned.
        //
        // Asked at every full-photon outer iteration, not only the first, of a start that has
        // not yet fitted within the bar at any (best_rms): the 5 mm bulb's 512^2 fit (sea water)
        // had R and G still travelling (a step at its bound) at the first and then spent 16 more
        // outer iterations each at rms > 6 % against a bar of ~0.8 %, most of the fit's photons
        // (docs/FULL_TRANSPORT.md, "The early stop asked again"). A start that has passed a point
        // within the bar is never stopped: its best point may feed the third solve (seed 11).
        if (abandon_above && outer >= coarse_outers && st[c].best_rms > (*abandon_above)[c] &&
            st[c].x_rms > (*abandon_above)[c] && rms_percent(st[c].at) > (*abandon_above)[c] && !step_at_bound(x[c], y)) {
          converged[c] = true, st[c].abandoned = true, st[c].stopped = "abandoned: its basin fits plainly worse than the first start's";
          if (ft.progress) {
            char buf[300];
            std::snprintf(buf, sizeof buf, "full transport, %s, channel %s: abandoned at sigma %.5g beta %.5g g %.5f (outer %d), rms %.3f %% "
                          "(inner %.3f %%) against the first start's %.3f %%", label.c_str(), kChannelName[c], x[c].sigma(),
                          x[c].beta(), x[c].g(), outer + 1, st[c].x_rms, rms_percent(st[c].at), (*abandon_above)[c] / kAbandonRms);
            ft.progress(buf);
          }
          continue;
        }
        if (ft.progress) {
          char buf[400];
          std::snprintf(buf, sizeof buf, "full transport, %s, outer %d, channel %s: from sigma %.5g beta %.5g g %.5f to sigma %.5g "
                        "beta %.5g g %.5f (reference %d: sigma %.5g g %.5f), rms %.3f %% there (%.3f %% without the model's noise), inner rms %.3f %% (%s)", label.c_str(), outer + 1,
                        kChannelName[c], x[c].sigma(), x[c].beta(), x[c].g(), y.sigma(), y.beta(), y.g(), st[c].references,
                        ref[c].sigma(), ref[c].g(), st[c].x_rms, st[c].x_cross_rms, rms_percent(st[c].at), st[c].stopped.c_str());
          ft.progress(buf);
        }
        if (outer >= coarse_outers && f.cwiseAbs().maxCoeff() < 2e-4) {
          if (follow && far_from_reference(st[c]) && st[c].recentres < kMaxRecentres) {
            // Not settled yet: the next outer iteration (at a new reference) decides; if there is
            // none, the limit is what stopped it.
            st[c].recentre = true, ++st[c].recentres, st[c].stopped = "outer iteration limit";
            continue;
          }
          converged[c] = true, st[c].stopped = "outer step below tolerance";
          continue;
        }
        st[c].stopped = "outer iteration limit";
        if (outer == coarse_outers) hx[c].clear(), hf[c].clear();  // the photon count changed: another map
        hx[c].push_back(xv), hf[c].push_back(f);
        if (int(hx[c].size()) > kAnderson + 1) hx[c].erase(hx[c].begin()), hf[c].erase(hf[c].begin());
        const int m = int(hx[c].size()) - 1;
        if (m < 1) continue;
        Eigen::MatrixXd dX(3, m), dF(3, m);
        for (int j = 0; j < m; ++j) dX.col(j) = hx[c][j + 1] - hx[c][j], dF.col(j) = hf[c][j + 1] - hf[c][j];
        const Eigen::VectorXd gamma = dF.colPivHouseholderQr().solve(f);
        const Eigen::Vector3d next = xv + f - (dX + dF) * gamma, d = next - xv;
        // In a refit, a secant step against the plain one (d . f <= 0) is taken for the secants'
        // noise (F - I is near singular along the sigma-beta-g valley): the plain step, and the
        // secants restart from it.
        if (!next.allFinite() || (follow && d.dot(f) <= 0)) {
          if (follow) hx[c].erase(hx[c].begin(), hx[c].end() - 1), hf[c].erase(hf[c].begin(), hf[c].end() - 1);
          continue;  // keep the plain step y
        }
        y = clamp({xv(0) + std::clamp(d(0), -kStepLs, kStepLs), xv(1) + std::clamp(d(1), -kStepLb, kStepLb),
                   xv(2) + std::clamp(d(2), -kStepT, kStepT)}, st[c].lam);
      }
    }
  };
  // The real cost (the Monte Carlo at full photons at the point itself) of each channel's state.
  auto final_eval = [&](std::array<LmState, 3>& st, const std::array<bool, 3>& active, uint64_t photons) {
    std::array<Params, 3> x, ref;
    for (int c = 0; c < 3; ++c) x[c] = st[c].x, ref[c] = st[c].has_ref ? st[c].ref : st[c].x;
    fm.linearize(x, ref, active, photons);
    const auto e = fm.inner_eval(x, active, true);
    for (int c = 0; c < 3; ++c)
      if (active[c]) st[c].at = e[c];
  };
  std::array<LmState, 3> a, b;
  // Per channel: the losing start's best full-photon iterate (rms %, where), for the warning below.
  std::array<double, 3> other_best_rms{HUGE_VAL, HUGE_VAL, HUGE_VAL}, other_best_cross_rms{HUGE_VAL, HUGE_VAL, HUGE_VAL};
  std::array<Params, 3> other_best_x;
  // Per channel: where the two basins' order is the model's noise's (a warning, below).
  std::array<std::string, 3> noise_decides;
  std::array<bool, 3> settled{};  // a channel whose basins the model's noise ordered: its later comparisons at more photons too
  // Per channel: the points already evaluated for a comparison at more photons (photons, point,
  // evaluation). A winner can be compared more than once - with the other start's end, a best
  // point, the third solve's end - and the same point, seed and photons give the same numbers
  // (~30 s a time at 2^25 photons on the g -0.95 hard case).
  std::array<std::vector<std::tuple<uint64_t, Params, ChannelEval>>, 3> settled_evals;
  const auto settle_eval = [&](std::array<LmState, 3>& st, const std::array<bool, 3>& active, uint64_t photons) {
    std::array<bool, 3> need{};
    bool any = false;
    for (int c = 0; c < 3; ++c) {
      if (!active[c]) continue;
      need[c] = true;
      for (const auto& [n, p, e] : settled_evals[c])
        if (n == photons && p.ls == st[c].x.ls && p.lb == st[c].x.lb && p.t == st[c].x.t) st[c].at = e, need[c] = false;
      any = any || need[c];
    }
    if (!any) return;
    std::array<Params, 3> x;
    for (int c = 0; c < 3; ++c) x[c] = st[c].x;
    fm.linearize_value(x, need, photons);
    const auto e = fm.inner_eval(x, need, false, false, true);
    for (int c = 0; c < 3; ++c)
      if (need[c]) st[c].at = e[c], settled_evals[c].emplace_back(photons, st[c].x, st[c].at);
  };
  // Which of two ends wins, per channel of `active`: y where it fits better by the rms at
  // ft.photons. Where the two lie apart (kApartBasins: maybe in different basins) and the noise-free rms
  // (cross_rms_percent) orders them the other way, the model's own noise may be deciding: both
  // are evaluated again at kSettlePhotons x the photons, each sampled in itself, and the rms there
  // decides (asked first at kSettleFirst x, and decided there where the outcome is plain);
  // where the two still disagree there, the fit warns. Their `at` stays at ft.photons.
  // `force`: those channels are compared at the higher photons whatever the two orders say (a
  // best point, sampled in itself, against ends sampled in their references: the plain rms
  // would not compare like with like).
  // Where the comparison was decided at kSettleFirst x: how plainly (`most`: the higher count).
  const auto further_note = [](double z, double most) {
    char buf[120];
    std::snprintf(buf, sizeof buf, " (decided there: the difference at %.3g photons predicted at %.1f standard errors)", most, z);
    return std::string(buf);
  };
  const auto decide = [&](const std::array<LmState, 3>& x, const std::array<LmState, 3>& y, const std::array<bool, 3>& active,
                          const std::array<bool, 3>& force = {}) {
    std::array<bool, 3> y_wins{}, settle{};
    bool any = false;
    for (int c = 0; c < 3; ++c) {
      if (!active[c]) continue;
      y_wins[c] = y[c].at.mean_cost < x[c].at.mean_cost;
      const bool apart = std::abs(x[c].x.ls - y[c].x.ls) > kApartBasins || std::abs(x[c].x.t - y[c].x.t) > kApartBasins;
      settle[c] = ft.settle_basins &&
                  (force[c] || (apart && (settled[c] || (y[c].at.cross_cost < x[c].at.cross_cost) != y_wins[c])));
      any = any || settle[c];
    }
    if (!any) return y_wins;
    const uint64_t first = std::min<uint64_t>(kMaxPhotons, kSettleFirst * ft.photons);
    const uint64_t most = std::min<uint64_t>(kMaxPhotons, kSettlePhotons * ft.photons);
    std::array<LmState, 3> xs = x, ys = y;
    for (int c = 0; c < 3; ++c) xs[c].has_ref = ys[c].has_ref = false;
    settle_eval(xs, settle, first);
    settle_eval(ys, settle, first);
    std::array<bool, 3> further{};
    std::array<uint64_t, 3> more{};
    std::array<double, 3> z{};
    for (int c = 0; c < 3; ++c) {
      if (!settle[c]) continue;
      const auto [d, se] = predicted_cost_difference(xs[c].at.mean_cost, xs[c].at.cost_noise, ys[c].at.mean_cost,
                                                      ys[c].at.cost_noise, double(first) / double(most));
      z[c] = se > 0 ? d / se : 0;
      const bool plain = first < most && se > 0 && std::abs(d) > kSettleZ * se &&
                         (d < 0) == (ys[c].at.mean_cost < xs[c].at.mean_cost) &&
                         (d < 0) == (ys[c].at.cross_cost < xs[c].at.cross_cost);
      further[c] = !plain && first < most;
      more[c] = further[c] ? most : first;
    }
    if (std::any_of(further.begin(), further.end(), [](bool f) { return f; })) {
      settle_eval(xs, further, most);
      settle_eval(ys, further, most);
    }
    for (int c = 0; c < 3; ++c) {
      if (!settle[c]) continue;
      settled[c] = true;
      y_wins[c] = ys[c].at.mean_cost < xs[c].at.mean_cost;
      const LmState &w = y_wins[c] ? ys[c] : xs[c], &l = y_wins[c] ? xs[c] : ys[c];
      const bool still = (l.at.cross_cost < w.at.cross_cost);
      char buf[700];
      std::snprintf(buf, sizeof buf, "channel %s: two ends apart (sigma %.5g mm^-1, g %.4f: rms %.3g %%, %.3g %% without "
                    "the model's noise; sigma %.5g mm^-1, g %.4f: %.3g %%, %.3g %%) at %.3g photons; at %.3g photons, each "
                    "sampled in itself: %.3g %% (%.3g %%) and %.3g %% (%.3g %%)%s", kChannelName[c], x[c].x.sigma(), x[c].x.g(),
                    rms_percent(x[c].at), cross_rms_percent(x[c].at), y[c].x.sigma(), y[c].x.g(), rms_percent(y[c].at),
                    cross_rms_percent(y[c].at), double(ft.photons), double(more[c]), rms_percent(xs[c].at), cross_rms_percent(xs[c].at),
                    rms_percent(ys[c].at), cross_rms_percent(ys[c].at), more[c] < most ? further_note(z[c], double(most)).c_str() : "");
      if (ft.progress) ft.progress(std::string("full transport, ") + buf);
      noise_decides[c].clear();
      if (!still) continue;
      std::snprintf(buf, sizeof buf, "channel %s: the fit's starts reached two basins (sigma %.5g mm^-1, g %.4f: rms %.3g %%; sigma "
                    "%.5g mm^-1, g %.4f: rms %.3g %%, both at %.3g photons) whose order the model's own Monte Carlo noise decides "
                    "(without it %.3g %% and %.3g %%): the estimate (the first) may be in the wrong basin; more --photons tell "
                    "them apart", kChannelName[c], w.x.sigma(), w.x.g(), rms_percent(w.at), l.x.sigma(), l.x.g(), rms_percent(l.at),
                    double(more[c]), cross_rms_percent(w.at), cross_rms_percent(l.at));
      noise_decides[c] = buf;
    }
    return y_wins;
  };
  std::array<bool, 3> all{true, true, true}, second{}, rest = all;
  bool any_second = false;
  for (int c = 0; c < 3; ++c) {
    a[c].x = start.x[c][0];
    b[c].x = start.x[c][1];
    a[c].lam = b[c].lam = std::log(ft.max_albedo);
    // The second start is solved whatever its grid cost (until the eighteenth session only within
    // 2x of the first's): a node's cost measures how near the grid came to its basin's floor, not
    // the floor. A medium of albedo 0.9, g 0.3 (sigma 0.02, 32^2) had its other-sign node at
    // 2.3x, so only the wrong basin was solved (sigma -28 %, ~40 sd, unwarned), although the
    // truth's fits better (rms 0.34 % against 0.46 %); where the other basin is plainly worse the
    // early stop (kAbandonRms) ends it at a full-photon outer iteration once off its step bound.
    second[c] = start.cost[c][1] < HUGE_VAL;
    any_second = any_second || second[c];
  }
  if (!ft.fixed_point) {  // the independent steps from the start alone (a diagnostic)
    for (int c = 0; c < 3; ++c) a[c].stopped = "no fixed point (independent steps from the start)";
    any_second = false;
  } else
    solve(a, all, "best start", ft.photons, 3, false);
  if (any_second) {
    std::array<double, 3> worse;
    for (int c = 0; c < 3; ++c) worse[c] = kAbandonRms * a[c].best_rms;
    solve(b, second, "other sign of g", ft.photons, 3, false, &worse);
    std::array<bool, 3> kept = second;
    for (int c = 0; c < 3; ++c) kept[c] = second[c] && !b[c].abandoned;
    if (std::any_of(kept.begin(), kept.end(), [](bool k) { return k; })) {  // none: nothing to compare (or simulate)
      final_eval(a, kept, ft.photons);
      final_eval(b, kept, ft.photons);
    }
    const std::array<bool, 3> b_wins = decide(a, b, kept);
    for (int c = 0; c < 3; ++c) {
      if (!kept[c]) continue;
      const LmState& loser = b_wins[c] ? a[c] : b[c];
      other_best_rms[c] = loser.best_rms, other_best_cross_rms[c] = loser.best_cross_rms, other_best_x[c] = loser.best_x;
      if (b_wins[c]) a[c] = b[c];
    }
    for (int c = 0; c < 3; ++c) rest[c] = !kept[c];
    // The losing start can have passed a point that fits far better than where either start
    // ended: at g -0.95, albedo 0.9 (32^2) the second start reaches the truth's basin (rms
    // 2.4 %), then its outer iteration wanders along g to the outer limit (g -0.96, 3-4.5 %) and
    // the first start's wrong basin (sigma 3x, g +0.89, 3.2 %) wins. A third solve from that
    // point, with its own references, settles where the wandering one did not. Since the
    // comparison is settled at more photons (kSettlePhotons) that wandering start can be the
    // winner (seed 11: its end 3.70 %, its best 1.55 %): the third solve begins at the better of
    // the two starts' best points.
    std::array<bool, 3> again{}, from_own{};
    std::array<LmState, 3> third;
    for (int c = 0; c < 3; ++c) {
      from_own[c] = a[c].best_rms < other_best_rms[c];
      const double best = from_own[c] ? a[c].best_rms : other_best_rms[c];
      again[c] = ft.solve_from_other_best && kept[c] && std::isfinite(best) && rms_percent(a[c].at) > kSolveAgain * best;
      third[c].x = !again[c] ? a[c].x : from_own[c] ? a[c].best_x : other_best_x[c], third[c].lam = a[c].lam;
    }
    // The rms at ft.photons can rank a best point in the truth's basin below the winner, as it
    // can rank two ends (decide): at 2^16 photons on a 32^2 all-orders rendering (sigma 0.02,
    // g 0.6) the second start passed sigma 0.023, g 0.62 (rms 3.28 %, 1.98 % without the model's
    // noise; 2.72 % at 2^22) and wandered off (reference moves spent) to sigma 0.057, g 0.79,
    // and the first start's sigma 0.0068, g -0.54 won (2.96 %, 2.50 %; 2.87 % at 2^22). Where
    // a best point lies apart from the winner and fits better without the model's noise, the
    // two are compared as two ends are (decide), and the best point, where it wins, replaces the
    // winner and starts the third solve. Not where that measure reads nothing (0: the misfit below the model's noise
    // scatter) or the rms is plainly worse (kAbandonRms): sea water B's other start passed g
    // -0.97 at rms 6.3 %, 0 % without the noise, against the winner's 0.99 % - a comparison at
    // 2^25 photons (+19 s) that changed nothing.
    std::array<bool, 3> probe{}, probe_own{}, probe_won{};
    std::array<std::string, 3> probe_warning;
    std::array<LmState, 3> candidate = a;
    for (int c = 0; c < 3; ++c) {
      if (again[c] || !kept[c] || !ft.solve_from_other_best || !ft.settle_basins) continue;
      const bool own = a[c].best_cross_rms < other_best_cross_rms[c];
      const double cross = own ? a[c].best_cross_rms : other_best_cross_rms[c];
      const Params& p = own ? a[c].best_x : other_best_x[c];
      const bool apart = std::abs(p.ls - a[c].x.ls) > kApartBasins || std::abs(p.t - a[c].x.t) > kApartBasins;
      const double rms = own ? a[c].best_rms : other_best_rms[c];
      // A zero reading (the misfit below the noise's scatter) counts only where the rms prefers
      // the point too. Written for binned 2 x 2 fit seed 2 (its grid at 4x), whose truth's start
      // passed sigma 0.0199, g 0.599 at rms 2.56 %, 0 % without the noise, against the winner's
      // 3.01 % - but at a coarse-photon outer iteration, which is no best point; not yet seen
      // to fire (docs/FULL_TRANSPORT.md, "The start grid's signs too close to call").
      const bool reads = cross > 0 || (cross == 0 && rms < rms_percent(a[c].at));
      if (!apart || !std::isfinite(cross) || !reads || !(cross < cross_rms_percent(a[c].at)) ||
          !(rms < kAbandonRms * rms_percent(a[c].at)))
        continue;
      probe[c] = true, probe_own[c] = own, candidate[c].x = p, candidate[c].has_ref = false;
    }
    if (std::any_of(probe.begin(), probe.end(), [](bool q) { return q; })) {
      final_eval(candidate, probe, ft.photons);
      // Its warning where the two orders still disagree stands unless a later comparison of the
      // same channel settles it; a probe that the winner wins cleanly leaves the earlier one.
      const std::array<std::string, 3> before = noise_decides;
      const std::array<bool, 3> candidate_wins = decide(a, candidate, probe, probe);
      for (int c = 0; c < 3; ++c) {
        if (probe[c] && candidate_wins[c]) probe_warning[c] = noise_decides[c];
        if (probe[c] && !candidate_wins[c] && noise_decides[c].empty()) noise_decides[c] = before[c];
      }
      for (int c = 0; c < 3; ++c) {
        if (!probe[c]) continue;
        if (ft.progress) {
          char buf[300];
          std::snprintf(buf, sizeof buf, "full transport, channel %s: a best point apart from the winner (sigma %.5g mm^-1, "
                        "g %.4f; %.3f %% without the model's noise, against %.3f %%): %s", kChannelName[c],
                        candidate[c].x.sigma(), candidate[c].x.g(), cross_rms_percent(candidate[c].at),
                        cross_rms_percent(a[c].at), candidate_wins[c] ? "a third solve from it" : "the winner stands");
          ft.progress(buf);
        }
        // The best point replaces the winner, and the third solve from it must fit better still:
        // binned 2 x 2 (fit seed 3) it won at 2^20 (1.93 % against 2.58 %) and the third solve
        // from it ended at g 0.49 fitting worse (2.63 %).
        // From the other start's best point the old winner is now the other start (its best
        // point the wrong-basin warning's measure), and the point the winner's own best: the
        // third solve is from the (new) winner's own best point.
        if (!candidate_wins[c]) continue;
        if (!probe_own[c])
          other_best_rms[c] = a[c].best_rms, other_best_cross_rms[c] = a[c].best_cross_rms, other_best_x[c] = a[c].best_x;
        candidate[c].best_rms = rms_percent(candidate[c].at), candidate[c].best_cross_rms = cross_rms_percent(candidate[c].at);
        candidate[c].best_x = candidate[c].x;
        again[c] = probe_won[c] = true, from_own[c] = true, third[c].x = candidate[c].x, a[c] = candidate[c];
        a[c].stopped = kPassedPoint;
      }
    }
    if (std::any_of(again.begin(), again.end(), [](bool g) { return g; })) {
      solve(third, again, "a start's best point", ft.photons, 0, false);
      final_eval(third, again, ft.photons);
      for (int c = 0; c < 3; ++c)
        if (again[c]) noise_decides[c].clear();  // the comparison that decides now is the next
      // A best point that won is compared with the third solve's end at the higher photons too
      // (it is sampled in itself, the end in its reference); its own warning stands where this
      // comparison raises none.
      const std::array<bool, 3> third_wins = decide(a, third, again, probe_won);
      for (int c = 0; c < 3; ++c)
        if (probe_won[c] && noise_decides[c].empty()) noise_decides[c] = probe_warning[c];
      for (int c = 0; c < 3; ++c) {
        if (!again[c]) continue;
        if (ft.progress) {
          char buf[300];
          std::snprintf(buf, sizeof buf, "full transport, channel %s: from the %s best point (rms %.3f %%) to rms %.3f %% "
                        "(%.3f %% without the model's noise), against the winner's %.3f %% (%.3f %%): %s", kChannelName[c],
                        from_own[c] ? "winning start's own" : "other start's", from_own[c] ? a[c].best_rms : other_best_rms[c],
                        rms_percent(third[c].at), cross_rms_percent(third[c].at), rms_percent(a[c].at),
                        cross_rms_percent(a[c].at), third_wins[c] ? "kept" : "not kept");
          ft.progress(buf);
        }
        // Kept: the start it left is now the other start (its best point the wrong-basin
        // warning's measure); the point it came from is its own first outer iteration.
        // From the winner's own best point the other start stays the loser.
        if (third_wins[c] && !from_own[c]) other_best_rms[c] = a[c].best_rms, other_best_x[c] = a[c].best_x;
        if (third_wins[c]) a[c] = third[c];
      }
    }
  }
  // The kept channels' winners were evaluated above (the same seed and photons: a channel's
  // random numbers do not depend on which channels share the dispatch; its float32 render may
  // move at rounding level with the other channels' media), so only the rest.
  if (std::any_of(rest.begin(), rest.end(), [](bool r) { return r; })) final_eval(a, rest, ft.photons);
  std::array<uint64_t, 3> photons{ft.photons, ft.photons, ft.photons};
  // --target-error: each channel whose Monte Carlo error is above the target, refitted from its
  // estimate at the photons that error asks for ((sd / target)^2, 1.2x for the batch estimate's
  // own scatter, as a power of 2).
  bool target_missed = false;
  std::array<bool, 3> refit_worse{};  // a refit that fitted worse than its start: kept the start
  if (ft.target_error_percent > 0) {
    for (;;) {
      std::array<bool, 3> more{};
      bool any = false;
      uint64_t next = 0;
      for (int c = 0; c < 3; ++c) {
        if (refit_worse[c]) {
          target_missed = true;
          continue;
        }
        const Eigen::Matrix3d mc = estimate_covariance(a[c], result.pixels_used).mc;
        const double g = a[c].x.g();
        const double sd[3] = {std::sqrt(mc(0, 0)), std::sqrt(mc(1, 1)), (1 - g * g) * std::sqrt(mc(2, 2))};
        double worst = 0;
        for (double v : sd) worst = std::isfinite(v) ? std::max(worst, v) : HUGE_VAL;  // no estimate of it: not met
        worst /= ft.target_error_percent / 100;
        if (worst <= 1) continue;
        if (photons[c] >= ft.max_photons || !std::isfinite(worst)) {
          target_missed = true;
          continue;
        }
        uint64_t n = photons[c] * 4;  // photons <= max <= 2^31: no overflow
        while (double(n) < 1.2 * worst * worst * double(photons[c]) && n < ft.max_photons) n *= 2;
        more[c] = any = true, next = std::max(next, std::min(n, ft.max_photons));
      }
      if (!any) break;
      // One photon count for the channels refitted together (one Monte Carlo dispatch).
      const std::array<uint64_t, 3> photons_before = photons;
      const std::array<LmState, 3> before = a;
      for (int c = 0; c < 3; ++c)
        if (more[c]) photons[c] = next;
      if (ft.progress) {
        char buf[200];
        std::snprintf(buf, sizeof buf, "full transport: --target-error %g %%: refitting at %.3g photons", ft.target_error_percent,
                      double(next));
        ft.progress(buf);
      }
      solve(a, more, "target error", next, 0, true);
      final_eval(a, more, next);
      // The refit should fit at least as well as its start does at the same photons. Where it
      // fits worse it ran to another fixed point: beer's B channel at 2^26 went to rms 1.40 %
      // (beta +141 %, 12 sd) from a start that fits to 0.93 % there (docs/FULL_TRANSPORT.md).
      // Then the start stays, with its own photons' errors, and says so. (Its rms at its own,
      // fewer photons - 3.3 % - is no guide: the model's noise is in it.) One Monte Carlo at
      // the new photons more per refit: ~14 % of a beer fit's time. The start is sampled in
      // itself there: its own reference may have been left far behind (the refit's follows it).
      std::array<LmState, 3> start_there = before;
      for (auto& q : start_there) q.has_ref = false;
      final_eval(start_there, more, next);
      for (int c = 0; c < 3; ++c) {
        if (!more[c] || !(start_there[c].at.mean_cost < a[c].at.mean_cost)) continue;
        char buf[400];
        std::snprintf(buf, sizeof buf, "channel %s: the refit at %.3g photons ran to a worse fit (rms %.3g %% against %.3g %% at "
                      "its start, both at those photons): the estimate at %.3g photons is kept, with its errors",
                      kChannelName[c], double(next), rms_percent(a[c].at), rms_percent(start_there[c].at), double(photons_before[c]));
        result.warnings.push_back(buf);
        a[c] = before[c], photons[c] = photons_before[c], refit_worse[c] = true;
      }
    }
  }

  // The independent last steps (FullTransportOptions::independent_steps), per photon count (the
  // channels refitted at more photons step at theirs). The fixed point's own rms stays what the
  // false-fixed-point check compares (the step's is another draw's).
  std::array<double, 3> fixed_point_rms;
  for (int c = 0; c < 3; ++c) fixed_point_rms[c] = rms_percent(a[c].at);
  static const uint32_t kStepKeys[4][2] = {{0x9e3779b9u, 0x85ebca6bu}, {0xc2b2ae35u, 0x27d4eb2fu},
                                            {0x165667b1u, 0xd3a2646cu}, {0xfd7046c5u, 0xb55a4f09u}};
  // free_albedo: the steps' estimate free past albedo 1 (up to kFreeAlbedo). The fixed point stays
  // bounded: a thick medium's orders diverge past 1, and a wandering iterate may meet one; the
  // steps start at a converged estimate, and one step from the bound kills its censoring at first
  // order (a Newton step from any nearby start). A later step's Monte Carlo past 1 that diverges
  // ends the steps there (warned).
  bool steps_diverged = false;
  std::array<bool, 3> step_left{};  // a step that left the linear model's reach was not taken
  std::array<int, 3> steps_taken{};
  const bool free_steps = ft.free_albedo && ft.max_albedo == 1;
  if (free_steps && ft.independent_steps > 0) {
    fm.set_max_albedo(kFreeAlbedo);
    for (auto& q : a) q.lam = std::log(kFreeAlbedo);
  }
  for (int step = 0; step < ft.independent_steps && !steps_diverged; ++step) {
    const uint32_t value_seed = ft.seed ^ kStepKeys[step][0], slope_seed = ft.seed ^ kStepKeys[step][1];
    for (int c0 = 0; c0 < 3 && !steps_diverged; ++c0) {
      std::array<bool, 3> group{};
      bool first = true;
      for (int c = 0; c < 3; ++c) group[c] = photons[c] == photons[c0], first = first && !(group[c] && c < c0);
      if (!first) continue;
      std::array<Params, 3> x;
      std::array<std::string, 3> stopped;
      for (int c = 0; c < 3; ++c) x[c] = a[c].x, stopped[c] = a[c].stopped;
      if (ft.progress) ft.progress("full transport: the independent last step at " + std::to_string(photons[c0]) + " photons");
      try {
        fm.linearize_independent(x, group, photons[c0], value_seed, slope_seed);
      } catch (const DivergedError&) {  // not at the first step: it starts at the bounded fixed point
        steps_diverged = true;
        break;
      }
      const std::array<LmState, 3> before = a;
      run_lm(inner, a, group, ft.max_iterations, 1e-8, "independent last step", ft);
      // A step beyond the outer iteration's bound has left the linear model's reach (few photons:
      // at 2^14 on a dense 32^2 image binned to 192 pixels one ran -32 % in sigma to albedo 1.1,
      // from a fixed point already far off): the start stays.
      for (int c = 0; c < 3; ++c) {
        if (!group[c]) continue;
        if (std::abs(a[c].x.ls - x[c].ls) > kStepLs || std::abs(a[c].x.lb - x[c].lb) > kStepLb ||
            std::abs(a[c].x.t - x[c].t) > kStepT)
          a[c] = before[c], step_left[c] = true;
        else
          ++steps_taken[c];
      }
      const auto e = fm.inner_eval(std::array<Params, 3>{a[0].x, a[1].x, a[2].x}, group, true);
      for (int c = 0; c < 3; ++c)
        if (group[c]) a[c].at = e[c], a[c].stopped = stopped[c];
    }
  }

  for (int c = 0; c < 3; ++c) {
    ChannelResult& r = result.channels[c];
    const LmState& s = a[c];
    r.extinction = s.x.sigma();
    r.scattering = s.x.beta();
    r.g = s.x.g();
    r.iterations = s.iterations;
    r.stopped = s.stopped;
    r.rms_error_percent = rms_percent(s.at);
    r.outer_best_rms_percent = std::isfinite(s.best_rms) ? s.best_rms : 0;
    r.fixed_point_rms_percent = fixed_point_rms[c];
    r.independent_steps_taken = steps_taken[c];
    r.higher_order_share = s.at.share, r.higher_order_share_se = s.at.share_se;
    const bool at_bound = at_albedo_bound(s.x, s.lam);
    const EstimateCovariance ec = estimate_covariance(s, result.pixels_used);
    const Eigen::Matrix3d& mc = ec.mc;
    const Eigen::Matrix3d cov = ec.data + ec.mc;
    r.photons_per_evaluation = photons[c];
    const double jac[3] = {r.extinction, r.scattering, 1 - r.g * r.g};
    if (cov.allFinite()) {
      r.sd_extinction = jac[0] * std::sqrt(std::max(cov(0, 0), 0.0));
      r.sd_scattering = jac[1] * std::sqrt(std::max(cov(1, 1), 0.0));
      r.sd_g = jac[2] * std::sqrt(std::max(cov(2, 2), 0.0));
      r.sd_mc_extinction = jac[0] * std::sqrt(std::max(mc(0, 0), 0.0));
      r.sd_mc_scattering = jac[1] * std::sqrt(std::max(mc(1, 1), 0.0));
      r.sd_mc_g = jac[2] * std::sqrt(std::max(mc(2, 2), 0.0));
    }
    const std::string ch = kChannelName[c];
    // Near g = +-1 the camera's phase factor at a collision ranges over (1 + |g|)^2 / (1 - |g|)^2
    // (~10^4 at 0.98) and its relative variance per collision is (1 + g^2) / (1 - g^2)^3, so a rare
    // collision decides the tally, the batches miss how rare, and the error they report is too
    // small: top_batch_share (batch_share.h) looks for it.
    r.mc_top_batch_share = top_batch_share(s.at.H, s.at.mc_shifts);
    if (r.mc_top_batch_share > kTopBatchShare) {
      char buf[400];
      std::snprintf(buf, sizeof buf, "channel %s: one of the Monte Carlo's batches carries %.0f %% of the variance of its part of the "
                    "error (heavy-tailed, as near g = +-1 where a rare collision decides the higher orders; g here %.3f): the "
                    "reported error is too small and the estimate may be off by more; raise --photons", ch.c_str(),
                    100 * r.mc_top_batch_share, r.g);
      result.warnings.push_back(buf);
    }
    // A fixed point of the linearised map need not be the real cost's minimum: the iteration can
    // leave a point that fits far better (milk-like own-model seed 15: rms 0.57 % at sigma -1.1 %
    // left for 2.31 % at +7.8 %, reported converged; docs/FULL_TRANSPORT.md). Never above 1.014x
    // on the 45 channels of the 15-media report.
    const auto fits_worse_than = [&](const char* who_passed, double rms, const Params& x, const char* what_it_may_be) {
      if (!std::isfinite(rms) || !(fixed_point_rms[c] > kLeftBetter * rms)) return;
      char buf[400];
      std::snprintf(buf, sizeof buf, "channel %s: the estimate fits worse (rms %.3g %%) than a point %s passed (%.3g %% at sigma "
                    "%.5g, beta %.5g mm^-1, g %.4f): it may be %s, off by more than its error", ch.c_str(), fixed_point_rms[c],
                    who_passed, rms, x.sigma(), x.beta(), x.g(), what_it_may_be);
      result.warnings.push_back(buf);
    };
    fits_worse_than("the full-transport iteration", s.best_rms, s.best_x, "a false fixed point");
    // The same across the two starts: the losing start can have passed a point that fits far
    // better than where either ended (g -0.95 at albedo 0.9, 32^2, fit seed 11: rms 1.55 % near
    // the truth against the winner's 2.94 % at sigma 3x, g +0.90). Since the twentieth session a
    // third solve from that point usually mends it; this warns where that one too ends worse.
    fits_worse_than("the fit's other start", other_best_rms[c], other_best_x[c], "in the wrong basin");
    if (!noise_decides[c].empty()) result.warnings.push_back(noise_decides[c]);
    if (std::abs(r.g) >= kTestedG && s.at.share > kTestedShareAtG) {
      char buf[400];
      std::snprintf(buf, sizeof buf, "channel %s: g %.3f with %.0f %% of the light in higher orders: outside what the full "
                    "transport is tested accurate on (|g| >= %.2f only up to %.0f %%); there its estimate was measured up to "
                    "8 sd off with its error unwarned (docs/FULL_TRANSPORT.md, Hard cases)", ch.c_str(), r.g,
                    100 * s.at.share, kTestedG, 100 * kTestedShareAtG);
      result.warnings.push_back(buf);
    }
    // Not converged: on the 15-media report the worst failures stopped so (rms at the estimate
    // up to 8x the rms at the truth; docs/FULL_TRANSPORT.md).
    if (r.stopped == kPassedPoint)
      result.warnings.push_back("channel " + ch + ": the estimate is a point the fit's iteration passed, not where a solve "
                                "ended (it fitted better than their ends at 4x-16x the photons): the fixed point is not "
                                "found at these photons; more --photons");
    if (r.stopped == "iteration limit" || r.stopped == "outer iteration limit")
      result.warnings.push_back("channel " + ch + ": the full-transport iteration did not converge (" + r.stopped +
                                "): this channel's estimate and its error are not reliable");
    if (s.x.ls >= std::log(kSigmaHi) - 1e-9 || s.x.ls <= std::log(kSigmaLo) + 1e-9)
      result.warnings.push_back("channel " + ch + ": the extinction ran to the full-transport fit's bound (1e-5 .. 0.2 mm^-1)");
    // The model's Monte Carlo stops a path after max_bounces orders: in a medium thick and white
    // enough what is left then is missing from the model's higher orders, and the fit makes up
    // for it with a biased medium. In the paper's tank at albedo 1 (`dilute simulate`, 2^16
    // photons): at sigma 0.2 mm^-1 (the fit's bound) 0.023 % at g 0 but 1.67 % at g -0.9, 0.53 %
    // at sigma 0.18, g -0.9, 0.05 % at sigma 0.15 (kCappedWarnShare 0.1 %).
    const std::string capped = capped_warning(s.at.energy, ch[0],
                                              MonteCarloSettings{}.max_bounces, "the full model near the estimate");
    if (!capped.empty()) result.warnings.push_back(capped + ": the estimate is biased by it");
    if (step_left[c])
      result.warnings.push_back("channel " + ch + ": an independent last step ran beyond the outer iteration's step bound (the "
                                "linear model's reach; too few photons?): not taken - the estimate is the one before it, "
                                "and its error may be too small");
    const double bound = std::exp(s.lam);
    if (at_bound && s.lam == 0)
      result.warnings.push_back("channel " + ch + ": the albedo ran to its bound 1 (scattering = extinction): the extinction's "
                                "error is one-sided (it is at least the scattering; the data allow it above by about its error); "
                                "its errors are those of an estimate censored at the bound");
    else if (at_bound) {
      char buf[300];
      std::snprintf(buf, sizeof buf, "channel %s: the albedo ran to its bound %.3g: its errors are those of an estimate censored at "
                    "the bound", ch.c_str(), bound);
      result.warnings.push_back(buf);
    } else if (r.scattering > r.extinction) {
      char buf[500];
      std::snprintf(buf, sizeof buf, "channel %s: the albedo came out above 1 (scattering / extinction %.5f, scattering - extinction "
                    "%.3g mm^-1, extinction's sd %.3g): the estimate is left free past 1 so that a truth at albedo 1 is not "
                    "biased up; a medium's albedo is at most 1 (for rendering take scattering = extinction)", ch.c_str(),
                    r.scattering / r.extinction, r.scattering - r.extinction, r.sd_extinction);
      result.warnings.push_back(buf);
    }
  }
  if (steps_diverged)
    result.warnings.push_back("full transport: an independent last step's Monte Carlo diverged past albedo 1 (a medium too thick "
                              "for it): the estimate is the previous step's");
  if (target_missed) {
    char buf[200];
    std::snprintf(buf, sizeof buf, "full transport: --target-error %g %% not reached in every channel at --max-photons %.3g "
                  "(uncertainty.monte_carlo says how far)", ft.target_error_percent, double(ft.max_photons));
    result.warnings.push_back(buf);
  }
  result.warnings.push_back("full transport: the reported errors include the model's own Monte Carlo noise at each "
                            "channel's monte_carlo_photons_per_evaluation (uncertainty.monte_carlo); against the actual errors on all-orders photographs: "
                            "docs/FULL_TRANSPORT.md");
  result.evaluations = fm.evaluations();
  result.monte_carlo_photons = fm.photons_used();
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return result;
}

}  // namespace dilute::fit
