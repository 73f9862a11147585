// Jobs RPCs against an in-process deltavold: Submit (validation, missing blobs, idempotency,
// result cache, queue full, draining), Get, Watch, Cancel (queued, running), List, Capabilities,
// health; timeouts, retries and restarts. Results are compared with the local pipeline.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <condition_variable>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <thread>

#include "deltavol/v1/jobs.grpc.pb.h"
#include "digest/digest.h"
#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"
#include "pipeline/repair.h"
#include "server/server_support.h"
#include "support/shapes.h"

namespace deltavol::testing {
namespace {

using Clock = std::chrono::steady_clock;

// Holds jobs RUNNING (before their real work) until opened, or until the job is cancelled.
class Gate {
 public:
  // The hook shares the gate's state, so a worker still inside it when the test body ends (and
  // the Gate goes out of scope before the fixture stops the daemon) never touches a dead mutex.
  server::DaemonOptions Install(server::DaemonOptions o = {}) {
    o.before_attempt = [s = s_](const std::string& id, int, const CancelToken& cancel) {
      std::unique_lock<std::mutex> lock(s->mu);
      s->entered.insert(id);
      s->cv.notify_all();
      while (!s->open && !cancel.cancelled()) s->cv.wait_for(lock, std::chrono::milliseconds(10));
      return OkStatus();
    };
    return o;
  }
  void Open() {
    std::lock_guard<std::mutex> lock(s_->mu);
    s_->open = true;
    s_->cv.notify_all();
  }
  // Waits until job `id` is held (10 s at most).
  bool WaitEntered(const std::string& id) {
    std::unique_lock<std::mutex> lock(s_->mu);
    return s_->cv.wait_for(lock, std::chrono::seconds(10),
                           [&] { return s_->entered.count(id) > 0; });
  }

 private:
  struct State {
    std::mutex mu;
    std::condition_variable cv;
    bool open = false;
    std::set<std::string> entered;
  };
  std::shared_ptr<State> s_ = std::make_shared<State>();
};

v1::Job WaitFinished(client::Client& c, const std::string& id) {
  auto job = c.Watch(id, nullptr);
  EXPECT_TRUE(job.ok()) << job.status().ToString();
  return job.ok() ? *job : v1::Job();
}

// google.rpc detail of a failed call.
template <typename Detail>
bool Unpack(const grpc::Status& st, Detail* out) {
  google::rpc::Status s;
  if (!s.ParseFromString(st.error_details())) return false;
  for (const auto& any : s.details()) {
    if (any.UnpackTo(out)) return true;
  }
  return false;
}

class JobsRpcTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    sample_ = new SampleFiles(MakeSample(11));
    other_ = new SampleFiles(MakeSample(12));
  }
  static void TearDownTestSuite() {
    delete sample_;
    delete other_;
  }
  void Start(server::DaemonOptions o = {}, const std::string& dir = "") {
    daemon_ = std::make_unique<TestDaemon>(std::move(o), dir);
    client_ = daemon_->Connect();
    channel_ = grpc::CreateChannel(daemon_->address(), grpc::InsecureChannelCredentials());
    stub_ = v1::Jobs::NewStub(channel_);
  }
  grpc::Status RawSubmit(const v1::SubmitRequest& req, v1::Job* job) {
    grpc::ClientContext ctx;
    return stub_->Submit(&ctx, req, job);
  }

  static SampleFiles* sample_;
  static SampleFiles* other_;
  std::unique_ptr<TestDaemon> daemon_;
  std::unique_ptr<client::Client> client_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::Jobs::Stub> stub_;
};
SampleFiles* JobsRpcTest::sample_ = nullptr;
SampleFiles* JobsRpcTest::other_ = nullptr;

// The same job run locally (what `deltavol run` does).
pipeline::RepairOutput LocalRun(const SampleFiles& f, int threads, bool all_outputs = false) {
  pipeline::PipelineSettings s;
  s.threads = threads;
  s.outputs.threemf = s.outputs.deviation_ply = all_outputs;
  auto mesh = pipeline::PrepareMesh(f.ref_stl, "ref.stl", io::MeshFormat::kAuto, {}, s.weld);
  EXPECT_TRUE(mesh.ok());
  auto scan = pipeline::PrepareScan(f.scan_ply, "scan.ply", io::CloudFormat::kAuto, {});
  EXPECT_TRUE(scan.ok());
  auto out = pipeline::RunRepair(**mesh, *scan, s, std::nullopt, nullptr, nullptr);
  EXPECT_TRUE(out.ok()) << out.status().ToString();
  return std::move(*out);
}

TEST_F(JobsRpcTest, JobMatchesTheLocalRunWithOneAndTwoThreads) {
  Start();
  const pipeline::RepairOutput local = LocalRun(*sample_, 2);
  ASSERT_GE(local.result.regions.size(), 1u);
  for (int threads : {1, 2}) {
    v1::SubmitRequest req = UploadSample(*client_, *sample_);
    req.mutable_settings()->set_threads(threads);
    req.set_skip_cache_lookup(true);
    auto job = client_->Submit(req);
    ASSERT_TRUE(job.ok()) << job.status().ToString();
    EXPECT_TRUE(job->state() == v1::QUEUED || job->state() == v1::RUNNING);
    std::vector<v1::JobState> seen;
    auto done = client_->Watch(job->id(), [&](const v1::Job& j) { seen.push_back(j.state()); });
    ASSERT_TRUE(done.ok());
    ASSERT_EQ(done->state(), v1::SUCCEEDED) << done->error().message();
    EXPECT_EQ(seen.back(), v1::SUCCEEDED);
    EXPECT_EQ(done->attempt(), 1);
    EXPECT_DOUBLE_EQ(done->result().total_volume_mm3(), local.result.total_volume_mm3);
    EXPECT_EQ(done->result().regions(), static_cast<int>(local.result.regions.size()));
    ASSERT_EQ(done->result().outputs_size(), static_cast<int>(local.files.size()) + 1);
    for (size_t i = 0; i < local.files.size(); ++i) {
      const auto& o = done->result().outputs(static_cast<int>(i));
      EXPECT_EQ(o.name(), local.files[i].name);
      auto bytes = client_->Read(o.digest());
      ASSERT_TRUE(bytes.ok());
      EXPECT_EQ(*bytes, local.files[i].bytes) << o.name() << " differs from the local run";
    }
    EXPECT_EQ(done->result().outputs(done->result().outputs_size() - 1).name(), "report.json");
    EXPECT_NE(done->result().report_json().find("\"total_volume_mm3\""), std::string::npos);
  }
}

// The outputs beyond the STLs come from the daemon too, with the local run's bytes.
TEST_F(JobsRpcTest, ThreeMfAndTheDeviationMapAreJobOutputs) {
  Start();
  const pipeline::RepairOutput local = LocalRun(*sample_, 2, true);
  v1::SubmitRequest req = UploadSample(*client_, *sample_);
  req.mutable_settings()->mutable_outputs()->set_threemf(true);
  req.mutable_settings()->mutable_outputs()->set_deviation_ply(true);
  auto job = client_->Submit(req);
  ASSERT_TRUE(job.ok()) << job.status().ToString();
  auto done = client_->Watch(job->id(), nullptr);
  ASSERT_TRUE(done.ok());
  ASSERT_EQ(done->state(), v1::SUCCEEDED) << done->error().message();
  std::map<std::string, v1::Digest> outputs;
  for (const auto& o : done->result().outputs()) outputs[o.name()] = o.digest();
  for (const char* name : {"delta.3mf", "deviation.ply"}) {
    ASSERT_TRUE(outputs.count(name)) << name;
    const pipeline::OutputFile* want = nullptr;
    for (const auto& f : local.files) want = f.name == name ? &f : want;
    ASSERT_NE(want, nullptr);
    auto bytes = client_->Read(outputs[name]);
    ASSERT_TRUE(bytes.ok());
    EXPECT_TRUE(*bytes == want->bytes) << name << " differs from the local run";
  }
}

TEST_F(JobsRpcTest, TwoWorkersRunJobsAtOnceWithTheSameResults) {
  Gate gate;
  server::DaemonOptions o = gate.Install();
  o.workers = 2;
  o.job_threads = 1;  // one arena of one thread per job: the two jobs truly overlap
  Start(o);
  const pipeline::RepairOutput a_local = LocalRun(*sample_, 1), b_local = LocalRun(*other_, 1);
  v1::SubmitRequest a = UploadSample(*client_, *sample_), b = UploadSample(*client_, *other_);
  auto ja = client_->Submit(a), jb = client_->Submit(b);
  ASSERT_TRUE(ja.ok() && jb.ok());
  // Both are held RUNNING at the same time, then released together.
  ASSERT_TRUE(gate.WaitEntered(ja->id()));
  ASSERT_TRUE(gate.WaitEntered(jb->id()));
  EXPECT_EQ(client_->Get(ja->id())->state(), v1::RUNNING);
  EXPECT_EQ(client_->Get(jb->id())->state(), v1::RUNNING);
  gate.Open();
  const v1::Job da = WaitFinished(*client_, ja->id()), db = WaitFinished(*client_, jb->id());
  ASSERT_EQ(da.state(), v1::SUCCEEDED);
  ASSERT_EQ(db.state(), v1::SUCCEEDED);
  EXPECT_EQ(*client_->Read(da.result().outputs(0).digest()), a_local.files[0].bytes);
  EXPECT_EQ(*client_->Read(db.result().outputs(0).digest()), b_local.files[0].bytes);
}

TEST_F(JobsRpcTest, ResultCacheAndBvhCache) {
  Start();
  v1::SubmitRequest req = UploadSample(*client_, *sample_);
  auto first = client_->Submit(req);
  ASSERT_TRUE(first.ok());
  const v1::Job a = WaitFinished(*client_, first->id());
  ASSERT_EQ(a.state(), v1::SUCCEEDED);
  EXPECT_FALSE(a.mesh_cache_hit());

  auto again = client_->Submit(req);  // identical work: answered from the cache at once
  ASSERT_TRUE(again.ok());
  EXPECT_NE(again->id(), a.id());
  EXPECT_EQ(again->state(), v1::SUCCEEDED);
  EXPECT_TRUE(again->cached());
  EXPECT_EQ(again->cached_from(), a.id());
  EXPECT_EQ(again->result().total_volume_mm3(), a.result().total_volume_mm3());

  req.mutable_settings()->set_threads(1);  // threads are not part of the key
  auto threads = client_->Submit(req);
  EXPECT_TRUE(threads->cached());

  req.mutable_settings()->mutable_damage()->set_high_sigmas(7);  // different settings: runs
  auto other = client_->Submit(req);
  ASSERT_TRUE(other.ok());
  EXPECT_FALSE(other->cached());
  const v1::Job b = WaitFinished(*client_, other->id());
  EXPECT_EQ(b.state(), v1::SUCCEEDED);
  EXPECT_TRUE(b.mesh_cache_hit());  // same reference mesh: BVH reused

  req.set_skip_cache_lookup(true);
  auto forced = client_->Submit(req);
  EXPECT_FALSE(forced->cached());
  EXPECT_EQ(WaitFinished(*client_, forced->id()).state(), v1::SUCCEEDED);
}

TEST_F(JobsRpcTest, IdempotentSubmitWithRequestId) {
  Start();
  v1::SubmitRequest req = UploadSample(*client_, *sample_);
  req.set_request_id("station-2/order-4711/part-1");
  (*req.mutable_labels())["part_id"] = "P-1";
  auto a = client_->Submit(req);
  auto b = client_->Submit(req);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->id(), b->id());
  v1::ListJobsRequest list;
  (*list.mutable_labels())["part_id"] = "P-1";
  EXPECT_EQ(client_->List(list)->jobs_size(), 1);
  req.set_priority(5);  // same id, different request
  v1::Job j;
  EXPECT_EQ(RawSubmit(req, &j).error_code(), grpc::StatusCode::ALREADY_EXISTS);
  WaitFinished(*client_, a->id());
}

TEST_F(JobsRpcTest, MissingBlobsAreListed) {
  Start();
  v1::SubmitRequest req;
  auto mesh = client_->Upload(sample_->ref_stl);
  *req.mutable_mesh() = *mesh;
  *req.mutable_scan() = digest::DigestOf(other_->scan_ply);  // never uploaded
  v1::Job j;
  grpc::Status st = RawSubmit(req, &j);
  ASSERT_EQ(st.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  google::rpc::PreconditionFailure pf;
  ASSERT_TRUE(Unpack(st, &pf));
  ASSERT_EQ(pf.violations_size(), 1);
  EXPECT_EQ(pf.violations(0).type(), "MISSING");
  EXPECT_EQ(pf.violations(0).subject(), "blobs/" + digest::ToString(req.scan()));
}

TEST_F(JobsRpcTest, BadRequestsAreInvalidArguments) {
  Start();
  const v1::SubmitRequest good = UploadSample(*client_, *sample_);
  v1::Job j;
  auto expect_invalid = [&](v1::SubmitRequest req, const std::string& needle) {
    grpc::Status st = RawSubmit(req, &j);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << needle;
    EXPECT_NE(st.error_message().find(needle), std::string::npos) << st.error_message();
  };
  v1::SubmitRequest r = good;
  r.mutable_settings()->mutable_damage()->set_low_fraction(2);
  expect_invalid(r, "damage.low_fraction");
  r = good;
  r.mutable_settings()->mutable_offset()->set_method(static_cast<v1::OffsetMethod>(42));
  expect_invalid(r, "offset.method");
  r = good;
  r.set_mesh_format("step");
  expect_invalid(r, "step");
  r = good;
  for (int i = 0; i < 16; ++i) r.add_initial_transform(i == 0 ? 2.0 : (i % 5 == 0 ? 1.0 : 0.0));
  expect_invalid(r, "rigid");
  r = good;
  r.set_priority(1000);
  expect_invalid(r, "priority");
  r = good;
  (*r.mutable_labels())["Bad Key"] = "x";
  expect_invalid(r, "label");
  r = good;
  r.mutable_mesh()->set_hash("abc");
  expect_invalid(r, "64 lowercase hex");
  r = good;
  r.set_timeout_seconds(10'000'000'000);  // past the clock's range as a deadline
  expect_invalid(r, "timeout_seconds");
  r = good;
  r.set_timeout_seconds(-1);
  expect_invalid(r, "timeout_seconds");
  // Accepted at Submit, it used to fail the job when Segment refused it.
  r = good;
  r.mutable_settings()->mutable_damage()->set_min_threshold_mm(0);
  expect_invalid(r, "damage.min_threshold_mm");
}

TEST_F(JobsRpcTest, CancelQueuedAndRunningJobs) {
  Gate gate;
  server::DaemonOptions o = gate.Install();
  o.workers = 1;
  Start(o);
  v1::SubmitRequest req = UploadSample(*client_, *sample_);
  req.set_skip_cache_lookup(true);
  auto running = client_->Submit(req);
  ASSERT_TRUE(gate.WaitEntered(running->id()));
  auto queued = client_->Submit(req);
  ASSERT_EQ(client_->Get(queued->id())->state(), v1::QUEUED);

  auto c1 = client_->Cancel(queued->id());
  ASSERT_TRUE(c1.ok());
  EXPECT_EQ(c1->state(), v1::CANCELLED);  // at once

  const auto t0 = Clock::now();
  auto c2 = client_->Cancel(running->id());
  ASSERT_TRUE(c2.ok());
  const v1::Job done = WaitFinished(*client_, running->id());
  EXPECT_EQ(done.state(), v1::CANCELLED);
  EXPECT_EQ(done.error().code(), static_cast<int>(grpc::StatusCode::CANCELLED));
  EXPECT_LT(std::chrono::duration<double>(Clock::now() - t0).count(), 5.0);
  // Cancelling a finished job changes nothing.
  EXPECT_EQ(client_->Cancel(running->id())->state(), v1::CANCELLED);
  EXPECT_EQ(client_->Cancel("j-0000000000000000").status().code(), StatusCode::kNotFound);
}

TEST_F(JobsRpcTest, FullQueueIsResourceExhaustedWithRetryInfo) {
  Gate gate;
  server::DaemonOptions o = gate.Install();
  o.workers = 1;
  o.max_queued = 1;
  Start(o);
  v1::SubmitRequest req = UploadSample(*client_, *sample_);
  req.set_skip_cache_lookup(true);
  auto a = client_->Submit(req);
  ASSERT_TRUE(gate.WaitEntered(a->id()));
  ASSERT_TRUE(client_->Submit(req).ok());  // queued: the queue is now full
  v1::Job j;
  grpc::Status st = RawSubmit(req, &j);
  ASSERT_EQ(st.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  google::rpc::RetryInfo retry;
  ASSERT_TRUE(Unpack(st, &retry));
  EXPECT_GT(retry.retry_delay().seconds(), 0);
  gate.Open();
}

TEST_F(JobsRpcTest, TimeoutFailsTheJobWithDeadlineExceeded) {
  Gate gate;  // never opened: the job waits until the watchdog cancels it
  Start(gate.Install());
  v1::SubmitRequest req = UploadSample(*client_, *sample_);
  req.set_timeout_seconds(1);
  auto job = client_->Submit(req);
  const v1::Job done = WaitFinished(*client_, job->id());
  EXPECT_EQ(done.state(), v1::FAILED);
  EXPECT_EQ(done.error().code(), static_cast<int>(grpc::StatusCode::DEADLINE_EXCEEDED));
}

TEST_F(JobsRpcTest, TransientFailuresAreRetriedThenKept) {
  server::DaemonOptions o;
  o.max_attempts = 2;
  o.before_attempt = [](const std::string&, int attempt, const CancelToken&) {
    return attempt == 1 ? InternalError("injected failure") : OkStatus();
  };
  Start(o);
  v1::SubmitRequest req = UploadSample(*client_, *sample_);
  const v1::Job ok = WaitFinished(*client_, client_->Submit(req)->id());
  EXPECT_EQ(ok.state(), v1::SUCCEEDED);
  EXPECT_EQ(ok.attempt(), 2);
  daemon_->Stop();

  o.before_attempt = [](const std::string&, int, const CancelToken&) {
    return InternalError("injected failure");
  };
  Start(o);  // a fresh data dir: upload again
  req = UploadSample(*client_, *sample_);
  auto submitted = client_->Submit(req);
  ASSERT_TRUE(submitted.ok()) << submitted.status().ToString();
  const v1::Job bad = WaitFinished(*client_, submitted->id());
  EXPECT_EQ(bad.state(), v1::FAILED);
  EXPECT_EQ(bad.attempt(), 2);
  EXPECT_EQ(bad.error().code(), static_cast<int>(grpc::StatusCode::INTERNAL));
  EXPECT_NE(bad.error().message().find("injected failure"), std::string::npos);
}

TEST_F(JobsRpcTest, BadInputFailsOnceAndWrongPartIsFailedPrecondition) {
  Start();
  v1::SubmitRequest req = UploadSample(*client_, *sample_);
  *req.mutable_mesh() = *client_->Upload("solid nothing\nendsolid\n");
  const v1::Job bad = WaitFinished(*client_, client_->Submit(req)->id());
  EXPECT_EQ(bad.state(), v1::FAILED);
  EXPECT_EQ(bad.attempt(), 1);  // deterministic errors are not retried
  EXPECT_EQ(bad.error().code(), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
  EXPECT_NE(bad.error().message().find("ref.stl"), std::string::npos) << bad.error().message();

  const SampleFiles box = MakeSample(13, "box");
  req = UploadSample(*client_, *sample_);
  *req.mutable_mesh() = *client_->Upload(box.ref_stl);
  const v1::Job wrong = WaitFinished(*client_, client_->Submit(req)->id());
  EXPECT_EQ(wrong.state(), v1::FAILED);
  EXPECT_EQ(wrong.error().code(), static_cast<int>(grpc::StatusCode::FAILED_PRECONDITION))
      << wrong.error().message();
}

TEST_F(JobsRpcTest, DrainRejectsSubmitsAndRequeuesRunningJobs) {
  Gate gate;
  server::DaemonOptions o = gate.Install();
  o.drain_timeout_s = 1;
  Start(o);
  v1::SubmitRequest req = UploadSample(*client_, *sample_);
  auto job = client_->Submit(req);
  ASSERT_TRUE(gate.WaitEntered(job->id()));
  std::thread stopper([&] { daemon_->daemon().Shutdown(); });
  // Health turns NOT_SERVING and Submit UNAVAILABLE while the running job drains.
  std::string health;
  for (int i = 0; i < 200 && health != "NOT_SERVING"; ++i) {
    auto h = client_->Health();
    health = h.ok() ? *h : "";
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  EXPECT_EQ(health, "NOT_SERVING");
  // Liveness stays SERVING while it drains (a Kubernetes liveness probe must not kill it).
  EXPECT_EQ(*client_->Health(server::kLivenessService), "SERVING");
  v1::Job j;
  EXPECT_EQ(RawSubmit(req, &j).error_code(), grpc::StatusCode::UNAVAILABLE);
  stopper.join();
  const std::string dir = daemon_->data_dir();
  daemon_.reset();

  Start({}, dir);  // restart: the interrupted job runs again, not counted as a failed attempt
  const v1::Job done = WaitFinished(*client_, job->id());
  EXPECT_EQ(done.state(), v1::SUCCEEDED);
  EXPECT_EQ(done.attempt(), 1);
}

TEST_F(JobsRpcTest, GetListWatchAndCapabilities) {
  Start();
  EXPECT_EQ(*client_->Health(), "SERVING");
  EXPECT_EQ(*client_->Health(server::kLivenessService), "SERVING");
  EXPECT_EQ(client_->Health("no.such.service").status().code(), StatusCode::kNotFound);
  auto caps = client_->Capabilities();
  ASSERT_TRUE(caps.ok());
  EXPECT_EQ(caps->pipeline_version(), pipeline::kPipelineVersion);
  EXPECT_GT(caps->max_blob_bytes(), 0);
  EXPECT_LT(caps->chunk_bytes(), caps->max_message_bytes());

  v1::SubmitRequest req = UploadSample(*client_, *sample_);
  std::vector<std::string> ids;
  for (int i = 0; i < 3; ++i) {
    (*req.mutable_labels())["part_id"] = i < 2 ? "A" : "B";
    req.set_skip_cache_lookup(true);
    ids.push_back(client_->Submit(req)->id());
  }
  for (const auto& id : ids) WaitFinished(*client_, id);
  v1::ListJobsRequest list;
  (*list.mutable_labels())["part_id"] = "A";
  auto a = client_->List(list);
  ASSERT_EQ(a->jobs_size(), 2);
  EXPECT_EQ(a->jobs(0).id(), ids[1]);                      // newest first
  EXPECT_TRUE(a->jobs(0).result().report_json().empty());  // lists stay small

  list.clear_labels();
  list.set_page_size(2);
  list.add_states(v1::SUCCEEDED);
  auto p1 = client_->List(list);
  ASSERT_EQ(p1->jobs_size(), 2);
  ASSERT_FALSE(p1->next_page_token().empty());
  list.set_page_token(p1->next_page_token());
  auto p2 = client_->List(list);
  ASSERT_EQ(p2->jobs_size(), 1);
  EXPECT_EQ(p2->jobs(0).id(), ids[0]);
  EXPECT_TRUE(p2->next_page_token().empty());

  EXPECT_EQ(client_->Get("j-nope").status().code(), StatusCode::kNotFound);
  EXPECT_EQ(client_->Watch("j-nope", nullptr).status().code(), StatusCode::kNotFound);
  // A finished job's watch is one message.
  int messages = 0;
  ASSERT_TRUE(client_->Watch(ids[0], [&](const v1::Job&) { ++messages; }).ok());
  EXPECT_EQ(messages, 1);
}

}  // namespace
}  // namespace deltavol::testing

namespace deltavol::testing {
namespace {

// gRPC sets SO_REUSEPORT by default: a second daemon on a taken port listened too, and the two
// shared the connections (a list answered 11, 11, 0, 11, 0, 0 jobs in turn). It must refuse.
TEST(DaemonPortTest, ASecondDaemonOnATakenPortRefusesToStart) {
  TestDaemon first;
  server::DaemonOptions o;
  o.listen = first.address();
  o.data_dir = TempPath("deltavold-second-port");
  std::filesystem::remove_all(o.data_dir);
  auto second = server::Daemon::Start(o);
  ASSERT_FALSE(second.ok());
  EXPECT_EQ(second.status().code(), StatusCode::kUnavailable);
  EXPECT_NE(second.status().message().find("port is taken"), std::string::npos)
      << second.status().message();
  // The first still answers, alone.
  auto c = first.Connect();
  EXPECT_TRUE(c->List(v1::ListJobsRequest()).ok());
  std::filesystem::remove_all(o.data_dir);
}

// --max-store-bytes: an upload that would need a blob a queued or running job uses is
// RESOURCE_EXHAUSTED; once the job is done its blobs make room, and a later identical request
// finds its inputs gone (FAILED_PRECONDITION: upload again) instead of a cached result whose
// outputs were removed.
TEST(StoreBudgetTest, BlobsJobsNeedStayAndTheRestMakeRoom) {
  Gate gate;
  server::DaemonOptions o = gate.Install();
  o.max_blob_bytes = 3 << 20;
  o.max_store_bytes = 3 << 20;
  o.store_keep_recent_s = 0;
  TestDaemon d(o);
  auto c = d.Connect(0);
  const SampleFiles sample = MakeSample(8);
  ASSERT_LT(sample.ref_stl.size() + sample.scan_ply.size(), 2u << 20);
  const v1::SubmitRequest req = UploadSample(*c, sample);
  auto job = c->Submit(req);
  ASSERT_TRUE(job.ok()) << job.status().ToString();
  ASSERT_TRUE(gate.WaitEntered(job->id()));
  const std::string big = RandomBytes((3 << 20) - 8192, 9);  // more than is left beside the job
  auto refused = c->Upload(big);
  EXPECT_EQ(refused.status().code(), StatusCode::kResourceExhausted) << refused.status().ToString();
  EXPECT_NE(refused.status().message().find("queued or running jobs need"), std::string::npos);
  gate.Open();
  auto done = c->Watch(job->id(), nullptr);
  ASSERT_TRUE(done.ok());
  ASSERT_EQ(done->state(), v1::SUCCEEDED);
  auto stored = c->Upload(big);  // the finished job's inputs and outputs make room
  ASSERT_TRUE(stored.ok()) << stored.status().ToString();
  EXPECT_EQ(c->Read(*stored).value(), big);
  auto again = c->Submit(req);
  EXPECT_EQ(again.status().code(), StatusCode::kFailedPrecondition) << again.status().ToString();
  EXPECT_NE(again.status().message().find("missing blobs"), std::string::npos);
}

TEST(StoreBudgetTest, ABudgetSmallerThanTheLargestBlobIsABadOption) {
  server::DaemonOptions o;
  o.data_dir = TempPath("deltavold-small-budget");
  o.max_blob_bytes = 2 << 20;
  o.max_store_bytes = 1 << 20;
  auto started = server::Daemon::Start(o);
  ASSERT_FALSE(started.ok());
  EXPECT_EQ(started.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(started.status().message().find("--max-store-bytes"), std::string::npos);
}

// The data dir's disk fills up (a 6 MiB tmpfs; needs root to mount, skipped otherwise): an
// upload that does not fit and a job whose outputs do not fit fail RESOURCE_EXHAUSTED, and the
// blobs already stored stay intact.
TEST(StoreBudgetTest, AFullDiskFailsTheJobWithResourceExhaustedAndKeepsTheInputs) {
  TinyDisk disk("deltavold-full-disk", 6);
  if (!disk.mounted()) GTEST_SKIP() << "cannot mount a tmpfs (not root?)";
  {
    server::DaemonOptions o;
    o.store = "sqlite:" + TempPath("deltavold-full-disk.sqlite");  // the queue on another disk
    std::filesystem::remove(TempPath("deltavold-full-disk.sqlite"));
    o.max_attempts = 1;
    TestDaemon d(o, disk.dir() + "/data");
    auto c = d.Connect(0);
    const SampleFiles sample = MakeSample(9);
    const v1::SubmitRequest req = UploadSample(*c, sample);
    Status full;
    for (int i = 0; i < 12 && full.ok(); ++i)
      full = c->Upload(RandomBytes(1 << 20, 70 + i)).status();
    ASSERT_EQ(full.code(), StatusCode::kResourceExhausted) << full.ToString();
    EXPECT_NE(full.message().find("disk is full"), std::string::npos) << full.ToString();
    // Fill what is left to the last block, so that the job's outputs cannot be written.
    for (int64_t n = 512 << 10; n >= 4096; n /= 2) {
      while (c->Upload(RandomBytes(static_cast<size_t>(n), static_cast<uint32_t>(n))).ok()) {
      }
    }
    auto job = c->Submit(req);
    ASSERT_TRUE(job.ok()) << job.status().ToString();
    auto done = c->Watch(job->id(), nullptr);
    ASSERT_TRUE(done.ok());
    EXPECT_EQ(done->state(), v1::FAILED);
    EXPECT_EQ(static_cast<StatusCode>(done->error().code()), StatusCode::kResourceExhausted)
        << done->error().message();
    EXPECT_NE(done->error().message().find("disk is full"), std::string::npos)
        << done->error().message();
    EXPECT_EQ(c->Read(req.mesh()).value(), sample.ref_stl);
    EXPECT_EQ(c->Read(req.scan()).value(), sample.scan_ply);
  }
}

}  // namespace
}  // namespace deltavol::testing
