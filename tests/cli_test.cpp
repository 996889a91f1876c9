// The `dilute` command as a user runs it: outputs, exit codes, one-line errors, nothing
// written on failure, inputs never overwritten.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>

#include <ImfChannelList.h>
#include <ImfFrameBuffer.h>
#include <ImfHeader.h>
#include <ImfOutputFile.h>
#include <ImfStringAttribute.h>
#include <ImfInputFile.h>

#include <cmath>

#include <nlohmann/json.hpp>

#include "exr_io.h"

namespace {

namespace fs = std::filesystem;

struct Result {
  int code;
  std::string out, err;
};

Result run(const std::string& args, const std::string& env = "") {
  fs::path err = fs::temp_directory_path() / ("dilute_cli_err_" + std::to_string(getpid()));
  std::string cmd = env + " " DILUTE_BINARY " " + args + " 2>" + err.string();
  FILE* p = popen(cmd.c_str(), "r");
  std::string out;
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, n);
  int status = pclose(p);
  std::ifstream e(err);
  std::stringstream ss;
  ss << e.rdbuf();
  fs::remove(err);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status), out, ss.str()};
}

class Cli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir = fs::temp_directory_path() / ("dilute_cli_" + std::to_string(getpid()));
    fs::create_directories(dir);
    write("scene.json", R"({"tank": {"size_mm": [300, 300, 250]},
      "source": {"kind": "point", "position_mm": [0, 150, 125], "intensity": 1},
      "medium": {"extinction": 0.008, "scattering": 0.0072, "g": 0.7},
      "camera": {"pixels": [64, 48], "mm_per_pixel": 4.6875}})");
    write("points.csv", "x_mm,y_mm\n1.0,150.0\n20.0,150.0\n100.0,150.0\n");
  }
  void TearDown() override { fs::remove_all(dir); }
  void write(const std::string& name, const std::string& text) { std::ofstream(dir / name) << text; }
  // The paper's tank with a catalogue material at a volume (ml), the camera over its face.
  void write_material_scene(const std::string& name, const std::string& material, double volume_ml, const std::string& pixels,
                            double mm_per_pixel) {
    write(name, R"({"tank": {"size_mm": [300, 300, 250]}, "source": {"kind": "point", "position_mm": [0, 150, 125], "intensity": 1},
        "medium": {"material": ")" + material + R"(", "volume_ml": )" + std::to_string(volume_ml) + R"(},
        "camera": {"pixels": )" + pixels + R"(, "mm_per_pixel": )" + std::to_string(mm_per_pixel) + "}}");
  }
  // The dense 32 x 32 all-orders rendering (sigma 0.02, beta 0.018 mm^-1, g 0.6; 2^22 photons) of
  // the basin tests: dense_all.json and dense_all.exr.
  bool render_dense_all() {
    write("dense_all.json", R"({"tank": {"size_mm": [300, 300, 250]},
        "source": {"kind": "point", "position_mm": [150, 150, 125], "intensity": 1},
        "medium": {"extinction": 0.02, "scattering": 0.018, "g": 0.6}, "effects": ["single", "multiple"],
        "camera": {"pixels": [32, 32], "mm_per_pixel": 9.375}})");
    return run("render " + path("dense_all.json") + " -o " + path("dense_all.exr") + " --photons 4194304").code == 0;
  }
  // The scene without a medium: what a fit starts from.
  void write_start_scene() {
    write("start.json", R"({"tank": {"size_mm": [300, 300, 250]},
      "source": {"kind": "point", "position_mm": [0, 150, 125], "intensity": 1},
      "camera": {"pixels": [64, 48], "mm_per_pixel": 4.6875}})");
  }
  std::string path(const std::string& name) const { return (dir / name).string(); }
  fs::path dir;
};

TEST_F(Cli, ModelMatchesTheSharedReferenceValues) {
  Result r = run("model " + path("scene.json") + " --points " + path("points.csv") + " --precision fp64");
  ASSERT_EQ(r.code, 0) << r.err;
  std::istringstream in(r.out);
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line, "x_mm,y_mm,R,G,B");
  const double want[3] = {1.427567211528645e-03, 4.185450639447371e-05, 1.059521067925110e-06};
  for (double w : want) {
    ASSERT_TRUE(std::getline(in, line));
    double x, y, rgb[3];
    ASSERT_EQ(std::sscanf(line.c_str(), "%lf,%lf,%lf,%lf,%lf", &x, &y, &rgb[0], &rgb[1], &rgb[2]), 5);
    for (double v : rgb) EXPECT_NEAR(v, w, 1e-9 * w);
  }
}

TEST_F(Cli, ModelWritesItsOutputFileAndRefusesToOverwriteAnInput) {
  Result r = run("model " + path("scene.json") + " --points " + path("points.csv") + " -o " + path("out.csv"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(fs::exists(path("out.csv")));
  std::string before;
  { std::ifstream f(path("points.csv")); std::stringstream ss; ss << f.rdbuf(); before = ss.str(); }
  r = run("model " + path("scene.json") + " --points " + path("points.csv") + " -o " + path("points.csv"));
  EXPECT_EQ(r.code, 2);
  std::ifstream f(path("points.csv"));
  std::stringstream ss;
  ss << f.rdbuf();
  EXPECT_EQ(ss.str(), before);
}

TEST_F(Cli, RenderWritesAFloatExrOfTheCameraSize) {
  Result r = run("render " + path("scene.json") + " -o " + path("img.exr") + " --noise poisson:1e9 --seed 7");
  ASSERT_EQ(r.code, 0) << r.err;
  dilute::RgbImage img = dilute::read_rgb_exr(path("img.exr"));
  EXPECT_EQ(img.width, 64);
  EXPECT_EQ(img.height, 48);
  // Same seed, same image.
  r = run("render " + path("scene.json") + " -o " + path("img2.exr") + " --noise poisson:1e9 --seed 7");
  ASSERT_EQ(r.code, 0);
  dilute::RgbImage b = dilute::read_rgb_exr(path("img2.exr"));
  EXPECT_EQ(img.channel[1], b.channel[1]);
}

// --quality presets: each agrees with `exact` to its documented accuracy, and an explicit
// --precision overrides the preset's.
TEST_F(Cli, QualityPresetsAgreeToTheirAccuracy) {
  for (const char* q : {"fast", "balanced", "exact"})
    ASSERT_EQ(run("render " + path("scene.json") + " -o " + path(std::string(q) + ".exr") + " --quality " + q).code, 0) << q;
  auto worst = [&](const std::string& name) {
    auto a = dilute::read_rgb_exr(path(name)), b = dilute::read_rgb_exr(path("exact.exr"));
    double e = 0;
    for (size_t k = 0; k < a.channel[0].size(); ++k)
      if (b.channel[0][k] > 0) e = std::max(e, std::abs(double(a.channel[0][k]) / b.channel[0][k] - 1));
    return e;
  };
  // Pixels next to the source: the footprint rule's tolerance (1e-5 against exact's 1e-8).
  EXPECT_LT(worst("fast.exr"), 5e-5);
  EXPECT_LT(worst("balanced.exr"), 5e-5);
  EXPECT_GT(worst("balanced.exr"), 0.0);
  Result r = run("render " + path("scene.json") + " -o " + path("f64.exr") + " --quality fast --precision fp64");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(dilute::read_rgb_exr(path("f64.exr")).channel[0], dilute::read_rgb_exr(path("balanced.exr")).channel[0]);
  r = run("render " + path("scene.json") + " -o " + path("x.exr") + " --quality best");
  EXPECT_EQ(r.code, 2);
}

TEST_F(Cli, BadInputsGiveOneLineNonZeroExitAndNoOutput) {
  write("bad.json", "{\"tank\": ");
  write("beta.json", R"({"tank": {"size_mm": [300, 300, 250]},
      "source": {"kind": "point", "position_mm": [0, 150, 125], "intensity": 1},
      "medium": {"extinction": 0.008, "scattering": 0.01, "g": 0.7},
      "camera": {"pixels": [64, 48], "mm_per_pixel": 4.6875}})");
  write("nopoints.csv", "x,y\n1,2\n");
  write("textpoints.csv", "x_mm,y_mm\n1,abc\n");
  struct Case {
    std::string args;
    int code;
    std::string says;
  } cases[] = {
      {"render " + path("missing.json") + " -o " + path("o.exr"), 4, "missing.json: cannot open"},
      {"render " + path("bad.json") + " -o " + path("o.exr"), 4, "bad.json: not valid JSON"},
      {"render " + path("beta.json") + " -o " + path("o.exr"), 4, "exceeds extinction"},
      {"render " + path("scene.json") + " -o " + path("nodir/o.exr"), 5, "does not exist"},
      {"render " + path("scene.json") + " -o " + path("o.exr") + " --noise laser:3", 2, "--noise"},
      {"model " + path("scene.json") + " --points " + path("nopoints.csv") + " -o " + path("o.exr"), 4, "header must be x_mm,y_mm"},
      {"model " + path("scene.json") + " --points " + path("textpoints.csv") + " -o " + path("o.exr"), 4, "is not a number"},
      {"model " + path("scene.json"), 2, "--points"},
  };
  for (auto& c : cases) {
    Result r = run(c.args);
    EXPECT_EQ(r.code, c.code) << c.args << "\n" << r.err;
    EXPECT_NE(r.err.find(c.says), std::string::npos) << c.args << "\n" << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_FALSE(fs::exists(path("o.exr")));
  }
  for (auto& e : fs::directory_iterator(dir)) EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos);
}

// An EXR with the given channel names, every pixel `value`.
void write_exr(const std::string& path, int w, int h, std::vector<std::string> names, float value) {
  Imf::Header header(w, h);
  for (auto& n : names) header.channels().insert(n.c_str(), Imf::Channel(Imf::FLOAT));
  std::vector<float> data(size_t(w) * h, value);
  Imf::OutputFile file(path.c_str(), header);
  Imf::FrameBuffer fb;
  for (auto& n : names) fb.insert(n.c_str(), Imf::Slice(Imf::FLOAT, (char*)data.data(), sizeof(float), sizeof(float) * w));
  file.setFrameBuffer(fb);
  file.writePixels(h);
}

TEST_F(Cli, FitRecoversTheRenderedMediumAndWritesItsResult) {
  Result r = run("render " + path("scene.json") + " -o " + path("img.exr") + " --precision fp64");
  ASSERT_EQ(r.code, 0) << r.err;
  write_start_scene();
  r = run("fit " + path("img.exr") + " --scene " + path("start.json") + " -o " + path("result.json") + " --residuals " +
          path("res.exr") + " --plot " + path("profile.png"));
  ASSERT_EQ(r.code, 0) << r.err;
  {
    std::ifstream png(path("profile.png"), std::ios::binary);
    char sig[8] = {};
    png.read(sig, 8);
    EXPECT_EQ(std::string(sig + 1, 3), "PNG");  // the PNG signature
  }
  std::ifstream f(path("result.json"));
  std::stringstream ss;
  ss << f.rdbuf();
  const std::string json = ss.str();
  EXPECT_NE(json.find("\"method\": \"lm\""), std::string::npos) << json;
  EXPECT_NE(json.find("\"pixels_used\""), std::string::npos);
  EXPECT_NE(r.out.find("0.008000"), std::string::npos) << r.out;  // sigma of the scene, to print precision
  EXPECT_TRUE(fs::exists(path("res.exr")));
}

TEST_F(Cli, AFittedResultJoinsTheUserCatalogue) {
  Result r = run("render " + path("scene.json") + " -o " + path("img.exr") + " --precision fp64");
  ASSERT_EQ(r.code, 0) << r.err;
  write_start_scene();
  r = run("fit " + path("img.exr") + " --scene " + path("start.json") + " -o " + path("result.json"));
  ASSERT_EQ(r.code, 0) << r.err;
  const std::string env = "DILUTE_MATERIALS=" + path("mine.json");
  r = run("material save " + path("result.json") + " --name \"My Syrup\" --volume-ml 12", env);
  ASSERT_EQ(r.code, 0) << r.err;
  r = run("material show \"my syrup\" --volume-ml 24", env);  // twice the photographed volume
  ASSERT_EQ(r.code, 0) << r.err;
  auto shown = nlohmann::json::parse(r.out);
  EXPECT_NEAR(shown["extinction"][0].get<double>(), 2 * 0.008, 1e-8) << r.out;  // 2 x the fitted sigma
  write_material_scene("use.json", "My Syrup", 12, "[64, 48]", 4.6875);
  r = run("render " + path("use.json") + " -o " + path("again.exr"), env);
  EXPECT_EQ(r.code, 0) << r.err;
  r = run("material list", env);
  EXPECT_NE(r.out.find("My Syrup"), std::string::npos);
  EXPECT_NE(r.out.find("Milk (lowfat)"), std::string::npos);
  r = run("material show \"Orange juice\"", env);
  EXPECT_EQ(r.code, 4);
  EXPECT_NE(r.err.find("Orange Powder"), std::string::npos) << r.err;
}

// A full-transport estimate may have albedo above 1 (left free past it: docs/FULL_TRANSPORT.md);
// saved as a material it takes albedo 1 (scattering = extinction), so that a scene using it is
// valid.
TEST_F(Cli, AFitResultWithAlbedoAboveOneJoinsTheCatalogueAtAlbedoOne) {
  write("free.json", R"({"channels": [
      {"extinction": 0.0100, "scattering": 0.0101, "g": 0.9, "rms_error_percent": 1.0},
      {"extinction": 0.0110, "scattering": 0.0100, "g": 0.9, "rms_error_percent": 1.0},
      {"extinction": 0.0120, "scattering": 0.0120, "g": 0.85, "rms_error_percent": 1.0}]})");
  const std::string env = "DILUTE_MATERIALS=" + path("mine.json");
  Result r = run("material save " + path("free.json") + " --name \"Free Milk\" --volume-ml 10", env);
  ASSERT_EQ(r.code, 0) << r.err;
  r = run("material show \"free milk\" --volume-ml 10", env);
  ASSERT_EQ(r.code, 0) << r.err;
  const auto shown = nlohmann::json::parse(r.out);
  EXPECT_NEAR(shown["scattering"][0].get<double>(), 0.0100, 1e-12) << r.out;  // clamped to the extinction
  EXPECT_NEAR(shown["scattering"][1].get<double>(), 0.0100, 1e-12) << r.out;  // below it: kept
  write_material_scene("use_free.json", "Free Milk", 10, "[32, 24]", 9.375);
  r = run("render " + path("use_free.json") + " -o " + path("free.exr"), env);
  EXPECT_EQ(r.code, 0) << r.err;
}

TEST_F(Cli, FitBadInputsGiveOneLineNonZeroExitAndNoOutput) {
  write_start_scene();
  write("notexr.exr", "this is not an image");
  write_exr(path("lum.exr"), 64, 48, {"Y"}, 1.0f);
  write_exr(path("small.exr"), 32, 48, {"R", "G", "B"}, 1.0f);
  write_exr(path("zero.exr"), 64, 48, {"R", "G", "B"}, 0.0f);
  write_exr(path("nan.exr"), 64, 48, {"R", "G", "B"}, NAN);
  write_exr(path("emptymask.exr"), 64, 48, {"R", "G", "B"}, 0.0f);
  Result ok = run("render " + path("scene.json") + " -o " + path("img.exr"));
  ASSERT_EQ(ok.code, 0);
  struct Case {
    std::string image, extra, says;
  } cases[] = {
      {"missing.exr", "", "missing.exr: no such file"},
      {"notexr.exr", "", "notexr.exr: not an OpenEXR file"},
      {"lum.exr", "", "lum.exr: has no R, G and B channels"},
      {"small.exr", "", "small.exr: is 32 x 48 pixels, the scene's camera 64 x 48"},
      {"zero.exr", "", "zero.exr: channel R has no positive pixel"},
      {"nan.exr", "", "nan.exr: no usable pixel"},
      {"img.exr", " --mask " + path("emptymask.exr"), "emptymask.exr: the mask is empty"},
  };
  for (auto& c : cases) {
    Result r = run("fit " + path(c.image) + " --scene " + path("start.json") + " -o " + path("out.json") + c.extra);
    EXPECT_EQ(r.code, 4) << c.image << "\n" << r.err;
    EXPECT_NE(r.err.find(c.says), std::string::npos) << c.image << "\n" << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_FALSE(fs::exists(path("out.json"))) << c.image;
  }
}

// --water: the bulb's disk in a pure-water image gives I0 (the scene's is wrong on purpose),
// so beta comes out absolute; the dimming gives sigma-hat, and the fit predicts it back.
TEST_F(Cli, WaterCalibrationGivesAbsoluteScatteringAndSigmaHat) {
  const std::string bulb = R"("tank": {"size_mm": [300, 300, 250]},
      "camera": {"pixels": [96, 96], "mm_per_pixel": 1.25, "origin_mm": [-40, 90]}, "effects": ["single", "direct"],)";
  auto source = [](const char* intensity) {
    return std::string(R"("source": {"kind": "sphere", "position_mm": [20, 150, 125], "radius_mm": 6, "samples": [8, 8], "intensity": )") +
           intensity + "},";
  };
  write("water.json", "{" + bulb + source("[2, 1.5, 1]") + R"("medium": {"extinction": 0, "scattering": 0, "g": 0}})");
  write("truth.json", "{" + bulb + source("[2, 1.5, 1]") +
                          R"("medium": {"extinction": [0.012, 0.02, 0.03], "scattering": [0.011, 0.012, 0.006], "g": [0.9, 0.5, -0.3]}})");
  write("guess.json", "{" + bulb + source("1") + R"("medium": {"extinction": 0.01, "scattering": 0.005, "g": 0.5}})");
  ASSERT_EQ(run("render " + path("water.json") + " -o " + path("water.exr") + " --precision fp64").code, 0);
  ASSERT_EQ(run("render " + path("truth.json") + " -o " + path("medium.exr") + " --precision fp64").code, 0);
  Result r = run("fit " + path("medium.exr") + " --scene " + path("guess.json") + " --water " + path("water.exr") + " -o " +
                 path("result.json"));
  ASSERT_EQ(r.code, 0) << r.err;
  std::ifstream f(path("result.json"));
  auto j = nlohmann::json::parse(f);
  const double I0[3] = {2, 1.5, 1}, sigma[3] = {0.012, 0.02, 0.03}, beta[3] = {0.011, 0.012, 0.006};
  for (int c = 0; c < 3; ++c) {
    EXPECT_NEAR(j["calibration"]["intensity"][c].get<double>(), I0[c], 1e-6 * I0[c]);
    EXPECT_NEAR(j["channels"][c]["extinction"].get<double>(), sigma[c], 1e-5 * sigma[c]);
    EXPECT_NEAR(j["channels"][c]["scattering"].get<double>(), beta[c], 1e-5 * beta[c]) << "absolute beta, channel " << c;
    const double hat = j["calibration"]["extinction_from_dimming"][c].get<double>();
    const double predicted = j["calibration"]["extinction_from_dimming_predicted"][c].get<double>();
    // Pixel averages against the model at pixel centres: agree to well under the 5 % warning.
    EXPECT_NEAR(hat, predicted, 0.01 * predicted) << "channel " << c;
    EXPECT_LT(hat, sigma[c]) << "in-scattered light brightens the disk";
  }
  for (const auto& w : j["warnings"]) EXPECT_EQ(w.get<std::string>().find("dimming"), std::string::npos) << w;
  // A point source has no disk; a water image of the wrong size; a water image without the bulb.
  write("nobulb.json", "{" + bulb + source("[2, 1.5, 1]") + R"("medium": {"extinction": 0, "scattering": 0, "g": 0}})");
  std::string nb = path("nobulb.json");
  {
    std::ifstream in(nb);
    std::string t((std::istreambuf_iterator<char>(in)), {});
    t.replace(t.find("\"effects\": [\"single\", \"direct\"]"), 31, "\"effects\": [\"single\"]");
    write("nobulb.json", t);
  }
  ASSERT_EQ(run("render " + nb + " -o " + path("dark.exr")).code, 0);
  write_exr(path("small.exr"), 32, 48, {"R", "G", "B"}, 1.0f);
  Result ok = run("render " + path("scene.json") + " -o " + path("point.exr"));
  ASSERT_EQ(ok.code, 0);
  write_start_scene();
  struct Case {
    std::string args;
    int code;
    std::string says;
  } cases[] = {
      {path("point.exr") + " --scene " + path("start.json") + " --water " + path("water.exr"), 2, "--water needs a sphere source"},
      {path("medium.exr") + " --scene " + path("guess.json") + " --water " + path("small.exr"), 4, "small.exr: is 32 x 48 pixels"},
      {path("medium.exr") + " --scene " + path("guess.json") + " --water " + path("dark.exr"), 4, "dark.exr: bulb pixel"},
      {path("medium.exr") + " --scene " + path("guess.json") + " --start water", 2, "--start water needs --water"},
      {path("medium.exr") + " --scene " + path("guess.json") + " --exclude-mm 3", 2, "is inside the bulb"},
      {path("point.exr") + " --scene " + path("start.json") + " --exclude-mm 0", 2, "--exclude-mm 0 would fit the pixels that touch the point source"},
      // CLI11's ranges let NaN through; every floating-point option refuses it (and inf).
      {path("medium.exr") + " --scene " + path("guess.json") + " --exclude-mm nan", 2, "--exclude-mm: Value nan is not a finite"},
      {path("medium.exr") + " --scene " + path("guess.json") + " --transport full --target-error nan", 2, "is not a finite"},
      {path("medium.exr") + " --scene " + path("guess.json") + " --transport auto --transport-tolerance nan", 2, "is not a finite"},
      {path("medium.exr") + " --scene " + path("guess.json") + " --exclude-mm 1e999", 2, "is not a finite"},
  };
  for (auto& c : cases) {
    Result e = run("fit " + c.args + " -o " + path("out.json"));
    EXPECT_EQ(e.code, c.code) << c.args << "\n" << e.err;
    EXPECT_NE(e.err.find(c.says), std::string::npos) << e.err;
    EXPECT_EQ(std::count(e.err.begin(), e.err.end(), '\n'), 1) << e.err;
    EXPECT_FALSE(fs::exists(path("out.json")));
  }
}

TEST_F(Cli, SimulateAndSweepValidityWriteTheirCsvAndRefuseBadGrids) {
  auto centred = [&](const std::string& name, const std::string& g) {
    write(name, R"({"tank": {"size_mm": [300, 300, 250]},
        "source": {"kind": "point", "position_mm": [150, 150, 125], "intensity": 1},
        "medium": {"extinction": 0.02, "scattering": 0.018, "g": )" + g + R"(},
        "camera": {"pixels": [64, 64], "mm_per_pixel": 4.6875}})");
  };
  centred("centre.json", "0.8");
  Result r = run("simulate " + path("centre.json") + " --photons 65536 --bins 12 -o " + path("mc.csv"));
  ASSERT_EQ(r.code, 0) << r.err;
  // Below the camera lobe's |g| the energy balance holds per photon, and says so; at g 0.96 it
  // holds in expectation only (the lobe weights the turns), and says that instead.
  EXPECT_NE(r.err.find("(balance"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("per photon, to rounding"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("in expectation only"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("still in the medium"), std::string::npos) << r.err;
  // An optically thick medium (sigma 10 mm^-1, albedo 1: ~2e6 steps to a wall) keeps its energy
  // past the 3000 orders: the profile lacks it, and says so (it wrote zeros, silently).
  write("thick.json", R"({"tank": {"size_mm": [300, 300, 250]},
      "source": {"kind": "point", "position_mm": [150, 150, 125], "intensity": 1},
      "medium": {"extinction": 10, "scattering": 10, "g": 0},
      "camera": {"pixels": [64, 64], "mm_per_pixel": 4.6875}})");
  Result t = run("simulate " + path("thick.json") + " --photons 4096 --bins 12 -o " + path("thick.csv"));
  ASSERT_EQ(t.code, 0) << t.err;
  EXPECT_NE(t.err.find("warning: channel R: 100 % of the emitted energy was still in the medium after 3000 scattering orders"),
            std::string::npos) << t.err;
  centred("forward.json", "0.96");
  Result f = run("simulate " + path("forward.json") + " --photons 65536 --bins 12 -o " + path("mc_forward.csv"));
  ASSERT_EQ(f.code, 0) << f.err;
  EXPECT_NE(f.err.find("in expectation only"), std::string::npos) << f.err;
  EXPECT_EQ(f.err.find("the energy balance misses"), std::string::npos) << f.err;
  // g -0.95 in a thick white medium: a path turns back hundreds of times, the lobe's weights
  // are heavy-tailed and the balance misses most of the energy (2e-5 of 12.6 W escaped at 2^16
  // photons), which the run must say; R (g 0, no lobe) balances per photon and says nothing.
  write("backward.json", R"({"tank": {"size_mm": [300, 300, 250]},
      "source": {"kind": "point", "position_mm": [150, 150, 125], "intensity": 1},
      "medium": {"extinction": 0.2, "scattering": 0.2, "g": [0, 0.5, -0.95]},
      "camera": {"pixels": [64, 64], "mm_per_pixel": 4.6875}})");
  Result h = run("simulate " + path("backward.json") + " --photons 16384 --bins 12 -o " + path("mc_backward.csv"));
  ASSERT_EQ(h.code, 0) << h.err;
  EXPECT_NE(h.err.find("warning: channel B: the energy balance misses"), std::string::npos) << h.err;
  EXPECT_EQ(h.err.find("channel R: the energy balance"), std::string::npos) << h.err;
  EXPECT_EQ(h.err.find("channel G: the energy balance"), std::string::npos) << h.err;
  // The per-pixel Monte Carlo of `render` (multiple scattering) runs the same check: the image of
  // that medium warns for B, not for R or G.
  nlohmann::json back = nlohmann::json::parse(std::ifstream(path("backward.json")));
  back["effects"] = {"single", "multiple"};
  back["camera"] = {{"pixels", {16, 16}}, {"mm_per_pixel", 18.75}};
  write("backward_render.json", back.dump());
  Result hr = run("render " + path("backward_render.json") + " --photons 16384 -o " + path("backward.exr"));
  ASSERT_EQ(hr.code, 0) << hr.err;
  EXPECT_NE(hr.err.find("warning: channel B: the energy balance misses"), std::string::npos) << hr.err;
  EXPECT_EQ(hr.err.find("channel R: the energy balance"), std::string::npos) << hr.err;
  EXPECT_EQ(hr.err.find("channel G: the energy balance"), std::string::npos) << hr.err;
  std::ifstream mc(path("mc.csv"));
  std::string line;
  std::getline(mc, line);
  EXPECT_EQ(line.rfind("rho_min_mm,rho_max_mm,single_R,single_R_se,multiple_R", 0), 0u) << line;
  int rows = 0;
  while (std::getline(mc, line)) ++rows;
  EXPECT_EQ(rows, 12);
  r = run("sweep validity --scene " + path("centre.json") + " --extinction 0.01:0.03:2 --absorption 0:0.004:2 --g 0.5 "
          "--photons 65536 -o " + path("v.csv") + " --plot " + path("v.png"));
  ASSERT_EQ(r.code, 0) << r.err;
  std::ifstream v(path("v.csv"));
  std::getline(v, line);
  EXPECT_EQ(line, "extinction,absorption,g,energy_difference,std_error,capped_share,balance_miss_share,unreliable");
  std::map<std::pair<double, double>, double> e;
  while (std::getline(v, line)) {
    double s, k, g, d, se, capped, miss;
    int unreliable;
    ASSERT_EQ(std::sscanf(line.c_str(), "%lf,%lf,%lf,%lf,%lf,%lf,%lf,%d", &s, &k, &g, &d, &se, &capped, &miss, &unreliable), 8) << line;
    EXPECT_GT(d, 0);
    EXPECT_LT(d, 1);
    EXPECT_GT(se, 0);
    // Dilute, g 0.5 (no lobe): nothing capped, the balance per photon to rounding.
    EXPECT_LT(capped, 1e-3) << line;
    EXPECT_LT(std::abs(miss), 1e-4) << line;
    EXPECT_EQ(unreliable, 0) << line;
    e[{s, k}] = d;
  }
  EXPECT_EQ(e.size(), 4u);
  auto at = [&](double s, double k) { return e[std::make_pair(s, k)]; };
  EXPECT_GT(at(0.03, 0.0), at(0.01, 0.0));    // denser: more multiple scattering
  EXPECT_LT(at(0.01, 0.004), at(0.01, 0.0));  // absorbing: less
  EXPECT_TRUE(fs::exists(path("v.png")));
  EXPECT_EQ(r.err.find("energy balance misses"), std::string::npos) << r.err;
  // The heavy-tailed point above (g -0.95, sigma 0.2, albedo 1) in a sweep: counted and said.
  r = run("sweep validity --scene " + path("centre.json") + " --extinction 0.2 --absorption 0 --g -0.95,0 --photons 16384 -o " +
          path("v_heavy.csv"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: sweep validity: at 1 of 2 points the energy balance misses more than 1 %"), std::string::npos) << r.err;
  // ... and marked in the CSV: the g -0.95 row unreliable, its balance's miss there; g 0 not.
  {
    std::ifstream h(path("v_heavy.csv"));
    std::getline(h, line);
    std::map<double, std::pair<double, int>> row;  // g -> (balance_miss_share, unreliable)
    while (std::getline(h, line)) {
      double s, k, g, d, se, capped, miss;
      int unreliable;
      ASSERT_EQ(std::sscanf(line.c_str(), "%lf,%lf,%lf,%lf,%lf,%lf,%lf,%d", &s, &k, &g, &d, &se, &capped, &miss, &unreliable), 8) << line;
      row[g] = {miss, unreliable};
    }
    ASSERT_EQ(row.size(), 2u);
    EXPECT_EQ(row[-0.95].second, 1);
    EXPECT_GT(row[-0.95].first, 0.01);
    EXPECT_EQ(row[0.0].second, 0);
    EXPECT_LT(std::abs(row[0.0].first), 1e-3);
  }
  struct Case {
    std::string args, says;
  } cases[] = {
      {"--extinction a:b --absorption 0 --g 0.5", "--extinction a:b: expected A:B:N"},
      {"--extinction 0.02,0.03 --absorption 0 --g 0.5", "--extinction 0.02,0.03: expected A:B:N"},  // was read as 0.02
      {"--extinction 0.01 --absorption 0 --g 1.2", "|g| must be below 1"},
      {"--extinction 0.01 --absorption 0 --g 0.5:0.9:3", "--g 0.5:0.9:3: expected numbers separated by commas"},  // was 0.5
      {"--extinction 0.01 --absorption 0 --g 0.5 --exclude-mm 500", "--exclude-mm must be in"},
  };
  for (auto& c : cases) {
    Result b = run("sweep validity --scene " + path("centre.json") + " " + c.args + " -o " + path("bad.csv"));
    EXPECT_EQ(b.code, 2) << c.args << "\n" << b.err;
    EXPECT_NE(b.err.find(c.says), std::string::npos) << b.err;
    EXPECT_EQ(std::count(b.err.begin(), b.err.end(), '\n'), 1) << b.err;
    EXPECT_FALSE(fs::exists(path("bad.csv")));
  }
  r = run("simulate " + path("centre.json") + " --rho-max-mm 200 -o " + path("bad.csv"));
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_NE(r.err.find("centre.json: --rho-max-mm 200 reaches past the tank's face: its source is 150 mm"), std::string::npos)
      << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_FALSE(fs::exists(path("bad.csv")));
  // sweep accuracy, noise-free: every fit from its random start lands on the truth.
  r = run("sweep accuracy --scene " + path("centre.json") + " --extinction 0.01:0.03:2 --g -0.5:0.9:2 --seeds 2 "
          "--noise none -o " + path("acc.csv") + " --plot " + path("acc.png"));
  ASSERT_EQ(r.code, 0) << r.err;
  std::ifstream acc(path("acc.csv"));
  std::getline(acc, line);
  EXPECT_EQ(line, "extinction,g,seeds,sigma_error,g_error,sigma_error_max,g_error_max");
  rows = 0;
  while (std::getline(acc, line)) {
    double s, g, n, es, eg, esm, egm;
    ASSERT_EQ(std::sscanf(line.c_str(), "%lf,%lf,%lf,%lf,%lf,%lf,%lf", &s, &g, &n, &es, &eg, &esm, &egm), 7) << line;
    EXPECT_LT(esm, 1e-5) << line;
    EXPECT_LT(egm, 1e-5) << line;
    ++rows;
  }
  EXPECT_EQ(rows, 4);
  EXPECT_TRUE(fs::exists(path("acc.png")));
  // A point whose image is black (sigma 10 mm^-1: e^-1250 across the tank) is skipped and said,
  // the others written (it ended the whole sweep with a message that did not name the point).
  r = run("sweep accuracy --scene " + path("centre.json") + " --extinction 0.02:10:2 --g 0.5 --seeds 1 --noise none -o " +
          path("dark.csv"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("extinction 10 mm^-1, g 0.5 skipped: its image cannot be fitted"), std::string::npos) << r.err;
  std::ifstream dark(path("dark.csv"));
  rows = 0;
  for (std::getline(dark, line); std::getline(dark, line); ++rows) EXPECT_EQ(line.rfind("0.02,0.5,1,", 0), 0u) << line;
  EXPECT_EQ(rows, 1);
  // Shards: the parts merged are the whole run, byte for byte (validity and accuracy).
  // (g given in descending order: the grid runs ascending, the order merge restores)
  const std::string grid = " --extinction 0.01:0.03:3 --absorption 0:0.004:2 --g 0.9,0.5 --photons 16384 ";
  r = run("sweep validity --scene " + path("centre.json") + grid + "-o " + path("whole.csv"));
  ASSERT_EQ(r.code, 0) << r.err;
  for (int i = 1; i <= 3; ++i) {
    r = run("sweep validity --scene " + path("centre.json") + grid + "--shard " + std::to_string(i) + "/3 -o " +
            path("part" + std::to_string(i) + ".csv"));
    ASSERT_EQ(r.code, 0) << r.err;
  }
  r = run("sweep merge " + path("part3.csv") + " " + path("part1.csv") + " " + path("part2.csv") + " -o " + path("merged.csv") +
          " --plot " + path("merged.png"));
  ASSERT_EQ(r.code, 0) << r.err;
  auto slurp = [&](const std::string& n) {
    std::ifstream f(path(n));
    std::stringstream ss;
    ss << f.rdbuf();
    return ss.str();
  };
  EXPECT_EQ(slurp("merged.csv"), slurp("whole.csv"));
  EXPECT_TRUE(fs::exists(path("merged.png")));
  const std::string agrid = " --extinction 0.01:0.03:2 --g 0.2:0.8:2 --seeds 1 ";
  r = run("sweep accuracy --scene " + path("centre.json") + agrid + "-o " + path("awhole.csv"));
  ASSERT_EQ(r.code, 0) << r.err;
  for (int i = 1; i <= 2; ++i)
    ASSERT_EQ(run("sweep accuracy --scene " + path("centre.json") + agrid + "--shard " + std::to_string(i) + "/2 -o " +
                  path("apart" + std::to_string(i) + ".csv")).code, 0);
  r = run("sweep merge " + path("apart2.csv") + " " + path("apart1.csv") + " -o " + path("amerged.csv"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(slurp("amerged.csv"), slurp("awhole.csv"));
  // A point in two shards, shards of different sweeps, a bad shard spec: refused, nothing written.
  for (const std::string& args : {path("part1.csv") + " " + path("part1.csv"), path("part1.csv") + " " + path("apart1.csv")}) {
    Result b = run("sweep merge " + args + " -o " + path("bad.csv"));
    EXPECT_EQ(b.code, 4) << b.err;
    EXPECT_EQ(std::count(b.err.begin(), b.err.end(), '\n'), 1) << b.err;
    EXPECT_FALSE(fs::exists(path("bad.csv")));
  }
  Result b = run("sweep validity --scene " + path("centre.json") + grid + "--shard 4/3 -o " + path("bad.csv"));
  EXPECT_EQ(b.code, 2) << b.err;
  EXPECT_NE(b.err.find("--shard 4/3: expected I/N"), std::string::npos) << b.err;
  EXPECT_FALSE(fs::exists(path("bad.csv")));
}

// The channels an EXR holds, and one of them.
std::vector<std::string> exr_channels(const std::string& path) {
  Imf::InputFile f(path.c_str());
  std::vector<std::string> names;
  for (auto it = f.header().channels().begin(); it != f.header().channels().end(); ++it) names.push_back(it.name());
  return names;
}
std::vector<float> exr_channel(const std::string& path, const std::string& name) {
  Imf::InputFile f(path.c_str());
  const auto dw = f.header().dataWindow();
  const int w = dw.max.x - dw.min.x + 1, h = dw.max.y - dw.min.y + 1;
  std::vector<float> v(size_t(w) * h);
  Imf::FrameBuffer fb;
  fb.insert(name, Imf::Slice(Imf::FLOAT, (char*)v.data(), sizeof(float), sizeof(float) * w));
  f.setFrameBuffer(fb);
  f.readPixels(dw.min.y, dw.max.y);
  return v;
}

TEST_F(Cli, RenderAddsMultipleScatteringWithItsStandardErrorAndAutoSaysWhatRan) {
  const std::string base = R"({"tank": {"size_mm": [300, 300, 250]},
      "source": {"kind": "point", "position_mm": [150, 150, 125], "intensity": 1},
      "camera": {"pixels": [32, 32], "mm_per_pixel": 9.375}, )";
  write("single.json", base + R"("medium": {"extinction": 0.02, "scattering": 0.018, "g": 0.5}})");
  write("all.json", base + R"("medium": {"extinction": 0.02, "scattering": 0.018, "g": 0.5}, "effects": ["single", "multiple"]})");
  write("multiple.json", base + R"("medium": {"extinction": 0.02, "scattering": 0.018, "g": 0.5}, "effects": ["multiple"]})");
  write("thin.json", base + R"("medium": {"extinction": 0.0002, "scattering": 0.00018, "g": 0.5}, "effects": "auto"})");
  write("dense.json", base + R"("medium": {"extinction": 0.02, "scattering": 0.018, "g": 0.5}, "effects": "auto"})");
  for (const char* n : {"single", "all", "multiple", "thin", "dense"}) {
    Result r = run(std::string("render ") + path(std::string(n) + ".json") + " -o " + path(std::string(n) + ".exr") +
                   " --photons 262144 --precision fp64");
    ASSERT_EQ(r.code, 0) << n << ": " << r.err;
    if (std::string(n) == "thin") {
      EXPECT_NE(r.err.find("ran single only (multiple skipped)"), std::string::npos) << r.err;
    }
    if (std::string(n) == "dense") {
      EXPECT_NE(r.err.find("ran single + multiple"), std::string::npos) << r.err;
    }
  }
  const std::vector<std::string> rgb = {"B", "G", "R"}, with_se = {"B", "G", "R", "se.B", "se.G", "se.R"};
  EXPECT_EQ(exr_channels(path("single.exr")), rgb);
  EXPECT_EQ(exr_channels(path("thin.exr")), rgb);
  EXPECT_EQ(exr_channels(path("all.exr")), with_se);
  EXPECT_EQ(exr_channels(path("dense.exr")), with_se);
  // single + multiple = all orders, pixel by pixel (the same photons: the same seed).
  const auto s = exr_channel(path("single.exr"), "G"), a = exr_channel(path("all.exr"), "G"),
             m = exr_channel(path("multiple.exr"), "G"), se = exr_channel(path("all.exr"), "se.G");
  int positive = 0;
  for (size_t i = 0; i < s.size(); ++i) {
    EXPECT_NEAR(a[i], s[i] + m[i], 1e-6f * (a[i] + 1e-30f)) << i;
    EXPECT_GE(m[i], 0.0f);
    EXPECT_GE(se[i], 0.0f);
    if (m[i] > 3 * se[i]) ++positive;
  }
  EXPECT_GT(positive, 900) << "multiple scattering resolved over most of the image";
  // Near the source (away from its own pixel) at sigma 0.02 multiple scattering is a large
  // share of what the camera sees (docs/MONTE_CARLO.md).
  const size_t px = 16 * 32 + 19;
  EXPECT_GT(m[px], 0.3f * s[px]);
  Result bad = run("render " + path("single.json") + " -o " + path("bad.exr") + " --photons 0");
  EXPECT_EQ(bad.code, 2) << bad.err;
  EXPECT_FALSE(fs::exists(path("bad.exr")));
  write("badfx.json", base + R"("medium": {"extinction": 0.02, "scattering": 0.018, "g": 0.5}, "effects": ["many"]})");
  bad = run("render " + path("badfx.json") + " -o " + path("bad.exr"));
  EXPECT_EQ(bad.code, 4) << bad.err;
  EXPECT_NE(bad.err.find("unknown effect \"many\""), std::string::npos) << bad.err;
  EXPECT_FALSE(fs::exists(path("bad.exr")));
  // The Monte Carlo samples HG: multiple scattering with a truncated Legendre phase is refused.
  write("legendre.json", base + R"("medium": {"extinction": 0.02, "scattering": 0.018, "g": 0.9},
      "phase": {"model": "hg-legendre", "terms": 20}, "effects": ["single", "multiple"]})");
  bad = run("render " + path("legendre.json") + " -o " + path("bad.exr"));
  EXPECT_EQ(bad.code, 2) << bad.err;
  EXPECT_NE(bad.err.find("Henyey-Greenstein only"), std::string::npos) << bad.err;
  EXPECT_FALSE(fs::exists(path("bad.exr")));
}

// dilute choose on rendered photographs of one medium at five volumes (all orders: direct,
// single and multiple scattering): sigma-hat is linear at first and bends where multiple
// scattering lights the bulb's line of sight; the recommendation is the last volume on the line.
TEST_F(Cli, ChooseFindsWhereSigmaHatStopsBeingLinear) {
  const std::string base = R"({"tank": {"size_mm": [300, 300, 250]},
      "source": {"kind": "sphere", "position_mm": [150, 150, 125], "radius_mm": 5, "intensity": 1, "samples": [10, 10]},
      "camera": {"pixels": [32, 32], "mm_per_pixel": 1.0, "origin_mm": [134, 134]})";
  write("scene.json", base + "}");
  write("water.json", base + R"(, "medium": {"extinction": 0, "scattering": 0, "g": 0}, "effects": ["direct"]})");
  ASSERT_EQ(run("render " + path("water.json") + " -o " + path("water.exr")).code, 0);
  std::string args;
  for (int v : {1, 4, 16, 32, 128}) {
    const double s = 0.001 * v;
    write("v.json", base + R"(, "effects": ["direct", "single", "multiple"], "medium": {"extinction": )" + std::to_string(s) +
                        R"(, "scattering": )" + std::to_string(0.95 * s) + R"(, "g": 0.8}})");
    const std::string img = path("v" + std::to_string(v) + ".exr");
    Result r = run("render " + path("v.json") + " -o " + img + " --photons 262144");
    ASSERT_EQ(r.code, 0) << r.err;
    args += " " + std::to_string(v) + "=" + img;
  }
  Result r = run("choose --scene " + path("scene.json") + " --water " + path("water.exr") + args + " -o " + path("choice.json") +
                 " --plot " + path("choice.png"));
  ASSERT_EQ(r.code, 0) << r.err;
  std::ifstream f(path("choice.json"));
  const nlohmann::json j = nlohmann::json::parse(f);
  EXPECT_EQ(j["recommended"]["volume_ml"].get<double>(), 32.0) << r.out;
  EXPECT_FALSE(j["volumes"][4]["linear"].get<bool>());
  EXPECT_LT(j["volumes"][4]["departure_from_line"][1].get<double>(), -0.2) << "sigma-hat saturates at 128 ml";
  // Eq. 3 ignores light scattered into the bulb's line of sight: sigma-hat below sigma even at 1 ml.
  const double s1 = j["volumes"][0]["sigma_hat_mm-1"][1].get<double>();
  EXPECT_GT(s1, 0.0007);
  EXPECT_LT(s1, 0.00095);
  EXPECT_GT(j["multiple_share_at_recommended"]["g_0"].get<double>(), 0.5);
  EXPECT_TRUE(fs::exists(path("choice.png")));
  for (const std::string& bad : {std::string(" 1=") + path("v1.exr") + " 4=" + path("v4.exr"), " x=" + path("v1.exr") + args,
                                 " 1=" + path("missing.exr") + args}) {
    Result b = run("choose --scene " + path("scene.json") + " --water " + path("water.exr") + bad + " -o " + path("bad.json"));
    EXPECT_NE(b.code, 0) << bad;
    EXPECT_EQ(std::count(b.err.begin(), b.err.end(), '\n'), 1) << b.err;
    EXPECT_FALSE(fs::exists(path("bad.json")));
  }
}

// A start at the extinction cap (10 mm^-1): exp(log 10) rounds above 10, and the fit once
// refused its own clamped iterate as "beyond any dilution", blaming the scene.
TEST_F(Cli, FitStartedAtTheExtinctionCapRunsInsteadOfRefusingItsOwnIterate) {
  write("cap_start.json", R"({"tank": {"size_mm": [300, 300, 250]},
      "source": {"kind": "point", "position_mm": [0, 150, 125], "intensity": 1},
      "medium": {"extinction": 10, "scattering": 9, "g": 0.5},
      "camera": {"pixels": [64, 48], "mm_per_pixel": 4.6875}})");
  ASSERT_EQ(run("render " + path("scene.json") + " -o " + path("img.exr")).code, 0);
  Result r = run("fit " + path("img.exr") + " --scene " + path("cap_start.json") + " --start scene -o " + path("r.json"));
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.err.find("beyond any dilution"), std::string::npos) << r.err;
  EXPECT_TRUE(fs::exists(path("r.json")));
}

// The fit says what single scattering misses at its estimate in this scene (the Monte Carlo's
// share of higher orders), in its warnings and its JSON; a point source on the tank's side
// (no disc of rho >= 5 mm on the face around it) gets no such figure.
TEST_F(Cli, FitReportsTheShareOfHigherOrdersAtItsEstimate) {
  write("dense.json", R"({"tank": {"size_mm": [300, 300, 250]},
      "source": {"kind": "point", "position_mm": [150, 150, 125], "intensity": 1},
      "medium": {"extinction": 0.02, "scattering": 0.018, "g": 0.6},
      "camera": {"pixels": [48, 48], "mm_per_pixel": 6.25}})");
  ASSERT_EQ(run("render " + path("dense.json") + " -o " + path("dense.exr") + " --precision fp64").code, 0);
  Result r = run("fit " + path("dense.exr") + " --scene " + path("dense.json") + " -o " + path("dense_r.json"));
  ASSERT_EQ(r.code, 0) << r.err;
  std::ifstream f(path("dense_r.json"));
  const nlohmann::json j = nlohmann::json::parse(f);
  // The default transport (auto) reads that the rendering holds single scattering only.
  EXPECT_EQ(j["transport"], "single");
  EXPECT_NE(j["transport_why"].get<std::string>().find("dilute:effects \"single\""), std::string::npos) << j["transport_why"];
  for (const auto& ch : j["channels"]) {
    ASSERT_TRUE(ch["higher_order_share"].is_number()) << ch.dump();
    EXPECT_GT(ch["higher_order_share"].get<double>(), 0.6);  // sigma 0.02 in the paper's tank: ~85 %
    EXPECT_LT(ch["higher_order_share"].get<double>(), 0.95);
  }
  int said = 0;
  for (const auto& w : j["warnings"]) said += w.get<std::string>().find("in higher orders") != std::string::npos;
  EXPECT_EQ(said, 3);
  ASSERT_EQ(run("render " + path("scene.json") + " -o " + path("img.exr")).code, 0);
  r = run("fit " + path("img.exr") + " --scene " + path("scene.json") + " -o " + path("side_r.json"));
  ASSERT_EQ(r.code, 0) << r.err;
  std::ifstream g(path("side_r.json"));
  const auto side = nlohmann::json::parse(g);  // named: a range-for over a temporary's member dangles
  for (const auto& ch : side["channels"]) EXPECT_TRUE(ch["higher_order_share"].is_null());
}

// A rendering says which effects it holds (dilute:effects), so that the fit's default
// transport does not look for higher orders in an image that has none; a value the reader does
// not know is ignored with a warning (the image is then taken as a photograph).
TEST_F(Cli, RenderingsSayWhichEffectsTheyHold) {
  ASSERT_EQ(run("render " + path("scene.json") + " -o " + path("single.exr")).code, 0);
  std::optional<std::string> effects;
  std::vector<std::string> warnings;
  const dilute::RgbImage img = dilute::read_rgb_exr(path("single.exr"), &warnings, &effects);
  EXPECT_EQ(effects, std::optional<std::string>("single"));
  write("both.json", R"({"tank": {"size_mm": [300, 300, 250]},
      "source": {"kind": "point", "position_mm": [0, 150, 125], "intensity": 1},
      "medium": {"extinction": 0.008, "scattering": 0.0072, "g": 0.7}, "effects": ["single", "multiple"],
      "camera": {"pixels": [16, 12], "mm_per_pixel": 18.75}})");
  ASSERT_EQ(run("render " + path("both.json") + " -o " + path("both.exr") + " --photons 4096").code, 0);
  dilute::read_rgb_exr(path("both.exr"), &warnings, &effects);
  EXPECT_EQ(effects, std::optional<std::string>("single,multiple"));
  EXPECT_TRUE(warnings.empty());
  for (const std::string bad : {"single,colour", "", "single,,multiple"}) {
    {  // written here: write_rgb_exr leaves an empty value out and writes what it is given

      Imf::Header h(img.width, img.height);
      for (const char* n : {"R", "G", "B"}) h.channels().insert(n, Imf::Channel(Imf::FLOAT));
      h.insert("dilute:effects", Imf::StringAttribute(bad));
      Imf::OutputFile out(path("bad.exr").c_str(), h);
      Imf::FrameBuffer fb;
      for (int c = 0; c < 3; ++c)
        fb.insert(std::string(1, "RGB"[c]), Imf::Slice(Imf::FLOAT, (char*)img.channel[c].data(), sizeof(float), sizeof(float) * img.width));
      out.setFrameBuffer(fb);
      out.writePixels(img.height);
    }
    warnings.clear();
    dilute::read_rgb_exr(path("bad.exr"), &warnings, &effects);
    EXPECT_FALSE(effects.has_value()) << bad;
    ASSERT_EQ(warnings.size(), 1u) << bad;
    EXPECT_NE(warnings[0].find("bad.exr: its \"dilute:effects\" header attribute is not a list"), std::string::npos) << warnings[0];
  }
  // The fit: its warnings carry the reader's, and this scene (a source on the side wall) has no
  // room for the full transport's radial Monte Carlo, so auto says so and fits single scattering.
  Result r = run("fit " + path("bad.exr") + " --scene " + path("scene.json") + " -o " + path("bad.json"));
  ASSERT_EQ(r.code, 0) << r.err;
  std::ifstream f(path("bad.json"));
  const nlohmann::json j = nlohmann::json::parse(f);
  EXPECT_EQ(j["transport"], "single");
  EXPECT_NE(j["transport_why"].get<std::string>().find("disc"), std::string::npos) << j["transport_why"];
  EXPECT_NE(j["warnings"].dump().find("dilute:effects"), std::string::npos) << j["warnings"];
}

// The start grid's record in a fit's JSON (j) and its table (out): its photons as its decision to
// run again says (`coarse` photons per node, 4x where it ran again), the table saying so where it
// did; each other-sign cost ratio the other sign's best over the better sign's (>= 1), and the
// grid run again exactly where one is below 1.5; the finer grids at 2x the coarse photons, 4x
// more only for a channel below 1.5, and exactly such a channel with a ratio of the grid run again.
void expect_start_grid_record(const nlohmann::json& j, const std::string& out, int coarse) {
  const nlohmann::json& grid = j["start_grid"];
  ASSERT_TRUE(grid.is_object()) << j.dump();
  const bool again = grid["ran_again"].get<bool>();
  EXPECT_EQ(grid["coarse_photons_per_medium"], again ? 4 * coarse : coarse) << grid.dump();
  EXPECT_EQ(grid["other_sign_cost_ratio_again"].is_null(), !again) << grid.dump();
  EXPECT_EQ(out.find("the start grid ran again") != std::string::npos, again) << out;
  double closest = HUGE_VAL;
  ASSERT_EQ(grid["other_sign_cost_ratio"].size(), 3u) << grid.dump();
  ASSERT_EQ(grid["fine_photons_per_medium"].size(), 3u) << grid.dump();
  for (int c = 0; c < 3; ++c) {
    const auto& q = grid["other_sign_cost_ratio"][c];
    EXPECT_TRUE(q.is_null() || q.get<double>() >= 1) << grid.dump();
    if (!q.is_null()) closest = std::min(closest, q.get<double>());
    const bool close = !q.is_null() && q.get<double>() < 1.5;
    EXPECT_EQ(grid["fine_photons_per_medium"][c], 2 * (close ? 4 * coarse : coarse)) << c << " " << grid.dump();
    // A channel not close has no grid run again, hence no second ratio; a close one has it.
    if (again) {
      EXPECT_EQ(grid["other_sign_cost_ratio_again"][c].is_null(), !close) << c << " " << grid.dump();
    }
  }
  EXPECT_EQ(again, closest < 1.5) << grid.dump();
  if (again) {
    EXPECT_EQ(grid["other_sign_cost_ratio_again"].size(), 3u) << grid.dump();
    for (const auto& q : grid["other_sign_cost_ratio_again"]) EXPECT_TRUE(q.is_null() || q.get<double>() >= 1) << grid.dump();
  }
}

// At few photons the model's own Monte Carlo noise can decide between two basins: the plain rms
// adds that noise's variance, which is smaller at low sigma. This 32 x 32 all-orders rendering
// (sigma 0.02, albedo 0.9, g 0.6) fitted unbinned at 2^16 photons landed at sigma 0.0068,
// albedo 1, g -0.53 on fit seeds 1-3 (2026-12-22; rms 2.77 % against 3.68 % at the other start's
// end near the truth, 2.31 % against 2.04 % without the model's noise), warned only of the
// independent step's reach. Where the two orders differ the ends are now compared again at 16x
// the photons (docs/FULL_TRANSPORT.md, "The model's noise deciding between two basins"): in the
// truth's basin, or warned that the noise decides. At fit seed 6 the second start passed the
// truth's basin (sigma 0.022, g 0.61) and wandered off to sigma 0.057 (its end fitting worse by
// both measures), so no two ends disagreed and sigma -66 % stood (30 sd); a best point apart
// from the winner that fits better without the model's noise is now compared the same way and
// starts a third solve where it wins. From the scene's medium (--start scene: one start, no grid;
// the full transport had ignored it) the fit stays in the truth's basin.
TEST_F(Cli, FitComparesTwoBasinsBeyondTheModelsNoise) {
  ASSERT_TRUE(render_dense_all());
  const std::string fit = "fit " + path("dense_all.exr") + " --scene " + path("dense_all.json") +
                          " --transport full --photons 65536 --max-pixels 100000 --mc-seed ";
  Result r;
  for (const int seed : {1, 6}) {
    r = run(fit + std::to_string(seed) + " -o " + path("grid.json"));
    ASSERT_EQ(r.code, 0) << r.err;
    const nlohmann::json grid = nlohmann::json::parse(std::ifstream(path("grid.json")));
    expect_start_grid_record(grid, r.out, 16384);
    for (int c = 0; c < 3; ++c) {
      const auto& ch = grid["channels"][c];
      bool warned = false;
      for (const auto& w : grid["warnings"]) {
        const std::string s = w.get<std::string>();
        warned = warned || (s.rfind(std::string("channel ") + "RGB"[c] + ":", 0) == 0 &&
                            s.find("whose order the model's own Monte Carlo noise decides") != std::string::npos);
      }
      const double sigma = ch["extinction"].get<double>(), g = ch["g"].get<double>();
      const double sd_sigma = ch["uncertainty"]["extinction"].get<double>(), sd_g = ch["uncertainty"]["g"].get<double>();
      std::printf("from the grid, fit seed %d, channel %d: sigma %.5g +- %.2g, g %.4f +- %.2g, %s\n", seed, c, sigma,
                  sd_sigma, g, sd_g, warned ? "warned" : "not warned");
      EXPECT_TRUE((std::abs(sigma - 0.02) < 3.5 * sd_sigma && std::abs(g - 0.6) < 3.5 * sd_g) || warned)
          << "fit seed " << seed << ": " << ch.dump() << grid["warnings"];
      // Seed 6's estimate is the point its second start passed (no solve from it fitted better
      // at 4x-16x the photons): so marked, and said.
      if (seed == 6) {
        EXPECT_EQ(ch["stopped"].get<std::string>().rfind("a best point", 0), 0u) << ch.dump();
        EXPECT_NE(grid["warnings"].dump().find(std::string("channel ") + "RGB"[c] + ": the estimate is a point the fit's iteration passed"),
                  std::string::npos)
            << grid["warnings"];
      }
    }
  }
  r = run(fit + "1 --start scene -o " + path("scene.json"));
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json from_scene = nlohmann::json::parse(std::ifstream(path("scene.json")));
  EXPECT_FALSE(from_scene.contains("start_grid")) << "no grid ran from the scene's medium";
  for (const auto& ch : from_scene["channels"]) {
    std::printf("from the scene's medium: sigma %.5g +- %.2g, g %.4f +- %.2g\n", ch["extinction"].get<double>(),
                ch["uncertainty"]["extinction"].get<double>(), ch["g"].get<double>(), ch["uncertainty"]["g"].get<double>());
    EXPECT_NEAR(ch["extinction"].get<double>(), 0.02, 3.5 * ch["uncertainty"]["extinction"].get<double>()) << ch.dump();
    EXPECT_NEAR(ch["g"].get<double>(), 0.6, 3.5 * ch["uncertainty"]["g"].get<double>()) << ch.dump();
  }
}

// The same rendering fitted in 2 x 2 blocks (192 of them) at fit seed 2: the start grid's coarse
// cost at 2^14 photons put sigma 0.01, g -0.5 first and the other sign's best at g 0.0 (1.15x),
// the second start from there walked to g -0.5 too, and both ends sat at sigma 0.0068 (-66 %),
// g -0.52, at 2^18 and at the default 2^21 alike (2026-12-24). Where the two signs are within
// 1.5x the grids run again at 4x the photons (docs/FULL_TRANSPORT.md, "The start grid's signs
// too close to call"): g 0.5 first, and the fit in the truth's basin.
TEST_F(Cli, FitBuysTheStartGridPhotonsWhereItsSignsOfGAreCloseToCall) {
  ASSERT_TRUE(render_dense_all());
  const Result r = run("fit " + path("dense_all.exr") + " --scene " + path("dense_all.json") +
                       " --transport full --photons 262144 --max-pixels 256 --mc-seed 2 -o " + path("binned.json"));
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(std::ifstream(path("binned.json")));
  EXPECT_EQ(j["binning"], 2);
  // The result says that the grid ran again, and why: a channel's two signs within 1.5x.
  EXPECT_EQ(j["start_grid"]["ran_again"], true) << j["start_grid"].dump();
  expect_start_grid_record(j, r.out, 16384);
  for (const auto& ch : j["channels"]) {
    std::printf("binned, fit seed 2: sigma %.5g +- %.2g, g %.4f +- %.2g\n", ch["extinction"].get<double>(),
                ch["uncertainty"]["extinction"].get<double>(), ch["g"].get<double>(), ch["uncertainty"]["g"].get<double>());
    EXPECT_NEAR(ch["extinction"].get<double>(), 0.02, 3.5 * ch["uncertainty"]["extinction"].get<double>()) << ch.dump();
    EXPECT_NEAR(ch["g"].get<double>(), 0.6, 3.5 * ch["uncertainty"]["g"].get<double>()) << ch.dump();
  }
}

TEST_F(Cli, FitWithTheFullTransportSaysSoAndRefusesWhatItCannotDo) {
  write("dense.json", R"({"tank": {"size_mm": [300, 300, 250]},
      "source": {"kind": "point", "position_mm": [150, 150, 125], "intensity": 1},
      "medium": {"extinction": 0.02, "scattering": 0.018, "g": 0.6},
      "camera": {"pixels": [32, 32], "mm_per_pixel": 9.375}})");
  ASSERT_EQ(run("render " + path("dense.json") + " -o " + path("dense.exr")).code, 0);
  // All orders (the per-pixel Monte Carlo; its dilute:effects says "single,multiple"): the
  // default transport (auto) is decided by the start's prediction, as for a photograph.
  nlohmann::json all = nlohmann::json::parse(std::ifstream(path("dense.json")));
  all["effects"] = {"single", "multiple"};
  write("dense_all.json", all.dump());
  ASSERT_EQ(run("render " + path("dense_all.json") + " -o " + path("dense_all.exr") + " --photons 4194304").code, 0);
  const std::string fit = "fit " + path("dense.exr") + " --scene " + path("dense.json");
  // --max-pixels below the ~780 used: fitted in 2 x 2 blocks (the residuals at full resolution).
  // From the scene's medium (--start scene): this test is the command's plumbing, and the start
  // grid was ~95 % of its time (two grids, 246 s of the sanitized CI); the grid's record is
  // checked where a fit from the grid runs (expect_start_grid_record, the two tests above), the
  // auto decision here is the given start's own Monte Carlo. At 2^16 photons (at 2^14 from the
  // truth the fixed point wandered to sigma +45 %, a false fixed point warned; 2^16: -13 %, 0.7 sd,
  // 3 s; measured 2026-12-24).
  Result r = run("fit " + path("dense_all.exr") + " --scene " + path("dense.json") + " --start scene --photons 65536 --max-pixels 256 -o " +
                 path("full.json") + " --plot " + path("full.png") + " --residuals " + path("full_res.exr"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(fs::exists(path("full.png")));
  // The residuals of the full model: finite, zero outside its disc, well below the image where
  // it is (a prediction of zeros would give 1).
  const dilute::RgbImage img = dilute::read_rgb_exr(path("dense_all.exr")), res = dilute::read_rgb_exr(path("full_res.exr"));
  double rr = 0, ee = 0;
  size_t used = 0;
  for (int c = 0; c < 3; ++c)
    for (size_t k = 0; k < img.channel[c].size(); ++k) {
      ASSERT_TRUE(std::isfinite(res.channel[c][k])) << k;
      used += res.channel[c][k] != 0;
      rr += double(res.channel[c][k]) * res.channel[c][k];
      ee += res.channel[c][k] != 0 ? double(img.channel[c][k]) * img.channel[c][k] : 0.0;
    }
  EXPECT_GT(used, 3 * 200u);
  std::printf("full transport's residuals / image (rms over the used pixels): %.3f\n", std::sqrt(rr / ee));
  EXPECT_LT(std::sqrt(rr / ee), 0.1);
  EXPECT_NE(r.out.find("transport full"), std::string::npos) << r.out;
  std::ifstream f(path("full.json"));
  const nlohmann::json j = nlohmann::json::parse(f);
  EXPECT_EQ(j["transport"], "full");
  EXPECT_NE(j["transport_why"].get<std::string>().find("the start predicts"), std::string::npos) << j["transport_why"];
  EXPECT_EQ(j["binning"], 2);
  EXPECT_NE(r.out.find("blocks of 2 x 2 pixels"), std::string::npos) << r.out;
  EXPECT_GT(j["monte_carlo_photons"].get<double>(), 0);
  EXPECT_FALSE(j.contains("start_grid")) << "--start scene: no grid ran";
  for (const auto& ch : j["channels"]) {
    EXPECT_TRUE(ch["higher_order_share"].is_number()) << ch.dump();
    EXPECT_TRUE(ch["uncertainty"]["monte_carlo"]["extinction"].is_number()) << ch.dump();
    const double top = ch["uncertainty"]["monte_carlo"]["top_batch_share"].get<double>();
    EXPECT_TRUE(top > 0 && top <= 1) << ch.dump();
    EXPECT_EQ(ch["monte_carlo_photons_per_evaluation"], 65536) << "no --target-error: the photons stay";
    const int taken = ch["independent_steps_taken"].get<int>();
    EXPECT_TRUE(taken == 0 || taken == 1) << "the default: one independent last step (0 where it left its reach, warned)";
    // The step's slope noise is a part of the Monte Carlo's error (its size: full_model_test).
    const auto& mc = ch["uncertainty"]["monte_carlo"];
    for (const char* p : {"extinction", "scattering", "g"}) {
      EXPECT_GT(mc["slope"][p].get<double>(), 0) << p << " " << ch.dump();
      EXPECT_LE(mc["slope"][p].get<double>(), mc[p].get<double>() * (1 + 1e-12)) << p << " " << ch.dump();
    }
  }
  // --independent-steps 0: the estimate is the fixed point - the default run's, on the same seed.
  r = run("fit " + path("dense_all.exr") + " --scene " + path("dense.json") + " --start scene --photons 65536 --max-pixels 256 " +
          "--independent-steps 0 --bounded-albedo -o " + path("steps0.json"));
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json j0 = nlohmann::json::parse(std::ifstream(path("steps0.json")));
  for (int c = 0; c < 3; ++c) {
    const auto &ch0 = j0["channels"][c], &ch = j["channels"][c];
    EXPECT_EQ(ch0["independent_steps_taken"], 0) << ch0.dump();
    EXPECT_EQ(ch0["uncertainty"]["monte_carlo"]["slope"]["extinction"], 0) << "no step, no slope of its own: " << ch0.dump();
    EXPECT_EQ(ch0["rms_error_percent"], ch0["fixed_point_rms_percent"]) << ch0.dump();
    std::printf("channel %d: fixed point's rms %.9g %% (steps 0) vs %.9g %% (the default's)\n", c,
                ch0["fixed_point_rms_percent"].get<double>(), ch["fixed_point_rms_percent"].get<double>());
    EXPECT_NEAR(ch0["fixed_point_rms_percent"].get<double>(), ch["fixed_point_rms_percent"].get<double>(),
                1e-6 * ch["fixed_point_rms_percent"].get<double>());
  }
  for (const std::string& bad : std::vector<std::string>{" --transport full --method paper", " --transport auto --method nelder-mead",
                                " --transport full --photons 100", " --transport full --target-error 0",
                                " --transport full --target-error 1 --max-photons 10", " --transport full --independent-steps 5",
                                " --transport full --independent-steps -1"}) {
    r = run(fit + bad + " -o " + path("bad.json"));
    EXPECT_EQ(r.code, 2) << bad << ": " << r.err;
    EXPECT_FALSE(fs::exists(path("bad.json"))) << bad;
  }
  // auto on a rendering of single scattering: single, and why (before any Monte Carlo; a scene
  // with no room for it: RenderingsSayWhichEffectsTheyHold).
  ASSERT_EQ(run("render " + path("scene.json") + " -o " + path("img.exr")).code, 0);
  r = run("fit " + path("img.exr") + " --scene " + path("scene.json") + " --transport auto -o " + path("auto.json"));
  ASSERT_EQ(r.code, 0) << r.err;
  std::ifstream g(path("auto.json"));
  const nlohmann::json a = nlohmann::json::parse(g);
  EXPECT_EQ(a["transport"], "single");
  EXPECT_NE(a["transport_why"].get<std::string>().find("holds no multiple scattering"), std::string::npos) << a["transport_why"];
}

// --bounded-albedo reaches the library: on an all-orders rendering of a medium at albedo 1 the
// default estimate (its independent last step free past 1) comes out above 1 in some channel
// (about half the draws: the test asks that one does, or it would not exercise the flag; the
// channels differ, so they are three draws - a grey medium renders three equal ones), and with
// the flag every channel stays at or below 1, those on the bound saying so. Measured
// (2026-12-22, fit seed 1): free albedo 0.913, 0.927, 1.0006; bounded B 1 exactly. Since the
// start grid runs again at 4x its photons where its two signs of g are close (2026-12-24), seed 1
// gives 0.913, 0.925, 0.9997 - none above 1 - and the test ran fit seed 2 (1.019, 1.009, 1.007;
// seed 3: 0.955, 1.012, 1.021). The start is not this test's subject and the grid was 99 % of
// its time (89 s of a 90 s fit, twice; 292 s under the sanitizers), so since the twenty-fourth
// session both fits begin at the scene's medium (`--start scene`, the truth): seed 2 gives
// 1.0186, 1.0041, 1.0185 free in about a second (seed 1: 0.913, 0.926, 1.009; seed 3: 0.949,
// 1.014, 1.013).
TEST_F(Cli, FitWithTheFullTransportFreesTheAlbedoUnlessBounded) {
  write("grey.json", R"({"tank": {"size_mm": [300, 300, 250]},
      "source": {"kind": "point", "position_mm": [150, 150, 125], "intensity": 1},
      "medium": {"extinction": [0.004, 0.005, 0.006], "scattering": [0.004, 0.005, 0.006], "g": [0.5, 0.4, 0.3]},
      "camera": {"pixels": [32, 32], "mm_per_pixel": 9.375}})");
  nlohmann::json all = nlohmann::json::parse(std::ifstream(path("grey.json")));
  all["effects"] = {"single", "multiple"};
  write("grey_all.json", all.dump());
  ASSERT_EQ(run("render " + path("grey_all.json") + " -o " + path("grey_all.exr") + " --photons 4194304").code, 0);
  const std::string fit =
      "fit " + path("grey_all.exr") + " --scene " + path("grey.json") + " --transport full --photons 65536 --mc-seed 2 --start scene";
  Result r = run(fit + " -o " + path("free.json"));
  ASSERT_EQ(r.code, 0) << r.err;
  const nlohmann::json free = nlohmann::json::parse(std::ifstream(path("free.json")));
  r = run(fit + " --bounded-albedo -o " + path("bounded.json"));
  ASSERT_EQ(r.code, 0) << r.err;
  const std::string said = r.out + r.err;
  const nlohmann::json bounded = nlohmann::json::parse(std::ifstream(path("bounded.json")));
  int above = 0;
  for (int c = 0; c < 3; ++c) {
    const auto &f = free["channels"][c], &b = bounded["channels"][c];
    const double fa = f["albedo"].get<double>(), ba = b["albedo"].get<double>();
    std::printf("channel %d: albedo free %.5f (sigma %.5g sd %.2g, beta %.5g sd %.2g), bounded %.5f\n", c, fa,
                f["extinction"].get<double>(), f["uncertainty"]["extinction"].get<double>(), f["scattering"].get<double>(),
                f["uncertainty"]["scattering"].get<double>(), ba);
    EXPECT_LE(ba, 1 + 1e-12) << b.dump();
    if (fa > 1) {
      ++above;
      EXPECT_DOUBLE_EQ(ba, 1.0) << "censored at the bound: " << b.dump();
    }
  }
  ASSERT_GE(above, 1) << "no channel came out above albedo 1 free: the test does not exercise --bounded-albedo";
  EXPECT_NE(said.find("the albedo ran to its bound 1 ("), std::string::npos) << said;
  EXPECT_EQ(said.find("the albedo came out above 1"), std::string::npos) << said;
}

TEST_F(Cli, NoVulkanDeviceExitsWithCode3) {
  Result r = run("render " + path("scene.json") + " -o " + path("o.exr"), "VK_ICD_FILENAMES=/nonexistent.json VK_DRIVER_FILES=/nonexistent.json");
  EXPECT_EQ(r.code, 3) << r.err;
  EXPECT_NE(r.err.find("Vulkan"), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_FALSE(fs::exists(path("o.exr")));
  r = run("devices", "VK_ICD_FILENAMES=/nonexistent.json VK_DRIVER_FILES=/nonexistent.json");
  EXPECT_EQ(r.code, 3);
}

TEST_F(Cli, DevicesListsAtLeastOne) {
  Result r = run("devices");
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("0: "), std::string::npos);
  r = run("render " + path("scene.json") + " -o " + path("o.exr") + " --device 99");
  EXPECT_EQ(r.code, 3);
}

}  // namespace
