#include <cmath>

#include "nelder_mead.h"
#include "peer_fits.h"

namespace dilute::peers {

PeerFit scalar_nelder_mead_fit(const PixelData& d, int intervals, double sigma0, double beta0, double g0) {
  // x = (log sigma, log beta, atanh g): the constraints hold by construction, as a user would do.
  fit::NelderMead nm({std::log(sigma0), std::log(beta0), std::atanh(g0)}, {0.3, 0.3, 0.3}, 1e-10, 3000);
  while (!nm.done()) {
    const auto& x = nm.ask();
    const double s = std::exp(x[0]), b = std::exp(x[1]), g = std::tanh(x[2]);
    double f = 0;
    for (size_t k = 0; k < d.rho.size(); ++k) {
      const double m = scalar_radiance(s, b, g, d.intensity, {d.rho[k], d.source_z, d.depth}, intervals);
      f += (d.value[k] - m) * (d.value[k] - m) / d.value[k];
    }
    nm.tell(f);
  }
  const auto& x = nm.best();
  return {std::exp(x[0]), std::exp(x[1]), std::tanh(x[2]), nm.evaluations()};
}

}  // namespace dilute::peers
