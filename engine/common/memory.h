// Large arrays and transparent huge pages.
//
// First-touch page faults are the cost of fresh memory, far cheaper per byte with 2 MiB pages
// than with 4 KiB ones on the VMs deltavol runs on (docs/benchmarks.md). Arrays of many MB
// (a parsed 100 MB STL, a scan, a batch of query results) therefore ask for huge pages before
// they are first written. The advice is only a hint: where THP is disabled nothing changes.
#pragma once

#include <cstddef>
#include <memory>
#include <vector>

namespace deltavol {

// madvise(MADV_HUGEPAGE) on the 2 MiB-aligned part of [p, p + bytes), if it is at least 4 MiB.
void AdviseHugePages(void* p, size_t bytes);

// v->reserve(n) followed by the advice, before any element is constructed.
template <typename T>
void ReserveLarge(std::vector<T>* v, size_t n) {
  if (n <= v->capacity()) return;
  v->reserve(n);
  AdviseHugePages(v->data(), n * sizeof(T));
}

// v->resize(n) with huge-page advice for the new storage.
template <typename T>
void ResizeLarge(std::vector<T>* v, size_t n) {
  ReserveLarge(v, n);
  v->resize(n);
}

// Uninitialised bytes with huge-page advice (e.g. a whole input file).
struct ByteBuffer {
  std::unique_ptr<char[]> data;
  size_t size = 0;
};
ByteBuffer AllocateBytes(size_t size);

}  // namespace deltavol
