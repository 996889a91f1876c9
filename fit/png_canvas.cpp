#include "png_canvas.h"

#include "atomic_file.h"
#include "errors.h"

namespace dilute {

PngCanvas::PngCanvas(int width, int height, const std::string& title, double title_size)
    : surface_(cairo_image_surface_create(CAIRO_FORMAT_RGB24, width, height)), cr_(cairo_create(surface_)) {
  cairo_set_source_rgb(cr_, 1, 1, 1);
  cairo_paint(cr_);
  cairo_select_font_face(cr_, "sans-serif", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_NORMAL);
  cairo_set_source_rgb(cr_, 0, 0, 0);
  cairo_set_font_size(cr_, title_size);
  cairo_move_to(cr_, 20, 26);
  cairo_show_text(cr_, title.c_str());
}

PngCanvas::~PngCanvas() {
  cairo_destroy(cr_);
  cairo_surface_destroy(surface_);
}

void PngCanvas::save(const std::string& path) {
  cairo_surface_flush(surface_);
  write_atomically(path, [&](const std::string& temp) {
    if (cairo_surface_write_to_png(surface_, temp.c_str()) != CAIRO_STATUS_SUCCESS) throw OutputError(path + ": cannot write the PNG");
  });
}

}  // namespace dilute
