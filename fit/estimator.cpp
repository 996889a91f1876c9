#include "estimator.h"

#include <functional>

#include <Eigen/Dense>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <optional>

#include "errors.h"
#include "nelder_mead.h"
#include "profile_plot.h"

namespace dilute::fit {

const char* method_name(Method m) {
  switch (m) {
    case Method::LevenbergMarquardt: return "lm";
    case Method::NelderMead: return "nelder-mead";
    case Method::Paper: return "paper";
  }
  return "?";
}

const char* weighting_name(Weighting w) {
  switch (w) {
    case Weighting::Uniform: return "uniform";
    case Weighting::Poisson: return "poisson";
    case Weighting::Relative: return "relative";
  }
  return "?";
}

Medium start_medium(const FitOptions& o, const Scene& scene) {
  if (o.start) return *o.start;
  if (scene.medium) return *scene.medium;
  return Medium{{0.01, 0.01, 0.01}, {0.01, 0.01, 0.01}, {0.5, 0.5, 0.5}};
}

namespace {

const char* kChannelName[3] = {"R", "G", "B"};
constexpr double kSigmaMin = 1e-7, kSigmaMax = 10, kAtanhMax = 5;  // |g| <= 0.99991

// Optimiser coordinates: s = log sigma, t = atanh g (constraints hold by construction).
struct Shape {
  double s, t;
  // exp(log(10)) can round above 10, which the medium's validation refuses: clamp once more.
  double sigma() const { return std::min(std::exp(s), kSigmaMax); }
  double g() const { return std::tanh(t); }
};

Shape clamp(Shape x) {
  x.s = std::clamp(x.s, std::log(kSigmaMin), std::log(kSigmaMax));
  x.t = std::clamp(x.t, -kAtanhMax, kAtanhMax);
  return x;
}

// Evaluates the three channels at once: beta, sigma, g per channel -> sums.
class Evaluator {
 public:
  Evaluator(ForwardModel& model, Weighting w, double floor, bool need_max, bool derivatives)
      : model_(model), weighting_(w), floor_(floor), need_max_(need_max), derivatives_(derivatives) {}
  // derivatives: the sums in sigma and g too (LM's steps, the final covariance); a simplex
  // reads only EE, ER, RR (and max R), so its evaluations go without them.
  std::array<ChannelSums, 3> operator()(const std::array<Shape, 3>& x, const Rgb& beta) {
    return evaluate(x, beta, derivatives_);
  }
  std::array<ChannelSums, 3> evaluate(const std::array<Shape, 3>& x, const Rgb& beta, bool derivatives) {
    Medium m;
    for (int c = 0; c < 3; ++c) {
      m.extinction[c] = x[c].sigma();
      m.scattering[c] = std::min(beta[c], m.extinction[c]);  // the model is linear in beta; only R is used
      m.g[c] = x[c].g();
    }
    model_.set_medium(shape_only(m));
    ++evaluations;
    return model_.reduce(weighting_, floor_, need_max_, derivatives);
  }
  // The weight model mu = beta R at the current estimate (IRLS round).
  void reweight(const std::array<Shape, 3>& x, const Rgb& beta) {
    Medium m;
    for (int c = 0; c < 3; ++c) m.extinction[c] = x[c].sigma(), m.scattering[c] = beta[c], m.g[c] = x[c].g();
    model_.set_medium(m, /*validate=*/false);  // an estimate may have beta slightly above sigma
    model_.update_weight_model();
  }
  int evaluations = 0;

 private:
  static Medium shape_only(Medium m) {
    for (int c = 0; c < 3; ++c) m.scattering[c] = m.extinction[c];  // R is per unit beta: beta is unused by reduce
    return m;
  }
  ForwardModel& model_;
  Weighting weighting_;
  double floor_;
  bool need_max_;  // the paper's objective normalises by max R: every pixel is visited
  bool derivatives_;
};

double cost(const ChannelSums& s, double beta) { return s.EE - 2 * beta * s.ER + beta * beta * s.RR; }

// The cost at the best beta for the shape (beta = ER / RR): what is left of the data's energy.
double projected_cost(const ChannelSums& s) { return s.RR > 0 ? s.EE - s.ER * s.ER / s.RR : HUGE_VAL; }

// J^T W J and J^T W r in (log beta, log sigma, atanh g) at the sums' point.
void normal_equations(const ChannelSums& s, double beta, Shape x, Eigen::Matrix3d& A, Eigen::Vector3d& b) {
  const double sig = x.sigma(), dg = 1 - x.g() * x.g();
  const double f[3] = {beta, beta * sig, beta * dg};  // d(beta R)/d theta = f_i * (R, Rs, Rg)_i
  const double RR[3][3] = {{s.RR, s.RRs, s.RRg}, {s.RRs, s.RsRs, s.RsRg}, {s.RRg, s.RsRg, s.RgRg}};
  const double ER[3] = {s.ER, s.ERs, s.ERg};
  const double RRb[3] = {s.RR, s.RRs, s.RRg};
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) A(i, j) = f[i] * f[j] * RR[i][j];
    b(i) = f[i] * (ER[i] - beta * RRb[i]);
  }
}

struct ChannelState {
  Shape x{}, trial{};
  double beta = 0, cost = 0, lambda = 1e-3;
  Eigen::Matrix2d A = Eigen::Matrix2d::Zero();  // reduced normal equations in (log sigma, atanh g), beta eliminated
  Eigen::Vector2d b = Eigen::Vector2d::Zero();
  bool done = false;
  int iterations = 0;
  std::string stopped;
};

// Variable projection: beta* = ER / RR at every point, and the Gauss-Newton system for
// (log sigma, atanh g) is the Schur complement of the full 3 x 3 one (Kaufman's Jacobian).
// Eliminating the linear parameter removes the beta-sigma valley that a joint step zigzags in.
double project(const ChannelSums& s, Shape x, double& beta, Eigen::Matrix2d& A2, Eigen::Vector2d& b2) {
  beta = s.RR > 0 ? s.ER / s.RR : 0;
  Eigen::Matrix3d A;
  Eigen::Vector3d b;
  normal_equations(s, beta, x, A, b);
  A2 = A.block<2, 2>(1, 1) - A.block<2, 1>(1, 0) * A.block<1, 2>(0, 1) / A(0, 0);
  b2 = b.segment<2>(1) - A.block<2, 1>(1, 0) * b(0) / A(0, 0);
  return s.EE - beta * s.ER;
}

void propose(ChannelState& st) {
  Eigen::Matrix2d M = st.A;
  for (int i = 0; i < 2; ++i) M(i, i) += st.lambda * std::max(st.A(i, i), 1e-300);
  Eigen::Vector2d d = M.ldlt().solve(st.b);
  if (!d.allFinite()) d.setZero();
  st.trial = clamp({st.x.s + std::clamp(d(0), -2.0, 2.0), st.x.t + std::clamp(d(1), -2.0, 2.0)});
}

// Levenberg-Marquardt, the three channels in lockstep (one device evaluation per step).
void run_lm(Evaluator& eval, std::array<ChannelState, 3>& st, const FitOptions& o) {
  std::array<Shape, 3> at;
  const Rgb unit{1, 1, 1};
  for (int c = 0; c < 3; ++c) at[c] = st[c].x;
  auto sums = eval(at, unit);
  for (int c = 0; c < 3; ++c) {
    st[c].cost = project(sums[c], st[c].x, st[c].beta, st[c].A, st[c].b);
    st[c].lambda = 1e-3;
    st[c].done = false;
    propose(st[c]);
  }
  for (int it = 0; it < o.max_iterations; ++it) {
    bool any = false;
    for (int c = 0; c < 3; ++c) {
      at[c] = st[c].done ? st[c].x : st[c].trial;
      any = any || !st[c].done;
    }
    if (!any) break;
    sums = eval(at, unit);
    for (int c = 0; c < 3; ++c) {
      ChannelState& s = st[c];
      if (s.done) continue;
      ++s.iterations;
      double beta;
      Eigen::Matrix2d A;
      Eigen::Vector2d b;
      const double trial_cost = project(sums[c], s.trial, beta, A, b);
      const double step = std::max(std::abs(s.trial.s - s.x.s), std::abs(s.trial.t - s.x.t));
      if (trial_cost <= s.cost) {
        s.x = s.trial, s.beta = beta, s.cost = trial_cost, s.A = A, s.b = b;
        s.lambda = std::max(s.lambda / 10, 1e-12);
        if (step < o.tolerance) s.done = true, s.stopped = "step below tolerance";
      } else {
        s.lambda *= 10;
        if (s.lambda > 1e12 || step < o.tolerance) s.done = true, s.stopped = "no further decrease";
      }
      if (!s.done) propose(s);
    }
  }
  for (auto& s : st)
    if (!s.done) s.stopped = "iteration limit", s.done = true;
}

// Nelder-Mead on (log sigma, atanh g): variable projection (beta eliminated exactly) or the
// paper's max-normalised objective (Eq. 6-7, then beta by least squares).
void run_nelder_mead(Evaluator& eval, std::array<ChannelState, 3>& st, const FitOptions& o, bool paper,
                     const Rgb& data_max, double initial_step) {
  std::vector<NelderMead> nm;
  for (auto& s : st) {
    if (paper)  // MATLAB fminsearch on (sigma, g): 5 % initial simplex, TolX 1e-4
      nm.emplace_back(std::vector<double>{s.x.sigma(), s.x.g()}, std::vector<double>{0.05 * s.x.sigma(), s.x.g() != 0 ? 0.05 * s.x.g() : 0.00025}, 1e-4, 400);
    else
      nm.emplace_back(std::vector<double>{s.x.s, s.x.t}, std::vector<double>{initial_step, initial_step}, o.simplex_tolerance, 2000);
  }
  auto shape_of = [&](const std::vector<double>& v) {
    return paper ? clamp({std::log(std::max(v[0], kSigmaMin)), std::atanh(std::clamp(v[1], -0.9999, 0.9999))})
                 : clamp({v[0], v[1]});
  };
  Rgb unit{1, 1, 1};
  while (!(nm[0].done() && nm[1].done() && nm[2].done())) {
    std::array<Shape, 3> at;
    for (int c = 0; c < 3; ++c) at[c] = shape_of(nm[c].ask());
    auto sums = eval(at, unit);
    for (int c = 0; c < 3; ++c) {
      if (nm[c].done()) continue;
      const ChannelSums& s = sums[c];
      double f;
      if (paper) {
        const double em = data_max[c], rm = s.max_R;
        f = rm > 0 ? s.EE / (em * em) - 2 * s.ER / (em * rm) + s.RR / (rm * rm) : HUGE_VAL;
      } else {
        f = projected_cost(s);
      }
      nm[c].tell(f);
    }
  }
  for (int c = 0; c < 3; ++c) {
    st[c].x = shape_of(nm[c].best());
    st[c].iterations = nm[c].iterations();
    st[c].stopped = nm[c].evaluations() >= (paper ? 400 : 2000) ? "evaluation limit" : "simplex below tolerance";
  }
}

// Global start on the data's radial profile (mean per log-rho bin over pixel centres), beta
// eliminated, relative weights so that the shape, not the brightest bins, decides. A local
// optimiser from an arbitrary start can settle in a false minimum: with the source at
// mid-depth the front and back halves of a line of sight see angles a and pi - a, so g and
// -g differ only through the attenuation (seen: g = +0.77 for a true -0.66). So: a (sigma, g)
// grid, then the best point of each sign of g refined by Nelder-Mead on the profile, and the
// better of the two kept. Each evaluation is one trace of ~200 lines; three per dispatch.
class ProfileCost {
 public:
  ProfileCost(ForwardModel& model, RadialProfile data) : scene_(model.scene()), data_(std::move(data)) {
    for (double r : data_.rho_mm) offsets_.push_back({r, 0.0});
    // A bulb's cap costs its samples per node; for a start its far field suffices: the point
    // source with I0 A(sigma r) (docs/SCENE.md), in float32.
    if (scene_.source.kind == Source::Kind::Sphere) {
      Scene point = scene_;
      point.source.kind = Source::Kind::Point;
      point.source.radius_mm = 0;
      point.effects.direct = false;
      point.source.intensity = {1, 1, 1};  // it traces q only (I0 is applied here, in double): float32 holds any units
      point_ = std::make_unique<ForwardModel>(model.context(), point, Precision::FP32, default_quadrature(Precision::FP32));
    }
    model_ = point_ ? point_.get() : &model;
  }
  // Cost [c][k] of channel c's data for each of three shapes k (one trace for all).
  std::array<std::array<double, 3>, 3> all(const std::array<Shape, 3>& x) {
    Medium m;
    for (int k = 0; k < 3; ++k) m.extinction[k] = m.scattering[k] = x[k].sigma(), m.g[k] = x[k].g();
    model_->set_medium(m, false);
    auto lines = model_->trace(offsets_);
    std::array<std::array<double, 3>, 3> out;
    for (int c = 0; c < 3; ++c)
      for (int k = 0; k < 3; ++k) {
        const double far = point_ ? sphere_far_factor(x[k].sigma() * scene_.source.radius_mm) : 1.0;
        double er = 0, rr = 0, ee = 0;
        for (size_t b = 0; b < lines.size(); ++b) {
          const double rh = offsets_[b][0], e = data_.value[b][c];
          if (!(e > 0)) continue;
          const double r = far * scene_.source.intensity[c] *
                           std::exp(-x[k].sigma() * std::hypot(rh, scene_.source.position_mm[2])) * lines[b].q[k] / rh;
          const double w = data_.pixels[b] / e;  // a bin mean's Poisson variance ~ e / count
          er += w * e * r, rr += w * r * r, ee += w * e * e;
        }
        out[c][k] = rr > 0 && std::isfinite(rr) ? (ee - er * er / rr) / ee : HUGE_VAL;
      }
    return out;
  }
  std::array<double, 3> operator()(int c, const std::array<Shape, 3>& x) { return all(x)[c]; }

 private:
  const Scene& scene_;
  std::unique_ptr<ForwardModel> point_;
  ForwardModel* model_;
  RadialProfile data_;
  std::vector<std::array<double, 2>> offsets_;
};

// Per channel: the refined best point of each sign of g, best first, with their costs.
struct Candidates {
  std::array<Shape, 2> x;
  std::array<double, 2> cost;
};

std::array<Candidates, 3> grid_start(ForwardModel& model, RadialProfile data) {
  ProfileCost cost(model, std::move(data));
  std::vector<Shape> grid;
  for (int a = 0; a < 17; ++a)
    for (int t = 0; t < 19; ++t) grid.push_back({std::log(1e-4) + a * std::log(2000.0) / 16, std::atanh(-0.95 + t * 1.93 / 18)});
  std::array<std::array<double, 2>, 3> best;  // per channel, per sign of g
  std::array<std::array<Shape, 2>, 3> best_x;
  for (auto& b : best) b = {HUGE_VAL, HUGE_VAL};
  for (size_t gi = 0; gi < grid.size(); gi += 3) {
    std::array<Shape, 3> x;
    for (int k = 0; k < 3; ++k) x[k] = grid[std::min(gi + k, grid.size() - 1)];
    const auto fc = cost.all(x);
    for (int c = 0; c < 3; ++c) {
      const auto& f = fc[c];
      for (int k = 0; k < 3; ++k) {
        int sign = x[k].t >= 0;
        if (f[k] < best[c][sign]) best[c][sign] = f[k], best_x[c][sign] = x[k];
      }
    }
  }
  std::array<Candidates, 3> out;
  for (int c = 0; c < 3; ++c) {
    // Refine the best point of each sign; three Nelder-Mead runs step together per trace
    // (the third repeats the first).
    std::vector<NelderMead> nm;
    for (int k = 0; k < 3; ++k) nm.emplace_back(std::vector<double>{best_x[c][k % 2].s, best_x[c][k % 2].t},
                                                std::vector<double>{0.15, 0.15}, 1e-4, 120);
    while (!(nm[0].done() && nm[1].done())) {
      std::array<Shape, 3> x;
      for (int k = 0; k < 3; ++k) x[k] = clamp({nm[k].ask()[0], nm[k].ask()[1]});
      auto f = cost(c, x);
      for (int k = 0; k < 2; ++k) nm[k].tell(f[k]);
    }
    const int pick = nm[0].best_value() <= nm[1].best_value() ? 0 : 1;
    out[c].x = {clamp({nm[pick].best()[0], nm[pick].best()[1]}), clamp({nm[1 - pick].best()[0], nm[1 - pick].best()[1]})};
    out[c].cost = {nm[pick].best_value(), nm[1 - pick].best_value()};
  }
  return out;
}

// The optimiser with its reweighting rounds (IRLS for Poisson/relative weights), from st.
void run_rounds(Evaluator& eval, std::array<ChannelState, 3>& st, const FitOptions& o, FitResult& result,
                const Rgb& data_max) {
  // Linear least squares for beta at the start, under whatever weights the device holds (a
  // weight model's scale does not move beta* = sum wER / sum wRR; its shape barely matters
  // for a start, and one weighting keeps one projection).
  {
    std::array<Shape, 3> at{st[0].x, st[1].x, st[2].x};
    auto sums = eval(at, {1, 1, 1});
    for (int c = 0; c < 3; ++c) st[c].beta = sums[c].RR > 0 && sums[c].ER > 0 ? sums[c].ER / sums[c].RR : 1e-6;
  }
  const bool reweight = result.weighting != Weighting::Uniform;
  const int rounds = reweight ? (o.method == Method::LevenbergMarquardt ? 8 : 4) : 1;
  for (int round = 0; round < rounds; ++round) {
    std::array<Shape, 3> before{st[0].x, st[1].x, st[2].x};
    if (reweight) eval.reweight(before, {st[0].beta, st[1].beta, st[2].beta});
    ++result.reweighting_rounds;
    if (o.method == Method::LevenbergMarquardt) {
      run_lm(eval, st, o);
    } else {
      // Later reweighting rounds start next to the previous answer: a small simplex.
      run_nelder_mead(eval, st, o, o.method == Method::Paper, data_max, round == 0 && !o.global_start ? 0.2 : round == 0 ? 0.02 : 1e-3);
    }
    if (o.method != Method::LevenbergMarquardt) {  // beta by (weighted) least squares
      std::array<Shape, 3> at{st[0].x, st[1].x, st[2].x};
      auto sums = eval(at, {1, 1, 1});
      for (int c = 0; c < 3; ++c) st[c].beta = sums[c].RR > 0 ? std::max(sums[c].ER / sums[c].RR, 1e-300) : 0;
    }
    // Stop when the weights no longer move the estimate by more than 1 % of its standard error
    // (noise-free data: 1e-7 for LM, which lands exactly; 1e-6 for the simplex, whose answers
    // scatter by ~1e-7 from one run to the next).
    bool settled = true;
    for (int c = 0; c < 3; ++c) {
      double limit = o.method == Method::LevenbergMarquardt ? 1e-7 : 1e-6;
      if (o.method == Method::LevenbergMarquardt && st[c].A.determinant() > 0) {
        Eigen::Matrix2d cov = st[c].A.inverse() * (std::max(st[c].cost, 0.0) / std::max(double(result.pixels_used) - 3, 1.0));
        limit = std::max(limit, 0.01 * std::sqrt(std::max(std::min(cov(0, 0), cov(1, 1)), 0.0)));
      }
      settled = settled && std::abs(st[c].x.s - before[c].s) < limit && std::abs(st[c].x.t - before[c].t) < limit;
    }
    if (settled) break;
  }

}

}  // namespace

namespace {
FitResult fit_impl(ForwardModel& model, const RgbImage& image, const std::vector<uint8_t>& mask, const FitOptions& o,
                   const std::function<void()>& release_image);
}  // namespace

FitResult fit_image(ForwardModel& model, const RgbImage& image, const std::vector<uint8_t>& mask, const FitOptions& o) {
  return fit_impl(model, image, mask, o, [] {});
}

FitResult fit_image(ForwardModel& model, RgbImage&& image, const std::vector<uint8_t>& mask, const FitOptions& o) {
  return fit_impl(model, image, mask, o, [&] {
    for (auto& ch : image.channel) std::vector<float>().swap(ch);
  });
}

namespace {
FitResult fit_impl(ForwardModel& model, const RgbImage& image, const std::vector<uint8_t>& mask, const FitOptions& o,
                   const std::function<void()>& release_image) {
  auto t0 = std::chrono::steady_clock::now();
  FitResult result;
  result.method = o.method;
  result.weighting = o.method == Method::Paper ? Weighting::Uniform : o.weighting;
  size_t used = 0;
  Rgb data_max{0, 0, 0};
  for (size_t k = 0; k < mask.size(); ++k)
    if (mask[k]) {
      ++used;
      for (int c = 0; c < 3; ++c) data_max[c] = std::max(data_max[c], double(image.channel[c][k]));
    }
  result.pixels_used = used;
  if (used < 16) throw InputError("the mask leaves " + std::to_string(used) + " usable pixels; at least 16 are needed");
  for (int c = 0; c < 3; ++c)
    if (!(data_max[c] > 0))
      throw InputError(std::string("channel ") + kChannelName[c] + " has no positive pixel under the mask (all zero?)");
  model.upload_measurement(image, mask);
  // The global start needs only the image's radial profile: taken now, the image can go
  // before the weight model's planes are made.
  std::optional<RadialProfile> start_profile;
  if (o.global_start) start_profile = radial_profile(model.scene(), image, mask, 256);
  release_image();  // the image is not read again
  // Weights 1/mu are floored at 1e-6 of the brightest pixel: dark pixels do not dominate.
  const double floor = 1e-6 * std::max({data_max[0], data_max[1], data_max[2]});
  Evaluator eval(model, result.weighting, floor, o.method == Method::Paper, o.method == Method::LevenbergMarquardt);

  std::array<ChannelState, 3> st;
  const Medium start = start_medium(o, model.scene());
  std::array<Shape, 3> from;
  for (int c = 0; c < 3; ++c)
    from[c] = clamp({std::log(std::max(start.extinction[c], kSigmaMin)), std::atanh(std::clamp(start.g[c], -0.999, 0.999))});
  std::array<Candidates, 3> cand{};
  bool second = false;
  if (o.global_start) {
    cand = grid_start(model, std::move(*start_profile));
    for (int c = 0; c < 3; ++c) {
      from[c] = cand[c].x[0];
      // The other sign of g is run too where the profile cannot tell them apart clearly.
      second = second || cand[c].cost[1] < 10 * cand[c].cost[0];
    }
  }
  // Projected cost of each channel at x under the current weights.
  auto chi2_at = [&](const std::array<ChannelState, 3>& x) {
    std::array<Shape, 3> at{x[0].x, x[1].x, x[2].x};
    auto sums = eval(at, {1, 1, 1});
    std::array<double, 3> chi2;
    for (int c = 0; c < 3; ++c) chi2[c] = projected_cost(sums[c]);
    return chi2;
  };
  for (int c = 0; c < 3; ++c) st[c].x = from[c], st[c].beta = 1;
  run_rounds(eval, st, o, result, data_max);
  if (second) {
    // A first answer that reproduces the image to 1e-6 rms in every channel with another
    // candidate is the global minimum (a noise-free rendering: the sweeps', the tests'; a
    // photograph's noise or a half-float EXR's rounding is far above it): the other sign of g
    // cannot fit better, and its run would double the fit's time.
    const auto sums = eval({st[0].x, st[1].x, st[2].x}, {1, 1, 1});
    bool exact = true;
    for (int c = 0; c < 3; ++c) {
      if (cand[c].cost[1] < 10 * cand[c].cost[0]) exact = exact && projected_cost(sums[c]) <= 1e-12 * sums[c].EE;
    }
    second = !exact;
  }
  if (second) {
    auto first = st;
    for (int c = 0; c < 3; ++c) {
      st[c] = ChannelState{};
      st[c].x = cand[c].cost[1] < 10 * cand[c].cost[0] ? cand[c].x[1] : first[c].x;
      st[c].beta = 1;
    }
    run_rounds(eval, st, o, result, data_max);
    // Compare both answers under the same weights, keep the better per channel, and renew
    // the weights at what was kept.
    auto chi2_second = chi2_at(st), chi2_first = chi2_at(first);
    bool changed = false;
    for (int c = 0; c < 3; ++c)
      if (chi2_first[c] <= chi2_second[c]) st[c] = first[c], changed = true;
    if (changed && result.weighting != Weighting::Uniform)
      eval.reweight({st[0].x, st[1].x, st[2].x}, {st[0].beta, st[1].beta, st[2].beta});
  }

  // Final sums at the estimate: cost, uncertainty.
  std::array<Shape, 3> at{st[0].x, st[1].x, st[2].x};
  Rgb beta{st[0].beta, st[1].beta, st[2].beta};
  auto sums = eval.evaluate(at, beta, true);
  for (int c = 0; c < 3; ++c) {
    ChannelResult& r = result.channels[c];
    const ChannelSums& s = sums[c];
    r.extinction = st[c].x.sigma();
    r.scattering = beta[c];
    r.g = st[c].x.g();
    r.iterations = st[c].iterations;
    r.stopped = st[c].stopped;
    const double chi2 = std::max(cost(s, beta[c]), 0.0);
    r.rms_error_percent = s.EE > 0 ? 100 * std::sqrt(chi2 / s.EE) : 0;
    Eigen::Matrix3d A;
    Eigen::Vector3d b;
    normal_equations(s, beta[c], st[c].x, A, b);
    Eigen::Matrix3d cov = A.inverse() * (chi2 / std::max(s.count - 3, 1.0));
    if (cov.allFinite()) {
      r.sd_scattering = beta[c] * std::sqrt(std::max(cov(0, 0), 0.0));
      r.sd_extinction = r.extinction * std::sqrt(std::max(cov(1, 1), 0.0));
      r.sd_g = (1 - r.g * r.g) * std::sqrt(std::max(cov(2, 2), 0.0));
    }
    const std::string ch = kChannelName[c];
    if (r.scattering < 2 * r.sd_scattering || r.scattering < 1e-9 * r.extinction) {
      result.warnings.push_back("channel " + ch + ": scattering is indistinguishable from 0 (a pure absorber): reported as "
                                "0 with g undefined; single scattering does not constrain the extinction then");
      r.scattering = 0;
      r.g_defined = false;
    }
    if (r.scattering > r.extinction) {
      char buf[200];
      std::snprintf(buf, sizeof buf, "channel %s: scattering exceeds extinction by %.3g (%.1f standard errors)", ch.c_str(),
                    r.scattering - r.extinction, (r.scattering - r.extinction) / std::max(r.sd_scattering, 1e-300));
      result.warnings.push_back(buf);
    }
    if (r.stopped == "iteration limit" || r.stopped == "evaluation limit")
      result.warnings.push_back("channel " + ch + ": the optimiser stopped at its " + r.stopped + " without converging");
  }
  // Uniform weights let the brightest pixels (next to the source) dominate the sums, whose
  // float32 rounding then hides the dim pixels that fix sigma (docs/FIT.md, "Float32 fits").
  if (model.precision() == Precision::FP32 && result.weighting == Weighting::Uniform)
    result.warnings.push_back("float32 with uniform weights: the sums' rounding limits sigma and beta to about 1 % "
                              "(0.1-4 % measured on noise-free images, more than the reported errors); "
                              "--precision fp64 or --weighting poisson avoid it");
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  result.evaluations = eval.evaluations;
  return result;
}

}  // namespace

}  // namespace dilute::fit
