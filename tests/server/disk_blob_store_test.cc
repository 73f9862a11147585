// The embedded CAS's upload path: aligned stages written by a writer thread (O_DIRECT where the
// file system has it) and flushed by another during the stream, resumes at any offset, digest
// checks over many stages.
#include "storage/disk_blob_store.h"

#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <set>
#include <string>
#include <vector>

#include "digest/digest.h"
#include "server/server_support.h"

namespace deltavol::server {
namespace {

using testing::RandomBytes;

std::string FreshDir(const std::string& base, const std::string& name) {
  const std::string dir = base + "/deltavol-blob-test-" + name + "-" + std::to_string(::getpid());
  std::filesystem::remove_all(dir);
  return dir;
}

// Appends data[from, to) in pieces of varying, odd sizes.
void AppendRange(BlobUpload* up, const std::string& data, size_t from, size_t to) {
  const size_t sizes[] = {777, (1 << 20) + 5, 4096, 3 << 20, 1, 65537};
  size_t k = 0;
  for (size_t off = from; off < to; ++k) {
    const size_t n = std::min(sizes[k % 6], to - off);
    ASSERT_TRUE(up->Append(static_cast<int64_t>(off), std::string_view(data).substr(off, n)).ok());
    off += n;
  }
}

// `cut`: where the first stream breaks (not block aligned).
void ResumeAtAnUnalignedOffset(const std::string& base, size_t size = (13 << 20) + 1234,
                               size_t cut = (5 << 20) + 4097 + 3) {
  const std::string dir = FreshDir(base, "resume");
  auto store = DiskBlobStore::Open(dir);
  ASSERT_TRUE(store.ok()) << store.status().ToString();
  const std::string data = RandomBytes(size, 1);
  const v1::Digest d = digest::DigestOf(data);
  {
    auto up = (*store)->BeginUpload(d);
    ASSERT_TRUE(up.ok());
    AppendRange(up->get(), data, 0, cut);
    EXPECT_EQ((*up)->committed_size(), static_cast<int64_t>(cut));
  }  // the stream breaks: what was accepted is kept
  EXPECT_EQ((*store)->QueryWriteStatus(d).committed_size, static_cast<int64_t>(cut));
  struct stat st;
  ASSERT_EQ(::stat((*store)->UploadPath(d).c_str(), &st), 0);
  EXPECT_EQ(st.st_size, static_cast<off_t>(cut));
  {
    auto up = (*store)->BeginUpload(d);
    ASSERT_TRUE(up.ok());
    ASSERT_EQ((*up)->committed_size(), static_cast<int64_t>(cut));
    EXPECT_FALSE((*up)->Append(0, "x").ok());  // not at the committed size
    AppendRange(up->get(), data, cut, data.size());
    ASSERT_TRUE((*up)->Finish(d.hash()).ok());
  }
  EXPECT_TRUE((*store)->Contains(d));
  auto back = (*store)->ReadAll(d);
  ASSERT_TRUE(back.ok());
  EXPECT_TRUE(*back == data);
  EXPECT_FALSE(std::filesystem::exists((*store)->UploadPath(d)));
  std::filesystem::remove_all(dir);
}

TEST(DiskBlobStore, UploadResumesAtAnUnalignedOffsetAcrossStages) {
  ResumeAtAnUnalignedOffset(::testing::TempDir());
}

TEST(DiskBlobStore, UploadsFlushedDuringTheStreamResumeAndVerify) {
  // Over 32 MiB the flusher thread fdatasyncs while stages are still being written: a stream
  // broken after a flush, and the resumed one, which flushes again before Finish.
  ResumeAtAnUnalignedOffset(::testing::TempDir(), (75 << 20) + 17, (41 << 20) + 4097 + 3);
}

TEST(DiskBlobStore, UploadWorksOnTmpfs) {
  // tmpfs may refuse O_DIRECT: stages then go through the page cache.
  if (!std::filesystem::is_directory("/dev/shm")) GTEST_SKIP() << "no /dev/shm";
  ResumeAtAnUnalignedOffset("/dev/shm");
}

void MismatchIsRejectedAndDiscarded(size_t size) {
  const std::string dir = FreshDir(::testing::TempDir(), "mismatch");
  auto store = DiskBlobStore::Open(dir);
  ASSERT_TRUE(store.ok());
  const std::string data = RandomBytes(size, 2);
  std::string other = data;
  other[(7 << 20) + 11] ^= 1;  // one bit in the third stage
  const v1::Digest d = digest::DigestOf(other);
  auto up = (*store)->BeginUpload(d);
  ASSERT_TRUE(up.ok());
  AppendRange(up->get(), data, 0, data.size());
  const Status st = (*up)->Finish(d.hash());
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("digest mismatch"), std::string::npos);
  up->reset();
  EXPECT_FALSE((*store)->Contains(d));
  EXPECT_FALSE(std::filesystem::exists((*store)->UploadPath(d)));
  EXPECT_EQ((*store)->QueryWriteStatus(d).committed_size, 0);
  std::filesystem::remove_all(dir);
}

TEST(DiskBlobStore, DigestMismatchOverManyStagesIsRejectedAndDiscarded) {
  MismatchIsRejectedAndDiscarded(9 << 20);
  MismatchIsRejectedAndDiscarded(40 << 20);  // the flusher has run
}

// Abandoned partial uploads expire: a closed .part not written for longer than the age goes, a
// fresh one and one still open stay, whatever their age; the daemon sweeps at start.
TEST(DiskBlobStore, AbandonedPartialUploadsExpire) {
  const std::string dir = FreshDir(::testing::TempDir(), "expire");
  auto store = DiskBlobStore::Open(dir);
  ASSERT_TRUE(store.ok()) << store.status().ToString();
  auto partial = [&](uint32_t seed) {
    const std::string data = RandomBytes(1 << 16, seed);
    const v1::Digest d = digest::DigestOf(data);
    auto up = (*store)->BeginUpload(d);
    EXPECT_TRUE(up.ok());
    EXPECT_TRUE((*up)->Append(0, std::string_view(data).substr(0, 5000)).ok());
    return std::make_pair(d, std::move(*up));
  };
  auto age = [](const std::string& path, int hours) {
    std::filesystem::last_write_time(
        path, std::filesystem::file_time_type::clock::now() - std::chrono::hours(hours));
  };
  auto [old_d, old_up] = partial(1);
  old_up.reset();  // closed: abandoned
  auto [fresh_d, fresh_up] = partial(2);
  fresh_up.reset();
  auto [open_d, open_up] = partial(3);  // still being written
  age((*store)->UploadPath(old_d), 30);
  age((*store)->UploadPath(open_d), 30);
  const auto [count, bytes] = (*store)->ExpireUploads(std::chrono::hours(24));
  EXPECT_EQ(count, 1u);
  EXPECT_EQ(bytes, 5000u);
  EXPECT_FALSE(std::filesystem::exists((*store)->UploadPath(old_d)));
  EXPECT_TRUE(std::filesystem::exists((*store)->UploadPath(fresh_d)));
  EXPECT_TRUE(std::filesystem::exists((*store)->UploadPath(open_d)));
  EXPECT_EQ((*store)->QueryWriteStatus(old_d).committed_size, 0);  // starts over
  open_up.reset();
  store->reset();

  // A daemon on a data dir with a day-old partial upload removes it at start.
  const std::string data_dir = FreshDir(::testing::TempDir(), "expire-daemon");
  std::string stale;
  {
    auto s = DiskBlobStore::Open(data_dir + "/cas");
    ASSERT_TRUE(s.ok());
    const std::string data = RandomBytes(1 << 12, 4);
    const v1::Digest d = digest::DigestOf(data);
    auto up = (*s)->BeginUpload(d);
    ASSERT_TRUE(up.ok());
    ASSERT_TRUE((*up)->Append(0, std::string_view(data).substr(0, 100)).ok());
    up->reset();
    stale = (*s)->UploadPath(d);
  }
  age(stale, 25);
  {
    testing::TestDaemon daemon({}, data_dir);
    EXPECT_FALSE(std::filesystem::exists(stale));
  }
  std::filesystem::remove_all(dir);
  std::filesystem::remove_all(data_dir);
}

// Two processes on one shared directory (two stores here: flock is per open file, so two stores
// in one process conflict as two processes would): the second writer of a digest is refused
// while the first writes, the first's bytes are published intact, and the second's expiry
// leaves the first's open partial alone.
TEST(DiskBlobStore, TwoStoresOnOneDirectoryNeverInterleaveAnUpload) {
  const std::string dir = FreshDir(::testing::TempDir(), "shared");
  auto a = DiskBlobStore::Open(dir);
  auto b = DiskBlobStore::Open(dir);
  ASSERT_TRUE(a.ok() && b.ok());
  const std::string data = RandomBytes(1 << 16, 9);
  const v1::Digest d = digest::DigestOf(data);
  auto up = (*a)->BeginUpload(d);
  ASSERT_TRUE(up.ok());
  ASSERT_TRUE((*up)->Append(0, std::string_view(data).substr(0, 1000)).ok());
  auto second = (*b)->BeginUpload(d);
  EXPECT_EQ(second.status().code(), StatusCode::kAborted) << second.status().ToString();
  std::filesystem::last_write_time(
      (*a)->UploadPath(d), std::filesystem::file_time_type::clock::now() - std::chrono::hours(30));
  EXPECT_EQ((*b)->ExpireUploads(std::chrono::hours(24)).first, 0u);
  EXPECT_TRUE(std::filesystem::exists((*a)->UploadPath(d)));
  ASSERT_TRUE((*up)->Append(1000, std::string_view(data).substr(1000)).ok());
  ASSERT_TRUE((*up)->Finish(d.hash()).ok());
  up->reset();
  EXPECT_TRUE((*b)->Contains(d));
  auto read = (*b)->ReadAll(d);
  ASSERT_TRUE(read.ok());
  EXPECT_EQ(*read, data);
  // Once the first writer is done the digest can be written again (e.g. after a deletion).
  auto again = (*b)->BeginUpload(d);
  EXPECT_TRUE(again.ok()) << again.status().ToString();
  std::filesystem::remove_all(dir);
}

// Sets a blob file's last use `age_s` seconds back.
void Age(const std::string& path, int age_s) {
  const auto t = std::filesystem::file_time_type::clock::now() - std::chrono::seconds(age_s);
  std::filesystem::last_write_time(path, t);
}

TEST(DiskBlobStore, ABudgetRemovesTheLeastRecentlyUsedBlobsNoJobNeeds) {
  const std::string dir = FreshDir(::testing::TempDir(), "budget");
  auto store = DiskBlobStore::Open(dir);
  ASSERT_TRUE(store.ok());
  DiskBlobStore& s = **store;
  std::vector<std::string> data;
  std::vector<v1::Digest> d;
  for (int i = 0; i < 5; ++i) {
    data.push_back(RandomBytes(100'000, 10 + i));
    auto put = s.Put(data.back());
    ASSERT_TRUE(put.ok());
    d.push_back(*put);
    Age(s.BlobPath(*put), 1000 - 100 * i);  // blob 0 the least recently used
  }
  std::set<std::string> pinned = {digest::ToString(d[0])};  // a queued job needs blob 0
  s.SetBudget(
      {550'000, std::chrono::seconds(60), [&] { return StatusOr<std::set<std::string>>(pinned); }});
  EXPECT_EQ(s.Measure().blob_bytes, 500'000);
  // A read makes blob 1 recently used.
  ASSERT_TRUE(s.ReadAll(d[1]).ok());
  // 150 kB more: blob 2 (oldest of the rest; 0 pinned, 1 just read) goes.
  auto p = s.Put(RandomBytes(150'000, 20));
  ASSERT_TRUE(p.ok()) << p.status().ToString();
  EXPECT_TRUE(s.Contains(d[0]));
  EXPECT_TRUE(s.Contains(d[1]));
  EXPECT_FALSE(s.Contains(d[2]));
  EXPECT_TRUE(s.Contains(d[3]) && s.Contains(d[4]));
  EXPECT_EQ(s.ReadAll(d[0]).value(), data[0]);
  EXPECT_LE(s.Measure().blob_bytes, 550'000);
  // An upload reserves its room when it begins: a second one that would overflow is refused
  // while the first is open (everything else is pinned or recent now).
  pinned = {digest::ToString(d[0]), digest::ToString(d[3]), digest::ToString(d[4])};
  const std::string big = RandomBytes(300'000, 30);
  auto up = s.BeginUpload(digest::DigestOf(big));
  ASSERT_FALSE(up.ok());
  EXPECT_EQ(up.status().code(), StatusCode::kResourceExhausted);
  EXPECT_NE(up.status().message().find("the blob store is full"), std::string::npos)
      << up.status().ToString();
  EXPECT_NE(up.status().message().find("--max-store-bytes"), std::string::npos);
  Age(s.BlobPath(*p), 1000);
  Age(s.BlobPath(d[1]), 1000);
  const std::string mid = RandomBytes(200'000, 31);
  auto first = s.BeginUpload(digest::DigestOf(mid));  // removes blob 1 and the 150 kB one
  ASSERT_TRUE(first.ok()) << first.status().ToString();
  EXPECT_FALSE(s.Contains(d[1]));
  const std::string other = RandomBytes(200'000, 32);
  auto second = s.BeginUpload(digest::DigestOf(other));
  EXPECT_EQ(second.status().code(), StatusCode::kResourceExhausted);
  ASSERT_TRUE((*first)->Append(0, mid).ok());
  ASSERT_TRUE((*first)->Finish(digest::DigestOf(mid).hash()).ok());
  first->reset();
  EXPECT_EQ(s.ReadAll(digest::DigestOf(mid)).value(), mid);
  // A pinned-set failure removes nothing.
  s.SetBudget({1, std::chrono::seconds(0), [] {
                 return StatusOr<std::set<std::string>>(
                     Status(StatusCode::kUnavailable, "db down"));
               }});
  EXPECT_EQ(s.Put("x").status().code(), StatusCode::kUnavailable);
  EXPECT_TRUE(s.Contains(d[0]) && s.Contains(d[3]) && s.Contains(d[4]));
  std::filesystem::remove_all(dir);
}

TEST(DiskBlobStore, AFullDiskFailsTheWriteWithResourceExhaustedAndLosesNothing) {
  testing::TinyDisk disk("blob-full", 8);
  if (!disk.mounted()) GTEST_SKIP() << "cannot mount a tmpfs (not root?)";
  auto store = DiskBlobStore::Open(disk.dir() + "/cas");
  ASSERT_TRUE(store.ok());
  std::vector<std::pair<v1::Digest, std::string>> kept;
  Status full;
  for (int i = 0; i < 20 && full.ok(); ++i) {
    std::string data = RandomBytes(1 << 20, 40 + i);
    auto d = (*store)->Put(data);
    if (d.ok())
      kept.emplace_back(*d, std::move(data));
    else
      full = d.status();
  }
  ASSERT_FALSE(full.ok()) << "8 MiB took 20 MiB";
  EXPECT_EQ(full.code(), StatusCode::kResourceExhausted);
  EXPECT_NE(full.message().find("disk is full"), std::string::npos) << full.ToString();
  // An upload stream meets the full disk too.
  const std::string big = RandomBytes(6 << 20, 60);
  auto up = (*store)->BeginUpload(digest::DigestOf(big));
  Status st = up.status();
  if (up.ok()) {
    st = (*up)->Append(0, big);
    if (st.ok()) st = (*up)->Finish(digest::DigestOf(big).hash());
    (*up)->Discard();
  }
  EXPECT_EQ(st.code(), StatusCode::kResourceExhausted) << st.ToString();
  ASSERT_GE(kept.size(), 3u);
  for (const auto& [d, data] : kept) {
    auto back = (*store)->ReadAll(d);
    ASSERT_TRUE(back.ok());
    EXPECT_EQ(*back, data);
  }
}

}  // namespace
}  // namespace deltavol::server
