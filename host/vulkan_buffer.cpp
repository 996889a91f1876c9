#include "vulkan_buffer.h"

#include <string>

#include "errors.h"

namespace dilute::vk {

namespace {
std::string size_text(uint64_t bytes) {
  return bytes >= (uint64_t(1) << 20) ? std::to_string(bytes >> 20) + " MiB" : std::to_string(bytes) + " bytes";
}
}  // namespace

Buffer::Buffer(Context& ctx, size_t bytes) : ctx_(&ctx), bytes_(bytes == 0 ? 16 : bytes) {
  // Callers split their work to fit; a request that still does not is one this device cannot run.
  if (bytes_ > ctx.info().max_storage_buffer_range)
    throw Error(kExitUsage, "the request needs a device buffer of " + size_text(bytes_) +
                                "; this device's limit (maxStorageBufferRange) is " +
                                size_text(ctx.info().max_storage_buffer_range));
  VkBufferCreateInfo bci{VK_STRUCTURE_TYPE_BUFFER_CREATE_INFO};
  bci.size = bytes_;
  bci.usage = VK_BUFFER_USAGE_STORAGE_BUFFER_BIT | VK_BUFFER_USAGE_UNIFORM_BUFFER_BIT;
  bci.sharingMode = VK_SHARING_MODE_EXCLUSIVE;
  check(vkCreateBuffer(ctx.device(), &bci, nullptr, &buffer_), "vkCreateBuffer");
  VkMemoryRequirements req;
  vkGetBufferMemoryRequirements(ctx.device(), buffer_, &req);
  VkMemoryAllocateInfo mai{VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
  mai.allocationSize = req.size;
  const VkMemoryPropertyFlags host = VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT | VK_MEMORY_PROPERTY_HOST_COHERENT_BIT;
  mai.memoryTypeIndex = ctx.memory_type(req.memoryTypeBits, host | VK_MEMORY_PROPERTY_DEVICE_LOCAL_BIT, host);
  VkResult r = injected_fault() == Fault::DeviceOutOfMemory ? VK_ERROR_OUT_OF_DEVICE_MEMORY
                                                             : vkAllocateMemory(ctx.device(), &mai, nullptr, &memory_);
  if (r != VK_SUCCESS) {
    vkDestroyBuffer(ctx.device(), buffer_, nullptr);
    check(r, "vkAllocateMemory");
  }
  vkBindBufferMemory(ctx.device(), buffer_, memory_, 0);
  check(vkMapMemory(ctx.device(), memory_, 0, VK_WHOLE_SIZE, 0, &mapped_), "vkMapMemory");
}

Buffer::Buffer(Buffer&& o) noexcept
    : ctx_(o.ctx_), bytes_(o.bytes_), buffer_(o.buffer_), memory_(o.memory_), mapped_(o.mapped_) {
  o.buffer_ = VK_NULL_HANDLE;
  o.memory_ = VK_NULL_HANDLE;
  o.mapped_ = nullptr;
}

Buffer::~Buffer() {
  if (memory_) {
    vkUnmapMemory(ctx_->device(), memory_);
    vkFreeMemory(ctx_->device(), memory_, nullptr);
  }
  if (buffer_) vkDestroyBuffer(ctx_->device(), buffer_, nullptr);
}

}  // namespace dilute::vk
