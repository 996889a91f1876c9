#include <ceres/ceres.h>

#include <cmath>

#include "peer_fits.h"

namespace dilute::peers {

namespace {

// Poisson-weighted residual of one pixel in x = (log sigma, log beta, atanh g).
struct PixelResidual {
  double rho, value, weight, source_z, depth, intensity;
  int intervals;
  template <class T>
  bool operator()(const T* x, T* r) const {
    using std::exp;
    using std::tanh;
    const T s = exp(x[0]), b = exp(x[1]), g = tanh(x[2]);
    r[0] = (value - scalar_radiance(s, b, g, intensity, {rho, source_z, depth}, intervals)) * weight;
    return true;
  }
};

}  // namespace

PeerFit ceres_fit(const PixelData& d, int intervals, double sigma0, double beta0, double g0) {
  double x[3] = {std::log(sigma0), std::log(beta0), std::atanh(g0)};
  ceres::Problem problem;
  for (size_t k = 0; k < d.rho.size(); ++k)
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PixelResidual, 1, 3>(new PixelResidual{
                                 d.rho[k], d.value[k], 1 / std::sqrt(d.value[k]), d.source_z, d.depth, d.intensity, intervals}),
                             nullptr, x);
  ceres::Solver::Options o;
  o.linear_solver_type = ceres::DENSE_QR;
  o.minimizer_type = ceres::TRUST_REGION;
  o.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  o.function_tolerance = 1e-15;
  o.parameter_tolerance = 1e-12;
  o.gradient_tolerance = 1e-20;
  o.max_num_iterations = 200;
  o.num_threads = 2;
  o.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(o, &problem, &summary);
  return {std::exp(x[0]), std::exp(x[1]), std::tanh(x[2]), int(summary.iterations.size())};
}

}  // namespace dilute::peers
