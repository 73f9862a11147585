// Test support for the daemon: small generated cases as file bytes, and a deltavold started in
// process on port 0 with its own data directory.
#pragma once

#include <array>
#include <memory>
#include <string>
#include <vector>

#include "daemon.h"
#include "rpc/client.h"

namespace deltavol::testing {

struct SampleFiles {
  std::string ref_stl;   // binary STL bytes
  std::string scan_ply;  // binary PLY bytes
};

// A dented cylinder (20 mm, 1 mm edges, 0.3 mm ray spacing): a job of well under a second.
// Different seeds give different scans (and poses) of different parts.
// part: "cylinder" or "box" (a different part, for the wrong-scan case).
// spacing_mm: finer for a longer job (0.1: a few seconds on one thread).
SampleFiles MakeSample(uint32_t seed, const std::string& part = "cylinder",
                       double spacing_mm = 0.3);

class TestDaemon {
 public:
  // Starts a daemon on 127.0.0.1:0 in a fresh data dir (or `data_dir` when given: restarts).
  explicit TestDaemon(server::DaemonOptions options = {}, const std::string& data_dir = "");
  ~TestDaemon();
  server::Daemon& daemon() { return *daemon_; }
  const std::string& data_dir() const { return data_dir_; }
  std::string address() const;
  // `digest_last_bytes`: ClientOptions' (-1: the default).
  std::unique_ptr<client::Client> Connect(int retries = 2, int64_t digest_last_bytes = -1) const;
  void Stop();

 private:
  std::string data_dir_;
  std::unique_ptr<server::Daemon> daemon_;
};

// Uploads the sample's files and returns a request for them.
v1::SubmitRequest UploadSample(client::Client& c, const SampleFiles& sample);

// A client of a daemon on 127.0.0.1:port, with short retry backoffs.
std::unique_ptr<client::Client> ConnectTo(int port);

// delta.stl of the local pipeline on the sample (default settings): what a job must return.
std::string LocalDelta(const SampleFiles& f);

// A fresh directory with a private CA and certificates (scripts/make-dev-certs.sh: ca.crt,
// server.crt/.key for localhost and 127.0.0.1, client.crt/.key with the CN "station-1").
std::string MakeTestCerts(const std::string& name);

// A token file under `dir` holding the given (name, role, token) lines; returns its path.
std::string WriteTokenFile(const std::string& dir,
                           const std::vector<std::array<std::string, 3>>& tokens);

// A tmpfs of `mib` MiB mounted on a fresh directory for a full-disk test, unmounted and removed
// at the end of the scope. Mounting needs root: check mounted() and skip without it.
class TinyDisk {
 public:
  TinyDisk(const std::string& name, int mib);
  ~TinyDisk();
  TinyDisk(const TinyDisk&) = delete;
  TinyDisk& operator=(const TinyDisk&) = delete;
  bool mounted() const { return mounted_; }
  const std::string& dir() const { return dir_; }

 private:
  std::string dir_;
  bool mounted_ = false;
};

// n pseudo-random bytes (deterministic per seed), for blobs.
std::string RandomBytes(size_t n, uint32_t seed);

}  // namespace deltavol::testing
