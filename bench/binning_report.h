// Issue 8 evidence: the all-orders photographs' radial bins against the full-transport fit's,
// tallied on the same photon paths (one seed), so that their difference is the binning's alone.
#pragma once
#include <cstdint>
#include <string>

namespace dilute::bench {

struct BinningReportOptions {
  std::string medium = "Coffee (espresso)";  // a Table 1 medium at its dilution
  int channel = 0;
  int pixels = 64;                            // the camera (the paper's tank, 300 mm across)
  uint64_t photons = uint64_t(1) << 26;
  std::string out;                            // directory: bins.csv
};

int run_binning_report(const BinningReportOptions& o);

}  // namespace dilute::bench
