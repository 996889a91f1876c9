#include "validity_plot.h"

#include <cairo.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>

#include "errors.h"
#include "png_canvas.h"

namespace dilute::cmd {

void write_validity_plot(const std::string& path, const std::vector<ValidityPoint>& pts, const std::string& title,
                         const MapStyle& style) {
  std::vector<double> gs, xs, ys;
  for (const auto& p : pts) {
    if (std::find(gs.begin(), gs.end(), p.g) == gs.end()) gs.push_back(p.g);
    if (std::find(xs.begin(), xs.end(), p.extinction) == xs.end()) xs.push_back(p.extinction);
    if (std::find(ys.begin(), ys.end(), p.absorption) == ys.end()) ys.push_back(p.absorption);
  }
  std::sort(xs.begin(), xs.end());
  std::sort(ys.begin(), ys.end());
  if (xs.empty() || ys.empty()) throw OutputError(path + ": nothing to plot");
  const int PW = 520, PH = 440, head = 40, W = PW * int(gs.size()) + 90, H = head + PH;
  PngCanvas canvas(W, H, title);
  cairo_t* cr = canvas.cr();
  // Colour: energy difference 0 -> 1, linear, white -> dark red.
  auto colour = [&](double v, double rgb[3]) {
    const double t = std::clamp(v / style.full_scale, 0.0, 1.0);
    rgb[0] = 1 - 0.45 * t, rgb[1] = 1 - 0.95 * t, rgb[2] = 1 - 0.9 * t;
  };
  const double x0 = xs.front(), x1 = xs.back(), y0 = ys.front(), y1 = ys.back();
  const double dx = xs.size() > 1 ? (x1 - x0) / (xs.size() - 1) : 1, dy = ys.size() > 1 ? (y1 - y0) / (ys.size() - 1) : 1;
  for (size_t gi = 0; gi < gs.size(); ++gi) {
    const double l = gi * PW + 80, r = l + PW - 110, t = head + 30, b = head + PH - 60;
    auto X = [&](double x) { return l + (r - l) * (x - (x0 - 0.5 * dx)) / (x1 - x0 + dx); };
    auto Y = [&](double y) { return b - (b - t) * (y - (y0 - 0.5 * dy)) / (y1 - y0 + dy); };
    cairo_set_source_rgb(cr, 0.85, 0.85, 0.85);  // no data (kappa >= sigma: nothing scatters)
    cairo_rectangle(cr, l, t, r - l, b - t);
    cairo_fill(cr);
    std::map<std::pair<size_t, size_t>, double> value;
    for (const auto& p : pts)
      if (p.g == gs[gi]) {
        const size_t i = std::find(xs.begin(), xs.end(), p.extinction) - xs.begin();
        const size_t j = std::find(ys.begin(), ys.end(), p.absorption) - ys.begin();
        value[{i, j}] = p.energy_difference;
        double rgb[3];
        colour(p.energy_difference, rgb);
        cairo_set_source_rgb(cr, rgb[0], rgb[1], rgb[2]);
        cairo_rectangle(cr, X(p.extinction - 0.5 * dx), Y(p.absorption + 0.5 * dy), X(x0 + dx) - X(x0), Y(y0) - Y(y0 + dy));
        cairo_fill(cr);
        if (p.unreliable) {  // crossed out: its figure is not to be trusted
          cairo_set_source_rgb(cr, 0, 0, 0);
          cairo_set_line_width(cr, 1);
          const double ax = X(p.extinction - 0.4 * dx), bx = X(p.extinction + 0.4 * dx);
          const double ay = Y(p.absorption - 0.4 * dy), by = Y(p.absorption + 0.4 * dy);
          cairo_move_to(cr, ax, ay), cairo_line_to(cr, bx, by);
          cairo_move_to(cr, ax, by), cairo_line_to(cr, bx, ay);
          cairo_stroke(cr);
        }
      }
    // 5 % contour: the cell edges where the value crosses 0.05.
    cairo_set_source_rgb(cr, 0, 0, 0);
    cairo_set_line_width(cr, 2.5);
    for (const auto& [ij, v] : value) {
      auto edge = [&](size_t i2, size_t j2, double ax, double ay, double bx, double by) {
        auto it = value.find({i2, j2});
        if (style.contour > 0 && it != value.end() && ((v < style.contour) != (it->second < style.contour))) {
          cairo_move_to(cr, X(ax), Y(ay));
          cairo_line_to(cr, X(bx), Y(by));
          cairo_stroke(cr);
        }
      };
      const double cx = xs[ij.first], cy = ys[ij.second];
      edge(ij.first + 1, ij.second, cx + 0.5 * dx, cy - 0.5 * dy, cx + 0.5 * dx, cy + 0.5 * dy);
      edge(ij.first, ij.second + 1, cx - 0.5 * dx, cy + 0.5 * dy, cx + 0.5 * dx, cy + 0.5 * dy);
    }
    if (style.paper_domain) {  // the paper's claim: sigma < 0.04 for kappa < 0.004 (dashed)
      const double dash[] = {6, 4};
      cairo_set_dash(cr, dash, 2, 0);
      cairo_set_source_rgb(cr, 0.1, 0.3, 0.9);
      cairo_set_line_width(cr, 1.5);
      cairo_rectangle(cr, X(std::max(0.0, x0 - 0.5 * dx)), Y(std::min(0.004, y1 + 0.5 * dy)), X(std::min(0.04, x1 + 0.5 * dx)) - X(std::max(0.0, x0 - 0.5 * dx)),
                      Y(std::max(0.0, y0 - 0.5 * dy)) - Y(std::min(0.004, y1 + 0.5 * dy)));
      cairo_stroke(cr);
      cairo_set_dash(cr, nullptr, 0, 0);
    }
    cairo_set_source_rgb(cr, 0, 0, 0);
    cairo_set_line_width(cr, 1);
    cairo_rectangle(cr, l, t, r - l, b - t);
    cairo_stroke(cr);
    cairo_set_font_size(cr, 11);
    char buf[64];
    for (size_t i = 0; i < xs.size(); i += std::max<size_t>(1, xs.size() / 6)) {
      std::snprintf(buf, sizeof buf, "%g", xs[i]);
      cairo_move_to(cr, X(xs[i]) - 12, b + 16);
      cairo_show_text(cr, buf);
    }
    for (size_t j = 0; j < ys.size(); j += std::max<size_t>(1, ys.size() / 6)) {
      std::snprintf(buf, sizeof buf, "%g", ys[j]);
      cairo_move_to(cr, l - 48, Y(ys[j]) + 4);
      cairo_show_text(cr, buf);
    }
    cairo_set_font_size(cr, 12);
    cairo_move_to(cr, l + 40, b + 36);
    cairo_show_text(cr, style.x_label.c_str());
    cairo_save(cr);
    cairo_move_to(cr, l - 60, b - 60);
    cairo_rotate(cr, -M_PI / 2);
    cairo_show_text(cr, style.y_label.c_str());
    cairo_restore(cr);
    std::snprintf(buf, sizeof buf, "g = %g", gs[gi]);
    cairo_set_font_size(cr, 13);
    cairo_move_to(cr, l, t - 10);
    cairo_show_text(cr, buf);
  }
  cairo_set_font_size(cr, 11);
  cairo_move_to(cr, 20, H - 12);
  const bool crossed = std::any_of(pts.begin(), pts.end(), [](const ValidityPoint& p) { return p.unreliable; });
  cairo_show_text(cr, (style.legend + (crossed ? "; crossed out: the Monte Carlo unreliable there (the CSV's unreliable column)" : "")).c_str());
  canvas.save(path);
}

}  // namespace dilute::cmd
