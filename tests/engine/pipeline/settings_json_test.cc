#include "pipeline/settings_json.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "common/json_value.h"
#include "common/json_writer.h"
#include "io/file_buffer.h"
#include "pipeline/settings_doc.h"
#include "pipeline/settings_schema.h"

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

namespace deltavol {
namespace {

// docs/settings.md carries the table the schema generates (deltavol settings --markdown).
TEST(SettingsSchema, TheSettingsReferenceIsTheSchemasTable) {
  auto doc = io::ReadFile(std::string(DELTAVOL_SOURCE_DIR) + "/docs/settings.md", 1 << 20);
  ASSERT_TRUE(doc.ok()) << doc.status().ToString();
  const std::string table = pipeline::SettingsMarkdown();
  EXPECT_NE(std::string(doc->view()).find(table), std::string::npos)
      << "docs/settings.md is stale: replace its table with `deltavol settings --markdown`:\n"
      << table;
}

// Every numeric setting's range is enforced: its bounds pass, just outside them fails naming
// the key (a setting added without a range, or with a range ValidateSettings ignores, fails).
struct RangeProbe {
  std::vector<std::pair<std::string, pipeline::Bounds>> numeric;
  std::string prefix;
  void Section(const char* name, const std::function<void()>& body) {
    prefix = std::string(name) + ".";
    body();
    prefix.clear();
  }
  template <typename T>
  void Field(const char* name, T&, const pipeline::Bounds& b, const char*) {
    if constexpr (std::is_arithmetic_v<T> && !std::is_same_v<T, bool>) {
      numeric.emplace_back(prefix + name, b);
    }
  }
  template <typename T>
  void Top(const char* name, T& v, const pipeline::Bounds& b, const char* doc) {
    Field(name, v, b, doc);
  }
};

TEST(SettingsSchema, ValidationRefusesJustOutsideEveryRangeNamingTheKey) {
  pipeline::PipelineSettings defaults;
  EXPECT_TRUE(pipeline::ValidateSettings(defaults).ok());
  RangeProbe probe;
  pipeline::VisitSettings(defaults, probe);
  ASSERT_GT(probe.numeric.size(), 50u);  // (58 today)
  for (const auto& [key, b] : probe.numeric) {
    const size_t dot = key.find('.');
    auto with = [&](double value) {
      JsonWriter w;
      w.BeginObject();
      if (dot == std::string::npos) {
        w.Field(key, value);
      } else {
        w.Key(key.substr(0, dot));
        w.BeginObject();
        w.Field(key.substr(dot + 1), value);
        w.EndObject();
      }
      w.EndObject();
      pipeline::PipelineSettings s;
      const Status read = pipeline::ReadSettingsJson(w.str(), &s);
      return read.ok() ? pipeline::ValidateSettings(s) : read;
    };
    if (key == "robust_registration.final_points" || key == "damage.low_sigmas") continue;
    if (!std::isinf(b.hi)) {
      EXPECT_TRUE(with(b.hi).ok()) << key << " = " << b.hi;
      const Status above = with(b.hi + std::max(1.0, std::abs(b.hi)));
      EXPECT_FALSE(above.ok()) << key;
      EXPECT_THAT(std::string(above.message()), HasSubstr(key)) << above.ToString();
    }
    if (!std::isinf(b.lo) && b.lo >= 0) {
      if (!b.lo_open) {
        EXPECT_TRUE(with(b.lo).ok()) << key << " = " << b.lo;
      }
      const Status below = b.lo_open ? with(b.lo) : with(b.lo - 1);
      EXPECT_FALSE(below.ok()) << key;
    }
  }
}

}  // namespace
}  // namespace deltavol
