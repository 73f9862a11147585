// deltavold end to end, in process over loopback TCP, JSON on stdout:
//  - upload throughput of a 256 MiB blob (client Write stream -> verified blob on disk) against
//    the floor of the same work without gRPC (SHA-256 + write + fsync of the same bytes);
//  - latency of a small job (Submit -> Watch -> SUCCEEDED, blobs already uploaded) against the
//    same job run locally (pipeline::RunRepair);
//  - jobs/s for a queue of N scans of one part with the BVH cache and without it (same scans);
//  - 100 concurrent clients each submitting 3 small jobs (uploads deduplicated, each job
//    waited): p50/p99 submit latency and jobs/s, against one client submitting the same 300
//    jobs one after another in the same run.
// Upload numbers are medians of 3 runs. Usage: daemon_bench [--jobs N] (default 100)
// [--upload-only] [--clients-only].
#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <random>
#include <thread>
#include <vector>

#include "bench_support.h"
#include "common/json_writer.h"
#include "common/log.h"
#include "daemon.h"
#include "digest/digest.h"
#include "io/writers.h"
#include "pipeline/repair.h"
#include "rpc/client.h"
#include "synth/synth.h"

using namespace deltavol;
using Clock = std::chrono::steady_clock;

namespace {

double Since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

struct Case {
  std::string ref, scan;
};

// A dented cylinder of `size` mm with edges of at most `edge` mm, scanned at `spacing` mm.
Case MakeCase(uint32_t seed, double size, double edge, double spacing) {
  synth::SynthSettings s;
  s.part = synth::Part::kCylinder;
  s.size_mm = size;
  s.max_edge_mm = edge;
  s.spacing_mm = spacing;
  s.dent_radius_mm = size / 8;
  s.dent_depth_mm = size / 30;
  s.seed = seed;
  auto c = synth::Generate(s);
  if (!c.ok()) std::abort();
  return {io::EncodeStlBinary(c->ref), *io::EncodePlyPoints(c->scan)};
}

std::unique_ptr<server::Daemon> StartDaemon(const std::string& dir, uint64_t cache_bytes,
                                            int workers = 1) {
  std::filesystem::remove_all(dir);
  server::DaemonOptions o;
  o.workers = workers;
  o.job_threads = workers > 1 ? 1 : 0;
  o.listen = "127.0.0.1:0";
  o.data_dir = dir;
  o.mesh_cache_bytes = cache_bytes;
  auto d = server::Daemon::Start(o);
  if (!d.ok()) {
    std::fprintf(stderr, "%s\n", d.status().ToString().c_str());
    std::abort();
  }
  return std::move(*d);
}

// `digest_last_bytes`: ClientOptions' (-1: the default).
std::unique_ptr<client::Client> ConnectTo(const server::Daemon& d, int64_t digest_last_bytes = -1) {
  client::ClientOptions o;
  o.server = "127.0.0.1:" + std::to_string(d.port());
  if (digest_last_bytes >= 0) o.digest_last_bytes = digest_last_bytes;
  auto c = client::Client::Connect(o);
  if (!c.ok()) std::abort();
  return std::move(*c);
}

// Upload of `data` (MB/s) by the default client (digest last: hashing while streaming) and by
// one that hashes first (digest_last_bytes 0), each to a fresh daemon, and the local floor:
// hash, write, fsync. *stream_mbs: the digest-first upload from its first chunk sent to the blob
// stored (the stream without the client's own SHA-256).
struct UploadRun {
  double digest_last_mbs = 0, digest_first_mbs = 0, stream_mbs = 0, floor_mbs = 0;
};

double UploadOnce(const std::string& dir, const std::string& data, int64_t digest_last_bytes,
                  double* stream_mbs) {
  std::filesystem::create_directories(dir);
  auto d = StartDaemon(dir, 0);
  auto c = ConnectTo(*d, digest_last_bytes);
  const auto t0 = Clock::now();
  Clock::time_point first_chunk;
  bool started = false;
  auto up = c->Upload(data, [&](int64_t, int64_t) {
    if (!started) first_chunk = Clock::now();
    started = true;
  });
  const double upload_s = Since(t0);
  if (!up.ok()) std::abort();
  *stream_mbs =
      data.size() / 1e6 / std::chrono::duration<double>(Clock::now() - first_chunk).count();
  d.reset();
  std::filesystem::remove_all(dir);
  return data.size() / 1e6 / upload_s;
}

UploadRun UploadThroughput(const std::string& dir, const std::string& data) {
  UploadRun r;
  double ignored = 0;
  r.digest_last_mbs = UploadOnce(dir + "/last", data, -1, &ignored);
  r.digest_first_mbs = UploadOnce(dir + "/first", data, 0, &r.stream_mbs);
  const std::string path = dir + "/floor.bin";
  const auto t1 = Clock::now();
  digest::Sha256 h;
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  for (size_t off = 0; off < data.size(); off += 1 << 20) {
    const std::string_view chunk(data.data() + off, std::min<size_t>(1 << 20, data.size() - off));
    h.Update(chunk);
    if (::write(fd, chunk.data(), chunk.size()) != static_cast<ssize_t>(chunk.size())) std::abort();
  }
  ::fsync(fd);
  ::close(fd);
  (void)h.FinalHex();
  r.floor_mbs = data.size() / 1e6 / Since(t1);
  return r;
}

// The disk's durable write speed for the same bytes: 4 MiB O_DIRECT writes, then fsync (what the
// CAS does; no client can upload faster). 0 where O_DIRECT is refused (e.g. tmpfs).
double DirectWriteFsync(const std::string& dir, const std::string& data) {
  const std::string path = dir + "/direct.bin";
  constexpr size_t kStage = 4 << 20;
  void* buf = nullptr;
  if (::posix_memalign(&buf, 4096, kStage) != 0) std::abort();
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_DIRECT, 0644);
  double mbs = 0;
  if (fd >= 0) {
    const auto t0 = Clock::now();
    bool ok = true;
    for (size_t off = 0; ok && off + kStage <= data.size(); off += kStage) {
      std::memcpy(buf, data.data() + off, kStage);
      ok = ::pwrite(fd, buf, kStage, static_cast<off_t>(off)) == static_cast<ssize_t>(kStage);
    }
    ok = ok && ::fsync(fd) == 0;
    if (ok) mbs = data.size() / kStage * kStage / 1e6 / Since(t0);
    ::close(fd);
  }
  std::free(buf);
  std::filesystem::remove(path);
  return mbs;
}

double RunQueue(const std::string& dir, uint64_t cache_bytes, const std::vector<Case>& cases,
                int* cache_hits) {
  auto d = StartDaemon(dir, cache_bytes);
  auto c = ConnectTo(*d);
  std::vector<v1::SubmitRequest> reqs;
  for (const Case& k : cases) {
    v1::SubmitRequest r;
    *r.mutable_mesh() = *c->Upload(k.ref);
    *r.mutable_scan() = *c->Upload(k.scan);
    r.set_mesh_name("ref.stl");
    r.set_scan_name("scan.ply");
    reqs.push_back(r);
  }
  const auto t0 = Clock::now();
  std::vector<std::string> ids;
  for (const auto& r : reqs) ids.push_back(c->Submit(r)->id());
  *cache_hits = 0;
  for (const auto& id : ids) {
    auto job = c->Watch(id, nullptr);
    if (!job.ok() || job->state() != v1::SUCCEEDED) std::abort();
    *cache_hits += job->mesh_cache_hit();
  }
  return ids.size() / Since(t0);
}

struct ClientsRun {
  std::vector<double> submit_s;  // per job: its uploads (mostly found on the server) + Submit
  double wall_s = 0;
  int failed = 0;
};

// `clients` threads, each with its own channel, submitting `each` jobs of cases[k % size] in a
// row (every job waited before the next), every one computed (no result cache); 2 workers of
// one thread each.
ClientsRun RunClients(const std::string& dir, const std::vector<Case>& cases, int clients,
                      int each) {
  auto d = StartDaemon(dir, 2ULL << 30, 2);
  ClientsRun run;
  std::mutex mu;
  const auto t0 = Clock::now();
  std::vector<std::thread> threads;
  for (int k = 0; k < clients; ++k) {
    threads.emplace_back([&, k] {
      auto c = ConnectTo(*d);
      const Case& cs = cases[static_cast<size_t>(k) % cases.size()];
      for (int j = 0; j < each; ++j) {
        const auto t = Clock::now();
        v1::SubmitRequest r;
        auto mesh = c->Upload(cs.ref);
        auto scan = c->Upload(cs.scan);
        StatusOr<v1::Job> job = mesh.ok() ? scan.status() : mesh.status();
        if (mesh.ok() && scan.ok()) {
          *r.mutable_mesh() = *mesh;
          *r.mutable_scan() = *scan;
          r.set_skip_cache_lookup(true);
          job = c->Submit(r);
        }
        const double took = Since(t);
        if (job.ok()) job = c->Watch(job->id(), nullptr);
        std::lock_guard<std::mutex> lock(mu);
        run.submit_s.push_back(took);
        if (!job.ok() || job->state() != v1::SUCCEEDED) ++run.failed;
      }
    });
  }
  for (auto& t : threads) t.join();
  run.wall_s = Since(t0);
  return run;
}

double Quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0 : v[std::min(v.size() - 1, static_cast<size_t>(q * v.size()))];
}

void ConcurrentClients(const std::string& dir, JsonWriter* w) {
  std::vector<Case> parts;
  for (uint32_t seed : {201, 202, 203}) parts.push_back(MakeCase(seed, 20, 1.0, 0.5));
  const ClientsRun many = RunClients(dir + "/clients-100", parts, 100, 3);
  const ClientsRun one = RunClients(dir + "/clients-1", parts, 1, 300);  // baseline
  w->Key("concurrent_clients");
  w->BeginObject();
  w->Field("clients", int64_t{100});
  w->Field("jobs", static_cast<int64_t>(many.submit_s.size()));
  w->Field("failed", static_cast<int64_t>(many.failed));
  w->Field("submit_p50_s", Quantile(many.submit_s, 0.5));
  w->Field("submit_p99_s", Quantile(many.submit_s, 0.99));
  w->Field("jobs_per_s", many.submit_s.size() / many.wall_s);
  w->Field("one_client_submit_p50_s", Quantile(one.submit_s, 0.5));
  w->Field("one_client_jobs_per_s", one.submit_s.size() / one.wall_s);
  w->Field("one_client_failed", static_cast<int64_t>(one.failed));
  w->Field("p99_vs_one_client_p50", Quantile(many.submit_s, 0.99) / Quantile(one.submit_s, 0.5));
  w->Field("jobs_per_s_vs_one_client",
           (many.submit_s.size() / many.wall_s) / (one.submit_s.size() / one.wall_s));
  w->EndObject();
}

}  // namespace

int main(int argc, char** argv) {
  int jobs = 100;
  bool upload_only = false, clients_only = false;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--jobs") == 0 && i + 1 < argc) {
      jobs = std::max(1, std::atoi(argv[++i]));
    } else if (std::strcmp(argv[i], "--upload-only") == 0) {
      upload_only = true;
    } else if (std::strcmp(argv[i], "--clients-only") == 0) {
      clients_only = true;
    } else {
      std::fprintf(stderr, "usage: %s [--jobs N] [--upload-only] [--clients-only]\n", argv[0]);
      return 2;
    }
  }
  server::TuneAllocator();  // as deltavold's main does
  server::SetLogLevel("warn");
  const std::string dir = bench::ScratchDir() + "/daemon_bench";
  std::filesystem::create_directories(dir);
  if (clients_only) {
    JsonWriter w;
    w.BeginObject();
    ConcurrentClients(dir, &w);
    w.EndObject();
    std::printf("%s\n", w.str().c_str());
    std::filesystem::remove_all(dir);
    return 0;
  }

  // Upload: median of 3 runs, each a fresh 256 MiB blob against the local floor of the same bytes.
  std::vector<double> up_runs, first_runs, stream_runs, floor_runs, hash_runs, direct_runs;
  for (int rep = 0; rep < 3; ++rep) {
    std::string blob(256u << 20, '\0');
    std::mt19937_64 rng(1 + rep);
    for (size_t i = 0; i + 8 <= blob.size(); i += 8) {
      const uint64_t v = rng();
      std::memcpy(&blob[i], &v, 8);
    }
    const UploadRun run = UploadThroughput(dir + "/u" + std::to_string(rep), blob);
    up_runs.push_back(run.digest_last_mbs);
    first_runs.push_back(run.digest_first_mbs);
    stream_runs.push_back(run.stream_mbs);
    floor_runs.push_back(run.floor_mbs);
    const auto th = Clock::now();
    (void)digest::Sha256Hex(blob);
    hash_runs.push_back(blob.size() / 1e6 / Since(th));
    direct_runs.push_back(DirectWriteFsync(dir, blob));
  }
  const double upload_mbs = bench::Median(up_runs), stream_mbs = bench::Median(stream_runs),
               floor_mbs = bench::Median(floor_runs);

  JsonWriter w;
  w.BeginObject();
  w.Key("upload");
  w.BeginObject();
  w.Field("bytes", static_cast<uint64_t>(256u << 20));
  // The default client: digest last (streams while it hashes), the whole upload timed.
  w.Field("mb_per_s", upload_mbs);
  // Baseline in the same run: digest first (the client hashes, then streams).
  w.Field("digest_first_mb_per_s", bench::Median(first_runs));
  w.Field("digest_last_vs_first", upload_mbs / bench::Median(first_runs));
  w.Field("stream_mb_per_s", stream_mbs);
  w.Field("local_hash_write_fsync_mb_per_s", floor_mbs);
  // The disk's durable speed (O_DIRECT + fsync, no hashing): the ceiling of the stream.
  w.Field("local_direct_write_fsync_mb_per_s", bench::Median(direct_runs));
  // Digest first, the client hashes the blob before the stream starts: with the stream at S and
  // hashing at H, that upload cannot beat 1 / (1/H + 1/S); digest last overlaps the two.
  w.Field("client_sha256_mb_per_s", bench::Median(hash_runs));
  w.Field("ratio_to_local_floor", upload_mbs / floor_mbs);
  w.Field("goal_mb_per_s", 500.0);
  w.EndObject();
  if (upload_only) {
    w.EndObject();
    std::printf("%s\n", w.str().c_str());
    std::filesystem::remove_all(dir);
    return 0;
  }

  // Small job latency: daemon vs local, same inputs.
  const Case small = MakeCase(5, 20, 1.0, 0.3);  // 6k triangles, ~20k points
  double daemon_s = 0, local_s = 0;
  {
    auto d = StartDaemon(dir + "/latency", 0);
    auto c = ConnectTo(*d);
    v1::SubmitRequest r;
    *r.mutable_mesh() = *c->Upload(small.ref);
    *r.mutable_scan() = *c->Upload(small.scan);
    r.set_skip_cache_lookup(true);
    daemon_s = bench::MedianSeconds(5, [&] {
      auto job = c->Watch(c->Submit(r)->id(), nullptr);
      if (!job.ok() || job->state() != v1::SUCCEEDED) std::abort();
    });
    local_s = bench::MedianSeconds(5, [&] {
      pipeline::PipelineSettings s;
      auto mesh = pipeline::PrepareMesh(small.ref, "ref.stl", io::MeshFormat::kAuto, {}, s.weld);
      auto scan = pipeline::PrepareScan(small.scan, "scan.ply", io::CloudFormat::kAuto, {});
      if (!pipeline::RunRepair(**mesh, *scan, s, std::nullopt, nullptr, nullptr).ok()) std::abort();
    });
  }

  // A queue of scans of one part (same reference mesh bytes, different damage and poses).
  std::vector<Case> cases;
  // 40 mm, 0.25 mm edges: ~360k triangles; scans at 1 mm spacing.
  for (int i = 0; i < jobs; ++i) cases.push_back(MakeCase(100 + i, 40, 0.25, 1.0));
  int hits_on = 0, hits_off = 0;
  const double with_cache = RunQueue(dir + "/queue-cache", 2ULL << 30, cases, &hits_on);
  const double without = RunQueue(dir + "/queue-nocache", 0, cases, &hits_off);

  w.Key("small_job_latency");
  w.BeginObject();
  w.Field("daemon_s", daemon_s);
  w.Field("local_run_s", local_s);
  w.Field("overhead_ratio", daemon_s / local_s);
  w.EndObject();
  w.Key("queue_one_part");
  w.BeginObject();
  w.Field("jobs", static_cast<int64_t>(jobs));
  w.Field("part", "cylinder 40 mm, edges <= 0.25 mm, scans at 1 mm spacing");
  w.Field("jobs_per_s_bvh_cache", with_cache);
  w.Field("jobs_per_s_no_cache", without);
  w.Field("speedup", with_cache / without);
  w.Field("bvh_cache_hits", static_cast<int64_t>(hits_on));
  w.Field("bvh_cache_hits_without_cache", static_cast<int64_t>(hits_off));
  w.EndObject();
  ConcurrentClients(dir, &w);
  w.EndObject();
  std::printf("%s\n", w.str().c_str());
  std::filesystem::remove_all(dir);
  return 0;
}
