#include "pareto_plot.h"

#include <cairo.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>

#include "errors.h"
#include "png_canvas.h"

namespace dilute::bench {

namespace {
// Errors below this are drawn on the floor (a float64 reference cannot resolve them).
constexpr double kErrorFloor = 1e-16;
double shown(double e) { return std::max(e, kErrorFloor); }
}  // namespace

std::vector<size_t> pareto_front(const std::vector<Measurement>& rows, const std::string& scene) {
  std::vector<size_t> idx;
  for (size_t k = 0; k < rows.size(); ++k)
    if (rows[k].scene == scene && std::isfinite(rows[k].max_rel_error)) idx.push_back(k);
  std::sort(idx.begin(), idx.end(), [&](size_t a, size_t b) {
    return rows[a].seconds != rows[b].seconds ? rows[a].seconds < rows[b].seconds : rows[a].max_rel_error < rows[b].max_rel_error;
  });
  std::vector<size_t> front;
  double best = HUGE_VAL;
  for (size_t k : idx)
    if (rows[k].max_rel_error < best) front.push_back(k), best = rows[k].max_rel_error;
  return front;
}

void write_pareto_plot(const std::string& path, const std::vector<Measurement>& rows, const std::string& title) {
  std::vector<std::string> scenes, knobs;
  for (const auto& r : rows) {
    if (std::find(scenes.begin(), scenes.end(), r.scene) == scenes.end()) scenes.push_back(r.scene);
    if (std::find(knobs.begin(), knobs.end(), r.knob) == knobs.end()) knobs.push_back(r.knob);
  }
  if (scenes.empty()) throw OutputError(path + ": nothing to plot");
  const int cols = 2, rows_n = int(scenes.size() + 1) / 2, PW = 560, PH = 420, head = 40, legend = 150;
  const int W = cols * PW, H = head + rows_n * PH + legend;
  PngCanvas canvas(W, H, title, 16);
  cairo_t* cr = canvas.cr();
  auto colour = [&](const std::string& knob) {
    static const double pal[][3] = {{0.85, 0.1, 0.1}, {0.1, 0.55, 0.1}, {0.1, 0.2, 0.85}, {0.8, 0.5, 0.0},
                                    {0.6, 0.1, 0.7}, {0.0, 0.6, 0.65}, {0.45, 0.45, 0.45}, {0.9, 0.3, 0.6},
                                    {0.55, 0.35, 0.15}, {0.0, 0.0, 0.0}, {0.55, 0.75, 0.1}, {0.3, 0.6, 1.0}};
    size_t i = std::find(knobs.begin(), knobs.end(), knob) - knobs.begin();
    return pal[i % 12];
  };
  for (size_t s = 0; s < scenes.size(); ++s) {
    const double ox = (s % cols) * PW, oy = head + (s / cols) * PH;
    const double l = ox + 70, r = ox + PW - 20, t = oy + 30, b = oy + PH - 50;
    double tmin = HUGE_VAL, tmax = 0, emin = HUGE_VAL, emax = 0;
    for (const auto& m : rows)
      if (m.scene == scenes[s] && std::isfinite(m.max_rel_error) && m.seconds > 0) {
        tmin = std::min(tmin, m.seconds), tmax = std::max(tmax, m.seconds);
        emin = std::min(emin, shown(m.max_rel_error)), emax = std::max(emax, shown(m.max_rel_error));
      }
    if (!(tmax > 0)) continue;
    const double lt0 = std::floor(std::log10(tmin)), lt1 = std::max(std::ceil(std::log10(tmax)), lt0 + 1);
    const double le0 = std::floor(std::log10(emin)), le1 = std::max(std::ceil(std::log10(emax)), le0 + 1);
    auto X = [&](double v) { return l + (r - l) * (std::log10(v) - lt0) / (lt1 - lt0); };
    auto Y = [&](double v) { return b - (b - t) * (std::log10(shown(v)) - le0) / (le1 - le0); };
    cairo_set_font_size(cr, 11);
    cairo_set_line_width(cr, 1);
    for (double d = le0; d <= le1; d += std::max(1.0, std::floor((le1 - le0) / 8))) {
      cairo_set_source_rgb(cr, 0.9, 0.9, 0.9);
      cairo_move_to(cr, l, Y(std::pow(10, d)));
      cairo_line_to(cr, r, Y(std::pow(10, d)));
      cairo_stroke(cr);
      char buf[16];
      std::snprintf(buf, sizeof buf, "1e%+03d", int(d));
      cairo_set_source_rgb(cr, 0, 0, 0);
      cairo_move_to(cr, ox + 22, Y(std::pow(10, d)) + 4);
      cairo_show_text(cr, buf);
    }
    for (double d = lt0; d <= lt1; d += 1) {
      cairo_set_source_rgb(cr, 0.9, 0.9, 0.9);
      cairo_move_to(cr, X(std::pow(10, d)), t);
      cairo_line_to(cr, X(std::pow(10, d)), b);
      cairo_stroke(cr);
      char buf[16];
      std::snprintf(buf, sizeof buf, "%g s", std::pow(10, d));
      cairo_set_source_rgb(cr, 0, 0, 0);
      cairo_move_to(cr, X(std::pow(10, d)) - 14, b + 16);
      cairo_show_text(cr, buf);
    }
    cairo_rectangle(cr, l, t, r - l, b - t);
    cairo_stroke(cr);
    cairo_set_font_size(cr, 13);
    cairo_move_to(cr, l, t - 10);
    cairo_show_text(cr, ("scene: " + scenes[s]).c_str());
    cairo_set_font_size(cr, 11);
    cairo_move_to(cr, (l + r) / 2 - 60, b + 34);
    cairo_show_text(cr, "time (s, log)  vs  max relative error (log)");
    // Pareto front first (under the points).
    auto front = pareto_front(rows, scenes[s]);
    cairo_set_source_rgb(cr, 0.2, 0.2, 0.2);
    cairo_set_line_width(cr, 1.4);
    for (size_t k = 0; k < front.size(); ++k) {
      const auto& m = rows[front[k]];
      if (k == 0) cairo_move_to(cr, X(m.seconds), Y(m.max_rel_error));
      else cairo_line_to(cr, X(m.seconds), Y(m.max_rel_error));
    }
    cairo_stroke(cr);
    for (size_t k = 0; k < rows.size(); ++k) {
      const auto& m = rows[k];
      if (m.scene != scenes[s] || !std::isfinite(m.max_rel_error) || !(m.seconds > 0)) continue;
      const double* c = colour(m.knob);
      cairo_set_source_rgb(cr, c[0], c[1], c[2]);
      cairo_arc(cr, X(m.seconds), Y(m.max_rel_error), 3.5, 0, 2 * M_PI);
      cairo_fill(cr);
    }
    for (size_t k : front) {  // front points ringed
      cairo_set_source_rgb(cr, 0, 0, 0);
      cairo_arc(cr, X(rows[k].seconds), Y(rows[k].max_rel_error), 6, 0, 2 * M_PI);
      cairo_stroke(cr);
    }
  }
  cairo_set_font_size(cr, 12);
  for (size_t k = 0; k < knobs.size(); ++k) {
    const double* c = colour(knobs[k]);
    const double x = 30 + (k % 4) * 270, y = head + rows_n * PH + 25 + (k / 4) * 22;
    cairo_set_source_rgb(cr, c[0], c[1], c[2]);
    cairo_arc(cr, x, y - 4, 4, 0, 2 * M_PI);
    cairo_fill(cr);
    cairo_move_to(cr, x + 10, y);
    cairo_show_text(cr, knobs[k].c_str());
  }
  cairo_set_source_rgb(cr, 0, 0, 0);
  cairo_move_to(cr, 30, H - 20);
  cairo_show_text(cr, "ringed, joined: the Pareto front (nothing else is both faster and more accurate)");
  canvas.save(path);
}

}  // namespace dilute::bench
