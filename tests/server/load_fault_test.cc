// Load and faults against a real deltavold process on loopback, bounded in count and time:
// 100 clients submitting 300 jobs with deduplicated uploads, an upload through a relay that
// resets the connection every 8 MiB, SIGTERM with streams open and jobs running, and a poison
// input that must not block the queue.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <map>
#include <mutex>
#include <set>
#include <thread>
#include <vector>

#include "digest/digest.h"
#include "server/daemon_process.h"
#include "server/server_support.h"

namespace deltavol::testing {
namespace {

using Clock = std::chrono::steady_clock;

// A small job (20 mm cylinder, 0.5 mm ray spacing: ~0.2 s).
SampleFiles SmallSample(uint32_t seed) { return MakeSample(seed, "cylinder", 0.5); }

std::unique_ptr<client::Client> Client(int port, int retries = 10) {
  client::ClientOptions o;
  o.server = "127.0.0.1:" + std::to_string(port);
  o.max_retries = retries;
  o.backoff_s = 0.05;
  o.deadline_s = 120;
  auto c = client::Client::Connect(o);
  EXPECT_TRUE(c.ok()) << c.status().ToString();
  return c.ok() ? std::move(*c) : nullptr;
}

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(p * static_cast<double>(v.size())))];
}

TEST(LoadTest, AHundredClientsSubmitThreeHundredJobsThatAllMatchTheLocalRun) {
  const std::string dir = TempPath("deltavold-load");
  std::filesystem::remove_all(dir);
  DaemonProcess d({DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir", dir, "--workers", "2",
                   "--job-threads", "1", "--max-uploads-per-client", "16"});
  const int port = d.Port();
  // Three parts; every client takes one and submits it three times in a row, each waited.
  std::vector<SampleFiles> samples;
  std::vector<std::string> local;
  for (uint32_t seed : {61, 62, 63}) {
    samples.push_back(SmallSample(seed));
    local.push_back(digest::ToString(digest::DigestOf(LocalDelta(samples.back()))));
  }
  constexpr int kClients = 100, kJobsEach = 3;
  std::atomic<int> stored{0}, succeeded{0}, matched{0}, errors{0};
  std::mutex mu;
  std::vector<double> submit_s;
  std::string first_error;
  const auto t0 = Clock::now();
  std::vector<std::thread> clients;
  for (int k = 0; k < kClients; ++k) {
    clients.emplace_back([&, k] {
      auto c = Client(port);
      const int part = k % 3;
      for (int j = 0; j < kJobsEach; ++j) {
        const auto t = Clock::now();
        v1::SubmitRequest req;
        bool up_mesh = false, up_scan = false;
        auto mesh = c->Upload(samples[part].ref_stl, nullptr, &up_mesh);
        auto scan = c->Upload(samples[part].scan_ply, nullptr, &up_scan);
        StatusOr<v1::Job> job = mesh.ok() ? scan.status() : mesh.status();
        if (mesh.ok() && scan.ok()) {
          *req.mutable_mesh() = *mesh;
          *req.mutable_scan() = *scan;
          req.set_mesh_name("ref.stl");
          req.set_scan_name("scan.ply");
          (*req.mutable_labels())["client"] = std::to_string(k);
          job = c->Submit(req);
        }
        const double took = std::chrono::duration<double>(Clock::now() - t).count();
        stored += up_mesh + up_scan;
        if (job.ok()) job = c->Watch(job->id(), nullptr);
        std::lock_guard<std::mutex> lock(mu);
        submit_s.push_back(took);
        if (!job.ok()) {
          ++errors;
          if (first_error.empty()) first_error = job.status().ToString();
          continue;
        }
        if (job->state() != v1::SUCCEEDED) {
          ++errors;
          if (first_error.empty()) first_error = job->error().message();
          continue;
        }
        ++succeeded;
        if (digest::ToString(job->result().outputs(0).digest()) == local[part]) ++matched;
      }
    });
  }
  for (auto& t : clients) t.join();
  const double wall = std::chrono::duration<double>(Clock::now() - t0).count();
  EXPECT_EQ(errors.load(), 0) << first_error;
  EXPECT_EQ(succeeded.load(), kClients * kJobsEach);
  EXPECT_EQ(matched.load(), kClients * kJobsEach);  // delta.stl byte for byte as the local run
  std::set<std::string> distinct;                   // the parts share their CAD mesh
  for (const auto& s : samples) distinct.insert({s.ref_stl, s.scan_ply});
  EXPECT_EQ(stored.load(), static_cast<int>(distinct.size()))
      << "each distinct input blob stored by exactly one upload";
  std::printf(
      "{\"clients\": %d, \"jobs\": %d, \"wall_s\": %.2f, \"jobs_per_s\": %.1f, "
      "\"submit_p50_s\": %.3f, \"submit_p99_s\": %.3f}\n",
      kClients, kClients * kJobsEach, wall, kClients * kJobsEach / wall, Percentile(submit_s, 0.5),
      Percentile(submit_s, 0.99));
  d.Kill(SIGTERM);
  EXPECT_EQ(d.Wait(), 0) << d.Log();
  std::filesystem::remove_all(dir);
}

// A TCP relay on loopback that resets every connection after `reset_after` bytes from the
// client (SO_LINGER 0: an RST, as a broken proxy or network would).
class ResettingRelay {
 public:
  ResettingRelay(int target_port, int64_t reset_after)
      : target_(target_port), reset_after_(reset_after) {
    listen_fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    EXPECT_EQ(::bind(listen_fd_, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
    EXPECT_EQ(::listen(listen_fd_, 16), 0);
    socklen_t len = sizeof a;
    ::getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&a), &len);
    port_ = ntohs(a.sin_port);
    acceptor_ = std::thread([this] { Accept(); });
  }
  ~ResettingRelay() {
    stop_ = true;
    ::shutdown(listen_fd_, SHUT_RDWR);
    ::close(listen_fd_);
    acceptor_.join();
    for (auto& t : pipes_) t.join();
  }
  int port() const { return port_; }
  int resets() const { return resets_; }

 private:
  void Accept() {
    while (!stop_) {
      const int client = ::accept(listen_fd_, nullptr, nullptr);
      if (client < 0) return;
      const int server = ::socket(AF_INET, SOCK_STREAM, 0);
      sockaddr_in a{};
      a.sin_family = AF_INET;
      a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
      a.sin_port = htons(static_cast<uint16_t>(target_));
      if (::connect(server, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
        ::close(client);
        ::close(server);
        continue;
      }
      auto conn = std::make_shared<Conn>(client, server);
      pipes_.emplace_back([this, conn] { Pump(conn, true); });
      pipes_.emplace_back([this, conn] { Pump(conn, false); });
    }
  }
  struct Conn {
    Conn(int c, int s) : client(c), server(s) {}
    ~Conn() {
      ::close(client);
      ::close(server);
    }
    int client, server;
    std::atomic<bool> closed{false};
    int64_t upstream = 0;
  };
  void Pump(const std::shared_ptr<Conn>& c, bool up) {
    const int from = up ? c->client : c->server, to = up ? c->server : c->client;
    char buf[64 << 10];
    while (!c->closed) {
      const ssize_t n = ::recv(from, buf, sizeof buf, 0);
      if (n <= 0) break;
      if (up && (c->upstream += n) > reset_after_) {
        ++resets_;
        break;
      }
      if (::send(to, buf, static_cast<size_t>(n), MSG_NOSIGNAL) != n) break;
    }
    if (!c->closed.exchange(true)) {
      const linger hard{1, 0};
      for (int fd : {c->client, c->server}) {
        ::setsockopt(fd, SOL_SOCKET, SO_LINGER, &hard, sizeof hard);
        ::shutdown(fd, SHUT_RDWR);
      }
    }
  }

  int target_, port_ = 0, listen_fd_ = -1;
  const int64_t reset_after_;
  std::atomic<bool> stop_{false};
  std::atomic<int> resets_{0};
  std::thread acceptor_;
  std::vector<std::thread> pipes_;
};

TEST(FaultTest, AnUploadResumesThroughARelayThatResetsEvery8MiB) {
  const std::string dir = TempPath("deltavold-relay");
  std::filesystem::remove_all(dir);
  DaemonProcess d({DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir", dir});
  const int port = d.Port();
  ResettingRelay relay(port, 8 << 20);
  for (const size_t size : {size_t{10} << 20, size_t{20} << 20}) {  // digest first / digest last
    const std::string data = RandomBytes(size, static_cast<uint32_t>(size));
    auto through = Client(relay.port(), 30);
    const int before = relay.resets();
    auto d1 = through->Upload(data);
    ASSERT_TRUE(d1.ok()) << d1.status().ToString();
    EXPECT_GE(relay.resets() - before, static_cast<int>(size / (8 << 20)) - 1);
    auto direct = Client(port);
    EXPECT_EQ(direct->Read(*d1).value(), data);  // whole and verified
  }
  std::printf("relay resets: %d\n", relay.resets());
  d.Kill(SIGTERM);
  EXPECT_EQ(d.Wait(), 0) << d.Log();
  std::filesystem::remove_all(dir);
}

// SIGTERM with Watch streams open, an upload streaming and jobs running: the daemon exits 0
// within its drain time plus a few seconds; every client call ends with a status (no hang);
// after a restart every job finishes SUCCEEDED, none lost.
TEST(FaultTest, SigtermUnderLoadDrainsAndLosesNoJob) {
  const std::string dir = TempPath("deltavold-sigterm");
  std::filesystem::remove_all(dir);
  std::vector<std::string> ids;
  {
    DaemonProcess d({DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir", dir, "--workers", "2",
                     "--job-threads", "1", "--drain-timeout", "2"});
    const int port = d.Port();
    auto c = Client(port);
    std::vector<v1::SubmitRequest> reqs;
    for (uint32_t seed = 70; seed < 76; ++seed) {
      reqs.push_back(UploadSample(*c, MakeSample(seed, "cylinder", 0.15)));  // ~1-2 s each
    }
    for (const auto& req : reqs) {
      auto job = c->Submit(req);
      ASSERT_TRUE(job.ok()) << job.status().ToString();
      ids.push_back(job->id());
    }
    bool running = false;
    for (int i = 0; i < 2000 && !running; ++i) {
      for (const std::string& id : ids) running = running || c->Get(id)->state() == v1::RUNNING;
      if (!running) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    ASSERT_TRUE(running);
    std::atomic<int> ended{0};
    std::vector<std::thread> streams;
    for (const std::string& id : ids) {
      streams.emplace_back([&, id] {
        auto w = Client(port, 0);
        (void)w->Watch(id, nullptr);  // SUCCEEDED, or UNAVAILABLE at the shutdown
        ++ended;
      });
    }
    streams.emplace_back([&] {
      auto u = Client(port, 0);
      (void)u->Upload(RandomBytes(200 << 20, 5));  // streaming when the signal comes
      ++ended;
    });
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    const auto t0 = Clock::now();
    d.Kill(SIGTERM);
    EXPECT_EQ(d.Wait(), 0) << d.Log();
    const double stop_s = std::chrono::duration<double>(Clock::now() - t0).count();
    EXPECT_LT(stop_s, 2 + 5.0) << "drain 2 s + shutdown";
    for (auto& t : streams) t.join();
    EXPECT_EQ(ended.load(), static_cast<int>(ids.size()) + 1);
    std::printf("stopped in %.2f s\n", stop_s);
  }
  DaemonProcess d({DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir", dir, "--workers", "2",
                   "--job-threads", "1"});
  auto c = Client(d.Port());
  for (const std::string& id : ids) {
    auto job = c->Watch(id, nullptr);
    ASSERT_TRUE(job.ok()) << job.status().ToString();
    EXPECT_EQ(job->state(), v1::SUCCEEDED) << id << ": " << job->error().message();
  }
  d.Kill(SIGTERM);
  EXPECT_EQ(d.Wait(), 0);
  std::filesystem::remove_all(dir);
}

// A poison input that kills the daemon whenever it runs goes to FAILED with its reason after
// --max-attempts, and the job queued behind it runs (the queue is not blocked).
TEST(FaultTest, APoisonJobIsDeadLetteredAndTheQueueGoesOn) {
  const std::string dir = TempPath("deltavold-poison-queue");
  std::filesystem::remove_all(dir);
  const SampleFiles poison = MakeSample(81, "cylinder", 0.2);
  const SampleFiles next = SmallSample(82);
  std::string poison_id, next_id;
  for (int attempt = 1; attempt <= 2; ++attempt) {
    DaemonProcess d({DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir", dir, "--workers", "1",
                     "--max-attempts", "2"});
    auto c = Client(d.Port());
    if (attempt == 1) {
      v1::SubmitRequest req = UploadSample(*c, poison);
      req.set_priority(5);  // runs first
      auto p = c->Submit(req);
      ASSERT_TRUE(p.ok());
      poison_id = p->id();
      auto n = c->Submit(UploadSample(*c, next));
      ASSERT_TRUE(n.ok());
      next_id = n->id();
    }
    bool running = false;
    for (int i = 0; i < 4000 && !running; ++i) {
      auto j = c->Get(poison_id);
      running = j.ok() && j->state() == v1::RUNNING && j->attempt() == attempt;
      if (!running) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    ASSERT_TRUE(running) << "attempt " << attempt;
    d.Kill(SIGKILL);  // as a crash in the worker would
    d.Wait();
  }
  DaemonProcess d({DELTAVOLD_BIN, "--listen", "127.0.0.1:0", "--data-dir", dir, "--workers", "1",
                   "--max-attempts", "2"});
  auto c = Client(d.Port());
  auto p = c->Get(poison_id);
  ASSERT_TRUE(p.ok());
  EXPECT_EQ(p->state(), v1::FAILED);
  EXPECT_NE(p->error().message().find("stopped 2 times"), std::string::npos)
      << p->error().message();
  auto n = c->Watch(next_id, nullptr);
  ASSERT_TRUE(n.ok());
  EXPECT_EQ(n->state(), v1::SUCCEEDED);
  d.Kill(SIGTERM);
  EXPECT_EQ(d.Wait(), 0);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace deltavol::testing
