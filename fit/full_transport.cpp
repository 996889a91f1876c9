#include "full_transport.h"

#include <Eigen/Dense>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <optional>
#include <vector>

#include "errors.h"
#include "full_inner_solve.h"
#include "full_model.h"
#include "full_outer_solve.h"
#include "full_report.h"
#include "monte_carlo.h"
#include "pixel_binning.h"
#include "radial_interpolation.h"

namespace dilute::fit {

using namespace full;

namespace {

// How far past albedo 1 the independent steps' estimate may go (FullTransportOptions::free_albedo):
// several of its errors at 2^21 photons on the milks, where it was measured (docs/FULL_TRANSPORT.md).
constexpr double kFreeAlbedo = 1.1;
// A third solve where the two starts' winner ends fitting worse than this times the better of
// the two starts' best full-photon points (both rms, %).
constexpr double kSolveAgain = 1.2;

// The photograph in the fit's blocks, or nothing where its used pixels fit ft.max_pixels.
std::optional<BinnedImage> binned_for_fit(const Scene& scene, const RgbImage& image, const std::vector<uint8_t>& mask,
                                          const FullTransportOptions& ft) {
  if (ft.max_pixels < 16) throw Error(kExitUsage, "the full-transport fit needs max_pixels >= 16");
  const size_t used = size_t(std::count_if(mask.begin(), mask.end(), [](uint8_t m) { return m != 0; }));
  const int k = binning_factor(used, ft.max_pixels);
  if (k == 1) return std::nullopt;
  return bin_pixels(scene, image, mask, k);
}


// What the independent last steps did (FullTransportOptions::independent_steps).
struct IndependentSteps {
  bool diverged = false;       // a later step's Monte Carlo diverged past albedo 1: the estimate is the step before
  std::array<bool, 3> left{};  // a step that left the linear model's reach was not taken
  std::array<int, 3> taken{};
};

// The independent last steps from the fixed point `a` (each channel at its photons: the channels
// refitted at more photons step at theirs).
IndependentSteps take_independent_steps(FullModel& fm, const OuterSolve& outer, std::array<LmState, 3>& a,
                                        const std::array<uint64_t, 3>& photons, const FullTransportOptions& ft) {
  static const uint32_t kStepKeys[4][2] = {{0x9e3779b9u, 0x85ebca6bu}, {0xc2b2ae35u, 0x27d4eb2fu},
                                            {0x165667b1u, 0xd3a2646cu}, {0xfd7046c5u, 0xb55a4f09u}};
  // free_albedo: the steps' estimate free past albedo 1 (up to kFreeAlbedo). The fixed point stays
  // bounded: a thick medium's orders diverge past 1, and a wandering iterate may meet one; the
  // steps start at a converged estimate, and one step from the bound kills its censoring at first
  // order (a Newton step from any nearby start). A later step's Monte Carlo past 1 that diverges
  // ends the steps there (warned).
  IndependentSteps done;
  const bool free_steps = ft.free_albedo && ft.max_albedo == 1;
  if (free_steps && ft.independent_steps > 0) {
    fm.set_max_albedo(kFreeAlbedo);
    for (auto& q : a) q.lam = std::log(kFreeAlbedo);
  }
  for (int step = 0; step < ft.independent_steps && !done.diverged; ++step) {
    const uint32_t value_seed = ft.seed ^ kStepKeys[step][0], slope_seed = ft.seed ^ kStepKeys[step][1];
    for (int c0 = 0; c0 < 3 && !done.diverged; ++c0) {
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
        done.diverged = true;
        break;
      }
      const std::array<LmState, 3> before = a;
      run_lm(outer.inner(), a, group, ft.max_iterations, 1e-8, "independent last step", ft);
      // A step beyond the outer iteration's bound has left the linear model's reach (few photons:
      // at 2^14 on a dense 32^2 image binned to 192 pixels one ran -32 % in sigma to albedo 1.1,
      // from a fixed point already far off): the start stays.
      for (int c = 0; c < 3; ++c) {
        if (!group[c]) continue;
        if (std::abs(a[c].x.ls - x[c].ls) > kStepLs || std::abs(a[c].x.lb - x[c].lb) > kStepLb ||
            std::abs(a[c].x.t - x[c].t) > kStepT)
          a[c] = before[c], done.left[c] = true;
        else
          ++done.taken[c];
      }
      const auto e = fm.inner_eval(std::array<Params, 3>{a[0].x, a[1].x, a[2].x}, group, true);
      for (int c = 0; c < 3; ++c)
        if (group[c]) a[c].at = e[c], a[c].stopped = stopped[c];
    }
  }

  return done;
}

// --target-error: each channel whose Monte Carlo error is above the target, refitted from its
// estimate at the photons that error asks for ((sd / target)^2, 1.2x for the batch estimate's
// own scatter, as a power of 2); `photons` each channel's photons then. Whether the target was
// missed in any channel (at --max-photons, or a refit that fitted worse kept its start, warned).
bool refit_to_target_error(OuterSolve& outer, std::array<LmState, 3>& a, std::array<uint64_t, 3>& photons,
                           const FullTransportOptions& ft, size_t pixels, std::vector<std::string>& warnings) {
  bool target_missed = false;
  std::array<bool, 3> refit_worse{};  // a refit that fitted worse than its start: kept the start
  for (;;) {
    std::array<bool, 3> more{};
    bool any = false;
    uint64_t next = 0;
    for (int c = 0; c < 3; ++c) {
      if (refit_worse[c]) {
        target_missed = true;
        continue;
      }
      const Eigen::Matrix3d mc = estimate_covariance(a[c], pixels).mc;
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
    outer.solve(a, more, "target error", next, 0, true);
    outer.final_eval(a, more, next);
    // The refit should fit at least as well as its start does at the same photons. Where it
    // fits worse it ran to another fixed point: beer's B channel at 2^26 went to rms 1.40 %
    // (beta +141 %, 12 sd) from a start that fits to 0.93 % there (docs/FULL_TRANSPORT.md).
    // Then the start stays, with its own photons' errors, and says so. (Its rms at its own,
    // fewer photons - 3.3 % - is no guide: the model's noise is in it.) One Monte Carlo at
    // the new photons more per refit: ~14 % of a beer fit's time. The start is sampled in
    // itself there: its own reference may have been left far behind (the refit's follows it).
    std::array<LmState, 3> start_there = before;
    for (auto& q : start_there) q.has_ref = false;
    outer.final_eval(start_there, more, next);
    for (int c = 0; c < 3; ++c) {
      if (!more[c] || !(start_there[c].at.mean_cost < a[c].at.mean_cost)) continue;
      char buf[400];
      std::snprintf(buf, sizeof buf, "channel %s: the refit at %.3g photons ran to a worse fit (rms %.3g %% against %.3g %% at "
                    "its start, both at those photons): the estimate at %.3g photons is kept, with its errors",
                    kChannelName[c], double(next), rms_percent(a[c].at), rms_percent(start_there[c].at), double(photons_before[c]));
      warnings.push_back(buf);
      a[c] = before[c], photons[c] = photons_before[c], refit_worse[c] = true;
    }
  }
  return target_missed;
}

// What the starts' solves leave (solve_from_starts): per channel the winner, its real cost at
// ft.photons, and the losing start's best full-photon iterate (rms %, where; HUGE_VAL: none) for
// the wrong-basin warning.
struct StartsEnd {
  std::array<LmState, 3> a;
  std::array<double, 3> other_best_rms{HUGE_VAL, HUGE_VAL, HUGE_VAL};
  std::array<Params, 3> other_best_x;
};

// The starts' solves, the real cost at their ends and their comparisons (full_outer_solve.h),
// then a third solve from a start's best point where the winner fits plainly worse than it.
StartsEnd solve_from_starts(OuterSolve& outer, const FullModel::Start& start, const FullTransportOptions& ft) {
  StartsEnd end;
  std::array<LmState, 3>& a = end.a;
  std::array<LmState, 3> b;
  std::array<double, 3>& other_best_rms = end.other_best_rms;
  std::array<double, 3> other_best_cross_rms{HUGE_VAL, HUGE_VAL, HUGE_VAL};
  std::array<Params, 3>& other_best_x = end.other_best_x;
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
    outer.solve(a, all, "best start", ft.photons, 3, false);
  if (any_second) {
    std::array<double, 3> worse;
    for (int c = 0; c < 3; ++c) worse[c] = kAbandonRms * a[c].best_rms;
    outer.solve(b, second, "other sign of g", ft.photons, 3, false, &worse);
    std::array<bool, 3> kept = second;
    for (int c = 0; c < 3; ++c) kept[c] = second[c] && !b[c].abandoned;
    if (std::any_of(kept.begin(), kept.end(), [](bool k) { return k; })) {  // none: nothing to compare (or simulate)
      outer.final_eval(a, kept, ft.photons);
      outer.final_eval(b, kept, ft.photons);
    }
    const std::array<bool, 3> b_wins = outer.decide(a, b, kept);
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
      outer.final_eval(candidate, probe, ft.photons);
      // Its warning where the two orders still disagree stands unless a later comparison of the
      // same channel settles it; a probe that the winner wins cleanly leaves the earlier one.
      const std::array<std::string, 3> before = outer.noise_decides;
      const std::array<bool, 3> candidate_wins = outer.decide(a, candidate, probe, probe);
      for (int c = 0; c < 3; ++c) {
        if (probe[c] && candidate_wins[c]) probe_warning[c] = outer.noise_decides[c];
        if (probe[c] && !candidate_wins[c] && outer.noise_decides[c].empty()) outer.noise_decides[c] = before[c];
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
      outer.solve(third, again, "a start's best point", ft.photons, 0, false);
      outer.final_eval(third, again, ft.photons);
      for (int c = 0; c < 3; ++c)
        if (again[c]) outer.noise_decides[c].clear();  // the comparison that decides now is the next
      // A best point that won is compared with the third solve's end at the higher photons too
      // (it is sampled in itself, the end in its reference); its own warning stands where this
      // comparison raises none.
      const std::array<bool, 3> third_wins = outer.decide(a, third, again, probe_won);
      for (int c = 0; c < 3; ++c)
        if (probe_won[c] && outer.noise_decides[c].empty()) outer.noise_decides[c] = probe_warning[c];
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
  if (std::any_of(rest.begin(), rest.end(), [](bool r) { return r; })) outer.final_eval(a, rest, ft.photons);
  return end;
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
  // The starts' solves, the real cost at their ends and their comparisons (full_outer_solve.h).
  OuterSolve outer(fm, ft);
  StartsEnd ends = solve_from_starts(outer, start, ft);
  std::array<LmState, 3>& a = ends.a;
  std::array<uint64_t, 3> photons{ft.photons, ft.photons, ft.photons};
  const bool target_missed = ft.target_error_percent > 0 && refit_to_target_error(outer, a, photons, ft, result.pixels_used, result.warnings);

  // The independent last steps (FullTransportOptions::independent_steps), per photon count (the
  // channels refitted at more photons step at theirs). The fixed point's own rms stays what the
  // false-fixed-point check compares (the step's is another draw's).
  std::array<double, 3> fixed_point_rms;
  for (int c = 0; c < 3; ++c) fixed_point_rms[c] = rms_percent(a[c].at);
  const IndependentSteps steps = take_independent_steps(fm, outer, a, photons, ft);
  for (int c = 0; c < 3; ++c) {
    ChannelEnd e;
    e.fixed_point_rms = fixed_point_rms[c], e.photons = photons[c], e.steps_taken = steps.taken[c], e.step_left = steps.left[c];
    e.other_best_rms = ends.other_best_rms[c], e.other_best_x = ends.other_best_x[c], e.noise_decides = outer.noise_decides[c];
    report_channel(c, a[c], e, result.pixels_used, result.channels[c], result.warnings);
  }
  if (steps.diverged)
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
