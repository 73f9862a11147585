// PipelineSettings <-> deltavol.v1.PipelineSettings is 1:1: every proto field maps to its own
// engine setting and back, the settings JSON of `deltavol run --config` has the same leaves, and
// the client's reading of that JSON into the proto means the same settings.
#include "service/convert.h"

#include <google/protobuf/util/json_util.h>
#include <google/protobuf/util/message_differencer.h>
#include <gtest/gtest.h>

#include <set>

#include "common/json_value.h"
#include "common/json_writer.h"
#include "pipeline/settings_json.h"

namespace deltavol::server {
namespace {

using google::protobuf::FieldDescriptor;
using google::protobuf::Message;

// Calls fn(message, field, path) for every scalar or enum field, recursing into sub-messages.
void ForEachLeaf(
    Message* m, const std::string& prefix,
    const std::function<void(Message*, const FieldDescriptor*, const std::string&)>& fn) {
  const auto* d = m->GetDescriptor();
  for (int i = 0; i < d->field_count(); ++i) {
    const FieldDescriptor* f = d->field(i);
    const std::string path = prefix.empty() ? f->name() : prefix + "." + f->name();
    if (f->type() == FieldDescriptor::TYPE_MESSAGE) {
      ForEachLeaf(m->GetReflection()->MutableMessage(m, f), path, fn);
    } else {
      fn(m, f, path);
    }
  }
}

void CollectJsonLeaves(const JsonValue& v, const std::string& prefix, std::set<std::string>* out) {
  for (const auto& [k, child] : v.members()) {
    const std::string path = prefix.empty() ? k : prefix + "." + k;
    if (child.is_object()) {
      CollectJsonLeaves(child, path, out);
    } else {
      out->insert(path);
    }
  }
}

std::string EngineJson(const pipeline::PipelineSettings& s) {
  JsonWriter w;
  pipeline::WriteSettingsJson(s, &w);
  return w.str();
}

TEST(ConvertTest, ProtoLeavesAreExactlyTheSettingsJsonLeaves) {
  v1::PipelineSettings p = SettingsToProto(pipeline::PipelineSettings{});
  std::set<std::string> proto_leaves;
  ForEachLeaf(&p, "", [&](Message* m, const FieldDescriptor* f, const std::string& path) {
    proto_leaves.insert(path);
    // Every field is filled from the engine (optional fields present, enums specified).
    if (f->has_presence()) {
      EXPECT_TRUE(m->GetReflection()->HasField(*m, f)) << path;
    }
    if (f->type() == FieldDescriptor::TYPE_ENUM) {
      EXPECT_NE(m->GetReflection()->GetEnumValue(*m, f), 0) << path;
    }
  });
  auto json = ParseJson(EngineJson(pipeline::PipelineSettings{}));
  ASSERT_TRUE(json.ok());
  std::set<std::string> json_leaves;
  CollectJsonLeaves(*json, "", &json_leaves);
  EXPECT_EQ(proto_leaves, json_leaves);
}

TEST(ConvertTest, EveryFieldRoundTripsToItsOwnSetting) {
  const v1::PipelineSettings defaults = SettingsToProto(pipeline::PipelineSettings{});
  int changed = 0;
  v1::PipelineSettings probe = defaults;
  ForEachLeaf(&probe, "", [&](Message*, const FieldDescriptor*, const std::string& path) {
    // Change this one field away from its default and map proto -> engine -> proto.
    v1::PipelineSettings p = defaults;
    ForEachLeaf(&p, "", [&](Message* m, const FieldDescriptor* f, const std::string& q) {
      if (q != path) return;
      const auto* r = m->GetReflection();
      switch (f->cpp_type()) {
        case FieldDescriptor::CPPTYPE_DOUBLE: {
          const double v = r->GetDouble(*m, f);
          r->SetDouble(m, f, v == 0 ? 0.25 : v * 0.5);
          break;
        }
        case FieldDescriptor::CPPTYPE_INT32:
          r->SetInt32(m, f, r->GetInt32(*m, f) + 1);
          break;
        case FieldDescriptor::CPPTYPE_UINT64:
          r->SetUInt64(m, f, r->GetUInt64(*m, f) + 1);
          break;
        case FieldDescriptor::CPPTYPE_BOOL:
          r->SetBool(m, f, !r->GetBool(*m, f));
          break;
        case FieldDescriptor::CPPTYPE_ENUM:
          r->SetEnumValue(m, f, r->GetEnumValue(*m, f) == 1 ? 2 : 1);
          break;
        default:
          ADD_FAILURE() << "unexpected type of " << q;
      }
    });
    auto engine = SettingsFromProto(p);
    ASSERT_TRUE(engine.ok()) << path << ": " << engine.status().ToString();
    EXPECT_NE(EngineJson(*engine), EngineJson(pipeline::PipelineSettings{})) << path << " is lost";
    EXPECT_TRUE(google::protobuf::util::MessageDifferencer::Equals(SettingsToProto(*engine), p))
        << path << " does not come back";
    ++changed;
  });
  EXPECT_GT(changed, 40);
}

TEST(ConvertTest, SettingsJsonMeansTheSameToRunAndToSubmit) {
  // A --config file as `deltavol run` reads it ...
  const std::string config = R"({"registration": {"method": "paper_icp"},
      "damage": {"threshold_mm": 0.2, "min_region_points": 25},
      "offset": {"method": "paper", "max_iterations": 12},
      "icp": {"target": "mesh_samples"}, "output_frame": "scan", "threads": 2})";
  pipeline::PipelineSettings run;
  ASSERT_TRUE(pipeline::ReadSettingsJson(config, &run).ok());
  // ... and as `deltavol submit` reads it (proto JSON, enum words case-insensitive).
  v1::PipelineSettings proto;
  google::protobuf::util::JsonParseOptions opts;
  opts.case_insensitive_enum_parsing = true;
  ASSERT_TRUE(google::protobuf::util::JsonStringToMessage(config, &proto, opts).ok());
  auto submit = SettingsFromProto(proto);
  ASSERT_TRUE(submit.ok());
  EXPECT_EQ(EngineJson(*submit), EngineJson(run));
  // The whole effective settings document, written by the engine, reads back identically.
  v1::PipelineSettings all;
  ASSERT_TRUE(google::protobuf::util::JsonStringToMessage(EngineJson(run), &all, opts).ok());
  EXPECT_TRUE(google::protobuf::util::MessageDifferencer::Equals(all, SettingsToProto(run)));
}

TEST(ConvertTest, OutOfRangeAndUnknownEnumsAreRejectedWithTheKey) {
  v1::PipelineSettings p;
  p.mutable_icp()->set_trim_fraction(1.5);
  auto s = SettingsFromProto(p);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.status().message().find("icp.trim_fraction"), std::string::npos);
  v1::PipelineSettings q;
  q.set_output_frame(static_cast<v1::OutputFrame>(7));
  EXPECT_NE(SettingsFromProto(q).status().message().find("output_frame"), std::string::npos);
  v1::PipelineSettings r;
  r.set_threads(-1);
  EXPECT_EQ(SettingsFromProto(r).status().code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace deltavol::server
