#include "pipeline/settings_json.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "common/json_value.h"
#include "common/json_writer.h"

namespace deltavol {
namespace {

using ::testing::HasSubstr;

TEST(Json, ParsesAndRejects) {
  auto v = ParseJson(R"({"a": [1, 2.5e1, -3], "b": {"c": "x\ny\u00e9"}, "d": true, "e": null})");
  ASSERT_TRUE(v.ok()) << v.status().ToString();
  EXPECT_EQ(v->Find("a")->items()[1].as_number(), 25);
  EXPECT_EQ(v->Path({"b", "c"})->as_string(), "x\ny\xc3\xa9");
  EXPECT_TRUE(v->Find("d")->as_bool());
  EXPECT_TRUE(v->Find("e")->is_null());
  EXPECT_EQ(v->Find("zz"), nullptr);
  for (const char* bad :
       {"{", "[1,]", "{\"a\" 1}", "{\"a\":1,\"a\":2}", "nul", "1 2", "\"abc", "{\"a\": 1e999}"}) {
    EXPECT_FALSE(ParseJson(bad).ok()) << bad;
  }
  EXPECT_THAT(ParseJson("{\n  \"a\": x}").status().message(), HasSubstr("line 2"));
  EXPECT_FALSE(ParseJson(std::string(100, '[')).ok());  // nesting limit
}

TEST(SettingsJson, RoundTripAndErrors) {
  pipeline::PipelineSettings s;
  s.damage.threshold_mm = 0.25;
  s.icp.target = registration::IcpSettings::Target::kMeshSamples;
  s.registration.method = pipeline::PipelineSettings::Registration::Method::kPaperIcp;
  s.offset.max_iterations = 7;
  s.outliers.enabled = false;
  s.threads = 3;
  JsonWriter w;
  pipeline::WriteSettingsJson(s, &w);
  pipeline::PipelineSettings back;
  ASSERT_TRUE(pipeline::ReadSettingsJson(w.str(), &back).ok()) << w.str();
  JsonWriter w2;
  pipeline::WriteSettingsJson(back, &w2);
  EXPECT_EQ(w.str(), w2.str());
  EXPECT_EQ(back.damage.threshold_mm, 0.25);
  EXPECT_EQ(back.offset.max_iterations, 7);

  pipeline::PipelineSettings partial;
  ASSERT_TRUE(pipeline::ReadSettingsJson(R"({"damage": {"threshold_mm": 0.3}})", &partial).ok());
  EXPECT_EQ(partial.damage.threshold_mm, 0.3);
  EXPECT_EQ(partial.offset.max_iterations, pipeline::PipelineSettings().offset.max_iterations);

  EXPECT_THAT(pipeline::ReadSettingsJson(R"({"damage": {"treshold_mm": 1}})", &partial).message(),
              HasSubstr("damage.treshold_mm: unknown setting"));
  EXPECT_THAT(pipeline::ReadSettingsJson(R"({"offsets": {}})", &partial).message(),
              HasSubstr("offsets: unknown setting"));
  EXPECT_THAT(
      pipeline::ReadSettingsJson(R"({"offset": {"max_iterations": 2.5}})", &partial).message(),
      HasSubstr("must be an integer"));
  EXPECT_THAT(pipeline::ReadSettingsJson(R"({"icp": {"target": "points"}})", &partial).message(),
              HasSubstr("mesh_surface"));
}

}  // namespace
}  // namespace deltavol
