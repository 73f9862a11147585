#include "service/convert.h"

#include <google/protobuf/descriptor.h>

#include <cctype>
#include <functional>
#include <optional>
#include <string>
#include <type_traits>

#include "common/json_writer.h"
#include "digest/digest.h"
#include "pipeline/settings_json.h"
#include "pipeline/settings_schema.h"

namespace deltavol::server {
namespace {

using google::protobuf::FieldDescriptor;
using google::protobuf::Message;
using google::protobuf::Reflection;

// The proto field of a schema key (pipeline/settings_schema.h): the same name, in the message of
// its section (or PipelineSettings itself). Null when the proto lacks it (the mapping test fails).
const FieldDescriptor* FieldOf(const Message& m, const char* name) {
  return m.GetDescriptor()->FindFieldByName(name);
}

// Reads the set fields of a v1::PipelineSettings into the engine settings, by the schema. Unset
// fields (no presence: zero, or an UNSPECIFIED enum) keep the engine default.
struct FromProto {
  const Message* root = nullptr;
  const Message* section = nullptr;
  std::string prefix;
  Status status;

  void Fail(const std::string& what) {
    if (status.ok()) status = InvalidArgumentError("settings: " + what);
  }
  void Section(const char* name, const std::function<void()>& body) {
    const FieldDescriptor* f = FieldOf(*root, name);
    if (f == nullptr || f->type() != FieldDescriptor::TYPE_MESSAGE) {
      return Fail(std::string(name) + ": not in the proto");
    }
    section = &root->GetReflection()->GetMessage(*root, f);
    prefix = std::string(name) + ".";
    body();
    prefix.clear();
    section = nullptr;
  }
  template <typename T>
  void Field(const char* name, T& out, const pipeline::Bounds&, const char*) {
    const Message& m = section ? *section : *root;
    const FieldDescriptor* f = FieldOf(m, name);
    if (f == nullptr) return Fail(prefix + name + ": not in the proto");
    const Reflection* r = m.GetReflection();
    if (f->has_presence() && !r->HasField(m, f)) return;
    if constexpr (std::is_enum_v<T>) {
      if (f->cpp_type() != FieldDescriptor::CPPTYPE_ENUM) return Fail(prefix + name + ": type");
      const int number = r->GetEnumValue(m, f);
      if (number == 0) return;  // UNSPECIFIED: the default
      const auto* value = f->enum_type()->FindValueByNumber(number);
      std::string lower = value ? value->name() : "";
      for (char& c : lower) c = static_cast<char>(std::tolower(c));
      const std::optional<T> e = pipeline::EnumFromName<T>(lower);
      if (!e) return Fail(prefix + name + ": unknown value " + std::to_string(number));
      out = *e;
    } else {
      double v = 0;
      switch (f->cpp_type()) {
        case FieldDescriptor::CPPTYPE_BOOL:
          v = r->GetBool(m, f);
          break;
        case FieldDescriptor::CPPTYPE_DOUBLE:
          v = r->GetDouble(m, f);
          break;
        case FieldDescriptor::CPPTYPE_INT32:
          v = r->GetInt32(m, f);
          break;
        case FieldDescriptor::CPPTYPE_UINT64:
          // (exact below 2^53; larger values are beyond every range and fail validation)
          v = static_cast<double>(r->GetUInt64(m, f));
          break;
        default:
          return Fail(prefix + name + ": type");
      }
      if constexpr (std::is_same_v<T, bool>) {
        out = v != 0;
      } else if constexpr (std::is_same_v<T, uint64_t>) {
        out = f->cpp_type() == FieldDescriptor::CPPTYPE_UINT64 ? r->GetUInt64(m, f)
                                                               : static_cast<uint64_t>(v);
      } else {
        out = static_cast<T>(v);
      }
    }
  }
  template <typename T>
  void Top(const char* name, T& out, const pipeline::Bounds& b, const char* doc) {
    Field(name, out, b, doc);
  }
};

// Sets every field of a v1::PipelineSettings from the engine settings, by the schema.
struct ToProto {
  Message* root = nullptr;
  Message* section = nullptr;

  void Section(const char* name, const std::function<void()>& body) {
    const FieldDescriptor* f = FieldOf(*root, name);
    if (f == nullptr) return;  // (the mapping test names it)
    section = root->GetReflection()->MutableMessage(root, f);
    body();
    section = nullptr;
  }
  template <typename T>
  void Field(const char* name, T& v, const pipeline::Bounds&, const char*) {
    Message* m = section ? section : root;
    const FieldDescriptor* f = FieldOf(*m, name);
    if (f == nullptr) return;
    const Reflection* r = m->GetReflection();
    if constexpr (std::is_enum_v<T>) {
      std::string upper = pipeline::EnumName(v);
      for (char& c : upper) c = static_cast<char>(std::toupper(c));
      if (const auto* value = f->enum_type()->FindValueByName(upper)) r->SetEnum(m, f, value);
    } else {
      switch (f->cpp_type()) {
        case FieldDescriptor::CPPTYPE_BOOL:
          r->SetBool(m, f, static_cast<bool>(v));
          break;
        case FieldDescriptor::CPPTYPE_DOUBLE:
          r->SetDouble(m, f, static_cast<double>(v));
          break;
        case FieldDescriptor::CPPTYPE_INT32:
          r->SetInt32(m, f, static_cast<int32_t>(v));
          break;
        case FieldDescriptor::CPPTYPE_UINT64:
          r->SetUInt64(m, f, static_cast<uint64_t>(v));
          break;
        default:
          break;
      }
    }
  }
  template <typename T>
  void Top(const char* name, T& v, const pipeline::Bounds& b, const char* doc) {
    Field(name, v, b, doc);
  }
};

}  // namespace

StatusOr<pipeline::PipelineSettings> SettingsFromProto(const v1::PipelineSettings& p) {
  pipeline::PipelineSettings s;
  FromProto reader;
  reader.root = &p;
  pipeline::VisitSettings(s, reader);
  DELTAVOL_RETURN_IF_ERROR(reader.status);
  DELTAVOL_RETURN_IF_ERROR(pipeline::ValidateSettings(s));
  return s;
}

v1::PipelineSettings SettingsToProto(const pipeline::PipelineSettings& settings) {
  pipeline::PipelineSettings s = settings;
  v1::PipelineSettings p;
  ToProto writer;
  writer.root = &p;
  pipeline::VisitSettings(s, writer);
  return p;
}

grpc::Status ToGrpc(const Status& status) {
  if (status.ok()) return grpc::Status::OK;
  return grpc::Status(static_cast<grpc::StatusCode>(status.code()), status.message());
}

std::string CacheKey(const v1::SubmitRequest& request, const pipeline::PipelineSettings& settings) {
  pipeline::PipelineSettings s = settings;
  s.threads = 0;
  JsonWriter w;
  w.BeginObject();
  w.Field("pipeline_version", pipeline::kPipelineVersion);
  w.Field("mesh", digest::ToString(request.mesh()));
  w.Field("scan", digest::ToString(request.scan()));
  w.Field("mesh_name", request.mesh_name());
  w.Field("scan_name", request.scan_name());
  w.Field("mesh_format", request.mesh_format());
  w.Field("scan_format", request.scan_format());
  w.DoubleArray("initial_transform", request.initial_transform().data(),
                request.initial_transform().size());
  w.Key("settings");
  pipeline::WriteSettingsJson(s, &w);
  w.EndObject();
  return digest::Sha256Hex(w.str());
}

StatusOr<io::MeshFormat> MeshFormatOf(const v1::SubmitRequest& request) {
  if (request.mesh_format().empty()) return io::MeshFormat::kAuto;
  return io::MeshFormatFromName(request.mesh_format());
}

StatusOr<io::CloudFormat> ScanFormatOf(const v1::SubmitRequest& request) {
  if (request.scan_format().empty()) return io::CloudFormat::kAuto;
  return io::CloudFormatFromName(request.scan_format());
}

StatusOr<std::optional<registration::Transform>> InitialTransformOf(
    const v1::SubmitRequest& request) {
  const auto& v = request.initial_transform();
  if (v.empty()) return std::optional<registration::Transform>();
  if (v.size() != 16) {
    return InvalidArgumentError("initial_transform needs 16 numbers (row-major 4x4), got " +
                                std::to_string(v.size()));
  }
  registration::Transform T;
  for (int i = 0; i < 16; ++i) T(i / 4, i % 4) = v[i];
  if (Status st = registration::ValidateRigid(T); !st.ok()) {
    return InvalidArgumentError("initial_transform is " + st.message());
  }
  return std::optional<registration::Transform>(T);
}

void ResultToProto(const pipeline::RepairOutput& output, v1::JobResult* result) {
  const pipeline::PipelineResult& r = output.result;
  result->set_report_json(output.report_json);
  result->set_total_volume_mm3(r.total_volume_mm3);
  result->set_regions(static_cast<int32_t>(r.regions.size()));
  result->set_total_excess_volume_mm3(r.total_excess_volume_mm3);
  result->set_excess_regions(static_cast<int32_t>(r.excess_regions.size()));
  result->set_registration_rms_mm(r.registration.rms_mm);
  for (const std::string& w : r.warnings) result->add_warnings(w);
}

}  // namespace deltavol::server
