// The seconds-long version of `dilute-bench accuracy`: it runs, writes its CSV and plot, and
// what it measured is physically sensible (float64 beats float32, more nodes beat fewer).
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

namespace {

namespace fs = std::filesystem;

struct Row {
  std::string scene, knob, setting;
  double error, seconds;
};

// Quoted CSV fields (no embedded quotes in this file's fields).
std::vector<Row> read_csv(const fs::path& p, std::string& header) {
  std::ifstream in(p);
  std::getline(in, header);
  std::vector<Row> rows;
  std::string line;
  while (std::getline(in, line)) {
    std::vector<std::string> f;
    size_t i = 0;
    while (i < line.size()) {
      if (line[i] == '"') {
        size_t j = line.find('"', i + 1);
        f.push_back(line.substr(i + 1, j - i - 1));
        i = j + 2;
      } else {
        size_t j = line.find(',', i);
        if (j == std::string::npos) j = line.size();
        f.push_back(line.substr(i, j - i));
        i = j + 1;
      }
    }
    if (f.size() == 5) rows.push_back({f[0], f[1], f[2], std::stod(f[3]), std::stod(f[4])});
  }
  return rows;
}

TEST(AccuracyReport, QuickRunWritesCsvAndPlotWithSensibleFigures) {
  const fs::path dir = fs::temp_directory_path() / ("dilute_accuracy_" + std::to_string(getpid()));
  fs::create_directories(dir);
  const std::string cmd = std::string(DILUTE_BENCH) + " accuracy --quick --out " + dir.string() + " > " + (dir / "log").string();
  const int status = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << cmd;
  std::string header;
  auto rows = read_csv(dir / "accuracy.csv", header);
  EXPECT_EQ(header, "scene,knob,setting,max_rel_error,seconds");
  ASSERT_GT(rows.size(), 30u);
  std::map<std::string, std::map<std::string, double>> err;  // scene -> "knob/setting" -> error
  for (const auto& r : rows) {
    EXPECT_TRUE(std::isfinite(r.error) && r.error >= 0) << r.scene << " " << r.knob << " " << r.setting;
    EXPECT_GT(r.seconds, 0);
    err[r.scene][r.knob + "/" + r.setting] = r.error;
  }
  EXPECT_EQ(err.size(), 7u);  // four model scenes, the fit, the peers, the Monte Carlo
  for (auto& [scene, e] : err) {
    if (scene.rfind("easy", 0) == 0 || scene.rfind("hard", 0) == 0 || scene.rfind("absorber", 0) == 0) {
      EXPECT_LT(e["precision/fp64"], 1e-9) << scene;
      EXPECT_LT(e["precision/fp32"], 1e-5) << scene;
      EXPECT_GT(e["panel nodes (fp64)/3"], 100 * e["panel nodes (fp64)/8"]) << scene;
      EXPECT_GT(e["panel step (fp64)/2"], e["panel step (fp64)/0.5"]) << scene;
    }
    if (scene.rfind("sphere", 0) == 0) {
      EXPECT_GT(e["area samples (fp64)/4x4"], e["area samples (fp64)/10x10"]);
    }
    if (scene.rfind("fit", 0) == 0) {
      EXPECT_LT(e["fit method/lm fp64 tol 1e-10"], 1e-5) << scene;
    }
    if (scene.rfind("Monte Carlo", 0) == 0) {  // 4x the photons: half the error, in expectation
      EXPECT_LT(e["Monte Carlo photons/2^16"], e["Monte Carlo photons/2^14"] * 1.2) << scene;
      EXPECT_LT(e["Monte Carlo photons/2^16"], 0.2) << scene;
    }
    if (scene.rfind("easy", 0) == 0) {  // the profile's interpolation converges with its bins
      EXPECT_LT(e["radial path, bins (fp64)/2048"], 1e-9) << scene;
    }
  }
  std::ifstream png(dir / "accuracy.png", std::ios::binary);
  char sig[8] = {};
  png.read(sig, 8);
  EXPECT_EQ(std::string(sig + 1, 3), "PNG");
  fs::remove_all(dir);
}

}  // namespace
