#include "io/threemf.h"

#include <Model/COM/NMR_DLLInterfaces.h>

#include <array>
#include <cstdint>
#include <cstdio>
#include <limits>

namespace deltavol::io {
namespace {

constexpr std::array<const char*, 9> kCoreMetadata = {
    "Title",  "Designer",     "Description",      "Copyright",  "LicenseTerms",
    "Rating", "CreationDate", "ModificationDate", "Application"};

// Releases a lib3mf instance on scope exit.
struct Released {
  NMR::PLib3MFBase* p = nullptr;
  ~Released() {
    if (p) NMR::lib3mf_release(p);
  }
};

// Deterministic UUIDs (lib3mf draws random ones): the same delta gives the same package.
std::string Uuid(uint32_t kind, uint64_t index) {
  char b[40];
  std::snprintf(b, sizeof b, "00000000-0000-4000-8%03x-%012llx", kind & 0xfff,
                static_cast<unsigned long long>(index));
  return b;
}

uint64_t Le(const std::string& z, size_t at, int bytes) {
  uint64_t v = 0;
  for (int k = bytes - 1; k >= 0; --k) v = v << 8 | static_cast<uint8_t>(z[at + k]);
  return v;
}

// lib3mf stamps every ZIP entry with the time of writing; set them all to 1980-01-01 00:00 (the
// DOS epoch) in the central directory and the local headers, so that the package's bytes depend
// on its content only. lib3mf writes ZIP64 (sizes and offsets in extra fields). False if the
// structure is not as expected.
bool ClearZipTimes(std::string* zip) {
  std::string& z = *zip;
  if (z.size() < 22) return false;
  size_t eocd = std::string::npos;
  for (size_t i = z.size() - 22 + 1; i-- > 0 && z.size() - i <= 22 + 65535;) {
    if (Le(z, i, 4) == 0x06054b50) {
      eocd = i;
      break;
    }
  }
  if (eocd == std::string::npos) return false;
  uint64_t entries = Le(z, eocd + 10, 2), at = Le(z, eocd + 16, 4);
  if (at == 0xffffffffu || entries == 0xffffu) {
    // The ZIP64 end record, found through its locator just before the end record.
    if (eocd < 20 || Le(z, eocd - 20, 4) != 0x07064b50) return false;
    const uint64_t rec = Le(z, eocd - 20 + 8, 8);
    if (rec + 56 > z.size() || Le(z, rec, 4) != 0x06064b50) return false;
    entries = Le(z, rec + 32, 8);
    at = Le(z, rec + 48, 8);
  }
  auto put = [&](uint64_t pos) {  // time 0, date 1980-01-01
    if (pos + 4 > z.size()) return false;
    z[pos] = z[pos + 1] = 0;
    z[pos + 2] = 0x21, z[pos + 3] = 0;
    return true;
  };
  for (uint64_t e = 0; e < entries; ++e) {
    if (at + 46 > z.size() || Le(z, at, 4) != 0x02014b50) return false;
    const uint64_t name = Le(z, at + 28, 2), extra = Le(z, at + 30, 2), comment = Le(z, at + 32, 2);
    uint64_t local = Le(z, at + 42, 4);
    if (local == 0xffffffffu) {
      // In the ZIP64 extra field (id 1): sizes first, for those saturated in the header.
      bool found = false;
      for (uint64_t x = at + 46 + name; x + 4 <= at + 46 + name + extra;) {
        const uint64_t id = Le(z, x, 2), len = Le(z, x + 2, 2);
        if (id == 1) {
          uint64_t f = x + 4;
          if (Le(z, at + 24, 4) == 0xffffffffu) f += 8;  // uncompressed size
          if (Le(z, at + 20, 4) == 0xffffffffu) f += 8;  // compressed size
          if (f + 8 > x + 4 + len) return false;
          local = Le(z, f, 8);
          found = true;
          break;
        }
        x += 4 + len;
      }
      if (!found) return false;
    }
    if (local + 30 > z.size() || Le(z, local, 4) != 0x04034b50) return false;
    if (!put(at + 12) || !put(local + 10)) return false;
    at += 46 + name + extra + comment;
  }
  return true;
}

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
  DELTAVOL_RETURN_IF_ERROR(
      Check(NMR::lib3mf_model_setbuilduuidutf8(m, Uuid(0, 0).c_str()), "build UUID"));
  for (const auto& [key, value] : metadata) {
    DELTAVOL_RETURN_IF_ERROR(
        Check(NMR::lib3mf_model_addmetadatautf8(m, key.c_str(), value.c_str()), "metadata"));
  }
  uint64_t index = 0;
  for (const ThreeMfObject& o : objects) {
    ++index;
    if (!o.mesh || o.mesh->faces.empty())
      return InvalidArgumentError("3MF: " + o.name + " is empty");
    if (o.mesh->vertices.size() > static_cast<size_t>(std::numeric_limits<int32_t>::max()) ||
        o.mesh->faces.size() > static_cast<size_t>(std::numeric_limits<int32_t>::max())) {
      return InvalidArgumentError("3MF: " + o.name + " has too many vertices or triangles");
    }
    NMR::PLib3MFModelMeshObject* obj = nullptr;
    DELTAVOL_RETURN_IF_ERROR(Check(NMR::lib3mf_model_addmeshobject(m, &obj), "add mesh object"));
    Released hold{obj};
    DELTAVOL_RETURN_IF_ERROR(Check(NMR::lib3mf_object_setnameutf8(obj, o.name.c_str()), "name"));
    DELTAVOL_RETURN_IF_ERROR(
        Check(NMR::lib3mf_object_setuuidutf8(obj, Uuid(1, index).c_str()), "object UUID"));
    std::vector<NMR::MODELMESHVERTEX> v(o.mesh->vertices.size());
    for (size_t i = 0; i < v.size(); ++i) {
      for (int k = 0; k < 3; ++k) v[i].m_fPosition[k] = static_cast<float>(o.mesh->vertices[i][k]);
    }
    std::vector<NMR::MODELMESHTRIANGLE> t(o.mesh->faces.size());
    for (size_t i = 0; i < t.size(); ++i) {
      for (int k = 0; k < 3; ++k) t[i].m_nIndices[k] = static_cast<DWORD>(o.mesh->faces[i][k]);
    }
    DELTAVOL_RETURN_IF_ERROR(
        Check(NMR::lib3mf_meshobject_setgeometry(obj, v.data(), static_cast<DWORD>(v.size()),
                                                 t.data(), static_cast<DWORD>(t.size())),
              "geometry"));
    if (o.build) {
      NMR::PLib3MFModelBuildItem* item = nullptr;
      DELTAVOL_RETURN_IF_ERROR(
          Check(NMR::lib3mf_model_addbuilditem(m, obj, nullptr, &item), "build item"));
      Released hold_item{item};
      DELTAVOL_RETURN_IF_ERROR(
          Check(NMR::lib3mf_builditem_setuuidutf8(item, Uuid(2, index).c_str()), "item UUID"));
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
  DELTAVOL_RETURN_IF_ERROR(
      Check(NMR::lib3mf_writer_writetobuffer(writer, reinterpret_cast<BYTE*>(out.data()), size),
            "write"));
  if (!ClearZipTimes(&out)) return InternalError("3MF: lib3mf wrote an unexpected ZIP layout");
  return out;
}

}  // namespace deltavol::io
