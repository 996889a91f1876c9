// The GPU forward model: single scattering (and the bulb seen directly) for a scene, evaluated
// by the Vulkan compute shaders at listed points or over the camera's whole image.
#pragma once
#include <array>
#include <map>
#include <memory>
#include <span>
#include <tuple>
#include <vector>

#include "quadrature_settings.h"
#include "scene.h"
#include "shader_library.h"
#include "vulkan_buffer.h"
#include "vulkan_context.h"
#include "vulkan_pipeline.h"

namespace dilute {

enum class EvalPath { Auto, Radial, Pixel };
const char* path_name(EvalPath p);

struct RgbImage {
  int width = 0, height = 0;
  std::vector<float> channel[3];  // row-major, row 0 at the top (y = origin + (j + 1/2) p)
  // Read from half-float channels (read_rgb_exr): they end at 65504, where an HDR merge clips.
  std::array<bool, 3> half{};
};

// One line of sight: reduced scattering q, bulb radiance lq before attenuation, hit depth.
// Weighted sums over the masked pixels, per channel, for beta = 1 predictions R and their
// derivatives Rs = dR/dsigma, Rg = dR/dg (fit_reduce.comp).
struct ChannelSums {
  double EE = 0, ER = 0, ERs = 0, ERg = 0, RR = 0, RRs = 0, RRg = 0, RsRs = 0, RsRg = 0, RgRg = 0, max_R = 0, count = 0;
};
enum class Weighting { Uniform = 0, Poisson = 1, Relative = 2 };

struct LineValues {
  std::array<double, 3> q{};
  std::array<double, 3> lq{};
  std::array<double, 3> dq_dsigma{}, dq_dg{};  // fit derivatives (point source, HG)
  double z_front = -1;
  double loops = 0;  // loop iterations the shader spent (lavapipe's budget)
};

class ForwardModel {
 public:
  ForwardModel(vk::Context& ctx, const Scene& scene, Precision precision, QuadratureSettings quadrature);
  ~ForwardModel();

  // Radiance (W mm^-2 sr^-1 per channel) at tank points (x_mm, y_mm).
  std::vector<Rgb> radiance_at(std::span<const std::array<double, 2>> points_mm, EvalPath path);
  // The camera's image: each pixel the average radiance over its footprint.
  RgbImage render(EvalPath path);
  void render(EvalPath path, RgbImage& out);  // reuses out's memory

  EvalPath resolve(EvalPath requested) const;  // Auto -> Radial when the scene is symmetric
  const Scene& scene() const { return scene_; }
  // A new medium for the same scene (same pipelines when the shader variant stays the same).
  void set_medium(const Medium& medium, bool validate = true);  // no validation: a fit's weight model
  Precision precision() const { return precision_; }  // may differ from the requested one
  vk::Context& context() const { return ctx_; }
  const std::vector<std::string>& notes() const { return notes_; }  // what was changed, and why
  // Lines of sight at offsets (dx, dy) from the source (mm), as the shaders return them.
  std::vector<LineValues> trace(std::span<const std::array<double, 2>> offsets_mm, bool derivatives = false);

  // The fit: the measured image and its mask (1 = use) go to the device once; each call of
  // reduce() evaluates the current medium over all masked pixels and returns the sums.
  // Symmetric scenes project the data onto the profile's basis once per weighting round
  // (fit_project.comp), after which a call costs one profile trace, the few pixels next to
  // the source, and O(bins) on the host; need_max (the paper's objective: max R) or a medium
  // too attenuating for the projection's basis visits every pixel instead (exact path).
  void upload_measurement(const RgbImage& image, const std::vector<uint8_t>& mask);
  // Frees the measurement's device planes (after a fit, before rendering its prediction).
  void release_measurement();
  // derivatives = false (a derivative-free optimiser) traces the profile without dR/dsigma,
  // dR/dg: the derivative sums come back 0, and each call costs about half.
  std::array<ChannelSums, 3> reduce(Weighting weighting, double weight_floor, bool need_max = false,
                                    bool derivatives = true);
  // For tests and benchmarks: whether the last reduce() used the projection.
  bool last_reduce_projected() const { return last_projected_; }
  // Renders the current medium into the device planes that Poisson/relative weights read.
  void update_weight_model();

 private:
  vk::Pipeline& pipeline(ShaderId id, bool derivatives = false, int weighting = 0, bool listed = false);
  std::array<ChannelSums, 3> dispatch_reduce(Weighting weighting, bool listed, bool derivatives);
  void project(Weighting weighting);
  void bind_fit_buffers(vk::Pipeline& pipe, vk::Buffer& partial);
  bool projection_applies() const;
  int fit_bins() const;
  // Radial profile on the log grid into profile_: the fit's bins (fit = true, with or without
  // derivatives) or the renderer's.
  void build_profile(bool fit, bool derivatives);
  void upload_params();
  Rgb finish(double rho, const LineValues& v) const;
  void fill_image(ShaderId id, vk::Buffer& profile, int bins, RgbImage* out);  // null: keep on device
  void supersample_listed_pixels(std::span<const uint32_t> list, RgbImage& img);
  void supersample_batch(std::span<const uint32_t> list, RgbImage& img);
  void check_loop_budget(double loops) const;

  vk::Context& ctx_;
  Scene scene_;
  Medium medium_;
  Precision precision_;
  QuadratureSettings quad_;
  std::vector<double> params_;
  std::unique_ptr<vk::Buffer> param_buffer_;
  std::unique_ptr<vk::Buffer> planes_[3], status_;
  std::map<std::tuple<ShaderId, bool, int, bool>, std::unique_ptr<vk::Pipeline>> pipelines_;
  // The projection of the data (per channel: D_i, G_i,i..i+3 at the fit's profile nodes).
  struct Projection {
    bool valid = false;
    Weighting weighting = Weighting::Uniform;
    double floor = 0, footprint_sigma = 0;
    std::array<std::vector<double>, 3> D, G;  // G: 4 per node (band 0..3)
    std::array<double, 3> EE{}, count{};
  } projection_;
  std::unique_ptr<vk::Buffer> near_list_, project_partial_;
  bool last_projected_ = false;
  double projection_useless_sigma_ = -1;  // footprint sigma at which the projection was useless
  size_t used_pixels_ = 0;                 // in the uploaded mask
  double fit_rho_floor_mm_ = 0;            // the uploaded mask's nearest footprint to the source (0: none)
  // The fit's sums scale the data by 2^data_exp_ (from the measurement) and the model by
  // 2^model_exp_ (from the fit profile at the current medium), per channel (PC_FIT_DATA_SCALE,
  // PC_FIT_SCALED_INTENSITY = I0 2^model_exp_, P_FIT_WEIGHT_FLOOR).
  std::array<int, 3> data_exp_{}, model_exp_{};
  static constexpr size_t kProjectionMinPixels = 65536;
  std::unique_ptr<vk::Buffer> profile_;
  int profile_bins_ = 0;
  std::unique_ptr<vk::Buffer> measured_[3], mask_, partial_;
  bool channels_equal_ = false;
  std::vector<std::string> notes_;
};

// The parameter buffer (shaders/params.h) for a scene, in float64. Exposed for tests.
std::vector<double> build_params(const Scene& scene, const Medium& medium, const QuadratureSettings& q);
// Sphere far field = point source with I0 times this: the mean of e^{sigma r mu} over the
// bulb's projected disk, 2((x-1)e^x + 1)/x^2 with x = sigma r.
double sphere_far_factor(double sigma_r);
double sphere_far_factor_slope(double sigma_r);  // dA/dx

}  // namespace dilute
