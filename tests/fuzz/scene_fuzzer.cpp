// Fuzzes the scene parser: JSON text in, a validated Scene or an InputError out.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "errors.h"
#include "scene.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    dilute::Scene s = dilute::parse_scene_text(std::string_view(reinterpret_cast<const char*>(data), size), "fuzz.json");
    (void)s.symmetric();
    if (s.medium) (void)s.face_disc_radius_mm();
  } catch (const dilute::Error&) {
    // a refusal with a message is the correct outcome for bad input
  }
  return 0;
}
