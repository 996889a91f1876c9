// Fuzzes the image loader: bytes in, an RGB image of the size its header states, or an
// InputError out.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <span>

#include "errors.h"
#include "exr_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    dilute::RgbImage img = dilute::read_rgb_exr_bytes(std::span<const uint8_t>(data, size), "fuzz.exr", 1 << 16);
    const size_t n = size_t(img.width) * size_t(img.height);
    for (const auto& ch : img.channel)
      if (ch.size() != n) std::abort();  // a loaded image must be whole
  } catch (const dilute::Error&) {
  }
  return 0;
}
