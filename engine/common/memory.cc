#include "common/memory.h"

#include <sys/mman.h>

#include <cstdint>

namespace deltavol {

void AdviseHugePages(void* p, size_t bytes) {
  constexpr uintptr_t kHuge = 2u << 20;
  if (p == nullptr || bytes < 2 * kHuge) return;
  const uintptr_t begin = (reinterpret_cast<uintptr_t>(p) + kHuge - 1) & ~(kHuge - 1);
  const uintptr_t end = (reinterpret_cast<uintptr_t>(p) + bytes) & ~(kHuge - 1);
  if (end > begin) madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
}

ByteBuffer AllocateBytes(size_t size) {
  ByteBuffer b;
  b.data.reset(new char[size > 0 ? size : 1]);  // default-initialised: not touched
  b.size = size;
  AdviseHugePages(b.data.get(), size);
  return b;
}

}  // namespace deltavol
