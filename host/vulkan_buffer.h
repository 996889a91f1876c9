// A storage buffer in host-visible memory (device-local too where the device has such memory),
// mapped for its whole life: the host writes inputs and reads results through data().
#pragma once
#include <vulkan/vulkan.h>

#include <cstddef>
#include <cstring>
#include <span>

#include "vulkan_context.h"

namespace dilute::vk {

class Buffer {
 public:
  Buffer(Context& ctx, size_t bytes);
  ~Buffer();
  Buffer(Buffer&& other) noexcept;
  Buffer& operator=(Buffer&&) = delete;
  Buffer(const Buffer&) = delete;

  VkBuffer handle() const { return buffer_; }
  size_t size() const { return bytes_; }
  void* data() { return mapped_; }
  template <class T>
  std::span<T> as() { return {static_cast<T*>(mapped_), bytes_ / sizeof(T)}; }
  template <class T>
  void write(std::span<const T> values) { std::memcpy(mapped_, values.data(), values.size_bytes()); }

 private:
  Context* ctx_;
  size_t bytes_;
  VkBuffer buffer_ = VK_NULL_HANDLE;
  VkDeviceMemory memory_ = VK_NULL_HANDLE;
  void* mapped_ = nullptr;
};

}  // namespace dilute::vk
