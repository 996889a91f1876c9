#include "vulkan_context.h"

#include <algorithm>
#include <cstdlib>
#include <new>
#include <string>

#include <dlfcn.h>
#include <link.h>

#include "errors.h"

namespace dilute::vk {

void check(VkResult r, const char* what) {
  if (r == VK_SUCCESS) return;
  if (r == VK_ERROR_OUT_OF_DEVICE_MEMORY || r == VK_ERROR_OUT_OF_HOST_MEMORY)
    throw Error(kExitInternal, std::string(what) + ": out of " +
                                   (r == VK_ERROR_OUT_OF_DEVICE_MEMORY ? "device" : "host") +
                                   " memory (a smaller image or fewer photons per run needs less)");
  if (r == VK_ERROR_DEVICE_LOST)
    throw Error(kExitInternal, std::string(what) + ": the Vulkan device was lost (driver reset or GPU fault)");
  throw Error(kExitInternal, std::string(what) + " failed (VkResult " + std::to_string(r) + ")");
}

Fault injected_fault() {
  // Read once: the tests' way to make the driver fail where a real one can (docs/ROBUSTNESS.md).
  static const Fault fault = [] {
    const char* f = std::getenv("DILUTE_FAULT");
    if (!f) return Fault::None;
    const std::string v = f;
    return v == "device-lost" ? Fault::DeviceLost : v == "device-oom" ? Fault::DeviceOutOfMemory
                                                   : v == "host-oom" ? Fault::HostOutOfMemory : Fault::None;
  }();
  return fault;
}

namespace {

// The shared objects loaded now (their paths; the program itself and the vDSO have none).
std::vector<std::string> loaded_objects() {
  std::vector<std::string> out;
  dl_iterate_phdr(
      [](dl_phdr_info* info, size_t, void* data) {
        if (info->dlpi_name && info->dlpi_name[0] == '/') static_cast<std::vector<std::string>*>(data)->push_back(info->dlpi_name);
        return 0;
      },
      &out);
  return out;
}

// Keeps what the loader loaded since `before` (the Vulkan drivers and their libraries) resident
// past vkDestroyInstance. Why: lavapipe (Mesa 22.3.6-1+deb12u2) allocates a block once, in a
// pthread_once at its first enumeration, held by its globals; unloaded, the block is unreachable
// and LeakSanitizer reports it (128 bytes in every process: the sanitized suite failed on it).
// Resident, its globals still hold it; and a second instance does not load the driver again.
void keep_resident_since(const std::vector<std::string>& before) {
  for (const std::string& path : loaded_objects())
    if (std::find(before.begin(), before.end(), path) == before.end()) dlopen(path.c_str(), RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
}

VkInstance create_instance() {
  const std::vector<std::string> before = loaded_objects();
  VkApplicationInfo app{VK_STRUCTURE_TYPE_APPLICATION_INFO};
  app.pApplicationName = "dilute";
  app.apiVersion = VK_API_VERSION_1_1;
  VkInstanceCreateInfo ci{VK_STRUCTURE_TYPE_INSTANCE_CREATE_INFO};
  ci.pApplicationInfo = &app;
  VkInstance instance = VK_NULL_HANDLE;
  VkResult r = vkCreateInstance(&ci, nullptr, &instance);
  if (r == VK_ERROR_INCOMPATIBLE_DRIVER || r == VK_ERROR_INITIALIZATION_FAILED)
    throw NoDeviceError("no Vulkan implementation found (install mesa-vulkan-drivers for lavapipe)");
  check(r, "vkCreateInstance");
  uint32_t n = 0;  // the drivers' one-time set-up runs at the first enumeration
  vkEnumeratePhysicalDevices(instance, &n, nullptr);
  keep_resident_since(before);
  return instance;
}

std::vector<VkPhysicalDevice> physical_devices(VkInstance instance) {
  uint32_t n = 0;
  vkEnumeratePhysicalDevices(instance, &n, nullptr);
  std::vector<VkPhysicalDevice> devices(n);
  if (n) vkEnumeratePhysicalDevices(instance, &n, devices.data());
  return devices;
}

const char* type_name(VkPhysicalDeviceType t) {
  switch (t) {
    case VK_PHYSICAL_DEVICE_TYPE_DISCRETE_GPU: return "discrete";
    case VK_PHYSICAL_DEVICE_TYPE_INTEGRATED_GPU: return "integrated";
    case VK_PHYSICAL_DEVICE_TYPE_VIRTUAL_GPU: return "virtual";
    case VK_PHYSICAL_DEVICE_TYPE_CPU: return "cpu";
    default: return "other";
  }
}

int preference(VkPhysicalDeviceType t) {
  switch (t) {
    case VK_PHYSICAL_DEVICE_TYPE_DISCRETE_GPU: return 0;
    case VK_PHYSICAL_DEVICE_TYPE_INTEGRATED_GPU: return 1;
    case VK_PHYSICAL_DEVICE_TYPE_VIRTUAL_GPU: return 2;
    case VK_PHYSICAL_DEVICE_TYPE_CPU: return 3;
    default: return 4;
  }
}

bool has_extension(VkPhysicalDevice pd, const char* name) {
  uint32_t n = 0;
  vkEnumerateDeviceExtensionProperties(pd, nullptr, &n, nullptr);
  std::vector<VkExtensionProperties> ext(n);
  if (n) vkEnumerateDeviceExtensionProperties(pd, nullptr, &n, ext.data());
  for (const auto& e : ext)
    if (std::string(e.extensionName) == name) return true;
  return false;
}

DeviceInfo describe(VkPhysicalDevice pd, uint32_t index) {
  VkPhysicalDeviceSubgroupProperties sub{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_SUBGROUP_PROPERTIES};
  VkPhysicalDeviceDriverProperties drv{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_DRIVER_PROPERTIES};
  sub.pNext = &drv;
  VkPhysicalDeviceProperties2 props{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_PROPERTIES_2};
  props.pNext = &sub;
  vkGetPhysicalDeviceProperties2(pd, &props);
  VkPhysicalDeviceShaderAtomicInt64FeaturesKHR atomics{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_SHADER_ATOMIC_INT64_FEATURES_KHR};
  VkPhysicalDeviceFeatures2 features2{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_FEATURES_2};
  const bool has_atomics = has_extension(pd, VK_KHR_SHADER_ATOMIC_INT64_EXTENSION_NAME);
  if (has_atomics) features2.pNext = &atomics;
  vkGetPhysicalDeviceFeatures2(pd, &features2);
  const VkPhysicalDeviceFeatures& features = features2.features;
  DeviceInfo info;
  info.index = index;
  info.name = props.properties.deviceName;
  info.type = type_name(props.properties.deviceType);
  info.driver = std::string(drv.driverName) + " " + drv.driverInfo;
  info.float64 = features.shaderFloat64 == VK_TRUE;
  info.int64_atomics = has_atomics && features.shaderInt64 == VK_TRUE && atomics.shaderBufferInt64Atomics == VK_TRUE;
  info.max_storage_buffer_range = props.properties.limits.maxStorageBufferRange;
  // DILUTE_MAX_BUFFER_BYTES: act as a device with a smaller binding limit (tests of the tiling).
  if (const char* cap = std::getenv("DILUTE_MAX_BUFFER_BYTES"); cap && std::strtoull(cap, nullptr, 10) > 0)
    info.max_storage_buffer_range = std::min<uint64_t>(info.max_storage_buffer_range, std::strtoull(cap, nullptr, 10));
  info.subgroup_size = sub.subgroupSize;
  info.max_workgroup_count_x = props.properties.limits.maxComputeWorkGroupCount[0];
  info.max_workgroup_count_y = props.properties.limits.maxComputeWorkGroupCount[1];
  info.loop_budget_limited = drv.driverID == VK_DRIVER_ID_MESA_LLVMPIPE;
  return info;
}

std::optional<uint32_t> compute_queue_family(VkPhysicalDevice pd) {
  uint32_t n = 0;
  vkGetPhysicalDeviceQueueFamilyProperties(pd, &n, nullptr);
  std::vector<VkQueueFamilyProperties> families(n);
  vkGetPhysicalDeviceQueueFamilyProperties(pd, &n, families.data());
  for (uint32_t i = 0; i < n; ++i)
    if (families[i].queueFlags & VK_QUEUE_COMPUTE_BIT) return i;
  return std::nullopt;
}

}  // namespace

std::vector<DeviceInfo> list_devices() {
  VkInstance instance = create_instance();
  auto devices = physical_devices(instance);
  std::vector<DeviceInfo> out;
  for (uint32_t i = 0; i < devices.size(); ++i) out.push_back(describe(devices[i], i));
  vkDestroyInstance(instance, nullptr);
  if (out.empty()) throw NoDeviceError("no Vulkan device found (install mesa-vulkan-drivers for lavapipe)");
  return out;
}

Context::Context(std::optional<uint32_t> device_index) {
  instance_ = create_instance();
  auto devices = physical_devices(instance_);
  if (devices.empty()) {
    vkDestroyInstance(instance_, nullptr);
    throw NoDeviceError("no Vulkan device found (install mesa-vulkan-drivers for lavapipe)");
  }
  uint32_t chosen = 0;
  if (device_index) {
    if (*device_index >= devices.size()) {
      vkDestroyInstance(instance_, nullptr);
      throw NoDeviceError("--device " + std::to_string(*device_index) + ": there are only " +
                          std::to_string(devices.size()) + " Vulkan devices (see `dilute devices`)");
    }
    chosen = *device_index;
  } else {
    int best = 1 << 30;
    for (uint32_t i = 0; i < devices.size(); ++i) {
      VkPhysicalDeviceProperties p;
      vkGetPhysicalDeviceProperties(devices[i], &p);
      if (preference(p.deviceType) < best && compute_queue_family(devices[i])) {
        best = preference(p.deviceType);
        chosen = i;
      }
    }
  }
  physical_ = devices[chosen];
  info_ = describe(physical_, chosen);
  auto family = compute_queue_family(physical_);
  if (!family) {
    vkDestroyInstance(instance_, nullptr);
    throw NoDeviceError("Vulkan device " + info_.name + " has no compute queue");
  }
  vkGetPhysicalDeviceMemoryProperties(physical_, &memory_);

  float priority = 1.0f;
  VkDeviceQueueCreateInfo qci{VK_STRUCTURE_TYPE_DEVICE_QUEUE_CREATE_INFO};
  qci.queueFamilyIndex = *family;
  qci.queueCount = 1;
  qci.pQueuePriorities = &priority;
  VkPhysicalDeviceFeatures features{};
  features.shaderFloat64 = info_.float64 ? VK_TRUE : VK_FALSE;
  features.shaderInt64 = info_.int64_atomics ? VK_TRUE : VK_FALSE;
  VkPhysicalDeviceShaderAtomicInt64FeaturesKHR atomics{VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_SHADER_ATOMIC_INT64_FEATURES_KHR};
  atomics.shaderBufferInt64Atomics = VK_TRUE;
  const char* extensions[] = {VK_KHR_SHADER_ATOMIC_INT64_EXTENSION_NAME};
  VkDeviceCreateInfo dci{VK_STRUCTURE_TYPE_DEVICE_CREATE_INFO};
  dci.queueCreateInfoCount = 1;
  dci.pQueueCreateInfos = &qci;
  dci.pEnabledFeatures = &features;
  if (info_.int64_atomics) {
    dci.pNext = &atomics;
    dci.enabledExtensionCount = 1;
    dci.ppEnabledExtensionNames = extensions;
  }
  VkResult r = vkCreateDevice(physical_, &dci, nullptr, &device_);
  if (r != VK_SUCCESS) {
    vkDestroyInstance(instance_, nullptr);
    check(r, "vkCreateDevice");
  }
  vkGetDeviceQueue(device_, *family, 0, &queue_);
  VkCommandPoolCreateInfo pci{VK_STRUCTURE_TYPE_COMMAND_POOL_CREATE_INFO};
  pci.flags = VK_COMMAND_POOL_CREATE_RESET_COMMAND_BUFFER_BIT;
  pci.queueFamilyIndex = *family;
  check(vkCreateCommandPool(device_, &pci, nullptr, &pool_), "vkCreateCommandPool");
  VkFenceCreateInfo fci{VK_STRUCTURE_TYPE_FENCE_CREATE_INFO};
  check(vkCreateFence(device_, &fci, nullptr, &fence_), "vkCreateFence");
}

Context::~Context() {
  if (device_) {
    vkDeviceWaitIdle(device_);
    vkDestroyFence(device_, fence_, nullptr);
    vkDestroyCommandPool(device_, pool_, nullptr);
    vkDestroyDevice(device_, nullptr);
  }
  if (instance_) vkDestroyInstance(instance_, nullptr);
}

uint32_t Context::memory_type(uint32_t type_bits, VkMemoryPropertyFlags wanted,
                              VkMemoryPropertyFlags fallback) const {
  for (VkMemoryPropertyFlags flags : {wanted, fallback})
    for (uint32_t i = 0; i < memory_.memoryTypeCount; ++i)
      if ((type_bits & (1u << i)) && (memory_.memoryTypes[i].propertyFlags & flags) == flags) return i;
  throw Error(kExitInternal, "Vulkan device " + info_.name + " has no host-visible memory type");
}

void Context::run(const std::function<void(VkCommandBuffer)>& record) {
  VkCommandBufferAllocateInfo ai{VK_STRUCTURE_TYPE_COMMAND_BUFFER_ALLOCATE_INFO};
  ai.commandPool = pool_;
  ai.level = VK_COMMAND_BUFFER_LEVEL_PRIMARY;
  ai.commandBufferCount = 1;
  VkCommandBuffer cb;
  check(vkAllocateCommandBuffers(device_, &ai, &cb), "vkAllocateCommandBuffers");
  VkCommandBufferBeginInfo bi{VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
  bi.flags = VK_COMMAND_BUFFER_USAGE_ONE_TIME_SUBMIT_BIT;
  vkBeginCommandBuffer(cb, &bi);
  record(cb);
  vkEndCommandBuffer(cb);
  VkSubmitInfo si{VK_STRUCTURE_TYPE_SUBMIT_INFO};
  si.commandBufferCount = 1;
  si.pCommandBuffers = &cb;
  VkResult r = vkQueueSubmit(queue_, 1, &si, fence_);
  if (r == VK_SUCCESS) r = vkWaitForFences(device_, 1, &fence_, VK_TRUE, UINT64_MAX);
  if (r == VK_SUCCESS && injected_fault() == Fault::DeviceLost) r = VK_ERROR_DEVICE_LOST;
  if (injected_fault() == Fault::HostOutOfMemory) {
    vkResetFences(device_, 1, &fence_);
    vkFreeCommandBuffers(device_, pool_, 1, &cb);
    throw std::bad_alloc();
  }
  vkResetFences(device_, 1, &fence_);
  vkFreeCommandBuffers(device_, pool_, 1, &cb);
  check(r, "vkQueueSubmit");
}

}  // namespace dilute::vk
