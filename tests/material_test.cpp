// Table 1 as transcribed, concentration scaling (Eq. 8), mixtures (Eq. 9-10), renderer export.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "errors.h"
#include "material_catalogue.h"
#include "scene.h"

namespace dilute {
namespace {

TEST(Materials, AllFortyRowsOfTable1) {
  ASSERT_EQ(table1().size(), 40u);
  for (const auto& m : table1()) {
    for (int c = 0; c < 3; ++c) {
      // kappa = sigma - beta >= 0 within the table's rounding (4 decimals of 1e-2 mm^-1)
      EXPECT_GE(m.extinction[c] - m.scattering[c], -0.5e-6) << m.name << " channel " << c;
      EXPECT_GT(m.extinction[c], 0) << m.name;
      EXPECT_EQ(m.g[c].has_value(), m.scattering[c] > 0) << m.name << ": g is null exactly where beta = 0";
    }
  }
}

TEST(Materials, RowsDigitByDigit) {
  // Values read off the paper's Table 1 (x 1e-2 mm^-1 for sigma and beta).
  const Material& milk = find_material(table1(), "Milk (lowfat)");
  EXPECT_EQ(*milk.volume, 16);
  EXPECT_EQ(milk.volume_unit, "ml");
  EXPECT_DOUBLE_EQ(milk.extinction[0], 0.9126e-2);
  EXPECT_DOUBLE_EQ(milk.extinction[2], 1.2500e-2);
  EXPECT_DOUBLE_EQ(milk.scattering[1], 1.0744e-2);
  EXPECT_DOUBLE_EQ(*milk.g[0], 0.932);
  EXPECT_DOUBLE_EQ(milk.rms_error_percent, 0.95);
  const Material& coke = find_material(table1(), "Soda (coke)");
  EXPECT_EQ(*coke.volume, 1600);
  EXPECT_DOUBLE_EQ(coke.extinction[2], 1.7169e-2);
  EXPECT_EQ(coke.scattering[2], 0.0);
  EXPECT_FALSE(coke.g[2].has_value());
  EXPECT_DOUBLE_EQ(*coke.g[1], 0.972);
  const Material& merlot = find_material(table1(), "Wine (merlot)");
  EXPECT_DOUBLE_EQ(merlot.scattering[0], 0.0053e-2);
  EXPECT_FALSE(merlot.g[1].has_value());
  EXPECT_FALSE(merlot.g[2].has_value());
  const Material& capp = find_material(table1(), "Cappuccino Powder");
  EXPECT_EQ(*capp.volume, 0.25);
  EXPECT_EQ(capp.volume_unit, "tsp");
  EXPECT_DOUBLE_EQ(capp.scattering[2], 0.1568e-2);
  const Material& salt = find_material(table1(), "Salt Powder");
  EXPECT_EQ(*salt.volume, 1.75);
  EXPECT_EQ(salt.volume_unit, "cup");
  const Material& pacific = find_material(table1(), "Pacific Ocean Surface Water (1 hour)");
  EXPECT_FALSE(pacific.volume.has_value());
  EXPECT_DOUBLE_EQ(pacific.extinction[0], 3.3645e-2);
  EXPECT_DOUBLE_EQ(*pacific.g[1], 0.825);
  const Material& deep = find_material(table1(), "Mission Bay 10ft deep Water (8 hours)");
  EXPECT_DOUBLE_EQ(deep.scattering[2], 0.1611e-2);
  EXPECT_DOUBLE_EQ(*deep.g[2], 0.945);
}

TEST(Materials, NamesMatchCaseInsensitivelyByPrefixOrUniqueWord) {
  EXPECT_EQ(find_material(table1(), "milk (LOWFAT)").name, "Milk (lowfat)");
  EXPECT_EQ(find_material(table1(), "head").name, "Head & Shoulders");
  EXPECT_EQ(find_material(table1(), "Espresso").name, "Coffee (espresso)");
  try {
    find_material(table1(), "milk");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("ambiguous: Milk (lowfat), Milk (reduced), Milk (regular)"), std::string::npos);
  }
  try {
    find_material(table1(), "Orange juice");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("close: "), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("Orange Powder"), std::string::npos) << e.what();
  }
}

TEST(Materials, ConcentrationScalesSigmaAndBetaNotG) {
  const Material& esp = find_material(table1(), "Coffee (espresso)");
  EXPECT_NEAR(measured_fraction(esp), 8.0 / 23000, 1e-15);
  MediumDescription d = at_fraction(esp, 16.0 / 23000);  // twice the measured volume
  EXPECT_NEAR(d.extinction[0], 2 * 0.4376e-2, 1e-15);
  EXPECT_NEAR(d.scattering[2], 2 * 0.2970e-2, 1e-15);
  EXPECT_NEAR(d.absorption[1], 2 * (0.5115e-2 - 0.2828e-2), 1e-15);
  EXPECT_DOUBLE_EQ(*d.g[1], 0.896);
  MediumDescription u = at_fraction(esp, 1.0);  // undiluted: x 23000 / 8
  EXPECT_NEAR(u.extinction[0], 0.4376e-2 * 2875, 1e-12);
  // US customary units: 0.25 tsp = 1.2322 ml
  EXPECT_NEAR(volume_ml(0.25, "tsp"), 1.23223039844, 1e-9);
  EXPECT_NEAR(volume_ml(1, "cup"), 236.5882365, 1e-9);
  EXPECT_NEAR(volume_ml(1, "tbsp"), 3 * volume_ml(1, "tsp"), 1e-12);
  // sea water was measured undiluted
  EXPECT_EQ(measured_fraction(find_material(table1(), "Pacific")), 1.0);
}

TEST(Materials, MixturesByTheFigure15Cases) {
  const auto& t = table1();
  const Material* milk = &find_material(t, "Milk (lowfat)");
  const Material* esp = &find_material(t, "Coffee (espresso)");
  const Material* wine = &find_material(t, "Wine (merlot)");
  // Hand-computed: undiluted milk sigma_R = 0.009126 x 23000/16 = 13.118625, espresso
  // 0.004376 x 23000/8 = 12.581; g weighted by volume x beta.
  MediumDescription half = mix({{milk, 1}, {esp, 1}}, 1.0);
  EXPECT_NEAR(half.extinction[0], 12.8498125, 1e-9);
  EXPECT_NEAR(*half.g[0], 0.922689916, 1e-8);
  MediumDescription q = mix({{milk, 3}, {esp, 1}}, 1.0);
  EXPECT_NEAR(q.extinction[0], 12.98421875, 1e-9);
  EXPECT_NEAR(*q.g[0], 0.92787171354, 1e-9);
  MediumDescription wm = mix({{wine, 1}, {milk, 1}}, 1.0);
  EXPECT_NEAR(wm.extinction[0], 6.617878166666667, 1e-9);
  EXPECT_NEAR(wm.scattering[0], 6.558281333333333, 1e-9);
  EXPECT_NEAR(*wm.g[0], 0.93200260221, 1e-9);
  EXPECT_NEAR(wm.extinction[1], 7.851080666666667, 1e-9);
  EXPECT_DOUBLE_EQ(*wm.g[1], 0.902);  // wine's G has beta = 0: milk alone sets g
  // diluted afterwards: linear
  MediumDescription dil = mix({{milk, 1}, {esp, 1}}, 0.001);
  EXPECT_NEAR(dil.extinction[0], 0.0128498125, 1e-12);
}

TEST(Materials, ExportsUseTheRenderersParameterNames) {
  MediumDescription d = at_fraction(find_material(table1(), "Milk (lowfat)"), 1.0);
  std::string pbrt = to_pbrt(d, 1000, "m");
  for (const char* key : {"MakeNamedMedium \"Milk (lowfat)\"", "\"string type\" \"homogeneous\"", "\"rgb sigma_a\" [ ",
                          "\"rgb sigma_s\" [ ", "\"float scale\" 1000", "\"float g\" "})
    EXPECT_NE(pbrt.find(key), std::string::npos) << key << "\n" << pbrt;
  std::string mi = to_mitsuba(d, 1000, "m");
  for (const char* key : {"<medium type=\"homogeneous\" id=\"Milk__lowfat_\">", "<rgb name=\"sigma_t\" value=\"",
                          "<rgb name=\"albedo\" value=\"", "<float name=\"scale\" value=\"1000\"/>", "<phase type=\"hg\">",
                          "<float name=\"g\" value=\"", "</medium>"})
    EXPECT_NE(mi.find(key), std::string::npos) << key << "\n" << mi;
  auto j = nlohmann::json::parse(to_json(at_fraction(find_material(table1(), "Wine (merlot)"), 1.0)));
  EXPECT_TRUE(j["g"][1].is_null());
  EXPECT_EQ(j["g"][0], 0.974);
}

TEST(Materials, SceneTakesACatalogueMediumAtAConcentration) {
  auto j = nlohmann::json::parse(R"({"tank": {"size_mm": [300, 300, 250]},
    "source": {"kind": "point", "position_mm": [0, 150, 125], "intensity": 1},
    "medium": {"material": "Espresso", "volume_ml": 8},
    "camera": {"pixels": [64, 64], "mm_per_pixel": 4.6875}})");
  Scene s = parse_scene(j, "scene.json");
  EXPECT_NEAR(s.medium->extinction[0], 0.4376e-2, 1e-15);
  j["medium"] = {{"material", "Wine (merlot)"}, {"fraction", 1.0}};
  s = parse_scene(j, "scene.json");
  EXPECT_NEAR(s.medium->extinction[1], 1.6429e-2 * 23000 / 1500, 1e-12);
  EXPECT_EQ(s.medium->g[1], 0.0);  // undefined g multiplies beta = 0
  j["medium"] = {{"material", "Nope"}};
  EXPECT_THROW(parse_scene(j, "scene.json"), InputError);
}

}  // namespace
}  // namespace dilute
