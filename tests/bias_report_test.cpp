// The seconds-long version of `dilute-bench bias` (issue 8's measurement): the control fits
// (single-scattering images) recover the media, and the all-orders image of a scattering
// medium (soy milk, ~15 % higher orders) biases the single-scattering fit far beyond them,
// while a strong absorber (chardonnay, ~0.5 %) stays within a few per cent.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

namespace {

namespace fs = std::filesystem;

TEST(BiasReport, ControlsRecoverAndScatteringMediaAreBiased) {
  const fs::path dir = fs::temp_directory_path() / ("dilute_bias_" + std::to_string(getpid()));
  fs::create_directories(dir);
  const std::string cmd = std::string(DILUTE_BENCH) + " bias --quick --out " + dir.string() + " > " + (dir / "log.txt").string() + " 2>&1";
  const int status = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << cmd;
  std::ifstream in(dir / "bias.csv");
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line.rfind("medium,image,weighting,channel,multiple_share,sigma_true,sigma_fit,sigma_rel_error", 0), 0u) << line;
  double worst_control = 0, soy_all = 0, wine_all = 0;
  int rows = 0;
  while (std::getline(in, line)) {
    ++rows;
    const size_t q = line.find('"', 1);
    const std::string medium = line.substr(1, q - 1);
    std::stringstream ss(line.substr(q + 2));
    std::string image, weighting, channel, f;
    std::getline(ss, image, ','), std::getline(ss, weighting, ','), std::getline(ss, channel, ',');
    double v[12];
    for (double& x : v) {
      std::getline(ss, f, ',');
      x = std::stod(f);
    }
    const double sigma_err = std::abs(v[3]);  // multiple_share, sigma_true, sigma_fit, sigma_rel_error, ...
    if (image == "single_only") worst_control = std::max(worst_control, sigma_err);
    else if (medium.rfind("Soy", 0) == 0) soy_all = std::max(soy_all, sigma_err);
    else wine_all = std::max(wine_all, sigma_err);
  }
  EXPECT_EQ(rows, 2 * 2 * 3 * 3);  // media x images x weightings x channels
  EXPECT_LT(worst_control, 0.03) << "single-scattering images are fitted to their noise";
  EXPECT_GT(soy_all, 0.3) << "15 % higher orders bias the single-scattering fit";
  EXPECT_LT(wine_all, 0.25) << "0.5 % higher orders: a small bias";
  EXPECT_TRUE(fs::exists(dir / "bias.png"));
  fs::remove_all(dir);
}

}  // namespace
