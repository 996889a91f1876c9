// A white cairo canvas with a title, saved as PNG atomically: what every plot here starts and
// ends with (profile, accuracy-versus-time, validity map).
#pragma once
#include <cairo.h>

#include <string>

namespace dilute {

class PngCanvas {
 public:
  PngCanvas(int width, int height, const std::string& title, double title_size = 15);
  ~PngCanvas();
  PngCanvas(const PngCanvas&) = delete;
  PngCanvas& operator=(const PngCanvas&) = delete;
  cairo_t* cr() const { return cr_; }
  // Writes through a temporary file and a rename; throws OutputError naming path.
  void save(const std::string& path);

 private:
  cairo_surface_t* surface_;
  cairo_t* cr_;
};

}  // namespace dilute
