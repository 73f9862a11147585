// The real deltavold binary: SIGKILL mid-job and restart (no accepted job lost, results equal to
// the local run), SIGTERM drains and exits 0, and the systemd unit's command line starts it.
#include "server/daemon_process.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <thread>

#include "common/json_value.h"
#include "pipeline/repair.h"
#include "server/server_support.h"
#include "support/shapes.h"

namespace deltavol::testing {
namespace {

// GET http://127.0.0.1:port/path, the body ("" on failure).
std::string HttpGet(int port, const std::string& path) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (fd < 0 || ::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    if (fd >= 0) ::close(fd);
    return "";
  }
  const std::string req = "GET " + path + " HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n";
  if (::write(fd, req.data(), req.size()) != static_cast<ssize_t>(req.size())) {
    ::close(fd);
    return "";
  }
  std::string resp;
  char buf[65536];
  for (ssize_t n; (n = ::read(fd, buf, sizeof buf)) > 0;) resp.append(buf, static_cast<size_t>(n));
  ::close(fd);
  const size_t body = resp.find("\r\n\r\n");
  return body == std::string::npos ? "" : resp.substr(body + 4);
}

// The value of the sample `name{labels}` exactly as Prometheus' text format writes it, or -1.
double Sample(const std::string& text, const std::string& series) {
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) {
    if (line.rfind(series + " ", 0) == 0) return std::stod(line.substr(series.size() + 1));
  }
  return -1;
}

TEST(DaemonProcessTest, SigkillMidJobLosesNothingAndResultsMatchTheLocalRun) {
  const std::string dir = TempPath("deltavold-kill");
  std::filesystem::remove_all(dir);
  std::vector<SampleFiles> samples;
  for (uint32_t seed : {21u, 22u, 23u}) samples.push_back(MakeSample(seed));

  std::vector<std::string> ids;
  {
    DaemonProcess d(
        {DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir", dir, "--workers", "1"});
    auto c = ConnectTo(d.Port());
    for (const auto& s : samples) {
      auto job = c->Submit(UploadSample(*c, s));
      ASSERT_TRUE(job.ok()) << job.status().ToString();
      ids.push_back(job->id());
    }
    // Kill -9 while the first job runs.
    bool running = false;
    for (int i = 0; i < 4000 && !running; ++i) {
      running = c->Get(ids[0])->state() == v1::RUNNING;
      if (!running) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    ASSERT_TRUE(running);
    d.Kill(SIGKILL);
    EXPECT_EQ(d.Wait(), 128 + SIGKILL);
  }
  DaemonProcess d({DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir", dir, "--workers", "1"});
  auto c = ConnectTo(d.Port());
  for (size_t i = 0; i < ids.size(); ++i) {
    auto job = c->Watch(ids[i], nullptr);
    ASSERT_TRUE(job.ok()) << job.status().ToString();
    ASSERT_EQ(job->state(), v1::SUCCEEDED) << job->error().message();
    if (i == 0) {
      EXPECT_EQ(job->attempt(), 2);  // the killed attempt counts
    }
    ASSERT_GE(job->result().outputs_size(), 1);
    EXPECT_EQ(job->result().outputs(0).name(), "delta.stl");
    auto bytes = c->Read(job->result().outputs(0).digest());
    ASSERT_TRUE(bytes.ok());
    EXPECT_EQ(*bytes, LocalDelta(samples[i])) << "job " << ids[i];
  }
  d.Kill(SIGTERM);
  EXPECT_EQ(d.Wait(), 0) << d.Log();
}

// Prometheus metrics, scraped from the real binary while a job runs and after all are done:
// their counts match the jobs (docs/observability.md).
TEST(DaemonProcessTest, MetricsCountTheJobsRpcsUploadsAndCache) {
  const std::string dir = TempPath("deltavold-metrics");
  std::filesystem::remove_all(dir);
  const SampleFiles slow = MakeSample(41, "cylinder", 0.1), fast = MakeSample(42),
                    box = MakeSample(43, "box");
  DaemonProcess d({DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir", dir, "--metrics-listen",
                   "127.0.0.1:0", "--workers", "1", "--job-threads", "1"});
  const int port = d.Port();
  std::smatch m;
  const std::string log = d.Log();
  ASSERT_TRUE(std::regex_search(log, m, std::regex("\\(metrics port ([0-9]+)\\)"))) << log;
  const int metrics = std::stoi(m[1]);
  auto c = ConnectTo(port);
  std::vector<std::string> ids;
  auto submit = [&](v1::SubmitRequest req) {
    req.set_skip_cache_lookup(true);
    auto job = c->Submit(req);
    ASSERT_TRUE(job.ok()) << job.status().ToString();
    ids.push_back(job->id());
  };
  submit(UploadSample(*c, slow));
  // While the slow job runs: one busy worker of one.
  bool running = false;
  for (int i = 0; i < 4000 && !running; ++i) {
    running = c->Get(ids[0])->state() == v1::RUNNING;
    if (!running) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  ASSERT_TRUE(running);
  const std::string during = HttpGet(metrics, "/metrics");
  EXPECT_EQ(Sample(during, "deltavol_workers{state=\"busy\"}"), 1) << during;
  EXPECT_EQ(Sample(during, "deltavol_workers{state=\"total\"}"), 1);
  EXPECT_EQ(Sample(during, "deltavol_queue_jobs{state=\"RUNNING\",priority=\"0\"}"), 1);
  const v1::SubmitRequest fast_req = UploadSample(*c, fast);
  submit(fast_req);
  submit(fast_req);
  v1::SubmitRequest wrong = fast_req;  // a scan of another part: FAILED
  *wrong.mutable_mesh() = *c->Upload(box.ref_stl);
  submit(wrong);
  for (const std::string& id : ids) ASSERT_TRUE(c->Watch(id, nullptr).ok());
  const std::string after = HttpGet(metrics, "/metrics");
  EXPECT_EQ(Sample(after, "deltavol_jobs_finished_total{state=\"SUCCEEDED\"}"), 3) << after;
  EXPECT_EQ(Sample(after, "deltavol_jobs_finished_total{state=\"FAILED\"}"), 1);
  EXPECT_EQ(Sample(after, "deltavol_job_duration_seconds_count{state=\"SUCCEEDED\"}"), 3);
  EXPECT_EQ(Sample(after,
                   "deltavol_rpc_requests_total{code=\"OK\",method=\"/deltavol.v1.Jobs/"
                   "Submit\"}"),
            4);
  // The cache builds each distinct reference mesh once (the cylinders' references may be the
  // same part); the client uploads each distinct blob once.
  const std::set<std::string> meshes = {slow.ref_stl, fast.ref_stl, box.ref_stl};
  EXPECT_EQ(Sample(after, "deltavol_bvh_cache_requests_total{result=\"miss\"}"), meshes.size());
  EXPECT_EQ(Sample(after, "deltavol_bvh_cache_requests_total{result=\"hit\"}"), 4 - meshes.size());
  size_t bytes = 0;
  for (const std::string& b : std::set<std::string>{slow.ref_stl, slow.scan_ply, fast.ref_stl,
                                                    fast.scan_ply, box.ref_stl}) {
    bytes += b.size();
  }
  EXPECT_EQ(Sample(after, "deltavol_upload_bytes_total"), static_cast<double>(bytes));
  EXPECT_EQ(Sample(after, "deltavol_queue_jobs{state=\"SUCCEEDED\",priority=\"0\"}"), 3);
  EXPECT_EQ(Sample(after, "deltavol_queue_jobs{state=\"FAILED\",priority=\"0\"}"), 1);
  EXPECT_EQ(Sample(after, "deltavol_workers{state=\"busy\"}"), 0);
  EXPECT_GE(Sample(after, "deltavol_stage_duration_seconds_count{stage=\"registration\"}"), 3);
  EXPECT_GT(Sample(after, "deltavol_worker_busy_seconds_total"), 0);
  d.Kill(SIGTERM);
  EXPECT_EQ(d.Wait(), 0) << d.Log();
}

// --log-format json: every line is one JSON object, and every line about a job carries the job
// id with the request id and W3C traceparent its Submit came with (made up when the client sent
// none). The data dir's name has a quote and a backslash, which the "listening" line shows.
TEST(DaemonProcessTest, JsonLogsCarryEachJobsRequestIdAndTraceparent) {
  const std::string dir = TempPath("deltavold-json \"q\\");
  std::filesystem::remove_all(dir);
  const SampleFiles a = MakeSample(44), b = MakeSample(45);
  DaemonProcess d({DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir", dir, "--log-format",
                   "json", "--workers", "1"});
  const int port = d.Port();
  const std::string traceparent = "00-4bf92f3577b34da6a3ce929d0e0e4736-00f067aa0ba902b7-01";
  client::ClientOptions o;
  o.server = "127.0.0.1:" + std::to_string(port);
  o.request_id = "mes-order-4711";
  o.traceparent = traceparent;
  auto traced = client::Client::Connect(o);
  ASSERT_TRUE(traced.ok());
  auto plain = ConnectTo(port);
  auto ja = (*traced)->Submit(UploadSample(**traced, a));
  auto jb = plain->Submit(UploadSample(*plain, b));
  ASSERT_TRUE(ja.ok() && jb.ok());
  ASSERT_TRUE((*traced)->Watch(ja->id(), nullptr).ok());
  ASSERT_TRUE(plain->Watch(jb->id(), nullptr).ok());
  EXPECT_EQ(ja->trace().request_id(), "mes-order-4711");
  EXPECT_EQ(ja->trace().traceparent(), traceparent);
  d.Kill(SIGTERM);
  ASSERT_EQ(d.Wait(), 0) << d.Log();

  std::istringstream in(d.Log());
  std::map<std::string, std::vector<JsonValue>> about;  // job id -> its lines
  bool saw_dir = false;
  int lines = 0, traced_uploads = 0;
  for (std::string line; std::getline(in, line);) {
    ++lines;
    auto v = ParseJson(line);
    ASSERT_TRUE(v.ok() && v->is_object()) << line;
    for (const char* key : {"time", "level", "logger", "message"}) {
      ASSERT_TRUE(v->Find(key) && v->Find(key)->is_string()) << key << " in " << line;
    }
    const std::string& msg = v->Find("message")->as_string();
    saw_dir = saw_dir || msg.find(dir) != std::string::npos;
    // The uploads' lines carry their call's request id (and no job).
    if (msg.rfind("stored blob", 0) == 0 && v->Find("request_id") &&
        v->Find("request_id")->as_string() == "mes-order-4711") {
      ++traced_uploads;
      EXPECT_EQ(v->Find("job_id"), nullptr) << line;
    }
    for (const std::string& id : {ja->id(), jb->id()}) {
      if (msg.find("job " + id + ":") != std::string::npos) about[id].push_back(*v);
    }
  }
  EXPECT_GT(lines, 5);
  EXPECT_TRUE(saw_dir) << d.Log();
  EXPECT_GE(traced_uploads, 1) << d.Log();
  auto field = [](const JsonValue& v, const char* key) {
    const JsonValue* f = v.Find(key);
    return f && f->is_string() ? f->as_string() : std::string("<absent>");
  };
  // queued, running, its mesh, succeeded: at least those four per job.
  ASSERT_GE(about[ja->id()].size(), 4u) << d.Log();
  ASSERT_GE(about[jb->id()].size(), 4u) << d.Log();
  for (const JsonValue& v : about[ja->id()]) {
    EXPECT_EQ(field(v, "job_id"), ja->id());
    EXPECT_EQ(field(v, "request_id"), "mes-order-4711");
    EXPECT_EQ(field(v, "traceparent"), traceparent);
    EXPECT_EQ(field(v, "trace_id"), "4bf92f3577b34da6a3ce929d0e0e4736");
  }
  const std::string made_up = field(about[jb->id()][0], "traceparent");
  EXPECT_TRUE(std::regex_match(made_up, std::regex("00-[0-9a-f]{32}-[0-9a-f]{16}-01"))) << made_up;
  EXPECT_NE(made_up, traceparent);
  for (const JsonValue& v : about[jb->id()]) {
    EXPECT_EQ(field(v, "job_id"), jb->id());
    EXPECT_TRUE(std::regex_match(field(v, "request_id"), std::regex("[0-9a-f]{32}")));
    EXPECT_EQ(field(v, "traceparent"), made_up);
  }
}

// A job that was running every time the daemon died is failed after --max-attempts, instead of
// killing the daemon again at every restart (a poison input).
TEST(DaemonProcessTest, AJobInterruptedMaxAttemptsTimesFailsWithTheReason) {
  const std::string dir = TempPath("deltavold-poison");
  std::filesystem::remove_all(dir);
  const SampleFiles sample = MakeSample(24);
  std::string id;
  {
    DaemonProcess d(
        {DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir", dir, "--max-attempts", "1"});
    auto c = ConnectTo(d.Port());
    auto job = c->Submit(UploadSample(*c, sample));
    ASSERT_TRUE(job.ok());
    id = job->id();
    bool running = false;
    for (int i = 0; i < 4000 && !running; ++i) {
      running = c->Get(id)->state() == v1::RUNNING;
      if (!running) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    ASSERT_TRUE(running);
    d.Kill(SIGKILL);
    d.Wait();
  }
  DaemonProcess d(
      {DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir", dir, "--max-attempts", "1"});
  auto c = ConnectTo(d.Port());
  auto job = c->Get(id);
  ASSERT_TRUE(job.ok());
  EXPECT_EQ(job->state(), v1::FAILED);
  EXPECT_NE(job->error().message().find("stopped 1 times"), std::string::npos)
      << job->error().message();
  d.Kill(SIGTERM);
  EXPECT_EQ(d.Wait(), 0);
}

// ExecStart of deploy/systemd/deltavold.service, with the binary from this build and the data
// dir and address of the test appended (later flags override earlier ones), and the unit's TLS
// and token files replaced by the test's: health is open, the rest needs the token; SIGHUP
// (ExecReload) loads a changed token file.
TEST(DaemonProcessTest, SystemdUnitCommandLineStartsTheDaemon) {
  std::ifstream unit(std::string(DELTAVOL_SOURCE_DIR) + "/deploy/systemd/deltavold.service");
  ASSERT_TRUE(unit.good());
  std::string line, exec, reload;
  while (std::getline(unit, line)) {
    if (line.rfind("ExecStart=", 0) == 0) exec = line.substr(10);
    if (line.rfind("ExecReload=", 0) == 0) reload = line.substr(11);
  }
  ASSERT_FALSE(exec.empty());
  EXPECT_NE(reload.find("-HUP"), std::string::npos) << reload;
  std::istringstream words(exec);
  std::vector<std::string> args;
  for (std::string w; words >> w;) args.push_back(w);
  EXPECT_EQ(std::filesystem::path(args[0]).filename(), "deltavold");
  for (const char* flag : {"--tls-cert", "--tls-key", "--token-file"}) {
    EXPECT_NE(std::find(args.begin(), args.end(), flag), args.end()) << flag;
  }
  args[0] = DELTAVOLD_BIN;
  const std::string dir = TempPath("deltavold-unit");
  const std::string certs = MakeTestCerts("deltavold-unit-certs");
  const std::string tokens = WriteTokenFile(certs, {{"station", "submit", "dvt_station-1234567"}});
  args.insert(args.end(),
              {"--data-dir", dir, "--listen", "127.0.0.1:0", "--tls-cert", certs + "/server.crt",
               "--tls-key", certs + "/server.key", "--token-file", tokens});
  DaemonProcess d(args);
  const int port = d.Port();
  const auto connect = [&](const std::string& token) -> std::unique_ptr<client::Client> {
    client::ClientOptions o;
    o.server = "127.0.0.1:" + std::to_string(port);
    o.tls = true;
    o.ca_file = certs + "/ca.crt";
    o.token = token;
    o.max_retries = 0;
    auto c = client::Client::Connect(o);
    EXPECT_TRUE(c.ok()) << c.status().ToString();
    return c.ok() ? std::move(*c) : nullptr;
  };
  auto health = connect("")->Health();
  ASSERT_TRUE(health.ok()) << health.status().ToString() << d.Log();
  EXPECT_EQ(*health, "SERVING");
  EXPECT_TRUE(connect("dvt_station-1234567")->Capabilities().ok()) << d.Log();
  EXPECT_EQ(connect("dvt_mes-1234567")->Capabilities().status().code(),
            StatusCode::kUnauthenticated);
  WriteTokenFile(
      certs, {{"station", "submit", "dvt_station-1234567"}, {"mes", "read", "dvt_mes-1234567"}});
  d.Kill(SIGHUP);
  bool reloaded = false;
  for (int i = 0; i < 100 && !reloaded; ++i) {
    reloaded = connect("dvt_mes-1234567")->Capabilities().ok();
    if (!reloaded) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  EXPECT_TRUE(reloaded) << d.Log();
  EXPECT_NE(d.Log().find("reloaded " + tokens + ": 2 token(s)"), std::string::npos) << d.Log();
  d.Kill(SIGTERM);
  EXPECT_EQ(d.Wait(), 0) << d.Log();
}

TEST(DaemonProcessTest, BadOptionsExitTwoWithAMessage) {
  DaemonProcess d({DELTAVOLD_BIN, "--workers", "0"});
  EXPECT_EQ(d.Wait(), 2);
  EXPECT_NE(d.Log().find("--workers"), std::string::npos) << d.Log();
  DaemonProcess e({DELTAVOLD_BIN, "--no-such-flag"});
  EXPECT_EQ(e.Wait(), 2);
  EXPECT_NE(e.Log().find("unknown option"), std::string::npos);
  DaemonProcess f({DELTAVOLD_BIN, "--log-format", "xml"});
  EXPECT_EQ(f.Wait(), 2);
  EXPECT_NE(f.Log().find("--log-format"), std::string::npos) << f.Log();
  DaemonProcess stray({DELTAVOLD_BIN, "-w", "2", "serve"});
  EXPECT_EQ(stray.Wait(), 2);
  EXPECT_NE(stray.Log().find("unknown option '-w'"), std::string::npos) << stray.Log();
  EXPECT_NE(stray.Log().find("unexpected operand 'serve'"), std::string::npos) << stray.Log();
  // A bad value from the environment names its variable too.
  setenv("DELTAVOL_MAX_ATTEMPTS", "many", 1);
  DaemonProcess env({DELTAVOLD_BIN});
  unsetenv("DELTAVOL_MAX_ATTEMPTS");
  EXPECT_EQ(env.Wait(), 2);
  EXPECT_NE(env.Log().find("$DELTAVOL_MAX_ATTEMPTS"), std::string::npos) << env.Log();
  // Exposed without TLS and tokens: refused unless said so (then served, with a warning).
  const std::string open_dir = TempPath("deltavold-open");
  DaemonProcess open({DELTAVOLD_BIN, "--listen", "0.0.0.0:0", "--data-dir", open_dir});
  EXPECT_EQ(open.Wait(), 2);
  EXPECT_NE(open.Log().find("is not a loopback address"), std::string::npos) << open.Log();
  DaemonProcess allowed(
      {DELTAVOLD_BIN, "--listen", "0.0.0.0:0", "--data-dir", open_dir, "--allow-insecure"});
  allowed.Port();
  EXPECT_NE(allowed.Log().find("--allow-insecure: 0.0.0.0:0 is served in plaintext and without "
                               "authentication"),
            std::string::npos)
      << allowed.Log();
  allowed.Kill(SIGTERM);
  EXPECT_EQ(allowed.Wait(), 0);
  // A queue page on a taken port fails the start (exit 1) with the reason, before any job runs.
  const std::string dir = TempPath("deltavold-http-taken");
  DaemonProcess first({DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir", dir + "-1",
                       "--http-listen", "127.0.0.1:0"});
  first.Port();
  std::smatch m;
  const std::string log = first.Log();
  ASSERT_TRUE(std::regex_search(log, m, std::regex("\\(http port ([0-9]+)\\)"))) << log;
  DaemonProcess second({DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir", dir + "-2",
                        "--http-listen", "127.0.0.1:" + m[1].str()});
  EXPECT_EQ(second.Wait(), 1);
  EXPECT_NE(second.Log().find("cannot serve the queue page on 127.0.0.1:" + m[1].str()),
            std::string::npos)
      << second.Log();
  first.Kill(SIGTERM);
  EXPECT_EQ(first.Wait(), 0);
}

// A wrong job store fails the start with what is wrong, before anything is served: a malformed
// --store is a bad option (exit 2), an unreachable server a failed start (exit 1); the password
// of a URL is not logged.
TEST(DaemonProcessTest, AWrongStoreFailsTheStartWithTheReason) {
  const std::string dir = TempPath("deltavold-bad-store");
  DaemonProcess scheme({DELTAVOLD_BIN, "--data-dir", dir, "--store", "mysql://db/jobs"});
  EXPECT_EQ(scheme.Wait(), 2);
  EXPECT_NE(scheme.Log().find("expected sqlite, sqlite:PATH, postgres://"), std::string::npos)
      << scheme.Log();
  DaemonProcess down({DELTAVOLD_BIN, "--data-dir", dir, "--store",
                      "postgresql://deltavol:hunter2@127.0.0.1:1/jobs?connect_timeout=2"});
  EXPECT_EQ(down.Wait(), 1);
  EXPECT_NE(down.Log().find("cannot connect"), std::string::npos) << down.Log();
  EXPECT_EQ(down.Log().find("hunter2"), std::string::npos) << down.Log();
  setenv("DELTAVOL_STORE", "sqlite:", 1);  // the environment variable is read too
  DaemonProcess empty({DELTAVOLD_BIN, "--data-dir", dir});
  unsetenv("DELTAVOL_STORE");
  EXPECT_EQ(empty.Wait(), 2);
  EXPECT_NE(empty.Log().find("sqlite:PATH needs a path"), std::string::npos) << empty.Log();
  std::filesystem::remove_all(dir);
}

// The defaults `deltavold --help` prints are the daemon's (a hand-written help once said
// 200 000 000 points and 100 000 000 triangles where the parsers took 100 000 000 and 50 000 000).
TEST(DaemonProcessTest, HelpStatesTheDefaultsTheDaemonUses) {
  FILE* p = popen((std::string(DELTAVOLD_BIN) + " --help").c_str(), "r");
  ASSERT_NE(p, nullptr);
  std::string help;
  char buf[4096];
  for (size_t n; (n = fread(buf, 1, sizeof buf, p)) > 0;) help.append(buf, n);
  EXPECT_EQ(pclose(p), 0);
  const server::DaemonOptions o;
  const std::pair<const char*, uint64_t> expected[] = {
      {"--workers N", static_cast<uint64_t>(o.workers)},
      {"--max-queued N", static_cast<uint64_t>(o.max_queued)},
      {"--max-blob-bytes N", static_cast<uint64_t>(o.max_blob_bytes)},
      {"--max-store-bytes N", static_cast<uint64_t>(o.max_store_bytes)},
      {"--store-keep-recent S", static_cast<uint64_t>(o.store_keep_recent_s)},
      {"--max-uploads N", static_cast<uint64_t>(o.max_uploads)},
      {"--max-uploads-per-client N", static_cast<uint64_t>(o.max_uploads_per_client)},
      {"--upload-expiry S", static_cast<uint64_t>(o.upload_expiry_s)},
      {"--max-message-bytes N", static_cast<uint64_t>(o.max_message_bytes)},
      {"--max-attempts N", static_cast<uint64_t>(o.max_attempts)},
      {"--job-timeout S", static_cast<uint64_t>(o.job_timeout_s)},
      {"--drain-timeout S", static_cast<uint64_t>(o.drain_timeout_s)},
      {"--mesh-cache-mb N", o.mesh_cache_bytes >> 20},
      {"--max-points N", o.read.max_points},
      {"--max-triangles N", o.read.max_triangles}};
  for (const auto& [flag, value] : expected) {
    const size_t at = help.find(flag);
    ASSERT_NE(at, std::string::npos) << flag;
    const size_t def = help.find(" [", at);  // "--workers N [1]"
    ASSERT_EQ(def, at + std::strlen(flag)) << flag;
    EXPECT_EQ(std::strtoull(help.c_str() + def + 2, nullptr, 10), value) << flag;
  }
}

}  // namespace
}  // namespace deltavol::testing
