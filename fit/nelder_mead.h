// Nelder-Mead simplex minimiser with an ask/tell interface, so that several independent
// problems (the three colour channels) can share one GPU evaluation per step.
#pragma once
#include <vector>

namespace dilute::fit {

class NelderMead {
 public:
  NelderMead(std::vector<double> start, std::vector<double> step, double tolerance, int max_evaluations);
  const std::vector<double>& ask() const { return pending_; }  // the point to evaluate next
  void tell(double value);                                     // its objective value
  bool done() const { return done_; }
  const std::vector<double>& best() const { return simplex_[0]; }
  double best_value() const { return values_[0]; }
  int evaluations() const { return evaluations_; }
  int iterations() const { return iterations_; }

 private:
  enum class Phase { Init, Reflect, Expand, ContractOut, ContractIn, Shrink };
  void order();
  void start_iteration();
  std::vector<double> toward(double t) const;  // centroid + t (worst - centroid)

  std::vector<std::vector<double>> simplex_;
  std::vector<double> values_, centroid_, reflected_, pending_;
  double reflected_value_ = 0, tolerance_;
  int max_evaluations_, evaluations_ = 0, iterations_ = 0, init_index_ = 0, shrink_index_ = 0;
  Phase phase_ = Phase::Init;
  bool done_ = false;
};

}  // namespace dilute::fit
