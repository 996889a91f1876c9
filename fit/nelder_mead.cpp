#include "nelder_mead.h"

#include <algorithm>
#include <cmath>
#include <numeric>

namespace dilute::fit {

NelderMead::NelderMead(std::vector<double> start, std::vector<double> step, double tolerance, int max_evaluations)
    : tolerance_(tolerance), max_evaluations_(max_evaluations) {
  const size_t n = start.size();
  simplex_.assign(n + 1, start);
  for (size_t i = 0; i < n; ++i) simplex_[i + 1][i] += step[i];
  values_.assign(n + 1, 0);
  pending_ = simplex_[0];
}

std::vector<double> NelderMead::toward(double t) const {
  std::vector<double> x(centroid_.size());
  for (size_t i = 0; i < x.size(); ++i) x[i] = centroid_[i] + t * (simplex_.back()[i] - centroid_[i]);
  return x;
}

void NelderMead::order() {
  std::vector<size_t> idx(simplex_.size());
  std::iota(idx.begin(), idx.end(), 0);
  std::sort(idx.begin(), idx.end(), [&](size_t a, size_t b) { return values_[a] < values_[b]; });
  auto s = simplex_;
  auto v = values_;
  for (size_t i = 0; i < idx.size(); ++i) simplex_[i] = s[idx[i]], values_[i] = v[idx[i]];
}

void NelderMead::start_iteration() {
  order();
  double size = 0;
  for (size_t i = 1; i < simplex_.size(); ++i)
    for (size_t k = 0; k < simplex_[0].size(); ++k) size = std::max(size, std::abs(simplex_[i][k] - simplex_[0][k]));
  if (size < tolerance_ || evaluations_ >= max_evaluations_) {
    done_ = true;
    pending_ = simplex_[0];
    return;
  }
  ++iterations_;
  const size_t n = simplex_[0].size();
  centroid_.assign(n, 0);
  for (size_t i = 0; i < n; ++i)
    for (size_t k = 0; k < n; ++k) centroid_[k] += simplex_[i][k] / n;
  reflected_ = toward(-1);
  pending_ = reflected_;
  phase_ = Phase::Reflect;
}

void NelderMead::tell(double f) {
  if (done_) return;
  ++evaluations_;
  if (!std::isfinite(f)) f = HUGE_VAL;
  const size_t worst = simplex_.size() - 1;
  switch (phase_) {
    case Phase::Init:
      values_[init_index_] = f;
      if (++init_index_ < int(simplex_.size())) {
        pending_ = simplex_[init_index_];
        return;
      }
      start_iteration();
      return;
    case Phase::Reflect:
      reflected_value_ = f;
      if (f < values_[0]) {
        pending_ = toward(-2);
        phase_ = Phase::Expand;
      } else if (f < values_[worst - 1]) {
        simplex_[worst] = reflected_, values_[worst] = f;
        start_iteration();
      } else if (f < values_[worst]) {
        pending_ = toward(-0.5);
        phase_ = Phase::ContractOut;
      } else {
        pending_ = toward(0.5);
        phase_ = Phase::ContractIn;
      }
      return;
    case Phase::Expand:
      if (f < reflected_value_) simplex_[worst] = pending_, values_[worst] = f;
      else simplex_[worst] = reflected_, values_[worst] = reflected_value_;
      start_iteration();
      return;
    case Phase::ContractOut:
    case Phase::ContractIn: {
      double bound = phase_ == Phase::ContractOut ? reflected_value_ : values_[worst];
      if (f < bound) {
        simplex_[worst] = pending_, values_[worst] = f;
        start_iteration();
        return;
      }
      phase_ = Phase::Shrink;
      shrink_index_ = 1;
      for (size_t i = 1; i < simplex_.size(); ++i)
        for (size_t k = 0; k < simplex_[0].size(); ++k) simplex_[i][k] = simplex_[0][k] + 0.5 * (simplex_[i][k] - simplex_[0][k]);
      pending_ = simplex_[1];
      return;
    }
    case Phase::Shrink:
      values_[shrink_index_] = f;
      if (++shrink_index_ < int(simplex_.size())) {
        pending_ = simplex_[shrink_index_];
        return;
      }
      start_iteration();
      return;
  }
}

}  // namespace dilute::fit
