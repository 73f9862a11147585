// The real deltavold binary: SIGKILL mid-job and restart (no accepted job lost, results equal to
// the local run), SIGTERM drains and exits 0, and the systemd unit's command line starts it.
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <thread>

#include "pipeline/job.h"
#include "server/daemon_process.h"
#include "server/server_support.h"
#include "support/shapes.h"


namespace deltavol::testing {
namespace {

TEST(DaemonProcessTest, SigkillMidJobLosesNothingAndResultsMatchTheLocalRun) {
  const std::string dir = TempPath("deltavold-kill");
  std::filesystem::remove_all(dir);
  std::vector<SampleFiles> samples;
  for (uint32_t seed : {21u, 22u, 23u}) samples.push_back(MakeSample(seed));

  std::vector<std::string> ids;
  {
    DaemonProcess d({DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir", dir, "--workers",
                     "1"});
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

// A job that was running every time the daemon died is failed after --max-attempts, instead of
// killing the daemon again at every restart (a poison input).
TEST(DaemonProcessTest, AJobInterruptedMaxAttemptsTimesFailsWithTheReason) {
  const std::string dir = TempPath("deltavold-poison");
  std::filesystem::remove_all(dir);
  const SampleFiles sample = MakeSample(24);
  std::string id;
  {
    DaemonProcess d({DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir", dir,
                     "--max-attempts", "1"});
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
  DaemonProcess d({DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir", dir,
                   "--max-attempts", "1"});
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
// dir and address of the test appended (later flags override earlier ones).
TEST(DaemonProcessTest, SystemdUnitCommandLineStartsTheDaemon) {
  std::ifstream unit(std::string(DELTAVOL_SOURCE_DIR) + "/deploy/systemd/deltavold.service");
  ASSERT_TRUE(unit.good());
  std::string line, exec;
  while (std::getline(unit, line)) {
    if (line.rfind("ExecStart=", 0) == 0) exec = line.substr(10);
  }
  ASSERT_FALSE(exec.empty());
  std::istringstream words(exec);
  std::vector<std::string> args;
  for (std::string w; words >> w;) args.push_back(w);
  EXPECT_EQ(std::filesystem::path(args[0]).filename(), "deltavold");
  args[0] = DELTAVOLD_BIN;
  const std::string dir = TempPath("deltavold-unit");
  args.insert(args.end(), {"--data-dir", dir, "--listen", "127.0.0.1:0"});
  DaemonProcess d(args);
  auto c = ConnectTo(d.Port());
  auto health = c->Health();
  ASSERT_TRUE(health.ok()) << health.status().ToString() << d.Log();
  EXPECT_EQ(*health, "SERVING");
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

// The defaults `deltavold --help` prints are the daemon's (they said 200 000 000 points and
// 100 000 000 triangles where the parsers took 100 000 000 and 50 000 000).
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
    const size_t def = help.find("(default ", at);
    ASSERT_NE(def, std::string::npos) << flag;
    EXPECT_EQ(std::strtoull(help.c_str() + def + 9, nullptr, 10), value) << flag;
  }
}

}  // namespace
}  // namespace deltavol::testing
