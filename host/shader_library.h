// The embedded SPIR-V of every compute shader, by name and precision.
#pragma once
#include <cstdint>
#include <span>

namespace dilute {

enum class Precision { FP32, FP64 };
enum class ShaderId { Points, Image, Fill, FitReduce, FitProject, MonteCarlo, MonteCarloImage };

std::span<const uint32_t> shader_spirv(ShaderId id, Precision p);
const char* precision_name(Precision p);

}  // namespace dilute
