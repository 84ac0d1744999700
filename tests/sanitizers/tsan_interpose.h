// Shared by the TSan interposers (tsan_absl_sync.cc, tsan_grpc_sync.cc): the
// TSan annotation entry points and the lookup of the function an interposer
// stands in front of.
#ifndef TETHER_TESTS_SANITIZERS_TSAN_INTERPOSE_H_
#define TETHER_TESTS_SANITIZERS_TSAN_INTERPOSE_H_

#include <dlfcn.h>

#include <cstdio>
#include <cstdlib>

extern "C" {
void __tsan_acquire(void* addr);
void __tsan_release(void* addr);
}

namespace tether::tsan {

// The next definition of `symbol` after the interposer's (the library's
// own); aborts when there is none, since the build then interposes nothing.
template <typename Fn>
Fn Real(const char* symbol) {
  void* f = dlsym(RTLD_NEXT, symbol);
  if (f == nullptr) {
    std::fprintf(stderr, "tsan interposer: %s not found: %s\n", symbol, dlerror());
    std::abort();
  }
  return reinterpret_cast<Fn>(f);
}

}  // namespace tether::tsan

#endif  // TETHER_TESTS_SANITIZERS_TSAN_INTERPOSE_H_
