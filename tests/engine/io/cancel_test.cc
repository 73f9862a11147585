// Every text reader, and the binary PLY face and PCD point loops, stop with CANCELLED once the
// token fires (io/read_settings.h: checked every kCancelEvery elements), so a cancel, a drain or
// a job's time limit ends the reading of a large file; the same files read in full without it.
#include <gtest/gtest.h>

#include <cstring>
#include <string>

#include "io/cloud_io.h"
#include "io/mesh_io.h"

namespace deltavol::io {
namespace {

constexpr int kN = 3 * kCancelEvery;  // several checkpoints' worth of elements

// A strip of kN triangles over kN + 2 vertices in each mesh format.
std::string AsciiStl() {
  std::string s = "solid strip\n";
  for (int i = 0; i < kN; ++i) {
    s += "facet normal 0 0 1\nouter loop\n";
    for (int k = 0; k < 3; ++k) {
      s += "vertex " + std::to_string(i + k) + " " + std::to_string((i + k) % 2) + " 0\n";
    }
    s += "endloop\nendfacet\n";
  }
  return s + "endsolid strip\n";
}

std::string Obj() {
  std::string s;
  for (int i = 0; i < kN + 2; ++i)
    s += "v " + std::to_string(i) + " " + std::to_string(i % 2) + " 0\n";
  for (int i = 0; i < kN; ++i) {
    s += "f " + std::to_string(i + 1) + " " + std::to_string(i + 2) + " " + std::to_string(i + 3) +
         "\n";
  }
  return s;
}

std::string Ply(bool binary) {
  std::string s = std::string("ply\nformat ") + (binary ? "binary_little_endian" : "ascii") +
                  " 1.0\nelement vertex " + std::to_string(kN + 2) +
                  "\nproperty float x\nproperty float y\nproperty float z\nelement face " +
                  std::to_string(kN) + "\nproperty list uchar int vertex_indices\nend_header\n";
  for (int i = 0; i < kN + 2; ++i) {
    const float v[3] = {static_cast<float>(i), static_cast<float>(i % 2), 0};
    if (binary) {
      s.append(reinterpret_cast<const char*>(v), sizeof v);
    } else {
      s += std::to_string(i) + " " + std::to_string(i % 2) + " 0\n";
    }
  }
  for (int i = 0; i < kN; ++i) {
    if (binary) {
      const unsigned char n = 3;
      const int32_t f[3] = {i, i + 1, i + 2};
      s.append(reinterpret_cast<const char*>(&n), 1);
      s.append(reinterpret_cast<const char*>(f), sizeof f);
    } else {
      s += "3 " + std::to_string(i) + " " + std::to_string(i + 1) + " " + std::to_string(i + 2) +
           "\n";
    }
  }
  return s;
}

std::string Xyz() {
  std::string s;
  for (int i = 0; i < kN; ++i) s += std::to_string(i) + " 1 2\n";
  return s;
}

std::string Pcd(bool binary) {
  std::string s = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH " +
                  std::to_string(kN) + "\nHEIGHT 1\nPOINTS " + std::to_string(kN) + "\nDATA " +
                  (binary ? "binary" : "ascii") + "\n";
  for (int i = 0; i < kN; ++i) {
    const float v[3] = {static_cast<float>(i), 1, 2};
    if (binary) {
      s.append(reinterpret_cast<const char*>(v), sizeof v);
    } else {
      s += std::to_string(i) + " 1 2\n";
    }
  }
  return s;
}

TEST(ReadCancel, EveryReaderStopsOnceTheTokenFires) {
  CancelToken fired;
  fired.Cancel();
  ReadSettings stop, go;
  stop.cancel = &fired;
  for (const auto& [name, data] : {std::pair<std::string, std::string>{"a.stl", AsciiStl()},
                                   {"a.obj", Obj()},
                                   {"a.ply", Ply(false)},
                                   {"b.ply", Ply(true)}}) {
    auto whole = ParseMesh(data, name, go);
    ASSERT_TRUE(whole.ok()) << name << ": " << whole.status().ToString();
    EXPECT_EQ(whole->mesh.faces.size(), static_cast<size_t>(kN)) << name;
    auto cut = ParseMesh(data, name, stop);
    ASSERT_FALSE(cut.ok()) << name;
    EXPECT_EQ(cut.status().code(), StatusCode::kCancelled)
        << name << ": " << cut.status().ToString();
  }
  for (const auto& [name, data] : {std::pair<std::string, std::string>{"a.xyz", Xyz()},
                                   {"a.pcd", Pcd(false)},
                                   {"b.pcd", Pcd(true)},
                                   {"c.ply", Ply(false)}}) {
    auto whole = ParsePointCloud(data, name, go);
    ASSERT_TRUE(whole.ok()) << name << ": " << whole.status().ToString();
    auto cut = ParsePointCloud(data, name, stop);
    ASSERT_FALSE(cut.ok()) << name;
    EXPECT_EQ(cut.status().code(), StatusCode::kCancelled)
        << name << ": " << cut.status().ToString();
  }
}

}  // namespace
}  // namespace deltavol::io
