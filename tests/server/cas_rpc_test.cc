// ContentStore RPCs against an in-process deltavold: FindMissing, Write (resumed, mismatched,
// oversized; digest first and digest last), QueryWriteStatus, Read with offsets.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <limits>
#include <random>
#include <thread>

#include "deltavol/v1/cas.grpc.pb.h"
#include "digest/digest.h"
#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"
#include "server/server_support.h"

namespace deltavol::testing {
namespace {

class CasRpcTest : public ::testing::Test {
 protected:
  void SetUp() override {
    server::DaemonOptions o;
    o.max_blob_bytes = 8 << 20;
    daemon_ = std::make_unique<TestDaemon>(o);
    channel_ = grpc::CreateChannel(daemon_->address(), grpc::InsecureChannelCredentials());
    stub_ = v1::ContentStore::NewStub(channel_);
    client_ = daemon_->Connect();
  }

  // One Write stream of data[begin, end) in 512 KiB chunks, finish on request; `name(off, req)`
  // sets the naming fields of the chunk at `off`.
  template <typename NameFn>
  grpc::Status WriteChunks(const std::string& data, size_t begin, size_t end, bool finish,
                           int64_t* committed, NameFn&& name) {
    grpc::ClientContext ctx;
    v1::WriteResponse resp;
    auto w = stub_->Write(&ctx, &resp);
    size_t off = begin;
    do {
      v1::WriteRequest req;
      name(off, &req);
      const size_t n = std::min<size_t>(512 << 10, end - off);
      req.set_write_offset(static_cast<int64_t>(off));
      req.set_data(data.substr(off, n));
      off += n;
      req.set_finish_write(finish && off == end);
      if (!w->Write(req)) break;
    } while (off < end);
    w->WritesDone();
    grpc::Status st = w->Finish();
    if (committed) *committed = resp.committed_size();
    return st;
  }

  // Digest first: the digest in the first chunk.
  grpc::Status WriteRange(const v1::Digest& d, const std::string& data, size_t begin, size_t end,
                          bool finish, int64_t* committed) {
    return WriteChunks(data, begin, end, finish, committed, [&](size_t off, v1::WriteRequest* r) {
      if (off == begin) *r->mutable_digest() = d;
    });
  }

  // Digest last: upload `id`; the hash (when not empty) goes with the chunk that starts at or
  // after `hash_at`.
  grpc::Status WriteDigestLast(const std::string& id, const std::string& data, size_t begin,
                               size_t end, const std::string& hash, size_t hash_at, bool finish,
                               int64_t* committed) {
    const int64_t size = static_cast<int64_t>(data.size());
    return WriteChunks(data, begin, end, finish, committed, [&](size_t off, v1::WriteRequest* r) {
      if (off == begin) {
        r->set_upload_id(id);
        r->mutable_digest()->set_size_bytes(size);
      }
      if (!hash.empty() && off >= hash_at && off < hash_at + (512 << 10)) {
        r->mutable_digest()->set_hash(hash);
        r->mutable_digest()->set_size_bytes(size);
      }
    });
  }

  int64_t QueryDigestLast(const std::string& id, int64_t size) {
    grpc::ClientContext ctx;
    v1::QueryWriteStatusRequest req;
    req.set_upload_id(id);
    req.mutable_digest()->set_size_bytes(size);
    v1::QueryWriteStatusResponse resp;
    const grpc::Status st = stub_->QueryWriteStatus(&ctx, req, &resp);
    EXPECT_TRUE(st.ok()) << st.error_message();
    EXPECT_FALSE(resp.complete());
    return resp.committed_size();
  }

  v1::QueryWriteStatusResponse Query(const v1::Digest& d) {
    grpc::ClientContext ctx;
    v1::QueryWriteStatusRequest req;
    *req.mutable_digest() = d;
    v1::QueryWriteStatusResponse resp;
    EXPECT_TRUE(stub_->QueryWriteStatus(&ctx, req, &resp).ok());
    return resp;
  }

  std::unique_ptr<TestDaemon> daemon_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::ContentStore::Stub> stub_;
  std::unique_ptr<client::Client> client_;
};

TEST_F(CasRpcTest, FindMissingUploadAndReadWithOffsets) {
  const std::string a = RandomBytes(3 << 20, 1), b = RandomBytes(1000, 2);
  const v1::Digest da = digest::DigestOf(a), db = digest::DigestOf(b);
  auto missing = client_->FindMissing({da, db, da});
  ASSERT_TRUE(missing.ok());
  EXPECT_EQ(missing->size(), 2u);  // duplicates listed once

  bool uploaded = false;
  ASSERT_TRUE(client_->Upload(a, nullptr, &uploaded).ok());
  EXPECT_TRUE(uploaded);
  ASSERT_TRUE(client_->Upload(a, nullptr, &uploaded).ok());
  EXPECT_FALSE(uploaded);  // the second time nothing is sent
  missing = client_->FindMissing({da, db});
  ASSERT_EQ(missing->size(), 1u);
  EXPECT_EQ((*missing)[0].hash(), db.hash());

  auto back = client_->Read(da);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(*back, a);

  {  // a slice
    grpc::ClientContext ctx;
    v1::ReadRequest req;
    *req.mutable_digest() = da;
    req.set_read_offset(1000);
    req.set_read_limit(1500000);
    auto r = stub_->Read(&ctx, req);
    std::string got;
    v1::ReadResponse chunk;
    int chunks = 0;
    while (r->Read(&chunk)) {
      got += chunk.data();
      ++chunks;
      EXPECT_LE(chunk.data().size(), 1u << 20);
    }
    ASSERT_TRUE(r->Finish().ok());
    EXPECT_EQ(got, a.substr(1000, 1500000));
    EXPECT_EQ(chunks, 2);
  }
  {  // a limit past the end (offset + limit would overflow): the rest of the blob
    grpc::ClientContext ctx;
    v1::ReadRequest req;
    *req.mutable_digest() = da;
    req.set_read_offset(1);
    req.set_read_limit(std::numeric_limits<int64_t>::max());
    auto r = stub_->Read(&ctx, req);
    std::string got;
    v1::ReadResponse chunk;
    while (r->Read(&chunk)) got += chunk.data();
    ASSERT_TRUE(r->Finish().ok());
    EXPECT_EQ(got, a.substr(1));
  }
  {  // past the end
    grpc::ClientContext ctx;
    v1::ReadRequest req;
    *req.mutable_digest() = da;
    req.set_read_offset(static_cast<int64_t>(a.size()) + 1);
    auto r = stub_->Read(&ctx, req);
    v1::ReadResponse chunk;
    while (r->Read(&chunk)) {
    }
    EXPECT_EQ(r->Finish().error_code(), grpc::StatusCode::OUT_OF_RANGE);
  }
  auto none = client_->Read(db);
  EXPECT_EQ(none.status().code(), StatusCode::kNotFound);
}

TEST_F(CasRpcTest, InterruptedUploadResumesFromCommittedSize) {
  const std::string data = RandomBytes(3500000, 3);
  const v1::Digest d = digest::DigestOf(data);
  int64_t committed = -1;
  // First attempt: 1.5 MB, then the client goes away without finish_write.
  ASSERT_TRUE(WriteRange(d, data, 0, 1500000, false, &committed).ok());
  EXPECT_EQ(committed, 1500000);
  auto q = Query(d);
  EXPECT_EQ(q.committed_size(), 1500000);
  EXPECT_FALSE(q.complete());
  auto missing = client_->FindMissing({d});
  EXPECT_EQ(missing->size(), 1u);  // not visible before it is complete

  // Resuming from a wrong offset is refused and names the committed size.
  grpc::Status st = WriteRange(d, data, 1000, 2000000, false, nullptr);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("1500000"), std::string::npos) << st.error_message();

  // Resuming from the committed size completes it.
  ASSERT_TRUE(WriteRange(d, data, 1500000, data.size(), true, &committed).ok());
  EXPECT_EQ(committed, static_cast<int64_t>(data.size()));
  q = Query(d);
  EXPECT_TRUE(q.complete());
  EXPECT_EQ(*client_->Read(d), data);
}

TEST_F(CasRpcTest, ClientResumesAPartialUpload) {
  const std::string data = RandomBytes(2500000, 4);
  const v1::Digest d = digest::DigestOf(data);
  ASSERT_TRUE(WriteRange(d, data, 0, 2000000, false, nullptr).ok());
  int64_t first_sent = -1;
  auto up = client_->Upload(data, [&](int64_t done, int64_t) {
    if (first_sent < 0) first_sent = done;
  });
  ASSERT_TRUE(up.ok()) << up.status().ToString();
  // The first chunk the client reports ends past the 2 MB already held: it resumed.
  EXPECT_GT(first_sent, 2000000);
  EXPECT_EQ(*client_->Read(d), data);
}

TEST_F(CasRpcTest, DigestMismatchIsRejectedAndDiscarded) {
  const std::string data = RandomBytes(100000, 5);
  v1::Digest lie = digest::DigestOf(RandomBytes(100000, 6));  // same size, other content
  grpc::Status st = WriteRange(lie, data, 0, data.size(), true, nullptr);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("digest mismatch"), std::string::npos);
  EXPECT_EQ(client_->FindMissing({lie})->size(), 1u);
  EXPECT_EQ(Query(lie).committed_size(), 0);
}

TEST_F(CasRpcTest, BadDigestsAndSizesAreInvalidArguments) {
  v1::Digest bad;
  bad.set_hash("xyz");
  bad.set_size_bytes(10);
  EXPECT_EQ(client_->FindMissing({bad}).status().code(), StatusCode::kInvalidArgument);
  const std::string data = RandomBytes(1000, 7);
  v1::Digest big = digest::DigestOf(data);
  big.set_size_bytes(9 << 20);  // over the 8 MiB limit of this server
  grpc::Status st = WriteRange(big, data, 0, data.size(), true, nullptr);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("limit"), std::string::npos);
  v1::Digest small = digest::DigestOf(data.substr(0, 10));
  st = WriteRange(small, data, 0, data.size(), true, nullptr);  // more bytes than declared
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  // An empty blob is fine.
  EXPECT_TRUE(client_->Upload("").ok());
  EXPECT_EQ(*client_->Read(digest::DigestOf("")), "");
}

TEST_F(CasRpcTest, DigestLastUploadResumesAndIsVerifiedAtFinish) {
  const std::string data = RandomBytes(3 << 20, 8);
  const v1::Digest d = digest::DigestOf(data);
  int64_t committed = -1;
  // No hash yet: 1.25 MiB, then the stream breaks.
  ASSERT_TRUE(WriteDigestLast("u1", data, 0, 1310720, "", 0, false, &committed).ok());
  EXPECT_EQ(committed, 1310720);
  EXPECT_EQ(QueryDigestLast("u1", static_cast<int64_t>(data.size())), 1310720);
  EXPECT_EQ(client_->FindMissing({d})->size(), 1u);  // nothing visible yet
  // Resumed; the hash comes mid-stream, the blob is verified and published under it.
  ASSERT_TRUE(
      WriteDigestLast("u1", data, 1310720, data.size(), d.hash(), 2 << 20, true, &committed).ok());
  EXPECT_EQ(committed, static_cast<int64_t>(data.size()));
  EXPECT_TRUE(Query(d).complete());
  EXPECT_EQ(*client_->Read(d), data);
  EXPECT_EQ(QueryDigestLast("u1", static_cast<int64_t>(data.size())), 0);  // partial gone
}

TEST_F(CasRpcTest, DigestLastUploadOfAStoredBlobEndsWhenTheHashArrives) {
  const std::string data = RandomBytes(4 << 20, 9);
  const v1::Digest d = digest::DigestOf(data);
  ASSERT_TRUE(client_->Upload(data).ok());
  int64_t committed = -1;
  // The hash with the third chunk, then the client stops (no finish_write): the server answered
  // at once with the whole size and dropped the partial upload.
  ASSERT_TRUE(WriteDigestLast("u2", data, 0, 3 << 19, d.hash(), 1 << 20, false, &committed).ok());
  EXPECT_EQ(committed, static_cast<int64_t>(data.size()));
  EXPECT_EQ(QueryDigestLast("u2", static_cast<int64_t>(data.size())), 0);
  // Without the hash the same stream leaves a resumable partial upload.
  ASSERT_TRUE(WriteDigestLast("u3", data, 0, 3 << 19, "", 0, false, &committed).ok());
  EXPECT_EQ(committed, 3 << 19);
  EXPECT_EQ(QueryDigestLast("u3", static_cast<int64_t>(data.size())), 3 << 19);
}

TEST_F(CasRpcTest, DigestLastUploadErrors) {
  const std::string data = RandomBytes(1 << 20, 10);
  const v1::Digest d = digest::DigestOf(data);
  // finish_write without the hash.
  grpc::Status st = WriteDigestLast("u7", data, 0, data.size(), "", 0, true, nullptr);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("without the blob's hash"), std::string::npos);
  // A hash the bytes do not have: mismatch at finish, the upload discarded.
  const std::string other = digest::DigestOf(RandomBytes(1 << 20, 11)).hash();
  st = WriteDigestLast("u4", data, 0, data.size(), other, 0, true, nullptr);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("digest mismatch"), std::string::npos);
  EXPECT_EQ(QueryDigestLast("u4", static_cast<int64_t>(data.size())), 0);
  // A second, different hash in the same stream.
  {
    grpc::ClientContext ctx;
    v1::WriteResponse resp;
    auto w = stub_->Write(&ctx, &resp);
    v1::WriteRequest req;
    req.set_upload_id("u5");
    *req.mutable_digest() = d;
    req.set_data(data.substr(0, 1000));
    w->Write(req);
    req.mutable_digest()->set_hash(other);
    req.set_write_offset(1000);
    w->Write(req);
    w->WritesDone();
    st = w->Finish();
    EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(st.error_message().find("second digest"), std::string::npos) << st.error_message();
  }
  // Ids that could name another file, sizes over the limit.
  for (const std::string& bad : std::vector<std::string>{"../x", std::string(65, 'a'), "a b"}) {
    grpc::ClientContext ctx;
    v1::QueryWriteStatusRequest req;
    req.set_upload_id(bad);
    v1::QueryWriteStatusResponse resp;
    EXPECT_EQ(stub_->QueryWriteStatus(&ctx, req, &resp).error_code(),
              grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_EQ(WriteDigestLast(bad, data, 0, 1000, "", 0, false, nullptr).error_code(),
              grpc::StatusCode::INVALID_ARGUMENT);
  }
  const std::string big(9 << 20, 'x');  // over this server's 8 MiB
  st = WriteDigestLast("u6", big, 0, 1000, "", 0, false, nullptr);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(st.error_message().find("limit"), std::string::npos);
}

TEST_F(CasRpcTest, ClientUploadsLargeBlobsDigestLast) {
  auto c = daemon_->Connect(2, /*digest_last_bytes=*/1 << 20);
  const std::string data = RandomBytes((5 << 20) + 3, 12);
  bool uploaded = false;
  auto d = c->Upload(data, nullptr, &uploaded);
  ASSERT_TRUE(d.ok()) << d.status().ToString();
  EXPECT_TRUE(uploaded);
  EXPECT_EQ(digest::ToString(*d), digest::ToString(digest::DigestOf(data)));
  EXPECT_EQ(*c->Read(*d), data);
  // Again: the server holds it and ends the stream once the hash arrives.
  d = c->Upload(data, nullptr, &uploaded);
  ASSERT_TRUE(d.ok()) << d.status().ToString();
  EXPECT_FALSE(uploaded);
  // Below the threshold: digest first, as before.
  const std::string small = RandomBytes(1000, 13);
  ASSERT_TRUE(c->Upload(small, nullptr, &uploaded).ok());
  EXPECT_TRUE(uploaded);
}

// A killed client's digest-last upload is resumed by the next process of that client: the
// upload id follows from the client's namespace and the blob (it was random, and a new process
// started from zero). A partial upload under that id with other bytes (a blob that agrees in
// every sample) makes the server refuse the digest; the client then starts over under a random
// id and succeeds.
TEST_F(CasRpcTest, ANewProcessResumesADigestLastUploadUnderADerivedId) {
  client::ClientOptions o;
  o.server = daemon_->address();
  o.digest_last_bytes = 1 << 20;
  o.upload_namespace = "station-7:1000";
  const std::string data = RandomBytes((6 << 20) + 5, 41);
  const std::string id = client::UploadIdFor(o.upload_namespace, data);
  EXPECT_EQ(id.size(), 32u);
  EXPECT_NE(id, client::UploadIdFor("station-8:1000", data));
  int64_t committed = 0;
  // The first process sends 3 MiB and dies.
  ASSERT_TRUE(WriteDigestLast(id, data, 0, 3 << 20, "", 0, false, &committed).ok());
  ASSERT_EQ(committed, 3 << 20);
  auto c = client::Client::Connect(o);
  ASSERT_TRUE(c.ok());
  int64_t first_report = -1;
  auto d = (*c)->Upload(data, [&](int64_t done, int64_t) {
    if (first_report < 0) first_report = done;
  });
  ASSERT_TRUE(d.ok()) << d.status().ToString();
  EXPECT_EQ(digest::ToString(*d), digest::ToString(digest::DigestOf(data)));
  EXPECT_GT(first_report, 3 << 20);  // it went on from the server's 3 MiB
  EXPECT_EQ(*(*c)->Read(*d), data);

  // Another blob of that size, equal in every sample: the same id, other bytes.
  std::string other = RandomBytes((6 << 20) + 5, 42), twin = other;
  const size_t middle = other.size() - (2 << 20);
  twin[(1 << 20) + middle / 128] ^= 0x5a;  // between the first two sampled windows
  ASSERT_EQ(client::UploadIdFor(o.upload_namespace, twin),
            client::UploadIdFor(o.upload_namespace, other));
  const std::string twin_id = client::UploadIdFor(o.upload_namespace, twin);
  ASSERT_TRUE(WriteDigestLast(twin_id, twin, 0, 3 << 20, "", 0, false, &committed).ok());
  d = (*c)->Upload(other);
  ASSERT_TRUE(d.ok()) << d.status().ToString();
  EXPECT_EQ(digest::ToString(*d), digest::ToString(digest::DigestOf(other)));
  EXPECT_EQ(*(*c)->Read(*d), other);
}

// Upload streams beyond --max-uploads-per-client (one client: 127.0.0.1) or --max-uploads are
// refused at once with RESOURCE_EXHAUSTED and RetryInfo (each open stream costs ~21 MB and 3
// threads: 60 held 1.35 GB); a slot given back admits the next stream; the client library's
// upload waits and retries, so it still succeeds.
TEST(CasUploadLimits, StreamsBeyondTheCapsAreRefusedAndRetried) {
  for (const bool per_client : {true, false}) {
    server::DaemonOptions o;
    o.max_uploads = per_client ? 64 : 2;
    o.max_uploads_per_client = per_client ? 2 : 64;
    TestDaemon daemon(o);
    auto channel = grpc::CreateChannel(daemon.address(), grpc::InsecureChannelCredentials());
    auto stub = v1::ContentStore::NewStub(channel);
    // A raw stream that has sent its first KiB.
    struct Stream {
      std::string data;
      v1::Digest digest;
      grpc::ClientContext ctx;
      v1::WriteResponse resp;
      std::unique_ptr<grpc::ClientWriter<v1::WriteRequest>> w;
    };
    uint32_t seed = per_client ? 10 : 20;
    auto open = [&](Stream* s) {
      s->data = RandomBytes(1 << 16, seed++);
      s->digest = digest::DigestOf(s->data);
      s->w = stub->Write(&s->ctx, &s->resp);
      v1::WriteRequest req;
      *req.mutable_digest() = s->digest;
      req.set_data(s->data.substr(0, 1024));
      s->w->Write(req);
    };
    // Until the server holds `n` streams open.
    auto held = [&](int n) {
      for (int i = 0; i < 500 && daemon.daemon().open_uploads() != n; ++i) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      }
      return daemon.daemon().open_uploads() == n;
    };
    auto close = [](Stream* s) {
      s->w->WritesDone();
      return s->w->Finish();
    };
    Stream a, b, c;
    open(&a), open(&b);
    ASSERT_TRUE(held(2));
    open(&c);
    const grpc::Status refused = close(&c);
    EXPECT_EQ(refused.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << per_client;
    EXPECT_NE(
        refused.error_message().find(per_client ? "(--max-uploads-per-client)" : "(--max-uploads)"),
        std::string::npos)
        << refused.error_message();
    google::rpc::Status details;
    ASSERT_TRUE(details.ParseFromString(refused.error_details()));
    ASSERT_EQ(details.details_size(), 1);
    EXPECT_TRUE(details.details(0).Is<google::rpc::RetryInfo>());
    // One stream ends: the next is admitted and completes.
    EXPECT_TRUE(close(&a).ok());
    ASSERT_TRUE(held(1));  // the server gives the slot back when the call is done, just after
    Stream e;
    open(&e);
    v1::WriteRequest rest;
    rest.set_write_offset(1024);
    rest.set_data(e.data.substr(1024));
    rest.set_finish_write(true);
    e.w->Write(rest);
    EXPECT_TRUE(close(&e).ok());
    EXPECT_EQ(e.resp.committed_size(), 1 << 16);
    ASSERT_TRUE(held(1));  // e's slot back: only b open
    // Every slot held by raw streams: the client library's upload waits (RetryInfo) and
    // succeeds once one is given back.
    Stream f;
    open(&f);
    ASSERT_TRUE(held(2));
    auto client = daemon.Connect(/*retries=*/8);
    std::thread release([&] {
      std::this_thread::sleep_for(std::chrono::milliseconds(300));
      close(&f);
    });
    auto up = client->Upload(RandomBytes(1 << 16, seed++));
    release.join();
    EXPECT_TRUE(up.ok()) << up.status().ToString();
    close(&b);
  }
}

}  // namespace
}  // namespace deltavol::testing
