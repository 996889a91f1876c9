// result_json / result_table (fit/result_json.h): the full transport's start_grid record. JSON has
// no infinity: a sign of g without a finite cost on the grid must come out null, not a sentinel
// number (nlohmann's serializer writes non-finite doubles as null too, so this guards the
// contract rather than the mapping); the record is absent where no grid ran.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include <nlohmann/json.hpp>

#include "result_json.h"

namespace {

using dilute::fit::FitResult;

FitResult full_result() {
  FitResult r;
  r.transport = "full";
  for (auto& ch : r.channels) ch.extinction = 0.02, ch.scattering = 0.018, ch.g = 0.6;
  return r;
}

TEST(ResultJson, StartGridRatiosWithoutAFiniteCostAreNull) {
  FitResult r = full_result();
  r.start_grid = FitResult::StartGrid{16384, {1.15, HUGE_VAL, std::nan("")}, false, {}};
  const nlohmann::json j = nlohmann::json::parse(dilute::fit::result_json(r, nullptr));
  const nlohmann::json& g = j.at("start_grid");
  EXPECT_EQ(g.at("coarse_photons_per_medium"), 16384);
  EXPECT_DOUBLE_EQ(g.at("other_sign_cost_ratio")[0].get<double>(), 1.15);
  EXPECT_TRUE(g.at("other_sign_cost_ratio")[1].is_null());
  EXPECT_TRUE(g.at("other_sign_cost_ratio")[2].is_null());
  EXPECT_EQ(g.at("ran_again"), false);
  EXPECT_TRUE(g.at("other_sign_cost_ratio_again").is_null()) << "no second grid ran";
  EXPECT_EQ(dilute::fit::result_table(r).find("ran again"), std::string::npos);
}

TEST(ResultJson, AStartGridRunAgainIsRecordedAndSaid) {
  FitResult r = full_result();
  r.start_grid = FitResult::StartGrid{65536, {1.15, 3.0, 1.3}, true, {1.4, std::nan(""), HUGE_VAL}, {131072, 32768, 131072}};
  const nlohmann::json j = nlohmann::json::parse(dilute::fit::result_json(r, nullptr));
  const nlohmann::json& g = j.at("start_grid");
  EXPECT_EQ(g.at("ran_again"), true);
  EXPECT_DOUBLE_EQ(g.at("other_sign_cost_ratio_again")[0].get<double>(), 1.4);
  EXPECT_TRUE(g.at("other_sign_cost_ratio_again")[1].is_null()) << "G was not run again";
  EXPECT_TRUE(g.at("other_sign_cost_ratio_again")[2].is_null());
  const std::string table = dilute::fit::result_table(r);
  EXPECT_NE(table.find("the start grid ran again at 65536 photons per node"), std::string::npos) << table;
  EXPECT_NE(table.find("R 1.15, G 3, B 1.3; again: 1.4, -, inf), its finer grids at R 131072, G 32768, B 131072\n"), std::string::npos)
      << table;
  EXPECT_EQ(g.at("fine_photons_per_medium"), nlohmann::json::array({131072, 32768, 131072}));
}

TEST(ResultJson, NoStartGridNoRecord) {
  const nlohmann::json j = nlohmann::json::parse(dilute::fit::result_json(full_result(), nullptr));
  EXPECT_FALSE(j.contains("start_grid"));
}

}  // namespace
