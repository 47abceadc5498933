// Large buffers on transparent huge pages.
//
// The flip drivers copy the mesh into fresh slots on every call (1M tets: about
// 120 MB), and every kernel's output is a fresh array.  Fresh memory costs a
// page fault per 4 KB page on first touch: 26 ms per 80 MB on this machine,
// against 8 ms on 2 MB pages, which Linux hands out where asked (madvise) when
// transparent huge pages are set to "madvise" or "always" (numpy asks the same
// for its arrays).  Where they are off the request is a no-op.
#pragma once

#include <cstddef>
#include <cstdlib>
#include <new>

#if defined(__linux__)
#include <sys/mman.h>
#endif

namespace odt {

// Buffers from this size on are aligned to 2 MB and offered huge pages.
constexpr std::size_t kHugeFrom = std::size_t{4} << 20;
constexpr std::size_t kHugePage = std::size_t{2} << 20;

// Uninitialised storage for n objects of a trivial type T (at least one), 64-byte
// aligned; release it with big_free.  Throws std::bad_alloc.
template <typename T>
T* big_alloc(std::size_t n) {
  const std::size_t bytes = sizeof(T) * (n > 0 ? n : 1);
  const bool huge = bytes >= kHugeFrom;
  void* p = nullptr;
  if (posix_memalign(&p, huge ? kHugePage : 64, bytes) != 0) throw std::bad_alloc();
#if defined(__linux__) && defined(MADV_HUGEPAGE)
  if (huge) madvise(p, bytes - bytes % kHugePage, MADV_HUGEPAGE);
#endif
  return static_cast<T*>(p);
}

inline void big_free(void* p) noexcept { std::free(p); }

struct BigFree {
  void operator()(void* p) const noexcept { big_free(p); }
};

}  // namespace odt
