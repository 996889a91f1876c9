#include "full_model.h"

#include <cmath>
#include <string>

#include "radial_interpolation.h"

namespace dilute::fit::full {

namespace {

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

// The covariance of the mean of per-batch shifts.
Eigen::Matrix3d covariance_of_mean(const std::vector<Eigen::Vector3d>& shift) {
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  const double n = double(shift.size());
  if (n < 2) return cov;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& v : shift) mean += v / n;
  for (const auto& v : shift) cov += (v - mean) * (v - mean).transpose() / ((n - 1) * n);
  return cov;
}

}  // namespace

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

FullModel::FullModel(vk::Context& ctx, const Scene& scene, Precision precision, const RgbImage& image, const std::vector<uint8_t>& mask,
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

MonteCarloSettings FullModel::mc_settings(uint64_t photons) const {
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

std::vector<MonteCarloProfile> FullModel::simulate(const std::vector<SweepMedium>& media, uint64_t photons, bool tangents) {
  return simulate(media, photons, tangents, ft_.seed);
}

std::vector<MonteCarloProfile> FullModel::simulate(const std::vector<SweepMedium>& media, uint64_t photons, bool tangents, uint32_t seed) {
  photons_used_ += photons * media.size();
  MonteCarloSettings s = mc_settings(photons);
  s.seed = seed;
  s.tangents = tangents;
  return run_monte_carlo_sweep(ctx_, scene_, media, s);
}

void FullModel::render_unit(const std::array<double, 3>& sigma, const std::array<double, 3>& g, RgbImage& out) {
  Medium m;
  for (int c = 0; c < 3; ++c) m.extinction[c] = m.scattering[c] = sigma[c], m.g[c] = g[c];
  single_->set_medium(m);
  single_->render(EvalPath::Auto, out);
  for (int c = 0; c < 3; ++c)
    for (float& v : out.channel[c]) v = float(v / sigma[c]);
}

void FullModel::linearize(const std::array<Params, 3>& x0, const std::array<Params, 3>& ref, const std::array<bool, 3>& active,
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

void FullModel::spread_over_pixels(Linear& L, int h, const std::vector<double>& value, const std::array<std::vector<double>, 4>& tangent) const {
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

void FullModel::spread_value_over_pixels(Linear& L, int h, const std::vector<double>& value) const {
  const size_t n = geo_.index.size();
  L.M0[h].resize(n);
  for (size_t i = 0; i < n; ++i) L.M0[h][i] = interpolate_log_log(value[geo_.k0[i]], value[geo_.k0[i] + 1], geo_.t[i]);
}

void FullModel::set_value(Linear& L, const Params& x0, const MonteCarloProfile& p, double scale) {
  L.x0 = x0;
  L.m0 = p.radiance[1];
  L.se = p.std_error[1];
  L.batches = p.batch_multiple;
  for (auto& v : L.slope) v.clear();
  for (auto& v : L.slope_batches) v.clear();
  L.energy = static_cast<const MonteCarloEnergy&>(p);
  for (double& v : L.m0) v *= scale;
  for (double& v : L.se) v *= scale;
  for (auto& bm : L.batches)
    for (double& v : bm) v *= scale;
}

void FullModel::linearize_independent(const std::array<Params, 3>& x0, const std::array<bool, 3>& active, uint64_t photons,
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
    for (int h = 0; h < 2; ++h) spread_over_pixels(L, h, v[h], d);
    L.slope = d;
    for (int j = 0; j < 3; ++j) {
      L.slope_batches[j] = slope[4 * next + 1 + j].batch_multiple;
      for (auto& bm : L.slope_batches[j])
        for (double& q : bm) q *= scale_[c];
    }
    ++next;
    L.valid = true;
  }
}

std::array<ChannelEval, 3> FullModel::inner_eval(const std::array<Params, 3>& x, const std::array<bool, 3>& active, bool mc_noise,
                                                 bool jacobian, bool cost_noise) {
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
    // An independent step's slope noise (ChannelEval::mc_slope): per bin how its three slopes
    // shift the right side.
    const bool slope_noise = mc_noise && jacobian && !L.slope_batches[0].empty();
    std::vector<Eigen::Matrix3d> cs(slope_noise ? kBins : 0, Eigen::Matrix3d::Zero());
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
      if (slope_noise) {
        // Both halves go with the one slope: a change dM' of it moves the right side by
        // w (rm dM' - Jbar (dM' . dp)) = A dM'.
        // (The slope's own value moves dM too, through the interpolation's weights: that term
        // changed the reported slope noise in its third digit in its test; left out.)
        const int k0 = geo_.k0[i];
        double d0, d1;
        interpolate_log_log(L.slope[0][k0], L.slope[0][k0 + 1], geo_.t[i], &d0, &d1);
        const Eigen::Matrix3d A = w * (rm * Eigen::Matrix3d::Identity() - Jbar * dp.transpose());
        cs[k0] += d0 * A, cs[k0 + 1] += d1 * A;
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
    if (slope_noise) {  // independent of the value's draws: the covariances add
      e.mc_slope = slope_batch_covariance(cs, L);
      e.mc += e.mc_slope;
    }
    if (cost_noise) e.cost_noise = cost_noise_of_batches(gr, qd, qo, L.batches);
  }
  return out;
}

void FullModel::linearize_value(const std::array<Params, 3>& x0, const std::array<bool, 3>& active, uint64_t photons) {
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

const FullModel::GridNode* FullModel::best_node(const std::vector<GridNode>& nodes, const std::function<bool(double)>& admit) {
  const GridNode* best = nullptr;
  for (const GridNode& n : nodes)
    if (admit(n.x.g()) && (!best || n.cost < best->cost)) best = &n;
  return best;
}

FullModel::Start FullModel::best_of_each_sign(const Grid& grid) {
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

FullModel::Grid FullModel::grid_search_each(const std::array<std::vector<double>, 3>& sigmas, const std::array<std::vector<double>, 3>& gs,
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

FullModel::Grid FullModel::grid_search(const std::array<std::vector<double>, 3>& sigmas, const std::array<std::vector<double>, 3>& gs,
                                       uint64_t photons) {
  std::array<std::vector<std::pair<double, double>>, 3> sg;
  for (int c = 0; c < 3; ++c)
    for (double s : sigmas[c])
      for (double g : gs[c]) sg[c].push_back({s, g});
  return grid_search(sg, photons);
}

FullModel::Grid FullModel::grid_search(const std::array<std::vector<std::pair<double, double>>, 3>& sgs, uint64_t photons) {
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

FullModel::Start FullModel::grid_start() {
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

Eigen::Matrix3d FullModel::batch_covariance(const std::vector<Eigen::Vector3d>& gb, const std::vector<std::vector<double>>& batches,
                                            const std::vector<double>& m, std::vector<Eigen::Vector3d>& shift) {
  shift.clear();
  for (const auto& bm : batches) {
    if (bm.empty()) continue;
    Eigen::Vector3d v = Eigen::Vector3d::Zero();
    for (int b = 0; b < kBins; ++b) v += gb[b] * (bm[b] - m[b]);
    shift.push_back(v);
  }
  return covariance_of_mean(shift);
}

Eigen::Matrix3d FullModel::slope_batch_covariance(const std::vector<Eigen::Matrix3d>& cs, const Linear& L) {
  std::vector<Eigen::Vector3d> shift;
  for (size_t k = 0; k < L.slope_batches[0].size(); ++k) {
    bool full = true;
    for (const auto& sb : L.slope_batches) full = full && k < sb.size() && sb[k].size() == size_t(kBins);
    if (!full) continue;
    Eigen::Vector3d v = Eigen::Vector3d::Zero();
    for (int b = 0; b < kBins; ++b)
      v += cs[b] * Eigen::Vector3d(L.slope_batches[0][k][b] - L.slope[1][b], L.slope_batches[1][k][b] - L.slope[2][b],
                                   L.slope_batches[2][k][b] - L.slope[3][b]);
    shift.push_back(v);
  }
  return covariance_of_mean(shift);
}

}  // namespace dilute::fit::full
