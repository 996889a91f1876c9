// Accuracy against time, log-log, one panel per scene, with each scene's Pareto front.
#pragma once
#include <string>
#include <vector>

namespace dilute::bench {

struct Measurement {
  std::string scene, knob, setting;
  double max_rel_error = 0, seconds = 0;
};

// Indices of the measurements of `scene` on its Pareto front (no other is both faster and
// more accurate), fastest first.
std::vector<size_t> pareto_front(const std::vector<Measurement>& rows, const std::string& scene);

// PNG (cairo), written atomically.
void write_pareto_plot(const std::string& path, const std::vector<Measurement>& rows, const std::string& title);

}  // namespace dilute::bench
