// The fuzzers' seeds and every input they ever broke, through the same entry points: seeds
// load (or are refused as the robustness table says), regressions give a clear InputError
// instead of the crash, hang or huge allocation they once caused.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "errors.h"
#include "exr_io.h"
#include "scene.h"

namespace {

namespace fs = std::filesystem;
const fs::path kFuzz = fs::path(DILUTE_SOURCE_DIR) / "tests" / "fuzz";

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::vector<fs::path> files(const fs::path& d) {
  std::vector<fs::path> out;
  if (fs::is_directory(d))
    for (auto& e : fs::directory_iterator(d)) out.push_back(e.path());
  std::sort(out.begin(), out.end());
  return out;
}

std::span<const uint8_t> bytes(const std::string& s) { return {reinterpret_cast<const uint8_t*>(s.data()), s.size()}; }

TEST(FuzzSeeds, EveryLayoutLoadsExceptDeepData) {
  const auto seeds = files(kFuzz / "seeds" / "exr");
  ASSERT_GE(seeds.size(), 10u);
  for (const auto& f : seeds) {
    const std::string data = slurp(f);
    if (f.filename() == "deep.exr") {
      EXPECT_THROW(dilute::read_rgb_exr_bytes(bytes(data), f.string()), dilute::InputError);
      continue;
    }
    dilute::RgbImage img = dilute::read_rgb_exr_bytes(bytes(data), f.string());
    EXPECT_EQ(img.width, 8) << f;
    EXPECT_EQ(img.height, 6) << f;
    EXPECT_NEAR(img.channel[0][0], 1.0f, 1e-2f) << f;  // the seeds' first pixel (lossy codecs included)
    EXPECT_EQ(dilute::read_rgb_exr(f.string()).channel[1], img.channel[1]) << f << ": file and memory readers agree";
  }
  for (const auto& f : files(kFuzz / "seeds" / "scene")) EXPECT_NO_THROW(dilute::parse_scene_text(slurp(f), f.string())) << f;
}

// Each once crashed, hung or allocated gigabytes. Those found so far are damaged headers:
// each must now be refused by the header walk, before OpenEXR allocates anything (a later
// refusal, after the allocation, would still be an InputError - hence the message check),
// from memory and from the file; any other exception fails the test.
TEST(FuzzRegressions, DamagedHeadersAreRefusedBeforeOpenExrAllocates) {
  const auto found = files(kFuzz / "regressions" / "exr");
  ASSERT_FALSE(found.empty());
  for (const auto& f : found) {
    const std::string data = slurp(f);
    for (bool from_file : {false, true}) {
      try {
        if (from_file) dilute::read_rgb_exr(f.string());
        else dilute::read_rgb_exr_bytes(bytes(data), f.filename().string());
        ADD_FAILURE() << f << " loaded";
      } catch (const dilute::InputError& e) {
        const std::string what = e.what();
        EXPECT_NE(what.find(f.filename().string() + ": damaged header"), std::string::npos) << what;
        EXPECT_EQ(what.find('\n'), std::string::npos) << what;
      }
    }
  }
}

TEST(FuzzRegressions, ScenesAreParsedOrRefusedWithAMessage) {
  const auto found = files(kFuzz / "regressions" / "scene");
  if (found.empty()) GTEST_SKIP() << "the scene fuzzer has found nothing yet";
  for (const auto& f : found) {
    try {
      dilute::parse_scene_text(slurp(f), f.filename().string());
    } catch (const dilute::InputError&) {
    }
  }
}

}  // namespace
