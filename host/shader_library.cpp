#include "shader_library.h"

#include <cstdint>

#include "fill_fp32.h"
#include "fill_fp64.h"
#include "fit_project_fp32.h"
#include "fit_project_fp64.h"
#include "fit_reduce_fp32.h"
#include "fit_reduce_fp64.h"
#include "image_fp32.h"
#include "monte_carlo_fp32.h"
#include "monte_carlo_image_fp32.h"
#include "image_fp64.h"
#include "points_fp32.h"
#include "points_fp64.h"

namespace dilute {

std::span<const uint32_t> shader_spirv(ShaderId id, Precision p) {
  const bool d = p == Precision::FP64;
  switch (id) {
    case ShaderId::Points: return d ? std::span<const uint32_t>(points_fp64_spirv) : std::span<const uint32_t>(points_fp32_spirv);
    case ShaderId::Image: return d ? std::span<const uint32_t>(image_fp64_spirv) : std::span<const uint32_t>(image_fp32_spirv);
    case ShaderId::Fill: return d ? std::span<const uint32_t>(fill_fp64_spirv) : std::span<const uint32_t>(fill_fp32_spirv);
    case ShaderId::FitReduce:
      return d ? std::span<const uint32_t>(fit_reduce_fp64_spirv) : std::span<const uint32_t>(fit_reduce_fp32_spirv);
    case ShaderId::MonteCarlo:  // float32 only: a statistical estimate
      return std::span<const uint32_t>(monte_carlo_fp32_spirv);
    case ShaderId::MonteCarloImage:
      return std::span<const uint32_t>(monte_carlo_image_fp32_spirv);
    case ShaderId::FitProject:
      return d ? std::span<const uint32_t>(fit_project_fp64_spirv) : std::span<const uint32_t>(fit_project_fp32_spirv);
  }
  return {};
}

const char* precision_name(Precision p) { return p == Precision::FP64 ? "fp64" : "fp32"; }

}  // namespace dilute
