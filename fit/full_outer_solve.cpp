#include "full_outer_solve.h"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <optional>

#include "cost_comparison.h"

namespace dilute::fit::full {

namespace {

// At most kMaxReferences moves per start: the cap is against a random walk of the reference at
// the fixed point (OuterSolve::solve), not against the approach to it, so a move while the iterate travels
// (its last outer step, plain or Anderson's, at the step's bound) does not count. Wine R at
// 2^21, started 14x low in sigma, had spent its five moves on the way up and stopped at the
// outer limit at sigma -4.8 %, its reference frozen at a quarter of the truth's sigma. Counting
// an Anderson jump as travel can follow it to a bad point (the float32 hard case at 2^16, fit
// seed 18: a reference at rms 89 %, a fixed point at sigma +58 %, warned only as a false fixed
// point); the plain step alone as travel failed seed 8 as badly (docs/FULL_TRANSPORT.md,
// "A far start").
constexpr int kMaxReferences = 5;
// In a --target-error refit (`follow`, full_outer_solve.h) the reference keeps following the iterate: once
// more where the iteration settles farther than kRefMove from a spent reference, or where it has
// left it by kRunaway, at most kMaxRecentres times.
constexpr int kMaxRecentres = 3;
constexpr double kRunaway = 3 * kRefMove;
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
constexpr int kMaxOuter = 20;  // outer iterations (Monte Carlo linearisations) per start
constexpr int kAnderson = 3;   // the outer iteration's Anderson acceleration: secants kept

// Where the comparison was decided at kSettleFirst x: how plainly (`most`: the higher count).
std::string further_note(double z, double most) {
  char buf[120];
  std::snprintf(buf, sizeof buf, " (decided there: the difference at %.3g photons predicted at %.1f standard errors)", most, z);
  return std::string(buf);
}

}  // namespace

Eigen::Vector3d anderson_step(const std::vector<Eigen::Vector3d>& xs, const std::vector<Eigen::Vector3d>& fs) {
  const int m = int(xs.size()) - 1;
  Eigen::MatrixXd dX(3, m), dF(3, m);
  for (int j = 0; j < m; ++j) dX.col(j) = xs[j + 1] - xs[j], dF.col(j) = fs[j + 1] - fs[j];
  const Eigen::VectorXd gamma = dF.colPivHouseholderQr().solve(fs.back());
  return xs.back() + fs.back() - (dX + dF) * gamma;
}

OuterSolve::OuterSolve(FullModel& fm, const FullTransportOptions& ft)
    : fm_(fm), ft_(ft), coarse_(std::max(ft.photons / 8, std::min<uint64_t>(ft.photons, uint64_t(1) << 16))) {
  inner_ = [this](const std::array<Params, 3>& x, const std::array<bool, 3>& act, bool jacobian) {
    return fm_.inner_eval(x, act, false, jacobian);
  };
}

void OuterSolve::solve(std::array<LmState, 3>& st, const std::array<bool, 3>& active, const std::string& label, uint64_t photons,
                       int coarse_outers, bool follow, const std::array<double, 3>* abandon_above) {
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
      // see `follow` in full_outer_solve.h.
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
    fm_.linearize(x, ref, live, outer < coarse_outers ? coarse_ : photons);
    run_lm(inner_, st, live, ft_.max_iterations, 1e-8, label + ", outer " + std::to_string(outer + 1), ft_);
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
        if (ft_.progress) {
          char buf[300];
          std::snprintf(buf, sizeof buf, "full transport, %s, channel %s: abandoned at sigma %.5g beta %.5g g %.5f (outer %d), rms %.3f %% "
                        "(inner %.3f %%) against the first start's %.3f %%", label.c_str(), kChannelName[c], x[c].sigma(),
                        x[c].beta(), x[c].g(), outer + 1, st[c].x_rms, rms_percent(st[c].at), (*abandon_above)[c] / kAbandonRms);
          ft_.progress(buf);
        }
        continue;
      }
      if (ft_.progress) {
        char buf[400];
        std::snprintf(buf, sizeof buf, "full transport, %s, outer %d, channel %s: from sigma %.5g beta %.5g g %.5f to sigma %.5g "
                      "beta %.5g g %.5f (reference %d: sigma %.5g g %.5f), rms %.3f %% there (%.3f %% without the model's noise), inner rms %.3f %% (%s)", label.c_str(), outer + 1,
                      kChannelName[c], x[c].sigma(), x[c].beta(), x[c].g(), y.sigma(), y.beta(), y.g(), st[c].references,
                      ref[c].sigma(), ref[c].g(), st[c].x_rms, st[c].x_cross_rms, rms_percent(st[c].at), st[c].stopped.c_str());
        ft_.progress(buf);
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
      if (hx[c].size() < 2) continue;
      const Eigen::Vector3d next = anderson_step(hx[c], hf[c]), d = next - xv;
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
}

void OuterSolve::final_eval(std::array<LmState, 3>& st, const std::array<bool, 3>& active, uint64_t photons) {
  std::array<Params, 3> x, ref;
  for (int c = 0; c < 3; ++c) x[c] = st[c].x, ref[c] = st[c].has_ref ? st[c].ref : st[c].x;
  fm_.linearize(x, ref, active, photons);
  const auto e = fm_.inner_eval(x, active, true);
  for (int c = 0; c < 3; ++c)
    if (active[c]) st[c].at = e[c];
}

void OuterSolve::settle_eval(std::array<LmState, 3>& st, const std::array<bool, 3>& active, uint64_t photons) {
  std::array<bool, 3> need{};
  bool any = false;
  for (int c = 0; c < 3; ++c) {
    if (!active[c]) continue;
    need[c] = true;
    for (const auto& [n, p, e] : settled_evals_[c])
      if (n == photons && p.ls == st[c].x.ls && p.lb == st[c].x.lb && p.t == st[c].x.t) st[c].at = e, need[c] = false;
    any = any || need[c];
  }
  if (!any) return;
  std::array<Params, 3> x;
  for (int c = 0; c < 3; ++c) x[c] = st[c].x;
  fm_.linearize_value(x, need, photons);
  const auto e = fm_.inner_eval(x, need, false, false, true);
  for (int c = 0; c < 3; ++c)
    if (need[c]) st[c].at = e[c], settled_evals_[c].emplace_back(photons, st[c].x, st[c].at);
}

std::array<bool, 3> OuterSolve::decide(const std::array<LmState, 3>& x, const std::array<LmState, 3>& y,
                                       const std::array<bool, 3>& active, const std::array<bool, 3>& force) {
  std::array<bool, 3> y_wins{}, settle{};
  bool any = false;
  for (int c = 0; c < 3; ++c) {
    if (!active[c]) continue;
    y_wins[c] = y[c].at.mean_cost < x[c].at.mean_cost;
    const bool apart = std::abs(x[c].x.ls - y[c].x.ls) > kApartBasins || std::abs(x[c].x.t - y[c].x.t) > kApartBasins;
    settle[c] = ft_.settle_basins &&
                (force[c] || (apart && (settled_[c] || (y[c].at.cross_cost < x[c].at.cross_cost) != y_wins[c])));
    any = any || settle[c];
  }
  if (!any) return y_wins;
  const uint64_t first = std::min<uint64_t>(kMaxPhotons, kSettleFirst * ft_.photons);
  const uint64_t most = std::min<uint64_t>(kMaxPhotons, kSettlePhotons * ft_.photons);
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
    settled_[c] = true;
    y_wins[c] = ys[c].at.mean_cost < xs[c].at.mean_cost;
    const LmState &w = y_wins[c] ? ys[c] : xs[c], &l = y_wins[c] ? xs[c] : ys[c];
    const bool still = (l.at.cross_cost < w.at.cross_cost);
    char buf[700];
    std::snprintf(buf, sizeof buf, "channel %s: two ends apart (sigma %.5g mm^-1, g %.4f: rms %.3g %%, %.3g %% without "
                  "the model's noise; sigma %.5g mm^-1, g %.4f: %.3g %%, %.3g %%) at %.3g photons; at %.3g photons, each "
                  "sampled in itself: %.3g %% (%.3g %%) and %.3g %% (%.3g %%)%s", kChannelName[c], x[c].x.sigma(), x[c].x.g(),
                  rms_percent(x[c].at), cross_rms_percent(x[c].at), y[c].x.sigma(), y[c].x.g(), rms_percent(y[c].at),
                  cross_rms_percent(y[c].at), double(ft_.photons), double(more[c]), rms_percent(xs[c].at), cross_rms_percent(xs[c].at),
                  rms_percent(ys[c].at), cross_rms_percent(ys[c].at), more[c] < most ? further_note(z[c], double(most)).c_str() : "");
    if (ft_.progress) ft_.progress(std::string("full transport, ") + buf);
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
}

}  // namespace dilute::fit::full
