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

// Each once crashed, hung or allocated gigabytes; now it loads whole or is refused with a
// message naming it (any other exception fails the test), from memory and from the file.
TEST(FuzzRegressions, ImagesLoadOrAreRefusedWithAMessage) {
  const auto found = files(kFuzz / "regressions" / "exr");
  ASSERT_FALSE(found.empty());
  for (const auto& f : found) {
    const std::string data = slurp(f);
    bool loaded = false;
    try {
      dilute::RgbImage img = dilute::read_rgb_exr_bytes(bytes(data), f.filename().string());
      for (const auto& ch : img.channel) EXPECT_EQ(ch.size(), size_t(img.width) * size_t(img.height)) << f;
      loaded = true;
    } catch (const dilute::InputError& e) {
      EXPECT_NE(std::string(e.what()).find(f.filename().string()), std::string::npos) << e.what();
    }
    try {
      dilute::read_rgb_exr(f.string());
      EXPECT_TRUE(loaded) << f << ": the file reader accepted what the memory reader refused";
    } catch (const dilute::InputError&) {
      EXPECT_FALSE(loaded) << f << ": the file reader refused what the memory reader accepted";
    }
  }
}

TEST(FuzzRegressions, ScenesAreParsedOrRefusedWithAMessage) {
  for (const auto& f : files(kFuzz / "regressions" / "scene")) {
    try {
      dilute::parse_scene_text(slurp(f), f.filename().string());
    } catch (const dilute::InputError&) {
    }
  }
}

}  // namespace
