#include "profile_plot.h"

#include <cairo.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "errors.h"
#include "png_canvas.h"

namespace dilute::fit {

RadialProfile radial_profile(const Scene& scene, const RgbImage& img, const std::vector<uint8_t>& mask, int bins) {
  const auto& cam = scene.camera;
  const auto& sp = scene.source.position_mm;
  std::vector<double> rho(mask.size(), 0);
  double lo = HUGE_VAL, hi = 0;
  for (size_t k = 0; k < mask.size(); ++k) {
    if (!mask[k]) continue;
    const int i = int(k % size_t(img.width)), j = int(k / size_t(img.width));
    rho[k] = std::hypot(cam.origin_mm[0] + (i + 0.5) * cam.mm_per_pixel - sp[0], cam.origin_mm[1] + (j + 0.5) * cam.mm_per_pixel - sp[1]);
    lo = std::min(lo, rho[k]), hi = std::max(hi, rho[k]);
  }
  RadialProfile p;
  if (!(hi > lo)) return p;
  const double u0 = std::log(lo), du = (std::log(hi * 1.0001) - u0) / bins;
  std::vector<double> n(bins, 0), r(bins, 0);
  std::vector<std::array<double, 3>> s(bins, {0, 0, 0});
  for (size_t k = 0; k < mask.size(); ++k) {
    if (!mask[k]) continue;
    int b = std::clamp(int((std::log(rho[k]) - u0) / du), 0, bins - 1);
    n[b] += 1, r[b] += rho[k];
    for (int c = 0; c < 3; ++c) s[b][c] += img.channel[c][k];
  }
  for (int b = 0; b < bins; ++b)
    if (n[b] > 0) {
      p.rho_mm.push_back(r[b] / n[b]);
      p.value.push_back({s[b][0] / n[b], s[b][1] / n[b], s[b][2] / n[b]});
      p.pixels.push_back(n[b]);
    }
  return p;
}

void write_profile_plot(const std::string& path, const RadialProfile& measured, const RadialProfile& fitted,
                        const std::string& title) {
  const int W = 900, H = 600, left = 90, right = 30, top = 50, bottom = 70;
  double xmax = 0, ymin = HUGE_VAL, ymax = 0;
  for (const auto* p : {&measured, &fitted})
    for (size_t k = 0; k < p->rho_mm.size(); ++k) {
      xmax = std::max(xmax, p->rho_mm[k]);
      for (double v : p->value[k])
        if (v > 0) ymin = std::min(ymin, v), ymax = std::max(ymax, v);
    }
  if (!(ymax > 0) || !(xmax > 0)) throw OutputError(path + ": nothing to plot (no positive profile values)");
  const double ly0 = std::floor(std::log10(ymin)), ly1 = std::ceil(std::log10(ymax));
  auto X = [&](double x) { return left + (W - left - right) * x / xmax; };
  auto Y = [&](double v) { return top + (H - top - bottom) * (ly1 - std::log10(v)) / std::max(ly1 - ly0, 1.0); };

  PngCanvas canvas(W, H, title);
  cairo_t* cr = canvas.cr();
  cairo_set_font_size(cr, 13);
  // axes, decade grid and labels
  cairo_set_line_width(cr, 1);
  for (double d = ly0; d <= ly1; d += 1) {
    cairo_set_source_rgb(cr, 0.88, 0.88, 0.88);
    cairo_move_to(cr, left, Y(std::pow(10, d)));
    cairo_line_to(cr, W - right, Y(std::pow(10, d)));
    cairo_stroke(cr);
    char buf[32];
    std::snprintf(buf, sizeof buf, "1e%+03d", int(d));
    cairo_set_source_rgb(cr, 0, 0, 0);
    cairo_move_to(cr, 20, Y(std::pow(10, d)) + 4);
    cairo_show_text(cr, buf);
  }
  const double step = xmax > 200 ? 50 : xmax > 80 ? 20 : xmax > 20 ? 5 : 1;
  for (double x = 0; x <= xmax; x += step) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%g", x);
    cairo_move_to(cr, X(x) - 8, H - bottom + 20);
    cairo_show_text(cr, buf);
  }
  cairo_set_source_rgb(cr, 0, 0, 0);
  cairo_rectangle(cr, left, top, W - left - right, H - top - bottom);
  cairo_stroke(cr);
  cairo_move_to(cr, W / 2 - 140, H - 20);
  cairo_show_text(cr, "distance from the source rho (mm)");
  cairo_save(cr);
  cairo_move_to(cr, 14, H / 2 + 120);
  cairo_rotate(cr, -M_PI / 2);
  cairo_show_text(cr, "radiance (W mm^-2 sr^-1 for the scene's intensity in W/sr)");
  cairo_restore(cr);
  // data: dots; fit: lines
  const double colour[3][3] = {{0.85, 0.1, 0.1}, {0.1, 0.6, 0.1}, {0.1, 0.2, 0.85}};
  cairo_rectangle(cr, left, top, W - left - right, H - top - bottom);
  cairo_clip(cr);
  for (int c = 0; c < 3; ++c) {
    cairo_set_source_rgb(cr, colour[c][0], colour[c][1], colour[c][2]);
    for (size_t k = 0; k < measured.rho_mm.size(); ++k)
      if (measured.value[k][c] > 0) {
        cairo_arc(cr, X(measured.rho_mm[k]), Y(measured.value[k][c]), 2.2, 0, 2 * M_PI);
        cairo_fill(cr);
      }
    cairo_set_line_width(cr, 1.6);
    bool started = false;
    for (size_t k = 0; k < fitted.rho_mm.size(); ++k) {
      if (!(fitted.value[k][c] > 0)) continue;
      if (!started) cairo_move_to(cr, X(fitted.rho_mm[k]), Y(fitted.value[k][c]));
      else cairo_line_to(cr, X(fitted.rho_mm[k]), Y(fitted.value[k][c]));
      started = true;
    }
    cairo_stroke(cr);
  }
  cairo_reset_clip(cr);
  cairo_set_font_size(cr, 13);
  const char* names[3] = {"R", "G", "B"};
  for (int c = 0; c < 3; ++c) {
    cairo_set_source_rgb(cr, colour[c][0], colour[c][1], colour[c][2]);
    cairo_move_to(cr, W - right - 210, top + 22 + 18 * c);
    std::string label = std::string(names[c]) + ": measured (dots), fit (line)";
    cairo_show_text(cr, label.c_str());
  }
  canvas.save(path);
}

}  // namespace dilute::fit
