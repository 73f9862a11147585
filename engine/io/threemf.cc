#include "io/threemf.h"

#include <Model/COM/NMR_DLLInterfaces.h>

#include <array>
#include <cstdio>
#include <limits>

namespace deltavol::io {
namespace {

constexpr std::array<const char*, 9> kCoreMetadata = {
    "Title", "Designer", "Description", "Copyright", "LicenseTerms",
    "Rating", "CreationDate", "ModificationDate", "Application"};

// Releases a lib3mf instance on scope exit.
struct Released {
  NMR::PLib3MFBase* p = nullptr;
  ~Released() {
    if (p) NMR::lib3mf_release(p);
  }
};

Status Check(LIB3MFRESULT rc, const char* what) {
  if (rc == LIB3MF_OK) return OkStatus();
  char code[16];
  std::snprintf(code, sizeof code, "0x%08x", static_cast<unsigned>(rc));
  return InternalError(std::string("3MF (lib3mf): ") + what + " failed, error " + code);
}

}  // namespace

StatusOr<std::string> EncodeThreeMf(std::span<const ThreeMfObject> objects,
                                    std::span<const std::pair<std::string, std::string>> metadata) {
  for (const auto& [key, value] : metadata) {
    bool core = false;
    for (const char* k : kCoreMetadata) core = core || key == k;
    if (!core) return InvalidArgumentError("3MF: metadata name '" + key + "' is not a core name");
  }
  Released model;
  NMR::PLib3MFModel* m = nullptr;
  DELTAVOL_RETURN_IF_ERROR(Check(NMR::lib3mf_createmodel(&m), "create model"));
  model.p = m;
  DELTAVOL_RETURN_IF_ERROR(Check(NMR::lib3mf_model_setunit(m, NMR::MODELUNIT_MILLIMETER), "unit"));
  for (const auto& [key, value] : metadata) {
    DELTAVOL_RETURN_IF_ERROR(
        Check(NMR::lib3mf_model_addmetadatautf8(m, key.c_str(), value.c_str()), "metadata"));
  }
  for (const ThreeMfObject& o : objects) {
    if (!o.mesh || o.mesh->faces.empty()) return InvalidArgumentError("3MF: " + o.name + " is empty");
    if (o.mesh->vertices.size() > static_cast<size_t>(std::numeric_limits<int32_t>::max()) ||
        o.mesh->faces.size() > static_cast<size_t>(std::numeric_limits<int32_t>::max())) {
      return InvalidArgumentError("3MF: " + o.name + " has too many vertices or triangles");
    }
    NMR::PLib3MFModelMeshObject* obj = nullptr;
    DELTAVOL_RETURN_IF_ERROR(Check(NMR::lib3mf_model_addmeshobject(m, &obj), "add mesh object"));
    Released hold{obj};
    DELTAVOL_RETURN_IF_ERROR(Check(NMR::lib3mf_object_setnameutf8(obj, o.name.c_str()), "name"));
    std::vector<NMR::MODELMESHVERTEX> v(o.mesh->vertices.size());
    for (size_t i = 0; i < v.size(); ++i) {
      for (int k = 0; k < 3; ++k) v[i].m_fPosition[k] = static_cast<float>(o.mesh->vertices[i][k]);
    }
    std::vector<NMR::MODELMESHTRIANGLE> t(o.mesh->faces.size());
    for (size_t i = 0; i < t.size(); ++i) {
      for (int k = 0; k < 3; ++k) t[i].m_nIndices[k] = static_cast<DWORD>(o.mesh->faces[i][k]);
    }
    DELTAVOL_RETURN_IF_ERROR(Check(
        NMR::lib3mf_meshobject_setgeometry(obj, v.data(), static_cast<DWORD>(v.size()),
                                           t.data(), static_cast<DWORD>(t.size())),
        "geometry"));
    if (o.build) {
      NMR::PLib3MFModelBuildItem* item = nullptr;
      DELTAVOL_RETURN_IF_ERROR(
          Check(NMR::lib3mf_model_addbuilditem(m, obj, nullptr, &item), "build item"));
      Released hold_item{item};
    } else {
      DELTAVOL_RETURN_IF_ERROR(
          Check(NMR::lib3mf_object_settype(obj, NMR::MODELOBJECTTYPE_OTHER), "object type"));
    }
  }
  NMR::PLib3MFModelWriter* writer = nullptr;
  DELTAVOL_RETURN_IF_ERROR(Check(NMR::lib3mf_model_querywriter(m, "3mf", &writer), "writer"));
  Released hold_writer{writer};
  ULONG64 size = 0;
  DELTAVOL_RETURN_IF_ERROR(Check(NMR::lib3mf_writer_getstreamsize(writer, &size), "stream size"));
  std::string out(size, '\0');
  DELTAVOL_RETURN_IF_ERROR(Check(
      NMR::lib3mf_writer_writetobuffer(writer, reinterpret_cast<BYTE*>(out.data()), size),
      "write"));
  return out;
}

}  // namespace deltavol::io
