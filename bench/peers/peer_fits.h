// Peers (a) and (b): fitting sigma, beta, g of one channel to pixel-centre data with the
// scalar model - (a) Nelder-Mead on the Poisson-weighted squares, (b) Ceres Solver's
// Levenberg-Marquardt with automatic derivatives. Bench only.
#pragma once
#include <vector>

#include "scalar_model.h"

namespace dilute::peers {

struct PixelData {
  std::vector<double> rho;    // mm, one per used pixel
  std::vector<double> value;  // measured radiance
  double source_z = 125, depth = 250, intensity = 1;
};

struct PeerFit {
  double sigma = 0, beta = 0, g = 0;
  int evaluations = 0;  // model evaluations of the whole image (Nelder-Mead) or LM iterations (Ceres)
};

PeerFit scalar_nelder_mead_fit(const PixelData& d, int intervals, double sigma0, double beta0, double g0);
PeerFit ceres_fit(const PixelData& d, int intervals, double sigma0, double beta0, double g0);

}  // namespace dilute::peers
