// The issue-8 seed study's draw on which the full-transport fit landed in the wrong basin:
// "outside 2" (sigma = beta = 0.002 mm^-1, g -0.3; 64^2, photograph 13 at 2^24 photons, fit seed
// 2013 at 2^21). The start grid's best node lay in a second basin (sigma 0.0042, albedo 0.67,
// g +0.15) and its second start, the finer grid's best node of the other sign (g -0.05), slid into
// the same one: all three channels converged at sigma 0.00405 (+102 %, ~50 reported sd), g +0.17,
// unwarned, although the truth fits the photograph better (rms 0.824 % against 0.852 %, R). The
// second start now refines the coarse grid's best node of the other sign within that sign.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

namespace {

namespace fs = std::filesystem;

// One row of full_seeds.csv: seed, channel, the estimate and its reported sd.
struct Row {
  std::string line, seed;
  double sigma = 0, beta = 0, g = 0, sd_sigma = 0, sd_beta = 0, sd_g = 0;
};

struct Study {
  std::string log;  // the bench's stdout and stderr
  std::vector<Row> rows;
};

// Runs `dilute-bench full-seeds ARGS` into a fresh temporary directory and reads its log and rows;
// fails the test (fatally) when the bench exits non-zero or writes a malformed CSV.
void run_full_seeds(const std::string& args, Study& out) {
  const fs::path dir = fs::temp_directory_path() / ("dilute_full_seeds_" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string cmd = std::string(DILUTE_BENCH) + " full-seeds " + args + " --out " + dir.string() + " > " +
                          (dir / "log.txt").string() + " 2>&1";
  const int status = std::system(cmd.c_str());
  std::ifstream log(dir / "log.txt");
  out.log.assign(std::istreambuf_iterator<char>(log), std::istreambuf_iterator<char>());
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0)
      << cmd << "\n" << out.log.substr(out.log.size() > 2000 ? out.log.size() - 2000 : 0);
  std::ifstream in(dir / "full_seeds.csv");
  std::string line;
  std::getline(in, line);
  ASSERT_EQ(line.rfind("seed,channel,sigma,beta,g,sd_sigma,sd_beta,sd_g,", 0), 0u) << line;
  while (std::getline(in, line)) {
    std::stringstream ss(line);
    std::vector<std::string> f;
    for (std::string x; std::getline(ss, x, ',');) f.push_back(x);
    ASSERT_GE(f.size(), 8u) << line;
    out.rows.push_back({line, f[0], std::stod(f[2]), std::stod(f[3]), std::stod(f[4]), std::stod(f[5]), std::stod(f[6]),
                        std::stod(f[7])});
  }
  fs::remove_all(dir);
}

TEST(FullSeedsReport, OutsideTwoPhotographThirteenLandsInTheTruthsBasin) {
  Study s;
  ASSERT_NO_FATAL_FAILURE(run_full_seeds(
      "--media \"outside 2\" --seeds 1 --first-index 13 --pixels 64 --truth-photons 16777216 --photons 2097152", s));
  ASSERT_EQ(s.rows.size(), 3u);
  for (const Row& r : s.rows) {
    EXPECT_EQ(r.seed, "13");
    // Within 4 reported sd (measured after the change, 2026-12-22: sigma +5.3/+1.4/+4.8 %, 0.2-1.0
    // sd; the wrong basin was ~50 sd away in sigma, 100 in g).
    EXPECT_NEAR(r.sigma, 0.002, 4 * r.sd_sigma) << r.line;
    EXPECT_NEAR(r.beta, 0.002, 4 * r.sd_beta) << r.line;
    EXPECT_NEAR(r.g, -0.3, 4 * r.sd_g) << r.line;
  }
}

// "outside 3" (sigma 0.01, albedo 0.5, g 0.5; photograph 0, fit seed 2000): the second start (g
// -0.55) is solved and stopped at its first full-photon outer iteration in all three channels
// (rms 2.1 % against the first start's 0.75 %). With every second start stopped, the fit ran a
// Monte Carlo of no medium and exited 2 ("Monte Carlo sweep: no medium"; 2026-12-22, before the
// guard): found by a seed study, not by the suite.
TEST(FullSeedsReport, OutsideThreeStopsItsPlainlyWorseSecondStartsAndFits) {
  Study s;
  ASSERT_NO_FATAL_FAILURE(
      run_full_seeds("--media \"outside 3\" --seeds 1 --pixels 64 --truth-photons 16777216 --photons 2097152 --verbose", s));
  size_t stopped = 0;
  for (size_t at = s.log.find("abandoned at"); at != std::string::npos; at = s.log.find("abandoned at", at + 1)) ++stopped;
  EXPECT_EQ(stopped, 3u) << "the test no longer exercises the early stop of every second start";
  ASSERT_EQ(s.rows.size(), 3u);
  for (const Row& r : s.rows) {
    // Measured (2026-12-22): sigma +1.2, +0.7, +1.3 % (2.2, 1.3, 2.4 sd; sd 0.54 %), g 0.499 (1.5 sd).
    EXPECT_NEAR(r.sigma, 0.01, 4 * r.sd_sigma) << r.line;
    EXPECT_NEAR(r.beta, 0.005, 4 * r.sd_beta) << r.line;
    EXPECT_NEAR(r.g, 0.5, 4 * r.sd_g) << r.line;
  }
}

// Each (options, says): `full-seeds` on "outside 3" with those options is refused before any work
// - exit 2, one line starting with `says`, no CSV written.
void expect_refused(const std::string& tag, const std::vector<std::pair<std::string, std::string>>& cases) {
  const fs::path dir = fs::temp_directory_path() / ("dilute_full_seeds_" + tag + "_" + std::to_string(getpid()));
  for (const auto& [options, says] : cases) {
    fs::remove_all(dir);
    fs::create_directories(dir);
    const std::string cmd = std::string(DILUTE_BENCH) + " full-seeds --media \"outside 3\" --seeds 1 --pixels 64 " + options + " --out " +
                            dir.string() + " > " + (dir / "log.txt").string() + " 2>&1";
    const int status = std::system(cmd.c_str());
    std::ifstream log(dir / "log.txt");
    const std::string text((std::istreambuf_iterator<char>(log)), std::istreambuf_iterator<char>());
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 2) << cmd << "\n" << text;
    EXPECT_EQ(text.rfind(says, 0), 0u) << text;
    EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 1) << text;
    EXPECT_FALSE(fs::exists(dir / "full_seeds.csv"));
  }
  fs::remove_all(dir);
}

// --sphere-radius must leave the bulb inside the disc every report's mask leaves out (3 pixels,
// 14.06 mm at 64^2, or --exclude-mm): a larger one would fit pixels that see the bulb itself; and
// --exclude-mm 0 would fit the point's own pixel. Refused before any work, in one line naming the
// option and the disc, with no output written.
TEST(FullSeedsReport, RefusesABulbBeyondTheExcludedPixels) {
  const std::string bulb = "dilute-bench: --sphere-radius must be below the disc the report leaves out around the source (";
  expect_refused("bulb", {{"--sphere-radius 15", bulb + "14.062500 mm here; --exclude-mm, default 3 pixels)"},
                          {"--sphere-radius 13 --exclude-mm 12", bulb + "12.000000 mm here;"},
                          {"--exclude-mm 0", "dilute-bench: --exclude-mm 0.000000 must be above 0"}});
}

// --start-offset (a diagnostic: the steps from a start off the truth) needs --start-at-truth and
// three finite offsets of at most 3 (log sigma, log beta, atanh g): refused in one line, exit 2,
// nothing written.
TEST(FullSeedsReport, RefusesAStartOffsetItCannotUse) {
  expect_refused("offset",
                 {{"--start-offset 0.1 0 0", "dilute-bench: --start-offset requires --start-at-truth"},
                  {"--start-at-truth --start-offset nan 0 0", "dilute-bench: --start-offset: must be a finite number within -3..3, not nan"},
                  {"--start-at-truth --start-offset 0 0 4", "dilute-bench: --start-offset: must be a finite number within -3..3, not 4"},
                  {"--start-at-truth --start-offset 0 0", "dilute-bench: --start-offset: At least 3 required"}});
}

}  // namespace
