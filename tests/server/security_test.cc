// TLS, mTLS, bearer tokens and roles of the daemon in process (security/auth.h, tls.h), and
// the start refusals of an exposed daemon.
#include <gtest/gtest.h>

#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <thread>

#include "daemon.h"
#include "security/auth.h"
#include "server/server_support.h"
#include "support/shapes.h"

namespace deltavol::testing {
namespace {

using server::Action;
using server::Authenticator;
using server::Identity;
using server::Role;

constexpr const char* kAlice = "dvt_alice-0123456789abcdef";
constexpr const char* kBob = "dvt_bob-0123456789abcdef";
constexpr const char* kReader = "dvt_reader-0123456789abcdef";
constexpr const char* kAdmin = "dvt_admin-0123456789abcdef";

std::string Hash64(char c) { return "sha256:" + std::string(64, c); }

TEST(TokenFileTest, ParsesNamesRolesAndHashesAndNamesTheBadLine) {
  auto t = server::ParseTokenFile("# comment\n\nalice submit " + Hash64('a') +
                                      "  # station 1\nro read " + Hash64('B') + "\nroot admin " +
                                      Hash64('c') + "\n",
                                  "tok");
  ASSERT_TRUE(t.ok()) << t.status().ToString();
  ASSERT_EQ(t->by_hash.size(), 3u);
  EXPECT_EQ(t->by_hash.at(std::string(64, 'a')).name, "alice");
  EXPECT_EQ(t->by_hash.at(std::string(64, 'a')).role, Role::kSubmit);
  EXPECT_EQ(t->by_hash.at(std::string(64, 'b')).role, Role::kRead);  // hex is case-folded
  EXPECT_EQ(t->by_hash.at(std::string(64, 'c')).role, Role::kAdmin);

  const std::pair<std::string, std::string> bad[] = {
      {"alice submit " + Hash64('a') + "\nbob owner " + Hash64('b'), "tok:2: unknown role"},
      {"alice submit " + Hash64('a') + "\nalice read " + Hash64('b'), "tok:2: the name"},
      {"alice submit " + Hash64('a') + "\nbob read " + Hash64('a'), "tok:2: this hash"},
      {"alice submit sha256:abc", "tok:1: the hash"},
      {"alice submit " + std::string(64, 'a'), "tok:1: the hash"},
      {"alice submit", "tok:1: expected"},
      {"alice submit " + Hash64('a') + " extra", "tok:1: expected"},
      {"al ice submit " + Hash64('a'), "tok:1: expected"},
      {"al/ice submit " + Hash64('a'), "tok:1: a name"},
      {"# nothing\n", "tok: holds no token"},
  };
  for (const auto& [text, message] : bad) {
    auto r = server::ParseTokenFile(text, "tok");
    ASSERT_FALSE(r.ok()) << text;
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
    EXPECT_NE(r.status().message().find(message), std::string::npos) << r.status().ToString();
  }
}

TEST(TokenFileTest, RolesAllowWhatTheyShould) {
  const Identity submit{"alice", Role::kSubmit}, read{"ro", Role::kRead},
      admin{"root", Role::kAdmin};
  const auto ok = [](const Identity& who, Action a, const std::string& owner = "") {
    return Authenticator::Authorize(who, a, owner).ok();
  };
  for (Action a : {Action::kUpload, Action::kReadBlob, Action::kSubmit, Action::kReadJob,
                   Action::kList, Action::kCancel, Action::kCapabilities}) {
    EXPECT_TRUE(ok(admin, a, "someone")) << static_cast<int>(a);
  }
  EXPECT_TRUE(ok(submit, Action::kUpload));
  EXPECT_TRUE(ok(submit, Action::kSubmit));
  EXPECT_TRUE(ok(submit, Action::kReadBlob));
  EXPECT_TRUE(ok(submit, Action::kReadJob, "alice"));
  EXPECT_TRUE(ok(submit, Action::kCancel, "alice"));
  EXPECT_FALSE(ok(submit, Action::kReadJob, "bob"));
  EXPECT_FALSE(ok(submit, Action::kCancel, "bob"));
  EXPECT_FALSE(ok(submit, Action::kList));
  EXPECT_TRUE(ok(read, Action::kReadJob, "alice"));
  EXPECT_TRUE(ok(read, Action::kList));
  EXPECT_TRUE(ok(read, Action::kReadBlob));
  EXPECT_FALSE(ok(read, Action::kUpload));
  EXPECT_FALSE(ok(read, Action::kSubmit));
  EXPECT_FALSE(ok(read, Action::kCancel, "ro"));
  const Status denied = Authenticator::Authorize(read, Action::kSubmit);
  EXPECT_EQ(denied.code(), StatusCode::kPermissionDenied);
  EXPECT_EQ(denied.message(), "permission denied");
}

TEST(TokenFileTest, LoopbackAddresses) {
  for (const char* a : {"127.0.0.1:50051", "127.3.4.5:1", "localhost:9", "[::1]:50051",
                        "ipv4:127.0.0.1:5", "unix:/run/deltavol.sock", "127.0.0.1"}) {
    EXPECT_TRUE(server::IsLoopbackAddress(a)) << a;
  }
  for (const char* a : {"0.0.0.0:50051", "[::]:50051", "10.0.0.7:50051", "deltavol:50051",
                        "128.0.0.1:1", "127.0.0.1.example.com:1", "[::1"}) {
    EXPECT_FALSE(server::IsLoopbackAddress(a)) << a;
  }
}

// Daemon::Start on options that must be refused: the message says what to give.
Status StartStatus(server::DaemonOptions o) {
  o.data_dir = TempPath("deltavold-refused");
  std::filesystem::remove_all(o.data_dir);
  auto d = server::Daemon::Start(o);
  return d.ok() ? OkStatus() : d.status();
}

TEST(DaemonSecurityTest, AnExposedDaemonNeedsTlsAndTokensOrAllowInsecure) {
  const std::string certs = MakeTestCerts("certs-exposed");
  const std::string tokens = WriteTokenFile(certs, {{"root", "admin", kAdmin}});
  server::DaemonOptions o;
  o.listen = "0.0.0.0:0";
  Status st = StartStatus(o);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("not a loopback address"), std::string::npos) << st.ToString();
  EXPECT_NE(st.message().find("in plaintext and without authentication"), std::string::npos)
      << st.ToString();
  o.tls_cert = certs + "/server.crt";
  o.tls_key = certs + "/server.key";
  st = StartStatus(o);
  EXPECT_NE(st.message().find("--token-file"), std::string::npos) << st.ToString();
  EXPECT_EQ(st.message().find("plaintext"), std::string::npos) << st.ToString();
  o.token_file = tokens;
  EXPECT_TRUE(StartStatus(o).ok());
  server::DaemonOptions plain;
  plain.listen = "0.0.0.0:0";
  plain.allow_insecure = true;
  EXPECT_TRUE(StartStatus(plain).ok());
  server::DaemonOptions page;
  page.listen = "127.0.0.1:0";
  page.http_listen = "0.0.0.0:0";
  st = StartStatus(page);
  EXPECT_NE(st.message().find("the queue page has no login"), std::string::npos) << st.ToString();
}

TEST(DaemonSecurityTest, BadTlsAndTokenFilesFailTheStartNamingTheFile) {
  const std::string certs = MakeTestCerts("certs-bad");
  server::DaemonOptions o;
  o.listen = "127.0.0.1:0";
  o.tls_cert = certs + "/server.crt";
  Status st = StartStatus(o);
  EXPECT_NE(st.message().find("both --tls-cert and --tls-key"), std::string::npos);
  o.tls_key = certs + "/client.key";  // another certificate's key
  st = StartStatus(o);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("client.key: this key does not belong to the certificate"),
            std::string::npos)
      << st.ToString();
  o.tls_key = certs + "/server.crt";  // a certificate where the key should be
  st = StartStatus(o);
  EXPECT_NE(st.message().find("server.crt: holds no PEM private key"), std::string::npos)
      << st.ToString();
  o.tls_key = certs + "/server.key";
  o.tls_cert = certs + "/server.key";
  st = StartStatus(o);
  EXPECT_NE(st.message().find("server.key: holds no PEM certificate"), std::string::npos)
      << st.ToString();
  o.tls_cert = certs + "/missing.crt";
  st = StartStatus(o);
  EXPECT_NE(st.message().find("missing.crt: cannot read the certificate: no such file"),
            std::string::npos)
      << st.ToString();
  server::DaemonOptions t;
  t.listen = "127.0.0.1:0";
  t.token_file = WriteTokenFile(certs + "/t", {{"root", "owner", kAdmin}});
  st = StartStatus(t);
  EXPECT_NE(st.message().find("tokens:2: unknown role 'owner'"), std::string::npos)
      << st.ToString();
}

std::unique_ptr<client::Client> TlsClient(const TestDaemon& d, const std::string& certs,
                                          const std::string& token = "",
                                          const std::string& cert_name = "") {
  client::ClientOptions o;
  o.server = d.address();
  o.max_retries = 0;
  o.backoff_s = 0.05;
  o.deadline_s = 10;
  o.tls = true;
  o.ca_file = certs + "/ca.crt";
  o.token = token;
  if (!cert_name.empty()) {
    o.client_cert_file = certs + "/" + cert_name + ".crt";
    o.client_key_file = certs + "/" + cert_name + ".key";
  }
  auto c = client::Client::Connect(o);
  EXPECT_TRUE(c.ok()) << c.status().ToString();
  return c.ok() ? std::move(*c) : nullptr;
}

server::DaemonOptions Secured(const std::string& certs, const std::string& tokens) {
  server::DaemonOptions o;
  o.tls_cert = certs + "/server.crt";
  o.tls_key = certs + "/server.key";
  o.token_file = tokens;
  return o;
}

TEST(DaemonSecurityTest, TokensAndRolesDecideEveryCall) {
  const std::string certs = MakeTestCerts("certs-roles");
  const std::string tokens = WriteTokenFile(certs, {{"alice", "submit", kAlice},
                                                    {"bob", "submit", kBob},
                                                    {"ro", "read", kReader},
                                                    {"root", "admin", kAdmin}});
  TestDaemon d(Secured(certs, tokens));
  auto alice = TlsClient(d, certs, kAlice);
  auto bob = TlsClient(d, certs, kBob);
  auto reader = TlsClient(d, certs, kReader);
  auto root = TlsClient(d, certs, kAdmin);
  auto nobody = TlsClient(d, certs);
  auto forged = TlsClient(d, certs, "dvt_not-a-token");

  // Health is open; everything else needs a valid token.
  auto health = nobody->Health();
  ASSERT_TRUE(health.ok()) << health.status().ToString();
  EXPECT_EQ(*health, "SERVING");
  for (auto* c : {nobody.get(), forged.get()}) {
    auto caps = c->Capabilities();
    EXPECT_EQ(caps.status().code(), StatusCode::kUnauthenticated);
    EXPECT_NE(caps.status().message().find("missing or invalid credentials"), std::string::npos);
    EXPECT_EQ(c->Upload("some bytes").status().code(), StatusCode::kUnauthenticated);
  }
  // A plaintext client does not get through the TLS port at all.
  auto plain = d.Connect(0);
  EXPECT_EQ(plain->Capabilities().status().code(), StatusCode::kUnavailable);

  const SampleFiles sample = MakeSample(3);
  v1::SubmitRequest req = UploadSample(*alice, sample);
  req.set_request_id("alice-1");
  auto job = alice->Submit(req);
  ASSERT_TRUE(job.ok()) << job.status().ToString();
  EXPECT_EQ(job->submitted_by(), "alice");

  // Another submitter sees nothing of it, not even through a request id it guessed.
  EXPECT_EQ(bob->Get(job->id()).status().code(), StatusCode::kPermissionDenied);
  EXPECT_EQ(bob->Cancel(job->id()).status().code(), StatusCode::kPermissionDenied);
  EXPECT_EQ(bob->Watch(job->id(), nullptr).status().code(), StatusCode::kPermissionDenied);
  v1::SubmitRequest stolen = req;
  auto taken = bob->Submit(stolen);
  EXPECT_EQ(taken.status().code(), StatusCode::kAlreadyExists);
  EXPECT_EQ(taken.status().message().find(job->id()), std::string::npos)
      << taken.status().ToString();
  EXPECT_EQ(bob->List({}).status().code(), StatusCode::kPermissionDenied);
  EXPECT_TRUE(bob->Get("j-0000000000000000").status().code() == StatusCode::kNotFound);

  // The reader reads everything and changes nothing.
  auto seen = reader->Get(job->id());
  ASSERT_TRUE(seen.ok());
  EXPECT_EQ(seen->submitted_by(), "alice");
  auto listed = reader->List({});
  ASSERT_TRUE(listed.ok());
  EXPECT_EQ(listed->jobs_size(), 1);
  EXPECT_EQ(reader->Upload("other bytes").status().code(), StatusCode::kPermissionDenied);
  EXPECT_EQ(reader->Cancel(job->id()).status().code(), StatusCode::kPermissionDenied);

  // The submitter follows and fetches its own job; the admin may cancel anyone's.
  auto done = alice->Watch(job->id(), nullptr);
  ASSERT_TRUE(done.ok()) << done.status().ToString();
  EXPECT_EQ(done->state(), v1::SUCCEEDED);
  auto files = alice->FetchOutputs(*done, TempPath("alice-fetch"));
  ASSERT_TRUE(files.ok()) << files.status().ToString();
  auto again = alice->Submit(req);  // the same request id and request: the same job
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->id(), job->id());
  v1::SubmitRequest fresh = req;
  fresh.set_request_id("alice-2");
  fresh.set_skip_cache_lookup(true);
  auto second = alice->Submit(fresh);
  ASSERT_TRUE(second.ok());
  auto cancelled = root->Cancel(second->id());
  ASSERT_TRUE(cancelled.ok()) << cancelled.status().ToString();
}

TEST(DaemonSecurityTest, ReloadTakesANewTokenFileAndKeepsTheOldOnAnError) {
  const std::string certs = MakeTestCerts("certs-reload");
  const std::string tokens = WriteTokenFile(certs, {{"alice", "submit", kAlice}});
  TestDaemon d(Secured(certs, tokens));
  auto alice = TlsClient(d, certs, kAlice);
  auto bob = TlsClient(d, certs, kBob);
  EXPECT_TRUE(alice->Capabilities().ok());
  EXPECT_EQ(bob->Capabilities().status().code(), StatusCode::kUnauthenticated);
  WriteTokenFile(certs, {{"bob", "submit", kBob}});
  ASSERT_TRUE(d.daemon().Reload().ok());
  EXPECT_TRUE(bob->Capabilities().ok());
  EXPECT_EQ(alice->Capabilities().status().code(), StatusCode::kUnauthenticated);  // revoked
  {
    std::ofstream broken(tokens, std::ios::app);
    broken << "carol superuser sha256:" << std::string(64, '0') << "\n";
  }
  const Status st = d.daemon().Reload();
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("unknown role 'superuser'"), std::string::npos) << st.ToString();
  EXPECT_TRUE(bob->Capabilities().ok());  // the served tokens stayed
}

// A certificate rotated under an open stream: new connections get the new certificate within
// a few seconds, the stream opened before goes on to its end, a bad new set is refused.
TEST(DaemonSecurityTest, ReloadRotatesTheCertificateWithoutDroppingOpenStreams) {
  const std::string old_certs = MakeTestCerts("certs-rotate-old");
  const std::string new_certs = MakeTestCerts("certs-rotate-new");  // another CA
  const std::string live = TempPath("certs-rotate-live");
  std::filesystem::remove_all(live);
  std::filesystem::create_directories(live);
  const auto install = [&](const std::string& from) {
    for (const char* f : {"server.crt", "server.key"}) {
      std::filesystem::copy_file(from + "/" + f, live + "/" + f,
                                 std::filesystem::copy_options::overwrite_existing);
    }
  };
  install(old_certs);
  const std::string tokens = WriteTokenFile(live, {{"alice", "submit", kAlice}});
  server::DaemonOptions o = Secured(live, tokens);
  struct Hold {
    std::mutex mu;
    std::condition_variable cv;
    bool entered = false, open = false;
  };
  auto hold = std::make_shared<Hold>();
  o.before_attempt = [hold](const std::string&, int, const CancelToken& cancel) {
    std::unique_lock<std::mutex> lock(hold->mu);
    hold->entered = true;
    hold->cv.notify_all();
    while (!hold->open && !cancel.cancelled())
      hold->cv.wait_for(lock, std::chrono::milliseconds(10));
    return OkStatus();
  };
  TestDaemon d(o);
  auto before = TlsClient(d, old_certs, kAlice);
  auto job = before->Submit(UploadSample(*before, MakeSample(4)));
  ASSERT_TRUE(job.ok()) << job.status().ToString();
  {
    std::unique_lock<std::mutex> lock(hold->mu);
    ASSERT_TRUE(hold->cv.wait_for(lock, std::chrono::seconds(10), [&] { return hold->entered; }));
  }
  std::vector<v1::JobState> states;
  std::thread watcher([&] {
    auto last = before->Watch(job->id(), [&](const v1::Job& j) { states.push_back(j.state()); });
    EXPECT_TRUE(last.ok()) << last.status().ToString();
    if (last.ok()) states.push_back(last->state());
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // the stream is open

  // A key of another certificate is refused, the served set stays.
  std::filesystem::copy_file(new_certs + "/server.key", live + "/server.key",
                             std::filesystem::copy_options::overwrite_existing);
  EXPECT_NE(d.daemon().Reload().message().find("does not belong"), std::string::npos);
  install(new_certs);
  ASSERT_TRUE(d.daemon().Reload().ok());
  bool rotated = false;
  for (int i = 0; i < 100 && !rotated; ++i) {  // the file watcher reads every second
    rotated = TlsClient(d, new_certs, kAlice)->Capabilities().ok();
    if (!rotated) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  EXPECT_TRUE(rotated);
  EXPECT_EQ(TlsClient(d, old_certs, kAlice)->Capabilities().status().code(),
            StatusCode::kUnavailable);  // the old CA does not vouch for the new certificate
  {
    std::lock_guard<std::mutex> lock(hold->mu);
    hold->open = true;
    hold->cv.notify_all();
  }
  watcher.join();
  ASSERT_FALSE(states.empty());
  EXPECT_EQ(states.back(), v1::SUCCEEDED);
}

TEST(DaemonSecurityTest, MutualTlsNeedsAClientCertificateAndNamesTheSubmitter) {
  const std::string certs = MakeTestCerts("certs-mtls");
  server::DaemonOptions o;
  o.tls_cert = certs + "/server.crt";
  o.tls_key = certs + "/server.key";
  o.tls_client_ca = certs + "/ca.crt";
  o.health_listen = "127.0.0.1:0";
  TestDaemon d(o);
  EXPECT_EQ(TlsClient(d, certs)->Capabilities().status().code(), StatusCode::kUnavailable);
  auto station = TlsClient(d, certs, "", "client");
  auto job = station->Submit(UploadSample(*station, MakeSample(5)));
  ASSERT_TRUE(job.ok()) << job.status().ToString();
  EXPECT_EQ(job->submitted_by(), "station-1");  // the certificate's common name
  // Health for the probes in plaintext on its own port, and only health there.
  ASSERT_GT(d.daemon().health_port(), 0);
  auto probe = ConnectTo(d.daemon().health_port());
  auto health = probe->Health();
  ASSERT_TRUE(health.ok()) << health.status().ToString();
  EXPECT_EQ(*health, "SERVING");
  EXPECT_EQ(probe->Health(server::kLivenessService).value(), "SERVING");
  EXPECT_EQ(probe->Capabilities().status().code(), StatusCode::kUnimplemented);
  EXPECT_TRUE(station->Watch(job->id(), nullptr).ok());
}

}  // namespace
}  // namespace deltavol::testing
