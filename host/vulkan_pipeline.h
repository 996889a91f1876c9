// A compute pipeline: one SPIR-V module, its specialization constants (which effects are
// compiled in), N storage-buffer bindings and a push-constant block.
#pragma once
#include <vulkan/vulkan.h>

#include <cstdint>
#include <span>
#include <vector>

#include "vulkan_buffer.h"
#include "vulkan_context.h"

namespace dilute::vk {

// Specialization constant: id and a 32-bit value (bools as 0/1, as Vulkan wants them).
struct SpecConstant {
  uint32_t id;
  int32_t value;
};

class Pipeline {
 public:
  Pipeline(Context& ctx, std::span<const uint32_t> spirv, uint32_t buffer_count,
           std::vector<SpecConstant> constants, uint32_t push_bytes);
  ~Pipeline();
  Pipeline(const Pipeline&) = delete;
  Pipeline& operator=(const Pipeline&) = delete;

  // Binds buffers to bindings 0..N-1 (a new descriptor set; the old one is released).
  void bind(std::span<Buffer* const> buffers);
  // Records one dispatch into cb (after bind).
  void record(VkCommandBuffer cb, const void* push, uint32_t gx, uint32_t gy, uint32_t gz = 1) const;

 private:
  Context* ctx_;
  uint32_t buffer_count_;
  uint32_t push_bytes_;
  VkShaderModule module_ = VK_NULL_HANDLE;
  VkDescriptorSetLayout set_layout_ = VK_NULL_HANDLE;
  VkPipelineLayout layout_ = VK_NULL_HANDLE;
  VkPipeline pipeline_ = VK_NULL_HANDLE;
  VkDescriptorPool pool_ = VK_NULL_HANDLE;
  VkDescriptorSet set_ = VK_NULL_HANDLE;
};

// A barrier between two dispatches that share buffers.
void compute_barrier(VkCommandBuffer cb);

}  // namespace dilute::vk
