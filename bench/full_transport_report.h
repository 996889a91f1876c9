// Issue 8, part 2: the full-transport fit against the single-scattering fit on all-orders
// Monte Carlo photographs of Table 1 media at their dilutions and of media outside the table
// (`dilute-bench full`), and the honesty of its standard errors over noise seeds
// (`dilute-bench full-seeds`).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace dilute::bench {

struct FullReportOptions {
  bool quick = false;
  int pixels = 128;                         // camera pixels per side over the 300 mm face
  uint64_t truth_photons = uint64_t(1) << 23;  // the photographs' Monte Carlo, per channel
  uint64_t photons = uint64_t(1) << 21;        // the fit's, per medium and evaluation
  double target_error_percent = -1;            // the fit's --target-error (off below 0)
  uint64_t max_photons = uint64_t(1) << 25;     // and its --max-photons
  double lobe_from_g = 0.9;                     // the fit's camera lobe's ramp start (the photographs keep 0.9)
  double max_albedo = 1;                        // the fit's FullTransportOptions::max_albedo
  int independent_steps = 1;                    // the fit's FullTransportOptions::independent_steps
  bool self_independent = false;                // full-seeds: the own model's photograph from an independent seed at truth_photons
  bool bounded_albedo = false;                  // the fit's FullTransportOptions::free_albedo off
  bool steps_only = false;                      // full-seeds: no fixed point, the independent steps from the start alone
  bool start_at_truth = false;                  // full-seeds: the fit started at the truth (no start grid)
  // full-seeds with start_at_truth: the start moved off the truth by these in log sigma, log beta
  // and atanh g (every channel), so that a step's dependence on its start's distance shows.
  std::vector<double> start_offset;
  bool rms_check = false;                       // full-seeds: the full model's rms at the estimate and at the truth
  std::vector<std::string> media;           // names (Table 1, or "outside N"); empty: the default set
  int seeds = 20;                           // full-seeds
  // full-seeds: which noise changes from seed to seed ("both"; "photo": the photograph only,
  // the fit's Monte Carlo seed fixed; "fit": the fit's seed only, one photograph).
  std::string vary = "both";
  bool self = false;     // photographs of the fit's own model on its seed, noisy (sharing the fit's Monte Carlo noise)
  // full: the fit's Monte Carlo seed 1 + the medium's index instead of 1 for every medium, so
  // that the media's Monte Carlo errors are independent (tallies over channels then count).
  bool seed_per_medium = false;
  int first_index = 0;    // full: the media seeded as if the list began here; full-seeds: the first seed
  // A frosted bulb of this radius (mm; 8 x 8 cap samples) instead of the point source: the
  // photographs' single scattering integrates its caps and their Monte Carlo emits from its
  // surface (the bulb absorbing what returns); 0: a point.
  double sphere_radius_mm = 0;
  // The disc around the source the fits leave out (mm; below 0: 3 pixels, the reports' default
  // since the first). A bulb must lie inside it; `dilute fit` leaves out its radius + 3 pixels.
  double exclude_mm = -1;
  bool fp32 = false;  // the fits' single scattering in float32 (the all-orders photographs stay float64)
  bool verbose = false;  // the fit's progress on stderr
  std::string out_dir;
};

int run_full_transport(const FullReportOptions& o);
int run_full_transport_seeds(const FullReportOptions& o);

}  // namespace dilute::bench
