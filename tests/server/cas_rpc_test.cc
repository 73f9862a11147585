// ContentStore RPCs against an in-process deltavold: FindMissing, Write (resumed, mismatched,
// oversized), QueryWriteStatus, Read with offsets.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <random>

#include "deltavol/v1/cas.grpc.pb.h"
#include "digest/digest.h"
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

  // Writes data[begin, end) at offset begin; finish on request.
  grpc::Status WriteRange(const v1::Digest& d, const std::string& data, size_t begin, size_t end,
                          bool finish, int64_t* committed) {
    grpc::ClientContext ctx;
    v1::WriteResponse resp;
    auto w = stub_->Write(&ctx, &resp);
    size_t off = begin;
    do {
      v1::WriteRequest req;
      if (off == begin) *req.mutable_digest() = d;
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

}  // namespace
}  // namespace deltavol::testing
