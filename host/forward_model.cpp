#include "forward_model.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "../shaders/params.h"
#include "errors.h"
#include "gauss_legendre.h"

namespace dilute {

namespace {

struct Push {
  int32_t width, height, row0, nbins, source_i, source_j, pad0, pad1;
};

// Invocations per workgroup. lavapipe pays a fixed cost per workgroup, which dominates light
// shaders (the radial fill) at 64; 256 amortises it. docs/PERFORMANCE.md.
constexpr int kWorkgroup = 256;
constexpr int kLineStride = 14;  // REALs per line of sight in points.comp's output
// Our count leaves out a few short loops (channels, emission terms): keep a margin below 65535.
constexpr double kLoopBudget = 60000;

int max_panels(const QuadratureSettings& q, int legendre_terms) {
  // The panel grading bounds the count: log(t1/t0) < 60 for any rho >= 1e-6 mm, the
  // attenuation part spans at most cutoff e-folds, the Legendre part at most 2 pi N density.
  double units = 60 + q.cutoff / q.exp_stretch + 2 * std::numbers::pi * legendre_terms * q.legendre_density;
  return 4 * int(std::ceil(units / q.panel_step)) + 16;
}

void validate_quadrature(const QuadratureSettings& q) {
  auto bad = [](const std::string& w) { throw Error(kExitUsage, "quadrature: " + w); };
  if (q.panel_nodes < 1 || q.panel_nodes > 32) bad("panel nodes must be 1..32");
  if (!(q.panel_step >= 0.02 && q.panel_step <= 8)) bad("panel step must be in [0.02, 8]");
  if (!(q.exp_stretch > 0 && q.exp_stretch <= 16)) bad("exp stretch must be in (0, 16]");
  if (!(q.cutoff >= 5 && q.cutoff <= 700)) bad("cutoff must be in [5, 700] e-folds");
  if (!(q.legendre_density > 0)) bad("Legendre density must be positive");
  if (!(q.footprint_tol > 0)) bad("footprint tolerance must be positive");
  if (!(q.far_tol >= 0)) bad("far tolerance must be >= 0");
  if (q.radial_bins < 16 || q.radial_bins > (1 << 20)) bad("radial bins must be 16..1048576");
}

// Push constants of the fit shaders (whole image, the profile's length, the source's pixel).
Push fit_push(const Scene& scene, int bins) {
  const auto& cam = scene.camera;
  const double p = cam.mm_per_pixel;
  const double si = (scene.source.position_mm[0] - cam.origin_mm[0]) / p;
  const double sj = (scene.source.position_mm[1] - cam.origin_mm[1]) / p;
  return Push{cam.pixels[0], cam.pixels[1], 0, bins, int32_t(std::floor(si)), int32_t(std::floor(sj)), 0, 0};
}

// The power of two that brings a positive peak to [0.5, 1) (0 for none), within float32's
// exponent range: the fit's sums' scales (PC_FIT_DATA_SCALE, PC_FIT_SCALED_INTENSITY).
int scale_exponent(double peak) {
  if (!(peak > 0) || !std::isfinite(peak)) return 0;
  int e = 0;
  std::frexp(peak, &e);
  return std::clamp(-e, -120, 120);
}

}  // namespace

const char* path_name(EvalPath p) {
  switch (p) {
    case EvalPath::Auto: return "auto";
    case EvalPath::Radial: return "radial";
    case EvalPath::Pixel: return "pixel";
  }
  return "?";
}

QuadratureSettings default_quadrature(Precision p) {
  QuadratureSettings q;
  q.panel_step = 0.75;
  // Footprint averaging to 1e-5: far below photon noise, and one sample per pixel beyond
  // ~110 pixels from the source (1e-6 would need 2 x 2 out to ~350).
  q.footprint_tol = 1e-5;
  if (p == Precision::FP32) {
    q.panel_nodes = 6;
    q.panel_step = 1.0;
    q.cutoff = 25;
    q.footprint_tol = 1e-5;
    q.far_tol = 1e-6;
    q.radial_bins = 1024;
  }
  return q;
}

std::optional<QualityPreset> quality_preset(const std::string& name) {
  if (name == "fast") {  // float32: ~1e-6 relative, the fastest front points
    QualityPreset p{Precision::FP32, default_quadrature(Precision::FP32)};
    p.quadrature.radial_bins = 512;
    return p;
  }
  if (name == "balanced") return QualityPreset{Precision::FP64, default_quadrature(Precision::FP64)};  // ~1e-11
  if (name == "exact") {  // float64 with half-size panels: ~1e-13, about twice the time
    QualityPreset p{Precision::FP64, default_quadrature(Precision::FP64)};
    p.quadrature.panel_step = 0.5;
    p.quadrature.footprint_tol = 1e-8;
    p.quadrature.radial_bins = 4096;
    return p;
  }
  return std::nullopt;
}

double sphere_far_factor(double x) {
  // The closed form cancels like eps / x^2 for small x: sum 2 (k+1) x^k / (k+2)! there.
  if (std::abs(x) < 1) {
    double sum = 0, term = 1;  // term = x^k / (k+2)! * 2
    for (int k = 0; k < 30; ++k) {
      term = k == 0 ? 1.0 : term * x / (k + 2);
      sum += (k + 1) * term;
    }
    return sum;
  }
  return 2 * ((x - 1) * std::exp(x) + 1) / (x * x);
}

double sphere_far_factor_slope(double x) {
  // A'(x) = 2 (x^2 e^x - 2 (x - 1) e^x - 2) / x^3; its series sum 2 (k+1) k x^(k-1) / (k+2)!.
  if (std::abs(x) < 1) {
    double sum = 0, term = 1;  // term = 2 x^k / (k+2)!
    for (int k = 0; k < 32; ++k) {
      term = k == 0 ? 1.0 : term * x / (k + 2);
      if (k >= 1) sum += (k + 1) * k * term / x;
    }
    return x == 0 ? 2.0 / 3.0 : sum;
  }
  return 2 * (x * x * std::exp(x) - 2 * (x - 1) * std::exp(x) - 2) / (x * x * x);
}

std::vector<double> build_params(const Scene& s, const Medium& m, const QuadratureSettings& q) {
  std::vector<double> P(P_COUNT, 0.0);
  const bool sphere = s.source.kind == Source::Kind::Sphere;
  const double r = s.source.radius_mm;
  for (int c = 0; c < 3; ++c) {
    double* ch = &P[P_CHANNEL + c * P_CHANNEL_STRIDE];
    const double g = m.g[c];
    ch[PC_SIGMA] = m.extinction[c];
    ch[PC_BETA] = m.scattering[c];
    ch[PC_G] = g;
    ch[PC_ONE_MINUS_G] = 1 - g;
    ch[PC_ONE_PLUS_G] = 1 + g;
    ch[PC_INTENSITY] = s.source.intensity[c];
    ch[PC_GRADE] = std::min((1 - g) / (1 + g), 1.0);
    ch[PC_FAR_FACTOR] = sphere ? sphere_far_factor(m.extinction[c] * r) : 1.0;
    ch[PC_FAR_FACTOR_DSIGMA] = sphere ? r * sphere_far_factor_slope(m.extinction[c] * r) : 0.0;
    ch[PC_FIT_DATA_SCALE] = 1.0, ch[PC_FIT_SCALED_INTENSITY] = s.source.intensity[c];  // reduce() sets them
    // Far-field error ~ (r/d)^2 (1 + (1-|g|)^-2): the lobe must be wide against the cap.
    const double lobe = 1 - std::abs(g);
    ch[PC_FAR_RANGE2] = (sphere && s.source.emission.uniform()) ? q.far_tol / (1 + 1 / (lobe * lobe)) : 0.0;
  }
  const auto& sp = s.source.position_mm;
  P[P_SOURCE_X] = sp[0];
  P[P_SOURCE_Y] = sp[1];
  P[P_SOURCE_Z] = sp[2];
  P[P_RADIUS] = r;
  P[P_DEPTH] = s.tank.size_mm[2];
  P[P_TANK_W] = s.tank.size_mm[0];
  P[P_TANK_H] = s.tank.size_mm[1];
  const double p = s.camera.mm_per_pixel;
  P[P_MM_PER_PIXEL] = p;
  const double si = (sp[0] - s.camera.origin_mm[0]) / p, sj = (sp[1] - s.camera.origin_mm[1]) / p;
  P[P_SOURCE_FRAC_X] = si - std::floor(si);
  P[P_SOURCE_FRAC_Y] = sj - std::floor(sj);
  P[P_STEP] = q.panel_step;
  P[P_EXP_STRETCH] = q.exp_stretch;
  P[P_CUTOFF] = q.cutoff;
  P[P_LEGENDRE_DENSITY] = q.legendre_density;
  P[P_FOOTPRINT_TOL] = q.footprint_tol;
  // The footprint rule must not change with the medium (a fit would see the model jump as
  // sigma crosses a threshold): it is sized for sigma up to 0.05 mm^-1, or the medium's own.
  P[P_FOOTPRINT_SIGMA] = std::max({0.05, m.extinction[0], m.extinction[1], m.extinction[2]});
  P[P_EXCLUDE_RADIUS] = sphere ? 0.0 : 0.5 * p;
  for (int a = 0; a < 3; ++a) P[P_EMISSION_AXIS + a] = s.source.emission.axis[a];
  for (size_t k = 0; k < s.source.emission.coefficients.size() && k < P_EMISSION_TERMS; ++k)
    P[P_EMISSION_COEF + k] = s.source.emission.coefficients[k];

  QuadratureRule panel = gauss_legendre(q.panel_nodes);
  for (int i = 0; i < q.panel_nodes; ++i) {
    P[P_PANEL_RULE + i] = panel.nodes[i];
    P[P_PANEL_RULE + q.panel_nodes + i] = panel.weights[i];
  }
  if (sphere) {
    // Cap rule in u = (1 - cos theta)/(1 - cos alpha) = 1 - v^2: v removes the square-root
    // behaviour of the distance to the bulb at the cap's rim (grazing rays).
    const int n = s.source.samples[0], mm = s.source.samples[1];
    QuadratureRule cone = gauss_legendre(n);
    for (int i = 0; i < n; ++i) {
      double v = 0.5 * (cone.nodes[i] + 1), wv = 0.5 * cone.weights[i];
      P[P_CONE_RULE + i] = 1 - v * v;
      P[P_CONE_RULE + n + i] = 2 * v * wv;
    }
    for (int j = 0; j < mm; ++j) {
      double phi = 2 * std::numbers::pi * (j + 0.5) / mm;
      P[P_CONE_RULE + 64 + j] = std::cos(phi);
      P[P_CONE_RULE + 64 + 128 + j] = std::sin(phi);
    }
  }
  for (int s_ord = 1; s_ord <= P_FOOTPRINT_MAX; ++s_ord) {
    QuadratureRule fr = gauss_legendre(s_ord);
    for (int k = 0; k < s_ord; ++k) {
      P[P_FOOTPRINT_RULE + s_ord * (s_ord - 1) + k] = 0.5 * fr.nodes[k];
      P[P_FOOTPRINT_RULE + s_ord * (s_ord - 1) + s_ord + k] = 0.5 * fr.weights[k];
    }
  }
  return P;
}

ForwardModel::ForwardModel(vk::Context& ctx, const Scene& scene, Precision precision, QuadratureSettings quadrature)
    : ctx_(ctx), scene_(scene), medium_(scene.require_medium()), precision_(precision), quad_(quadrature) {
  validate_quadrature(quad_);
  if (precision_ == Precision::FP32 && scene_.phase.model == Phase::Model::HGLegendre && ctx_.info().float64 &&
      !quad_.allow_fp32_legendre) {
    // The truncated series rings: its line integrals cancel by up to 1e4 against their terms,
    // so float32 rounding (even of the node positions) leaves errors up to ~1e-2. Measured in
    // tests/forward_accuracy_test.cpp; docs/PERFORMANCE.md.
    precision_ = Precision::FP64;
    if (quad_ == default_quadrature(Precision::FP32)) quad_ = default_quadrature(Precision::FP64);
    notes_.push_back("hg-legendre evaluates in float64: in float32 the truncated series' cancellation leaves errors up to 1e-2");
  }
  if (precision_ == Precision::FP64 && !ctx_.info().float64)
    throw Error(kExitNoDevice, "Vulkan device " + ctx_.info().name + " has no float64 support; use --precision fp32");
  channels_equal_ = true;
  for (int c = 1; c < 3; ++c)
    channels_equal_ = channels_equal_ && medium_.extinction[c] == medium_.extinction[0] && medium_.g[c] == medium_.g[0];
  params_ = build_params(scene_, medium_, quad_);
  upload_params();
}

ForwardModel::~ForwardModel() = default;

void ForwardModel::set_medium(const Medium& medium, bool validate) {
  if (validate) validate_medium(medium, scene_.origin + ": medium");
  bool equal = true;
  for (int c = 1; c < 3; ++c) equal = equal && medium.extinction[c] == medium.extinction[0] && medium.g[c] == medium.g[0];
  if (equal != channels_equal_) pipelines_.clear();  // CHANNELS is a specialization constant
  channels_equal_ = equal;
  medium_ = medium;
  scene_.medium = medium;
  const double u0 = params_[P_LOG_RHO0], du = params_[P_LOG_RHO_STEP];
  params_ = build_params(scene_, medium_, quad_);
  params_[P_LOG_RHO0] = u0;
  params_[P_LOG_RHO_STEP] = du;
  upload_params();
}

void ForwardModel::check_loop_budget(double loops) const {
  if (ctx_.info().loop_budget_limited && loops > kLoopBudget)
    throw Error(kExitUsage, "this evaluation needs " + std::to_string(long(loops)) +
                                " loop iterations per line of sight, beyond what lavapipe runs in one invocation "
                                "(65535); use fewer sphere samples or Legendre terms, or a larger --panel-step");
}

void ForwardModel::upload_params() {
  const size_t elem = precision_ == Precision::FP64 ? 8 : 4;
  // std140 array of vec4/dvec4: the length rounds up to whole vectors.
  if (!param_buffer_) param_buffer_ = std::make_unique<vk::Buffer>(ctx_, (params_.size() + 3) / 4 * 4 * elem);
  if (precision_ == Precision::FP64) {
    param_buffer_->write(std::span<const double>(params_));
  } else {
    auto dst = param_buffer_->as<float>();
    for (size_t i = 0; i < params_.size(); ++i) {
      dst[i] = float(params_[i]);
      // A finite scene value beyond float32 would run as inf (an image of inf, written as if fine).
      if (std::isfinite(params_[i]) && !std::isfinite(dst[i])) {
        const bool intensity = i < P_CHANNEL + 3 * P_CHANNEL_STRIDE && (i - P_CHANNEL) % P_CHANNEL_STRIDE == PC_INTENSITY;
        char buf[64];
        std::snprintf(buf, sizeof buf, "%.3g", params_[i]);
        throw Error(kExitUsage, scene_.origin + ": " + (intensity ? "the source's intensity " : "a scene value ") + buf +
                                    " exceeds float32's range (3.4e38): use --precision fp64, or smaller units");
      }
    }
  }
}

EvalPath ForwardModel::resolve(EvalPath requested) const {
  if (requested == EvalPath::Auto) return scene_.symmetric() ? EvalPath::Radial : EvalPath::Pixel;
  if (requested == EvalPath::Radial && !scene_.symmetric())
    throw Error(kExitUsage, scene_.origin + ": --path radial needs a radially symmetric scene (the bulb's emission "
                            "profile breaks the symmetry); use --path pixel or auto");
  return requested;
}

vk::Pipeline& ForwardModel::pipeline(ShaderId id, bool derivatives, int weighting, bool listed) {
  auto key = std::make_tuple(id, derivatives, weighting, listed);
  auto it = pipelines_.find(key);
  if (it != pipelines_.end()) return *it->second;
  const bool sphere = scene_.source.kind == Source::Kind::Sphere;
  const bool legendre = scene_.phase.model == Phase::Model::HGLegendre;
  std::vector<vk::SpecConstant> sc = {
      {0, sphere},
      {1, legendre},
      {2, legendre ? scene_.phase.terms : 1},
      {3, quad_.panel_nodes},
      {4, sphere ? scene_.source.samples[0] : 1},
      {5, sphere ? scene_.source.samples[1] : 1},
      {6, scene_.effects.single},
      {7, scene_.effects.direct},
      {8, sphere && !scene_.source.emission.uniform()},
      {9, channels_equal_ ? 1 : 3},
      {10, max_panels(quad_, legendre ? scene_.phase.terms : 0)},
      {11, derivatives},
      {12, weighting},
      {13, listed},
      {20, kWorkgroup},
  };
  const uint32_t buffers = id == ShaderId::Points ? 3 : (id == ShaderId::FitReduce || id == ShaderId::FitProject) ? 11 : 6;
  auto p = std::make_unique<vk::Pipeline>(ctx_, shader_spirv(id, precision_), buffers, sc, sizeof(Push));
  return *pipelines_.emplace(key, std::move(p)).first->second;
}

std::vector<LineValues> ForwardModel::trace(std::span<const std::array<double, 2>> offsets, bool derivatives) {
  const size_t n = offsets.size();
  const bool d = precision_ == Precision::FP64;
  const size_t elem = d ? 8 : 4;
  // Lines go in chunks whose buffers fit one storage-buffer binding (a full-resolution
  // per-pixel pass is GBs of line values) and keep the staging memory bounded.
  const size_t limit = std::min<uint64_t>(ctx_.info().max_storage_buffer_range, uint64_t(64) << 20);
  const size_t chunk = std::max<size_t>(1, std::min(n, limit / (kLineStride * elem)));
  vk::Buffer in(ctx_, chunk * 2 * elem), out(ctx_, chunk * kLineStride * elem);
  vk::Pipeline& pipe = pipeline(ShaderId::Points, derivatives);
  vk::Buffer* bufs[] = {param_buffer_.get(), &in, &out};
  pipe.bind(bufs);
  const size_t per_dispatch = size_t(kWorkgroup) * std::min<uint32_t>(ctx_.info().max_workgroup_count_x, 65535);
  std::vector<LineValues> lines(n);
  for (size_t base = 0; base < n; base += chunk) {
    const size_t m = std::min(chunk, n - base);
    for (size_t i = 0; i < m; ++i)
      for (int k = 0; k < 2; ++k) {
        if (d) in.as<double>()[2 * i + k] = offsets[base + i][k];
        else in.as<float>()[2 * i + k] = float(offsets[base + i][k]);
      }
    ctx_.run([&](VkCommandBuffer cb) {
      for (size_t first = 0; first < m; first += per_dispatch) {
        Push push{int32_t(m), 1, int32_t(first), 0, 0, 0, 0, 0};
        size_t count = std::min(per_dispatch, m - first);
        pipe.record(cb, &push, uint32_t((count + kWorkgroup - 1) / kWorkgroup), 1);
      }
    });
    for (size_t i = 0; i < m; ++i) {
      auto get = [&](int k) { return d ? out.as<double>()[kLineStride * i + k] : double(out.as<float>()[kLineStride * i + k]); };
      LineValues& v = lines[base + i];
      for (int c = 0; c < 3; ++c) {
        v.q[c] = get(c);
        v.lq[c] = get(3 + c);
      }
      v.z_front = get(6);
      v.loops = get(7);
      for (int c = 0; c < 3 && derivatives; ++c) {  // otherwise unwritten: left 0
        v.dq_dsigma[c] = get(8 + c);
        v.dq_dg[c] = get(11 + c);
      }
      check_loop_budget(v.loops);
    }
  }
  return lines;
}

Rgb ForwardModel::finish(double rho, const LineValues& v) const {
  const double zs = scene_.source.position_mm[2];
  const double h0 = std::hypot(rho, zs);
  Rgb e{};
  for (int c = 0; c < 3; ++c) {
    const double sigma = medium_.extinction[c];
    e[c] = medium_.scattering[c] * scene_.source.intensity[c] * std::exp(-sigma * h0) * v.q[c] / rho;
    if (v.z_front >= 0) e[c] += v.lq[c] * std::exp(-sigma * v.z_front);
  }
  return e;
}

std::vector<Rgb> ForwardModel::radiance_at(std::span<const std::array<double, 2>> points, EvalPath path) {
  path = resolve(path);
  const auto& sp = scene_.source.position_mm;
  const bool sphere = scene_.source.kind == Source::Kind::Sphere;
  const double rho_floor = sphere ? 1e-6 * scene_.source.radius_mm : 0.0;
  std::vector<std::array<double, 2>> offsets(points.size());
  std::vector<double> rho(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    offsets[i] = {points[i][0] - sp[0], points[i][1] - sp[1]};
    rho[i] = std::max(std::hypot(offsets[i][0], offsets[i][1]), rho_floor);
    if (!sphere && !(rho[i] >= 1e-6))
      throw InputError("point (" + std::to_string(points[i][0]) + ", " + std::to_string(points[i][1]) +
                       ") mm is on the point source's axis (rho < 1e-6 mm), where the radiance diverges");
  }
  std::vector<Rgb> out(points.size());
  if (path == EvalPath::Pixel) {
    auto lines = trace(offsets);
    for (size_t i = 0; i < points.size(); ++i) out[i] = finish(rho[i], lines[i]);
    return out;
  }
  // Radial: one line of sight per distinct rho, along +x from the source.
  std::vector<double> unique_rho(rho);
  std::sort(unique_rho.begin(), unique_rho.end());
  unique_rho.erase(std::unique(unique_rho.begin(), unique_rho.end()), unique_rho.end());
  std::vector<std::array<double, 2>> radial(unique_rho.size());
  for (size_t i = 0; i < unique_rho.size(); ++i) radial[i] = {unique_rho[i], 0.0};
  auto lines = trace(radial);
  for (size_t i = 0; i < points.size(); ++i) {
    size_t k = std::lower_bound(unique_rho.begin(), unique_rho.end(), rho[i]) - unique_rho.begin();
    out[i] = finish(rho[i], lines[k]);
  }
  return out;
}

void ForwardModel::update_weight_model() {
  build_profile(false, false);
  fill_image(ShaderId::Fill, *profile_, profile_bins_, nullptr);
}

void ForwardModel::fill_image(ShaderId id, vk::Buffer& profile, int bins, RgbImage* out) {
  projection_.valid = false;  // the device planes (the fit's weights) are about to change
  const auto& cam = scene_.camera;
  const size_t n = size_t(cam.pixels[0]) * cam.pixels[1];
  RgbImage scratch;
  RgbImage& img = out ? *out : scratch;
  img.width = cam.pixels[0];
  img.height = cam.pixels[1];
  // Device images persist across renders: first touch of fresh host-visible memory costs more
  // than the whole radial fill on lavapipe (page faults, ~170 ms per 100 MB here).
  if (!planes_[0] || planes_[0]->size() != n * sizeof(float))
    for (auto& plane : planes_) plane = std::make_unique<vk::Buffer>(ctx_, n * sizeof(float));
  // Pixels the shader leaves to the host (per-pixel path: footprints needing s x s > 1 samples;
  // radial path: a sphere's rim). The radial list is a thin ring, the per-pixel one can be all.
  const bool sphere = scene_.source.kind == Source::Kind::Sphere;
  const bool listing = id == ShaderId::Image || sphere;
  size_t capacity = id == ShaderId::Image ? n : 0;
  if (id == ShaderId::Fill && sphere) {
    const double ring = 2 * std::numbers::pi * scene_.source.radius_mm / cam.mm_per_pixel;
    const double width = 8 * params_[P_LOG_RHO_STEP] * scene_.source.radius_mm / cam.mm_per_pixel + 3;
    capacity = std::min(n, size_t(4 * (ring + 8) * width + 64));
  }
  if (!status_ || status_->size() < (capacity + 2) * sizeof(uint32_t))
    status_ = std::make_unique<vk::Buffer>(ctx_, (capacity + 2) * sizeof(uint32_t));
  vk::Buffer& status = *status_;
  std::fill_n(status.as<uint32_t>().data(), 2, 0u);
  vk::Pipeline& pipe = pipeline(id);
  vk::Buffer* bufs[] = {param_buffer_.get(), &profile, planes_[0].get(), planes_[1].get(), planes_[2].get(), &status};
  pipe.bind(bufs);
  const double p = cam.mm_per_pixel;
  const double si = (scene_.source.position_mm[0] - cam.origin_mm[0]) / p;
  const double sj = (scene_.source.position_mm[1] - cam.origin_mm[1]) / p;
  const int band = std::max(1, std::min<int>(int(ctx_.info().max_workgroup_count_y), 256));
  ctx_.run([&](VkCommandBuffer cb) {
    for (int row0 = 0; row0 < img.height; row0 += band) {
      Push push{img.width, img.height, row0, bins, int32_t(std::floor(si)), int32_t(std::floor(sj)), 0, 0};
      pipe.record(cb, &push, uint32_t((img.width + kWorkgroup - 1) / kWorkgroup), uint32_t(std::min(band, img.height - row0)));
    }
  });
  if (!out) return;  // the image stays on the device (the fit's weight model)
  for (int c = 0; c < 3; ++c) {
    auto src = planes_[c]->as<float>();
    img.channel[c].assign(src.begin(), src.begin() + n);  // reuses img's memory when it fits
  }
  if (listing) {
    auto st = status.as<uint32_t>();
    if (st[0] > capacity) throw Error(kExitInternal, "internal: more rim pixels than reserved");
    check_loop_budget(st[1]);
    supersample_listed_pixels(std::span<const uint32_t>(st.data() + 2, st[0]), img);
  }
}

void ForwardModel::supersample_listed_pixels(std::span<const uint32_t> list, RgbImage& img) {
  // In batches: the list can be every pixel of a full-resolution image, s x s samples each.
  constexpr size_t kBatch = size_t(1) << 14;  // up to 1M samples at 8 x 8
  for (size_t first = 0; first < list.size(); first += kBatch)
    supersample_batch(list.subspan(first, std::min(kBatch, list.size() - first)), img);
}

void ForwardModel::supersample_batch(std::span<const uint32_t> list, RgbImage& img) {
  const auto& cam = scene_.camera;
  const auto& sp = scene_.source.position_mm;
  const double p = cam.mm_per_pixel;
  const double W = scene_.tank.size_mm[0], H = scene_.tank.size_mm[1];
  std::vector<std::array<double, 2>> offsets;
  std::vector<double> weights;
  std::vector<uint32_t> owner;  // which listed pixel each sample belongs to
  for (uint32_t k = 0; k < list.size(); ++k) {
    const uint32_t index = list[k] & ((1u << 27) - 1);
    const int s = int(list[k] >> 27);
    const int i = int(index % uint32_t(img.width)), j = int(index / uint32_t(img.width));
    const double x0 = cam.origin_mm[0] + i * p - sp[0], y0 = cam.origin_mm[1] + j * p - sp[1];
    for (int a = 0; a < s; ++a)
      for (int b = 0; b < s; ++b) {
        const double* rule = &params_[P_FOOTPRINT_RULE + s * (s - 1)];
        const double dx = x0 + (0.5 + rule[a]) * p, dy = y0 + (0.5 + rule[b]) * p;
        const double x = sp[0] + dx, y = sp[1] + dy;
        if (x < 0 || x > W || y < 0 || y > H) continue;  // this part of the footprint sees no tank
        offsets.push_back({dx, dy});
        weights.push_back(rule[s + a] * rule[s + b]);
        owner.push_back(k);
      }
  }
  auto lines = trace(offsets);
  const bool sphere = scene_.source.kind == Source::Kind::Sphere;
  std::vector<Rgb> sum(list.size(), Rgb{0, 0, 0});
  for (size_t m = 0; m < offsets.size(); ++m) {
    double rho = std::hypot(offsets[m][0], offsets[m][1]);
    if (sphere) rho = std::max(rho, 1e-6 * scene_.source.radius_mm);
    Rgb e = finish(rho, lines[m]);
    for (int c = 0; c < 3; ++c) sum[owner[m]][c] += weights[m] * e[c];
  }
  for (uint32_t k = 0; k < list.size(); ++k) {
    const uint32_t index = list[k] & ((1u << 27) - 1);
    for (int c = 0; c < 3; ++c) img.channel[c][index] = float(sum[k][c]);
  }
}

RgbImage ForwardModel::render(EvalPath path) {
  RgbImage img;
  render(path, img);
  return img;
}

void ForwardModel::render(EvalPath path, RgbImage& img) {
  path = resolve(path);
  if (path == EvalPath::Pixel) {
    vk::Buffer unused(ctx_, 16);
    fill_image(ShaderId::Image, unused, 0, &img);
    return;
  }
  build_profile(false, false);
  fill_image(ShaderId::Fill, *profile_, profile_bins_, &img);
}

void ForwardModel::build_profile(bool fit, bool derivatives) {
  // Radial profile on a log-spaced rho grid covering every footprint sample of the image.
  const bool d = precision_ == Precision::FP64;
  const auto& cam = scene_.camera;
  const auto& sp = scene_.source.position_mm;
  const bool sphere = scene_.source.kind == Source::Kind::Sphere;
  const double p = cam.mm_per_pixel;
  double rho_max = 0;
  for (double x : {cam.origin_mm[0], cam.origin_mm[0] + cam.pixels[0] * p})
    for (double y : {cam.origin_mm[1], cam.origin_mm[1] + cam.pixels[1] * p})
      rho_max = std::max(rho_max, std::hypot(x - sp[0], y - sp[1]));
  rho_max = std::max(rho_max * 1.001, 1e-3);
  const double rho_min = sphere ? 1e-3 * std::min(p, scene_.source.radius_mm) : 0.499 * p;
  int bins = fit ? fit_bins() : quad_.radial_bins;
  double u0 = std::log(rho_min), du = (std::log(rho_max) - u0) / (bins - 1);
  // The fit reads the profile at its used pixels only, none nearer the source than
  // fit_rho_floor_mm_: the grid starts two steps below that, at the same step (its accuracy
  // unchanged), and needs fewer bins - most of a sphere's lie inside the bulb's excluded disc.
  if (fit && fit_rho_floor_mm_ > 0 && std::log(fit_rho_floor_mm_) - 2 * du > u0) {
    u0 = std::log(fit_rho_floor_mm_) - 2 * du;
    bins = std::max(8, int(std::ceil((std::log(rho_max) - u0) / du)) + 1);
    du = (std::log(rho_max) - u0) / (bins - 1);
  }
  params_[P_LOG_RHO0] = u0;
  params_[P_LOG_RHO_STEP] = du;
  upload_params();
  std::vector<std::array<double, 2>> radial(bins);
  for (int i = 0; i < bins; ++i) radial[i] = {std::exp(u0 + i * du), 0.0};
  auto lines = trace(radial, derivatives);
  const size_t elem = d ? 8 : 4;
  if (!profile_ || profile_bins_ != bins) profile_ = std::make_unique<vk::Buffer>(ctx_, size_t(bins) * kLineStride * elem);
  profile_bins_ = bins;
  // The fit's model scale: its largest R (beta = 1) over the profile near 1.
  for (int c = 0; fit && c < 3; ++c) {
    double peak = 0;
    for (int i = 0; i < bins; ++i) {
      const double rho = radial[i][0], h0 = std::hypot(rho, sp[2]);
      const double R = scene_.source.intensity[c] * std::exp(-medium_.extinction[c] * h0) * std::abs(lines[i].q[c]) / rho;
      if (std::isfinite(R)) peak = std::max(peak, R);
    }
    model_exp_[c] = scale_exponent(peak);
    // I0 b must stay a float32 (b is large where the attenuation underflows: inf x 0 = NaN).
    const double I0 = scene_.source.intensity[c];
    if (I0 > 0) model_exp_[c] = std::min(model_exp_[c], 125 - std::ilogb(I0));
    params_[P_CHANNEL + c * P_CHANNEL_STRIDE + PC_FIT_SCALED_INTENSITY] = std::ldexp(I0, model_exp_[c]);
  }
  for (int i = 0; i < bins; ++i) {
    double row[kLineStride] = {};
    for (int c = 0; c < 3; ++c) {
      row[c] = lines[i].q[c];
      row[8 + c] = lines[i].dq_dsigma[c];
      row[11 + c] = lines[i].dq_dg[c];
    }
    for (int k = 0; k < kLineStride; ++k) {
      if (d) profile_->as<double>()[kLineStride * i + k] = row[k];
      else profile_->as<float>()[kLineStride * i + k] = float(row[k]);
    }
  }
}

void ForwardModel::upload_measurement(const RgbImage& image, const std::vector<uint8_t>& mask) {
  const auto& cam = scene_.camera;
  const size_t n = size_t(cam.pixels[0]) * cam.pixels[1];
  if (image.width != cam.pixels[0] || image.height != cam.pixels[1] || mask.size() != n)
    throw Error(kExitInternal, "internal: measurement does not match the camera");
  projection_.valid = false;
  projection_useless_sigma_ = -1;
  used_pixels_ = size_t(std::count_if(mask.begin(), mask.end(), [](uint8_t m) { return m != 0; }));
  // The nearest any used pixel's footprint comes to the source (build_profile's fit grid): the
  // footprint samples lie inside the pixel's square; a rule that reached beyond it (a blur, a
  // dilated footprint) would have to widen this.
  fit_rho_floor_mm_ = HUGE_VAL;
  for (int j = 0; j < cam.pixels[1]; ++j)
    for (int i = 0; i < cam.pixels[0]; ++i)
      if (mask[size_t(j) * cam.pixels[0] + i]) fit_rho_floor_mm_ = std::min(fit_rho_floor_mm_, scene_.pixel_distance_to_source_mm(i, j));
  if (!std::isfinite(fit_rho_floor_mm_)) fit_rho_floor_mm_ = 0;
  for (int c = 0; c < 3; ++c) {
    measured_[c] = std::make_unique<vk::Buffer>(ctx_, n * sizeof(float));
    std::copy(image.channel[c].begin(), image.channel[c].end(), measured_[c]->as<float>().data());
    double peak = 0;
    for (size_t k = 0; k < n; ++k)
      if (mask[k] && std::isfinite(image.channel[c][k])) peak = std::max(peak, std::abs(double(image.channel[c][k])));
    data_exp_[c] = scale_exponent(peak);
  }
  mask_ = std::make_unique<vk::Buffer>(ctx_, (n + 31) / 32 * sizeof(uint32_t));
  auto bits = mask_->as<uint32_t>();
  std::fill(bits.begin(), bits.end(), 0u);
  for (size_t k = 0; k < n; ++k)
    if (mask[k]) bits[k >> 5] |= 1u << (k & 31);
}

// The fit's profile: the projection interpolates f = e^{-sigma h0} q, whose attenuation must
// be smooth across a bin (projection_applies()). 2048 bins: the projection pass costs twice as
// much at 4096 (1.0 vs 2.0 s at 3504 x 2336 on lavapipe) and covers sigma <= ~0.045 in the
// paper's tank at full resolution.
int ForwardModel::fit_bins() const { return std::max(quad_.radial_bins, 2048); }

// Interpolating the attenuation across a bin costs ~0.023 (sigma rho du)^4 (cubic Lagrange):
// below 1e-6 relative when sigma rho_max du <= 0.08; beyond, the exact path.
bool ForwardModel::projection_applies() const {
  const double du = params_[P_LOG_RHO_STEP], rho_max = std::exp(params_[P_LOG_RHO0] + (profile_bins_ - 1) * du);
  double s = 0;
  for (int c = 0; c < 3; ++c) s = std::max(s, medium_.extinction[c]);
  return scene_.symmetric() && s * rho_max * du <= 0.08;
}

std::array<ChannelSums, 3> ForwardModel::reduce(Weighting weighting, double weight_floor, bool need_max, bool derivatives) {
  if (!mask_) throw Error(kExitInternal, "internal: reduce() before upload_measurement()");
  if (!scene_.symmetric())
    throw Error(kExitUsage, scene_.origin + ": the fit needs a radially symmetric scene (a bulb's emission axis along z)");
  params_[P_WEIGHT_FLOOR] = weight_floor;
  if (!planes_[0]) update_weight_model();  // bound even when unread (uniform weighting)
  for (int c = 0; c < 3; ++c) {
    params_[P_CHANNEL + c * P_CHANNEL_STRIDE + PC_FIT_DATA_SCALE] = std::ldexp(1.0, data_exp_[c]);
    params_[P_FIT_WEIGHT_FLOOR + c] = std::ldexp(weight_floor, data_exp_[c]);
  }
  build_profile(true, derivatives);
  upload_params();  // with the model scales the profile set
  // Whether pixels need the listed pass depends on the mask and the footprint rule only: a
  // projection found useless stays so until either changes.
  // Where most pixels need s x s > 1 footprints (coarse pixels: sigma p large), the listed
  // pass is the whole image again and the plain pass is the cheaper one (project() notes it).
  auto useless = [&] { return projection_useless_sigma_ == params_[P_FOOTPRINT_SIGMA]; };
  // Small images: the plain pass is cheaper than the projection's fixed cost (a workgroup per
  // stencil): measured 0.26 s plain vs 0.50 s projected for a 40^2 fit on lavapipe.
  last_projected_ = !need_max && !useless() && used_pixels_ >= kProjectionMinPixels && projection_applies();
  if (last_projected_ && (!projection_.valid || projection_.weighting != weighting || projection_.floor != weight_floor ||
                          projection_.footprint_sigma != params_[P_FOOTPRINT_SIGMA] ||
                          int(projection_.D[0].size()) != profile_bins_))
    project(weighting);
  last_projected_ = last_projected_ && !useless();
  if (!last_projected_) return dispatch_reduce(weighting, false, derivatives);
  auto out = dispatch_reduce(weighting, true, derivatives);  // the listed pixels next to the source
  // The rest from the projection: f_i = I0 e^{-sigma h0_i} q_i and its derivatives.
  const int n = profile_bins_;
  const bool d = precision_ == Precision::FP64;
  const double u0 = params_[P_LOG_RHO0], du = params_[P_LOG_RHO_STEP], zs = scene_.source.position_mm[2];
  std::vector<double> f(n), fs(n), fg(n);
  for (int c = 0; c < 3; ++c) {
    const double sigma = medium_.extinction[c], I0 = scene_.source.intensity[c];
    for (int i = 0; i < n; ++i) {
      auto at = [&](int col) {
        const size_t k = size_t(i) * kLineStride + col + c;
        return d ? profile_->as<double>()[k] : double(profile_->as<float>()[k]);
      };
      const double h0 = std::hypot(std::exp(u0 + i * du), zs), att = I0 * std::exp(-sigma * h0);
      f[i] = att * at(0);
      if (!derivatives) continue;
      fs[i] = att * (at(8) - h0 * at(0));
      fg[i] = att * at(11);
    }
    const auto& D = projection_.D[c];
    const auto& G = projection_.G[c];
    auto dot = [&](const std::vector<double>& u) {
      double sum = 0;
      for (int i = 0; i < n; ++i) sum += D[i] * u[i];
      return sum;
    };
    auto form = [&](const std::vector<double>& u, const std::vector<double>& v) {
      double sum = 0;
      for (int i = 0; i < n; ++i) {
        sum += G[4 * i] * u[i] * v[i];
        for (int b = 1; b < 4 && i + b < n; ++b) sum += G[4 * i + b] * (u[i] * v[i + b] + u[i + b] * v[i]);
      }
      return sum;
    };
    ChannelSums& s = out[c];
    s.EE += projection_.EE[c];
    s.count += projection_.count[c];
    s.ER += dot(f), s.RR += form(f, f);
    if (!derivatives) continue;  // their sums stay 0, as the listed pass leaves them
    s.ERs += dot(fs), s.ERg += dot(fg);
    s.RRs += form(f, fs), s.RRg += form(f, fg);
    s.RsRs += form(fs, fs), s.RsRg += form(fs, fg), s.RgRg += form(fg, fg);
  }
  return out;
}

// The fit shaders' bindings (fit_reduce.comp, fit_project.comp share them) and push constants.
void ForwardModel::release_measurement() {
  for (auto& m : measured_) m.reset();
  mask_.reset();
  projection_.valid = false;
  fit_rho_floor_mm_ = 0;
}

void ForwardModel::bind_fit_buffers(vk::Pipeline& pipe, vk::Buffer& partial) {
  vk::Buffer* bufs[] = {param_buffer_.get(), profile_.get(), measured_[0].get(), measured_[1].get(),
                        measured_[2].get(),  mask_.get(),    &partial,           planes_[0].get(),
                        planes_[1].get(),    planes_[2].get(), near_list_.get()};
  pipe.bind(bufs);
}

void ForwardModel::project(Weighting weighting) {
  const auto& cam = scene_.camera;
  const size_t npix = size_t(cam.pixels[0]) * cam.pixels[1];
  const int n = profile_bins_, groups = n - 3;
  constexpr int kSums = 48;
  const bool d = precision_ == Precision::FP64;
  const size_t elem = d ? 8 : 4;
  // The near list holds at most the pixels with s x s > 1 footprints: bounded by the disk the
  // footprint rule needs, but a small image may list all of them.
  if (!near_list_ || near_list_->size() < (npix + 2) * sizeof(uint32_t))
    near_list_ = std::make_unique<vk::Buffer>(ctx_, (npix + 2) * sizeof(uint32_t));
  std::fill_n(near_list_->as<uint32_t>().data(), 2, 0u);
  if (!project_partial_ || project_partial_->size() != size_t(groups) * kSums * elem)
    project_partial_ = std::make_unique<vk::Buffer>(ctx_, size_t(groups) * kSums * elem);
  vk::Pipeline& pipe = pipeline(ShaderId::FitProject, false, int(weighting));
  bind_fit_buffers(pipe, *project_partial_);
  const Push push = fit_push(scene_, profile_bins_);
  ctx_.run([&](VkCommandBuffer cb) { pipe.record(cb, &push, uint32_t(groups), 1); });
  // The shader lists pixels in an atomic's order, which varies from run to run; the listed
  // pass's sums (and so a fit) would too (2e-8 in sigma at 2048^2): pixel order instead.
  {
    auto list = near_list_->as<uint32_t>();
    std::sort(list.begin() + 2, list.begin() + 2 + list[0]);
  }
  Projection& pr = projection_;
  for (int c = 0; c < 3; ++c) {
    pr.D[c].assign(n, 0.0);
    pr.G[c].assign(size_t(n) * 4, 0.0);
    pr.EE[c] = pr.count[c] = 0;
  }
  // Upper triangle of each 4 x 4 block: (0,0) (0,1) (0,2) (0,3) (1,1) (1,2) (1,3) (2,2) (2,3) (3,3).
  static constexpr int kRow[10] = {0, 0, 0, 0, 1, 1, 1, 2, 2, 3}, kCol[10] = {0, 1, 2, 3, 1, 2, 3, 2, 3, 3};
  for (int k = 0; k < groups; ++k)
    for (int c = 0; c < 3; ++c) {
      double v[16];
      for (int q = 0; q < 16; ++q) {
        const size_t at = size_t(k) * kSums + c * 16 + q;
        v[q] = d ? project_partial_->as<double>()[at] : double(project_partial_->as<float>()[at]);
      }
      // The data were scaled by 2^ea, the weights' model with them (fit_reduce's sums).
      const int ea = data_exp_[c], pw = int(weighting);
      for (int a = 0; a < 4; ++a) pr.D[c][k + a] += std::ldexp(v[a], (pw - 1) * ea);
      for (int e = 0; e < 10; ++e) pr.G[c][4 * (k + kRow[e]) + (kCol[e] - kRow[e])] += std::ldexp(v[4 + e], pw * ea);
      pr.EE[c] += std::ldexp(v[14], (pw - 2) * ea);
      pr.count[c] += v[15];
    }
  pr.valid = true;
  if (near_list_->as<uint32_t>()[0] >= 0.5 * double(used_pixels_)) projection_useless_sigma_ = params_[P_FOOTPRINT_SIGMA];
  pr.weighting = weighting;
  pr.floor = params_[P_WEIGHT_FLOOR];
  pr.footprint_sigma = params_[P_FOOTPRINT_SIGMA];
}

std::array<ChannelSums, 3> ForwardModel::dispatch_reduce(Weighting weighting, bool listed, bool derivatives) {
  const auto& cam = scene_.camera;
  const size_t n = listed ? near_list_->as<uint32_t>()[0] : size_t(cam.pixels[0]) * cam.pixels[1];
  std::array<ChannelSums, 3> out{};
  if (n == 0) return out;
  const uint32_t groups = uint32_t(std::clamp<size_t>((n + kWorkgroup - 1) / kWorkgroup, 1, 512));
  constexpr int kSums = 36;
  const bool d = precision_ == Precision::FP64;
  const size_t elem = d ? 8 : 4;
  if (!partial_ || partial_->size() != groups * kSums * elem) partial_ = std::make_unique<vk::Buffer>(ctx_, groups * kSums * elem);
  if (!near_list_) {  // bound even when unread
    near_list_ = std::make_unique<vk::Buffer>(ctx_, 2 * sizeof(uint32_t));
    std::fill_n(near_list_->as<uint32_t>().data(), 2, 0u);
  }
  vk::Pipeline& pipe = pipeline(ShaderId::FitReduce, derivatives, int(weighting), listed);
  bind_fit_buffers(pipe, *partial_);
  const Push push = fit_push(scene_, profile_bins_);
  ctx_.run([&](VkCommandBuffer cb) { pipe.record(cb, &push, groups, 1); });
  for (uint32_t g = 0; g < groups; ++g)
    for (int c = 0; c < 3; ++c) {
      double v[12];
      for (int k = 0; k < 12; ++k) {
        size_t at = size_t(g) * kSums + c * 12 + k;
        v[k] = d ? partial_->as<double>()[at] : double(partial_->as<float>()[at]);
      }
      // Undo the scales: data (and the weights' model) x 2^ea, model x 2^eb; weights 1/model^pw.
      const int ea = data_exp_[c], eb = model_exp_[c], pw = int(weighting);
      v[0] = std::ldexp(v[0], (pw - 2) * ea);
      for (int k : {1, 2, 3}) v[k] = std::ldexp(v[k], (pw - 1) * ea - eb);
      for (int k : {4, 5, 6, 7, 8, 9}) v[k] = std::ldexp(v[k], pw * ea - 2 * eb);
      v[10] = std::ldexp(v[10], -eb);
      ChannelSums& s = out[c];
      s.EE += v[0], s.ER += v[1], s.ERs += v[2], s.ERg += v[3], s.RR += v[4], s.RRs += v[5], s.RRg += v[6];
      s.RsRs += v[7], s.RsRg += v[8], s.RgRg += v[9], s.max_R = std::max(s.max_R, v[10]), s.count += v[11];
    }
  return out;
}

}  // namespace dilute
