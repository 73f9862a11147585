// The deltavol client commands end to end against a real deltavold process: submit --wait with
// --json and --out, batch of several parts sharing one mesh (uploaded once; re-run idempotent),
// cancel, get/list/health/capabilities, exit codes, progress as plain lines without a terminal
// and as a redrawn bar on one.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "cli/cli_support.h"
#include "common/json_value.h"
#include "server/daemon_process.h"
#include "support/shapes.h"

namespace deltavol::testing {
namespace {

const std::string kCase =
    " --part cylinder --size-mm 20 --max-edge-mm 1 --spacing-mm 0.3 --dent-radius-mm 4"
    " --dent-depth-mm 1";

class RemoteCliTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string(TempPath("remote-cli"));
    std::filesystem::remove_all(*dir_);
    for (int seed : {51, 52, 53}) {
      const auto r = Deltavol("synth" + kCase + " --seed " + std::to_string(seed) + " --out " +
                              *dir_ + "/case" + std::to_string(seed));
      ASSERT_EQ(r.exit_code, 0) << r.out;
    }
    daemon_ = new DaemonProcess({DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir",
                                 *dir_ + "/data", "--workers", "1"});
    server_ = new std::string(" --server 127.0.0.1:" + std::to_string(daemon_->Port()));
  }
  static void TearDownTestSuite() {
    daemon_->Kill(SIGTERM);
    EXPECT_EQ(daemon_->Wait(), 0);
    delete daemon_;
    delete server_;
    delete dir_;
  }
  static std::string Case(int seed) { return *dir_ + "/case" + std::to_string(seed); }
  static JsonValue Json(const CliRun& r) {
    auto j = ParseJson(r.stdout_text);
    EXPECT_TRUE(j.ok()) << r.out;
    return j.ok() ? *j : JsonValue();
  }

  static std::string* dir_;
  static std::string* server_;
  static DaemonProcess* daemon_;
};
std::string* RemoteCliTest::dir_ = nullptr;
std::string* RemoteCliTest::server_ = nullptr;
DaemonProcess* RemoteCliTest::daemon_ = nullptr;

TEST_F(RemoteCliTest, SubmitWaitMatchesTheLocalRunAndPrintsOneJsonDocument) {
  const std::string c = Case(51);
  const auto local = Deltavol("run --mesh " + c + "/ref.stl --scan " + c + "/scan.ply --out " + c +
                              "/local --json");
  ASSERT_EQ(local.exit_code, 0) << local.out;
  const auto r = Deltavol("submit" + *server_ + " --mesh " + c + "/ref.stl --scan " + c +
                          "/scan.ply --labels part_id=P-51 --wait --out " + c + "/remote --json");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const JsonValue job = Json(r);
  EXPECT_EQ(job.Find("state")->as_string(), "SUCCEEDED");
  const double remote_volume = job.Find("result")->Find("total_volume_mm3")->as_number();
  EXPECT_DOUBLE_EQ(remote_volume, Json(local).Find("total_volume_mm3")->as_number());
  for (const char* f : {"delta.stl", "region-0.stl", "report.json"}) {
    EXPECT_TRUE(std::filesystem::exists(c + "/remote/" + f)) << f;
  }
  std::ifstream a(c + "/remote/delta.stl", std::ios::binary),
      b(c + "/local/delta.stl", std::ios::binary);
  EXPECT_EQ(std::string(std::istreambuf_iterator<char>(a), {}),
            std::string(std::istreambuf_iterator<char>(b), {}));
  // Not a terminal: progress is plain lines, never a carriage return.
  EXPECT_EQ(r.stderr_text.find('\r'), std::string::npos);
  EXPECT_NE(r.stderr_text.find("RUNNING"), std::string::npos) << r.stderr_text;

  // get / list see it; get of an unknown job is exit 2.
  const std::string id = job.Find("id")->as_string();
  const auto g = Deltavol("get " + id + *server_ + " --json");
  ASSERT_EQ(g.exit_code, 0);
  EXPECT_EQ(Json(g).Find("id")->as_string(), id);
  const auto l = Deltavol("list" + *server_ + " --labels part_id=P-51 --json");
  ASSERT_EQ(l.exit_code, 0);
  EXPECT_EQ(Json(l).Find("jobs")->items().size(), 1u);
  EXPECT_EQ(Deltavol("get j-0000000000000000" + *server_).exit_code, 2);

  // fetch --json names the files it wrote in valid JSON, whatever the directory is called.
  const std::string odd = c + "/fe\"tch\\ed";
  const auto f = Deltavol("fetch " + id + *server_ + " --out '" + odd + "' --json");
  ASSERT_EQ(f.exit_code, 0) << f.out;
  const JsonValue fetched = Json(f);
  ASSERT_NE(fetched.Find("job"), nullptr) << f.out;
  ASSERT_NE(fetched.Find("files"), nullptr) << f.out;
  EXPECT_EQ(fetched.Find("job")->as_string(), id);
  ASSERT_FALSE(fetched.Find("files")->items().empty());
  for (const auto& file : fetched.Find("files")->items()) {
    EXPECT_EQ(file.as_string().rfind(odd, 0), 0u) << file.as_string();
    EXPECT_TRUE(std::filesystem::exists(file.as_string())) << file.as_string();
  }
}

TEST_F(RemoteCliTest, BatchUploadsASharedMeshOnceAndIsIdempotent) {
  const std::string m = *dir_ + "/batch.csv";
  {
    std::ofstream f(m);
    f << "# three scans of one part\nmesh,scan,part_id,priority\n";
    for (int seed : {51, 52, 53}) {
      f << "case" << seed << "/ref.stl,case" << seed << "/scan.ply,B-" << seed << ","
        << (seed == 53 ? 5 : 0) << "\n";
    }
  }
  const std::string out = *dir_ + "/batch-out";
  const auto r = Deltavol("batch " + m + *server_ + " --out " + out + " --json");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const JsonValue s = Json(r);
  const auto& parts = s.Find("parts")->items();
  ASSERT_EQ(parts.size(), 3u);
  for (const auto& p : parts) {
    EXPECT_EQ(p.Find("state")->as_string(), "SUCCEEDED") << p.Find("error")->as_string();
    EXPECT_GT(p.Find("volume_mm3")->as_number(), 0);
    EXPECT_TRUE(std::filesystem::exists(out + "/" + p.Find("part_id")->as_string() + "/delta.stl"));
  }
  // The three rows name three identical mesh files: one upload at most (case51's mesh may
  // already be on the server from another test), the three scans at most three.
  EXPECT_LE(s.Find("uploaded_files")->as_number(), 4);
  EXPECT_GE(s.Find("reused_files")->as_number(), 2);
  std::ifstream summary(out + "/summary.csv");
  std::string header;
  std::getline(summary, header);
  EXPECT_EQ(header.rfind("part_id,job_id,state,volume_mm3", 0), 0u) << header;

  // The same manifest again: the same jobs, nothing uploaded.
  const auto again = Deltavol("batch " + m + *server_ + " --json");
  ASSERT_EQ(again.exit_code, 0) << again.out;
  const JsonValue s2 = Json(again);
  EXPECT_EQ(s2.Find("uploaded_files")->as_number(), 0);
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(s2.Find("parts")->items()[i].Find("job_id")->as_string(),
              parts[i].Find("job_id")->as_string());
  }
  // A bad manifest names the line.
  {
    std::ofstream f(*dir_ + "/bad.csv");
    f << "mesh,scan\ncase51/ref.stl,missing.ply\n";
  }
  const auto bad = Deltavol("batch " + *dir_ + "/bad.csv" + *server_);
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.out.find("bad.csv:2"), std::string::npos) << bad.out;
}

TEST_F(RemoteCliTest, CancelAQueuedJob) {
  const std::string c = Case(52);
  const std::string submit = "submit" + *server_ + " --mesh " + c + "/ref.stl --scan " + c +
                             "/scan.ply --skip-cache --json";
  // One worker: the third job waits behind two others when it is cancelled.
  const auto first = Deltavol(submit);
  const auto second = Deltavol(submit);
  const auto third = Deltavol(submit);
  ASSERT_EQ(first.exit_code, 0) << first.out;
  ASSERT_EQ(second.exit_code, 0) << second.out;
  ASSERT_EQ(third.exit_code, 0) << third.out;
  const std::string id = Json(third).Find("id")->as_string();
  const auto cancel = Deltavol("cancel " + id + *server_ + " --json");
  ASSERT_EQ(cancel.exit_code, 0) << cancel.out;
  const auto watch = Deltavol("watch " + id + *server_ + " --json");
  EXPECT_EQ(watch.exit_code, 4) << watch.out;  // cancelled
  EXPECT_EQ(Json(watch).Find("state")->as_string(), "CANCELLED");
  // Its outputs: none, with the code of a cancelled job (not 3, "scan does not match").
  const auto fetch = Deltavol("fetch " + id + *server_ + " --out " + c + "/fetched");
  EXPECT_EQ(fetch.exit_code, 4) << fetch.out;
  EXPECT_NE(fetch.out.find("CANCELLED: it has no outputs"), std::string::npos) << fetch.out;
  EXPECT_EQ(Deltavol("watch " + Json(first).Find("id")->as_string() + *server_).exit_code, 0);
  EXPECT_EQ(Deltavol("watch " + Json(second).Find("id")->as_string() + *server_).exit_code, 0);
}

// Ctrl-C while `watch` follows a job stops the command, not the job: exit 4 (as the help says;
// it was 130) with how to re-attach, and the job still succeeds.
TEST_F(RemoteCliTest, InterruptingAWatchLeavesTheJobRunningAndSaysHowToReattach) {
  const std::string c = Case(53);
  const std::string submit = "submit" + *server_ + " --mesh " + c + "/ref.stl --scan " + c +
                             "/scan.ply --skip-cache --json";
  std::string id;
  for (int k = 0; k < 4; ++k) {  // one worker: the last waits behind three
    const auto r = Deltavol(submit);
    ASSERT_EQ(r.exit_code, 0) << r.out;
    id = Json(r).Find("id")->as_string();
  }
  const std::string err = TempPath("watch-interrupted.txt");
  const std::string cmd = "sh -c '" + std::string(DELTAVOL_BIN) + " watch " + id + *server_ +
                          " 2>" + err + " & p=$!; sleep 0.5; kill -INT $p; wait $p; echo $?'";
  FILE* p = popen(cmd.c_str(), "r");
  char buf[64] = {0};
  const size_t n = fread(buf, 1, sizeof buf - 1, p);
  pclose(p);
  EXPECT_EQ(std::atoi(std::string(buf, n).c_str()), 4) << buf;
  std::ifstream in(err);
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("deltavol watch " + id), std::string::npos) << text;
  EXPECT_EQ(Deltavol("watch " + id + *server_).exit_code, 0);  // it went on, and succeeded
}

// Every call carries --request-id (else a random one) as x-request-id and $TRACEPARENT (else a
// new trace) as traceparent; the daemon stores them with the job (and logs them). A malformed
// $TRACEPARENT exits 2 naming it.
TEST_F(RemoteCliTest, TheRequestIdAndTraceparentReachTheJob) {
  const std::string c = Case(53);
  const std::string submit =
      "submit" + *server_ + " --mesh " + c + "/ref.stl --scan " + c + "/scan.ply --json";
  const std::string tp = "00-0af7651916cd43dd8448eb211c80319c-b7ad6b7169203331-01";
  ::setenv("TRACEPARENT", tp.c_str(), 1);
  const auto traced = Deltavol(submit + " --request-id line-17-of-batch-3");
  ::setenv("TRACEPARENT", "00-0af7651916cd43dd8448eb211c80319c-b7ad6b7169203331", 1);
  const auto bad = Deltavol("health" + *server_);
  ::unsetenv("TRACEPARENT");
  const auto plain = Deltavol(submit + " --skip-cache");
  ASSERT_EQ(traced.exit_code, 0) << traced.out;
  EXPECT_EQ(Json(traced).Path({"trace", "request_id"})->as_string(), "line-17-of-batch-3");
  EXPECT_EQ(Json(traced).Path({"trace", "traceparent"})->as_string(), tp);
  EXPECT_EQ(bad.exit_code, 2) << bad.out;
  EXPECT_NE(bad.out.find("traceparent"), std::string::npos) << bad.out;
  ASSERT_EQ(plain.exit_code, 0) << plain.out;
  const std::string made = Json(plain).Path({"trace", "traceparent"})->as_string();
  EXPECT_NE(made, tp);
  EXPECT_EQ(made.size(), 55u) << made;
  EXPECT_EQ(Json(plain).Path({"trace", "request_id"})->as_string().size(), 32u);
  for (const auto* r : {&traced, &plain}) {
    EXPECT_EQ(Deltavol("watch " + Json(*r).Find("id")->as_string() + *server_).exit_code, 0);
  }
}

TEST_F(RemoteCliTest, HealthCapabilitiesAndAnUnreachableServer) {
  const auto h = Deltavol("health" + *server_ + " --json");
  EXPECT_EQ(h.exit_code, 0);
  EXPECT_EQ(Json(h).Find("status")->as_string(), "SERVING");
  const auto caps = Deltavol("capabilities" + *server_);
  ASSERT_EQ(caps.exit_code, 0);
  EXPECT_TRUE(Json(caps).Find("pipeline_version") != nullptr);
  const auto down = Deltavol("health --server 127.0.0.1:1 --retries 0 --deadline 2");
  EXPECT_EQ(down.exit_code, 5) << down.out;
}

TEST_F(RemoteCliTest, ProgressIsARedrawnBarOnATerminal) {
  // script(1) gives the command a pseudo-terminal for stdout and stderr.
  const std::string c = Case(53);
  const std::string cmd = std::string(DELTAVOL_BIN) + " submit" + *server_ + " --mesh " + c +
                          "/ref.stl --scan " + c + "/scan.ply --skip-cache --wait";
  const std::string log = *dir_ + "/tty.txt";
  const std::string run = "script -qec '" + cmd + "' " + log + " > /dev/null 2>&1";
  ASSERT_EQ(std::system(run.c_str()), 0);
  std::ifstream in(log);
  const std::string text((std::istreambuf_iterator<char>(in)), {});
  EXPECT_NE(text.find('\r'), std::string::npos) << text;
  EXPECT_NE(text.find("SUCCEEDED"), std::string::npos);
}

// The client's TLS, mTLS and token options against a daemon with mTLS and tokens: a refusal
// exits 6, a token without TLS or a certificate without its key exits 2, a job is its
// submitter's.
TEST(RemoteCliSecurityTest, TokensCertificatesAndTheirExitCodes) {
  const std::string dir = TempPath("remote-cli-tls");
  std::filesystem::remove_all(dir);
  ASSERT_EQ(std::system((std::string(DELTAVOL_SOURCE_DIR) + "/scripts/make-dev-certs.sh " + dir +
                         "/tls > /dev/null")
                            .c_str()),
            0);
  const auto token = [&](const std::string& name, const std::string& role) {
    FILE* p = popen((std::string(DELTAVOL_SOURCE_DIR) + "/scripts/new-token.sh " + name + " " +
                     role + " " + dir + "/tokens 2>/dev/null")
                        .c_str(),
                    "r");
    char buf[256] = {};
    const bool got = p && std::fgets(buf, sizeof buf, p) != nullptr;
    if (p) pclose(p);
    std::string t = got ? buf : "";
    while (!t.empty() && (t.back() == '\n' || t.back() == '\r')) t.pop_back();
    return t;
  };
  const std::string station = token("station-1", "submit");
  const std::string other = token("station-2", "submit");
  ASSERT_FALSE(station.empty());
  ASSERT_EQ(Deltavol("synth" + kCase + " --seed 54 --out " + dir + "/case").exit_code, 0);
  DaemonProcess d({DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir", dir + "/data",
                   "--tls-cert", dir + "/tls/server.crt", "--tls-key", dir + "/tls/server.key",
                   "--tls-client-ca", dir + "/tls/ca.crt", "--token-file", dir + "/tokens"});
  const std::string tls = " --server 127.0.0.1:" + std::to_string(d.Port()) + " --ca-file " + dir +
                          "/tls/ca.crt --client-cert " + dir + "/tls/client.crt" +
                          " --client-key " + dir + "/tls/client.key --retries 0";
  const auto none = Deltavol("capabilities" + tls);
  EXPECT_EQ(none.exit_code, 6) << none.out;
  EXPECT_NE(none.stderr_text.find("missing or invalid credentials"), std::string::npos);
  const auto plain = Deltavol("capabilities --server 127.0.0.1:1 --token " + station);
  EXPECT_EQ(plain.exit_code, 2) << plain.out;
  EXPECT_NE(plain.stderr_text.find("only over TLS"), std::string::npos) << plain.out;
  const auto half = Deltavol("capabilities --server 127.0.0.1:1 --ca-file " + dir +
                             "/tls/ca.crt --client-cert " + dir + "/tls/client.crt");
  EXPECT_EQ(half.exit_code, 2) << half.out;
  EXPECT_NE(half.stderr_text.find("--client-key"), std::string::npos) << half.out;
  const auto sub = Deltavol("submit" + tls + " --token " + station + " --mesh " + dir +
                            "/case/ref.stl --scan " + dir + "/case/scan.ply --wait --json");
  ASSERT_EQ(sub.exit_code, 0) << sub.out;
  auto job = ParseJson(sub.stdout_text);
  ASSERT_TRUE(job.ok()) << sub.out;
  EXPECT_EQ(job->Find("submitted_by")->as_string(), "station-1");
  const std::string id = job->Find("id")->as_string();
  const auto theirs = Deltavol("get " + id + tls + " --token " + other);
  EXPECT_EQ(theirs.exit_code, 6) << theirs.out;
  EXPECT_NE(theirs.stderr_text.find("permission denied"), std::string::npos) << theirs.out;
  setenv("DELTAVOL_TOKEN", station.c_str(), 1);  // the environment's token
  const auto mine = Deltavol("get " + id + tls);
  unsetenv("DELTAVOL_TOKEN");
  EXPECT_EQ(mine.exit_code, 0) << mine.out;
  d.Kill(SIGTERM);
  EXPECT_EQ(d.Wait(), 0);
}

}  // namespace
}  // namespace deltavol::testing
