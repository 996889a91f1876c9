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
#include "full_inner_solve.h"
#include "full_model.h"
#include "monte_carlo.h"
#include "pixel_binning.h"
#include "radial_interpolation.h"

namespace dilute::fit {

using namespace full;

namespace {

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
constexpr int kMaxOuter = 20;  // outer iterations (Monte Carlo linearisations) per start
constexpr int kAnderson = 3;   // the outer iteration's Anderson acceleration: secants kept
constexpr uint64_t kMaxPhotons = uint64_t(1) << 31;  // per medium and evaluation (the CLI's range)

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
