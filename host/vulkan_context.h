// Who owns the Vulkan device: instance, physical-device choice, logical device, one compute
// queue, a command pool. Everything else in host/ borrows a Context.
#pragma once
#include <vulkan/vulkan.h>

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

namespace dilute::vk {

struct DeviceInfo {
  uint32_t index = 0;
  std::string name;
  std::string type;  // "discrete", "integrated", "virtual", "cpu", "other"
  std::string driver;
  bool float64 = false;
  // 64-bit integer atomics on storage buffers (the Monte Carlo's per-pixel fixed-point tallies).
  bool int64_atomics = false;
  uint64_t max_storage_buffer_range = 0;
  uint32_t subgroup_size = 0;
  uint32_t max_workgroup_count_x = 0;
  uint32_t max_workgroup_count_y = 0;
  // lavapipe stops an invocation's loops after 65535 iterations in all (shaders/common.glsl).
  bool loop_budget_limited = false;
};

// Throws NoDeviceError when no Vulkan implementation or device is present.
std::vector<DeviceInfo> list_devices();

class Context {
 public:
  // No index: a discrete GPU, else an integrated one, else anything (lavapipe).
  explicit Context(std::optional<uint32_t> device_index = std::nullopt);
  ~Context();
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;

  const DeviceInfo& info() const { return info_; }
  VkDevice device() const { return device_; }
  uint32_t memory_type(uint32_t type_bits, VkMemoryPropertyFlags wanted, VkMemoryPropertyFlags fallback) const;

  // Records with `record`, submits, waits. Work is synchronous: a CLI call needs no overlap.
  void run(const std::function<void(VkCommandBuffer)>& record);

 private:
  VkInstance instance_ = VK_NULL_HANDLE;
  VkPhysicalDevice physical_ = VK_NULL_HANDLE;
  VkDevice device_ = VK_NULL_HANDLE;
  VkQueue queue_ = VK_NULL_HANDLE;
  VkCommandPool pool_ = VK_NULL_HANDLE;
  VkFence fence_ = VK_NULL_HANDLE;
  VkPhysicalDeviceMemoryProperties memory_{};
  DeviceInfo info_;
};

// Throws dilute::Error with the call that failed when r is not VK_SUCCESS.
void check(VkResult r, const char* what);

// DILUTE_FAULT=device-lost|device-oom|host-oom: a fault injected at the driver boundary (every
// submit reports a lost device; buffer allocations report no device memory; a submit fails
// to allocate host memory), so tests can show what a user sees when the real one happens.
enum class Fault { None, DeviceLost, DeviceOutOfMemory, HostOutOfMemory };
Fault injected_fault();

}  // namespace dilute::vk
