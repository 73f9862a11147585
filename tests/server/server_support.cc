#include "server/server_support.h"

#include <gtest/gtest.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <random>

#include "digest/digest.h"
#include "io/writers.h"
#include "pipeline/repair.h"
#include "support/shapes.h"
#include "synth/synth.h"

namespace deltavol::testing {

SampleFiles MakeSample(uint32_t seed, const std::string& part, double spacing_mm) {
  synth::SynthSettings s;
  s.part = part == "box" ? synth::Part::kBox : synth::Part::kCylinder;
  s.size_mm = 20;
  s.max_edge_mm = 1;
  s.spacing_mm = spacing_mm;
  s.dent_radius_mm = 4;
  s.dent_depth_mm = 1;
  s.seed = seed;
  auto c = synth::Generate(s);
  EXPECT_TRUE(c.ok()) << c.status().ToString();
  SampleFiles f;
  f.ref_stl = io::EncodeStlBinary(c->ref);
  auto ply = io::EncodePlyPoints(c->scan);
  EXPECT_TRUE(ply.ok());
  f.scan_ply = *ply;
  return f;
}

std::unique_ptr<client::Client> ConnectTo(int port) {
  client::ClientOptions o;
  o.server = "127.0.0.1:" + std::to_string(port);
  o.backoff_s = 0.05;
  auto c = client::Client::Connect(o);
  EXPECT_TRUE(c.ok());
  return c.ok() ? std::move(*c) : nullptr;
}

std::string LocalDelta(const SampleFiles& f) {
  pipeline::PipelineSettings s;
  auto mesh = pipeline::PrepareMesh(f.ref_stl, "ref.stl", io::MeshFormat::kAuto, {}, s.weld);
  auto scan = pipeline::PrepareScan(f.scan_ply, "scan.ply", io::CloudFormat::kAuto, {});
  auto out = pipeline::RunRepair(**mesh, *scan, s, std::nullopt, nullptr, nullptr);
  EXPECT_TRUE(out.ok()) << out.status().ToString();
  return out.ok() ? out->files.at(0).bytes : "";  // delta.stl
}

TestDaemon::TestDaemon(server::DaemonOptions options, const std::string& data_dir) {
  static std::atomic<int> counter{0};
  data_dir_ = data_dir.empty() ? TempPath("deltavold-" + std::to_string(counter++)) : data_dir;
  if (data_dir.empty()) std::filesystem::remove_all(data_dir_);
  options.listen = "127.0.0.1:0";
  options.data_dir = data_dir_;
  auto d = server::Daemon::Start(options);
  EXPECT_TRUE(d.ok()) << d.status().ToString();
  if (d.ok()) daemon_ = std::move(*d);
}

TestDaemon::~TestDaemon() { Stop(); }

void TestDaemon::Stop() {
  if (daemon_) daemon_->Shutdown();
  daemon_.reset();
}

std::string TestDaemon::address() const {
  return "127.0.0.1:" + std::to_string(daemon_ ? daemon_->port() : 0);
}

std::unique_ptr<client::Client> TestDaemon::Connect(int retries, int64_t digest_last_bytes) const {
  client::ClientOptions o;
  o.server = address();
  o.max_retries = retries;
  o.backoff_s = 0.05;
  if (digest_last_bytes >= 0) o.digest_last_bytes = digest_last_bytes;
  auto c = client::Client::Connect(o);
  EXPECT_TRUE(c.ok());
  return std::move(*c);
}

v1::SubmitRequest UploadSample(client::Client& c, const SampleFiles& sample) {
  v1::SubmitRequest req;
  auto mesh = c.Upload(sample.ref_stl);
  auto scan = c.Upload(sample.scan_ply);
  EXPECT_TRUE(mesh.ok()) << mesh.status().ToString();
  EXPECT_TRUE(scan.ok()) << scan.status().ToString();
  *req.mutable_mesh() = *mesh;
  *req.mutable_scan() = *scan;
  req.set_mesh_name("ref.stl");
  req.set_scan_name("scan.ply");
  return req;
}

std::string MakeTestCerts(const std::string& name) {
  const std::string dir = TempPath(name);
  std::filesystem::remove_all(dir);
  const std::string cmd =
      std::string(DELTAVOL_SOURCE_DIR) + "/scripts/make-dev-certs.sh '" + dir + "' > /dev/null";
  EXPECT_EQ(std::system(cmd.c_str()), 0) << cmd;
  return dir;
}

std::string WriteTokenFile(const std::string& dir,
                           const std::vector<std::array<std::string, 3>>& tokens) {
  std::filesystem::create_directories(dir);
  const std::string path = dir + "/tokens";
  std::ofstream out(path, std::ios::trunc);
  out << "# name role sha256:hex\n";
  for (const auto& [name, role, token] : tokens) {
    out << name << " " << role << " sha256:" << digest::Sha256Hex(token) << "\n";
  }
  return path;
}

TinyDisk::TinyDisk(const std::string& name, int mib) : dir_(TempPath(name)) {
  std::filesystem::remove_all(dir_);
  std::filesystem::create_directories(dir_);
  const std::string cmd =
      "mount -t tmpfs -o size=" + std::to_string(mib) + "m tmpfs '" + dir_ + "' 2>/dev/null";
  mounted_ = std::system(cmd.c_str()) == 0;
}

TinyDisk::~TinyDisk() {
  if (mounted_) (void)std::system(("umount '" + dir_ + "'").c_str());
  std::filesystem::remove_all(dir_);
}

std::string RandomBytes(size_t n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::string s(n, '\0');
  for (char& c : s) c = static_cast<char>(rng());
  return s;
}

}  // namespace deltavol::testing
