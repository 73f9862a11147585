// Queue throughput of the job stores (issue 18): empty jobs claimed and committed by 1, 2 and 3
// replicas on one PostgreSQL, and by the SQLite store as the single-process baseline in the same
// run. A replica here is a thread with its own store (its own connection), doing what a
// deltavold worker does per job: ClaimNext (SKIP LOCKED, a lease, a fencing token), then the
// fenced Update to SUCCEEDED; the job's work is empty. JSON on stdout: per store and replica
// count, claims+commits per second and the claim latency's p50 / p99.
//
// usage: queue_bench [--store postgresql://...] [--jobs 3000] [--replicas 1,2,3]
//   without --store: DELTAVOL_TEST_POSTGRES, else a throwaway server (scripts/pg-throwaway.sh,
//   with fsync on as in production; the JSON says the server's fsync setting)
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "bench_support.h"
#include "common/json_writer.h"
#include "storage/open_job_store.h"

using namespace deltavol;
using namespace deltavol::server;
using Clock = std::chrono::steady_clock;

namespace {

struct Run {
  double seconds = 0;
  std::vector<double> claim_ms;
  int64_t jobs = 0;
  std::string error;
};

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(q * static_cast<double>(v.size())))];
}

// `open` gives each replica its own store on the same database.
Run Measure(const std::function<StatusOr<std::unique_ptr<JobStore>>()>& open, int jobs,
            int replicas) {
  Run run;
  auto seed = open();
  if (!seed.ok()) {
    run.error = seed.status().ToString();
    return run;
  }
  for (int i = 0; i < jobs; ++i) {
    v1::Job job;
    job.set_id("q" + std::to_string(i));
    job.set_state(v1::QUEUED);
    job.set_cache_key("k" + std::to_string(i));
    bool full = false;
    if (auto st = (*seed)->Insert(job, jobs + 1, &full); !st.ok()) {
      run.error = st.status().ToString();
      return run;
    }
  }
  std::vector<std::unique_ptr<JobStore>> stores;
  for (int r = 0; r < replicas; ++r) {
    auto s = open();
    if (!s.ok()) {
      run.error = s.status().ToString();
      return run;
    }
    stores.push_back(std::move(*s));
  }
  std::vector<std::vector<double>> lat(replicas);
  std::vector<int64_t> done(replicas, 0);
  std::vector<std::string> errors(replicas);
  const auto t0 = Clock::now();
  std::vector<std::thread> threads;
  for (int r = 0; r < replicas; ++r) {
    threads.emplace_back([&, r] {
      const Lease lease{"bench-" + std::to_string(r), std::chrono::seconds(30)};
      for (;;) {
        const auto c0 = Clock::now();
        auto claim = stores[r]->ClaimNext(lease);
        lat[r].push_back(std::chrono::duration<double, std::milli>(Clock::now() - c0).count());
        if (!claim.ok()) {
          errors[r] = claim.status().ToString();
          return;
        }
        if (!claim->has_value()) return;
        v1::Job out = (*claim)->job;
        out.set_state(v1::SUCCEEDED);
        if (auto st = stores[r]->Update(out, v1::RUNNING, out.attempt(), (*claim)->fence);
            !st.ok()) {
          errors[r] = st.ToString();
          return;
        }
        ++done[r];
      }
    });
  }
  for (auto& t : threads) t.join();
  run.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  for (int r = 0; r < replicas; ++r) {
    run.jobs += done[r];
    run.claim_ms.insert(run.claim_ms.end(), lat[r].begin(), lat[r].end());
    if (!errors[r].empty()) run.error = errors[r];
  }
  return run;
}

std::vector<int> ParseInts(const char* s) {
  std::vector<int> v;
  for (const char* p = s; *p;) {
    v.push_back(std::atoi(p));
    p = std::strchr(p, ',');
    if (!p) break;
    ++p;
  }
  return v;
}

}  // namespace

int main(int argc, char** argv) {
  std::string url;
  int jobs = 3000;
  std::vector<int> replicas = {1, 2, 3};
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--store") && i + 1 < argc)
      url = argv[++i];
    else if (!std::strcmp(argv[i], "--jobs") && i + 1 < argc)
      jobs = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--replicas") && i + 1 < argc)
      replicas = ParseInts(argv[++i]);
    else {
      std::fprintf(stderr,
                   "usage: queue_bench [--store postgresql://...] [--jobs N] "
                   "[--replicas 1,2,3]\n");
      return 2;
    }
  }
  const std::string scratch = bench::ScratchDir() + "/queue_bench";
  std::string throwaway;
  if (url.empty() && std::getenv("DELTAVOL_TEST_POSTGRES"))
    url = std::getenv("DELTAVOL_TEST_POSTGRES");
  if (url.empty()) {
    throwaway = scratch + "/pg";
    std::system(("rm -rf '" + scratch + "' && mkdir -p '" + scratch + "'").c_str());
    FILE* p = ::popen(
        ("PG_FSYNC=on " + std::string(DELTAVOL_PG_SCRIPT) + " start '" + throwaway + "'").c_str(),
        "r");
    char line[512] = {};
    if (p && std::fgets(line, sizeof line, p)) url = line;
    if (p) ::pclose(p);
    while (!url.empty() && (url.back() == '\n')) url.pop_back();
    if (url.empty()) {
      std::fprintf(stderr, "queue_bench: no PostgreSQL (pass --store or install postgresql)\n");
      return 1;
    }
  } else {
    std::system(("mkdir -p '" + scratch + "'").c_str());
  }
  JsonWriter w;
  w.BeginObject();
  w.Field("benchmark", "queue");
  w.Field("jobs", static_cast<int64_t>(jobs));
  w.Field("cores", static_cast<int64_t>(std::thread::hardware_concurrency()));
  {
    std::string fsync;
    FILE* p = ::popen(("psql -At '" + url + "' -c 'SHOW fsync' 2>/dev/null").c_str(), "r");
    char line[64] = {};
    if (p && std::fgets(line, sizeof line, p)) fsync = line;
    if (p) ::pclose(p);
    while (!fsync.empty() && fsync.back() == '\n') fsync.pop_back();
    w.Field("postgres_fsync", fsync);
  }
  w.Key("runs");
  w.BeginArray();
  auto emit = [&](const std::string& store, int r, const Run& run) {
    w.BeginObject();
    w.Field("store", store);
    w.Field("replicas", static_cast<int64_t>(r));
    if (!run.error.empty()) w.Field("error", run.error);
    w.Field("jobs_done", run.jobs);
    w.Field("seconds", run.seconds);
    w.Field("claims_and_commits_per_s", run.seconds > 0 ? run.jobs / run.seconds : 0.0);
    w.Field("claim_p50_ms", Quantile(run.claim_ms, 0.50));
    w.Field("claim_p99_ms", Quantile(run.claim_ms, 0.99));
    w.EndObject();
  };
  // The baseline in the same run: SQLite, one process (synchronous=FULL: an fsync per commit).
  {
    const std::string path = scratch + "/queue.sqlite";
    std::remove(path.c_str());
    std::remove((path + "-wal").c_str());
    emit("sqlite", 1, Measure([&] { return OpenJobStore("sqlite:" + path, scratch); }, jobs, 1));
  }
  for (int r : replicas) {
    // A fresh database per run, so every run starts from the same empty queue.
    const std::string db = "deltavol_queue_bench_" + std::to_string(r);
    const std::string admin = url;
    const std::string base = url.substr(0, url.rfind('/') + 1);
    auto adminStore = [&](const std::string& sql) {
      std::system(("psql -q '" + admin + "' -c '" + sql + "' >/dev/null 2>&1").c_str());
    };
    adminStore("DROP DATABASE IF EXISTS " + db + " WITH (FORCE)");
    adminStore("CREATE DATABASE " + db);
    emit("postgres", r, Measure([&] { return OpenJobStore(base + db, scratch); }, jobs, r));
    adminStore("DROP DATABASE IF EXISTS " + db + " WITH (FORCE)");
  }
  w.EndArray();
  w.EndObject();
  std::printf("%s\n", w.str().c_str());
  if (!throwaway.empty()) {
    std::system((std::string(DELTAVOL_PG_SCRIPT) + " stop '" + throwaway + "'").c_str());
  }
  return 0;
}
