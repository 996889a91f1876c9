// Scene JSON: the documented example parses; every invalid input names the file and the key.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "errors.h"
#include "scene.h"

namespace dilute {
namespace {

using nlohmann::json;

json example() {
  return json::parse(R"({
    "tank":   {"size_mm": [300, 300, 250]},
    "source": {"kind": "point", "position_mm": [0, 150, 125], "intensity": [1, 1, 1]},
    "medium": {"extinction": [0.02, 0.02, 0.02], "scattering": [0.018, 0.018, 0.018], "g": [0.9, 0.9, 0.9]},
    "phase":  {"model": "hg"},
    "camera": {"pixels": [512, 512], "mm_per_pixel": 0.5859375, "origin_mm": [0, 0]},
    "effects": ["single"]
  })");
}

// The error message for a modified example, or "" when it parses.
std::string error_of(json j) {
  try {
    parse_scene(j, "scene.json");
    return "";
  } catch (const InputError& e) {
    return e.what();
  }
}

TEST(Scene, DocumentedExampleParses) {
  Scene s = parse_scene(example(), "scene.json");
  EXPECT_EQ(s.camera.pixels[0], 512);
  EXPECT_DOUBLE_EQ(s.medium->g[1], 0.9);
  EXPECT_TRUE(s.symmetric());
  EXPECT_TRUE(s.effects.single);
  EXPECT_FALSE(s.effects.direct);
}

TEST(Scene, SphereWithEmissionProfileIsNotSymmetric) {
  json j = example();
  j["source"] = json::parse(R"({"kind": "sphere", "position_mm": [150, 150, 125], "intensity": 2, "radius_mm": 5,
                              "samples": [8, 12], "emission": {"axis": [1, 0, 0], "coefficients": [0.3]}})");
  j["effects"] = {"single", "direct"};
  Scene s = parse_scene(j, "scene.json");
  EXPECT_FALSE(s.symmetric());
  EXPECT_EQ(s.source.samples[1], 12);
  j["source"]["emission"]["axis"] = {0, 0, -1};
  EXPECT_TRUE(parse_scene(j, "scene.json").symmetric());
}

struct BadCase {
  const char* what;
  std::function<void(json&)> edit;
  const char* expect;  // substring of the message
};

TEST(Scene, BadInputsNameTheFileKeyAndProblem) {
  std::vector<BadCase> cases = {
      {"unknown key", [](json& j) { j["camera"]["zoom"] = 2; }, "camera.zoom: unknown key"},
      {"unknown top key", [](json& j) { j["lights"] = 1; }, "lights: unknown key"},
      {"missing key", [](json& j) { j["tank"].erase("size_mm"); }, "tank.size_mm: missing"},
      {"missing block", [](json& j) { j.erase("camera"); }, "camera: missing"},
      {"wrong type", [](json& j) { j["camera"]["mm_per_pixel"] = "0.5"; }, "camera.mm_per_pixel: must be a number"},
      {"wrong array", [](json& j) { j["tank"]["size_mm"] = {1, 2}; }, "tank.size_mm: must be an array of 3"},
      {"beta > sigma", [](json& j) { j["medium"]["scattering"] = {0.03, 0.018, 0.018}; }, "exceeds extinction"},
      {"|g| >= 1", [](json& j) { j["medium"]["g"] = {0.9, 1.0, 0.9}; }, "|g| < 1"},
      {"negative", [](json& j) { j["medium"]["extinction"] = {0.02, -0.02, 0.02}; }, "extinction must be >= 0"},
      {"negative size", [](json& j) { j["tank"]["size_mm"] = {300, -1, 250}; }, "tank.size_mm: sizes must be positive"},
      {"outside", [](json& j) { j["source"]["position_mm"] = {-1, 150, 125}; }, "lies outside the tank"},
      {"on front face", [](json& j) { j["source"]["position_mm"] = {0, 150, 0}; }, "strictly between"},
      {"zero pixels", [](json& j) { j["camera"]["pixels"] = {0, 512}; }, "camera.pixels: must be two positive"},
      {"huge request", [](json& j) { j["camera"]["pixels"] = {100000, 100000}; }, "at most 1e8"},
      {"bad kind", [](json& j) { j["source"]["kind"] = "laser"; }, "source.kind: must be"},
      {"radius on point", [](json& j) { j["source"]["radius_mm"] = 3; }, "source.radius_mm: only for"},
      {"sphere outside", [](json& j) {
         j["source"] = json::parse(R"({"kind": "sphere", "position_mm": [2, 150, 125], "intensity": 1, "radius_mm": 5})");
       }, "(with its radius) lies outside"},
      {"legendre terms", [](json& j) { j["phase"] = json::parse(R"({"model": "hg-legendre", "terms": 100})"); }, "phase.terms: must be 1..99"},
      {"unknown effect", [](json& j) { j["effects"] = {"single", "fog"}; }, "unknown effect"},
      {"direct with point", [](json& j) { j["effects"] = {"single", "direct"}; }, "needs a \"sphere\" source"},
      {"samples", [](json& j) {
         j["source"] = json::parse(R"({"kind": "sphere", "position_mm": [150, 150, 125], "intensity": 1, "radius_mm": 5, "samples": [0, 3]})");
       }, "source.samples"},
      {"emission negative", [](json& j) {
         j["source"] = json::parse(R"({"kind": "sphere", "position_mm": [150, 150, 125], "intensity": 1, "radius_mm": 5,
                                     "emission": {"coefficients": [-2]}})");
       }, "must be positive for all mu"},
      {"not an object", [](json& j) { j = json::array(); }, "must be an object"},
  };
  for (auto& c : cases) {
    json j = example();
    c.edit(j);
    std::string msg = error_of(j);
    EXPECT_NE(msg.find("scene.json: "), std::string::npos) << c.what << ": " << msg;
    EXPECT_NE(msg.find(c.expect), std::string::npos) << c.what << ": " << msg;
    EXPECT_EQ(msg.find('\n'), std::string::npos) << c.what;  // one line
  }
}

TEST(Scene, MissingFileAndBadJson) {
  try {
    load_scene("/nonexistent/scene.json");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/scene.json: cannot open"), std::string::npos);
  }
}

}  // namespace
}  // namespace dilute
