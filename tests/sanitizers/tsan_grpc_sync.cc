// ThreadSanitizer happens-before annotations for Debian's uninstrumented gRPC
// (preset `tsan`, linked into tetherd; docs/decisions/0009).
//
// gRPC's C++ callback API is header code, compiled (instrumented) into
// tetherd, but the hand-offs between its threads happen inside libgrpc and
// libgrpc++, which TSan cannot see (lock-free queues and combiners; atomics in
// the libraries' own copies of inline functions). Without the two edges below
// every served stream gives false reports between gRPC's own header
// functions (CallOpSet::FillOps against CallOpSet::FinalizeResult, or
// FinalizeResult against the ServerCallbackWriterImpl destructor), and with
// them the project's reactors look unordered too. Each edge is what the real
// library guarantees; neither orders anything else:
//
// 1. A batch started with grpc_call_start_batch happens before its completion
//    callback. For a callback-CQ tag created by the instrumented header code
//    (a grpc_completion_queue_functor whose functor_run is in this
//    executable), the tag handed to libgrpc is a wrapper whose functor
//    acquires what the starting thread released, then runs the original.
//    Other tags (libgrpc++'s own, or a completion-queue tag) go through
//    unchanged.
// 2. Every ServerCallbackCall::Unref happens before the OnDone it enables:
//    ScheduleOnDone (libgrpc++, reached through the PLT from the header and
//    from libgrpc++'s own MaybeDone) acquires the reference counter's address,
//    where TSan keeps the releases of the instrumented Unrefs. The same for
//    CallOnCancel and the cancellation counter.
//
// The functions are defined here, in a shared library before libgrpc++ and
// libgrpc in tetherd's DT_NEEDED list, so the dynamic linker finds them first;
// each calls the real one (dlsym RTLD_NEXT).

#include <link.h>
#include <sys/uio.h>
#include <unistd.h>

#include <atomic>
#include <cstdint>
#include <utility>
#include <vector>

#include <grpc/grpc.h>
#include <grpcpp/support/server_callback.h>

#include "tests/sanitizers/tsan_interpose.h"

namespace {

using tether::tsan::Real;

// The executable's code segments: a functor_run pointing there was set by
// the instrumented header code (CallbackWithSuccessTag, CallbackWithStatusTag).
using Ranges = std::vector<std::pair<std::uintptr_t, std::uintptr_t>>;
int AddMainProgramCode(dl_phdr_info* info, size_t, void* data) {
  auto* ranges = static_cast<Ranges*>(data);
  for (int i = 0; i < info->dlpi_phnum; ++i) {
    const ElfW(Phdr)& ph = info->dlpi_phdr[i];
    if (ph.p_type == PT_LOAD && (ph.p_flags & PF_X) != 0) {
      const std::uintptr_t begin = info->dlpi_addr + ph.p_vaddr;
      ranges->emplace_back(begin, begin + ph.p_memsz);
    }
  }
  return 1;  // the first object is the main program
}

bool InMainProgramCode(std::uintptr_t address) {
  static const Ranges* const ranges = [] {
    auto* r = new Ranges;
    dl_iterate_phdr(&AddMainProgramCode, r);
    return r;
  }();
  for (const auto& [begin, end] : *ranges) {
    if (address >= begin && address < end) return true;
  }
  return false;
}

// Reads the tag's first word without trusting it to be a pointer (a
// completion-queue tag may be any value): process_vm_readv fails with EFAULT
// where a load would crash.
bool IsHeaderFunctor(void* tag) {
  if (tag == nullptr) return false;
  std::uintptr_t word = 0;
  iovec local{&word, sizeof(word)};
  iovec remote{tag, sizeof(word)};
  if (process_vm_readv(getpid(), &local, 1, &remote, 1, 0) != sizeof(word)) return false;
  return InMainProgramCode(word);
}

struct WrappedFunctor {
  grpc_completion_queue_functor base;  // first: libgrpc sees only this
  grpc_completion_queue_functor* original;
};

void RunWrapped(grpc_completion_queue_functor* base, int ok) {
  __tsan_acquire(base);
  auto* wrapped = reinterpret_cast<WrappedFunctor*>(base);
  grpc_completion_queue_functor* original = wrapped->original;
  delete wrapped;
  original->functor_run(original, ok);
}

// ServerCallbackCall's layout (server_callback.h): the vtable pointer, then
// on_cancel_conditions_remaining_ and callbacks_outstanding_.
struct CallCounters {
  void* vptr;
  std::atomic_int on_cancel_conditions_remaining;
  std::atomic_int callbacks_outstanding;
};
static_assert(sizeof(grpc::internal::ServerCallbackCall) == sizeof(CallCounters),
              "grpc::internal::ServerCallbackCall's layout changed");

CallCounters* Counters(grpc::internal::ServerCallbackCall* call) {
  return reinterpret_cast<CallCounters*>(call);
}

}  // namespace

extern "C" grpc_call_error grpc_call_start_batch(grpc_call* call, const grpc_op* ops, size_t nops,
                                                 void* tag, void* reserved) {
  using Fn = grpc_call_error (*)(grpc_call*, const grpc_op*, size_t, void*, void*);
  static const auto real = Real<Fn>("grpc_call_start_batch");
  if (!IsHeaderFunctor(tag)) return real(call, ops, nops, tag, reserved);
  auto* original = static_cast<grpc_completion_queue_functor*>(tag);
  auto* wrapped = new WrappedFunctor{};
  wrapped->base.functor_run = &RunWrapped;
  wrapped->base.inlineable = original->inlineable;
  wrapped->original = original;
  __tsan_release(&wrapped->base);
  const grpc_call_error result = real(call, ops, nops, &wrapped->base, reserved);
  if (result != GRPC_CALL_OK) delete wrapped;  // no completion comes for a refused batch
  return result;
}

namespace grpc::internal {

void ServerCallbackCall::ScheduleOnDone(bool inline_ondone) {
  using Fn = void (*)(ServerCallbackCall*, bool);
  static const auto real = Real<Fn>("_ZN4grpc8internal18ServerCallbackCall14ScheduleOnDoneEb");
  __tsan_acquire(&Counters(this)->callbacks_outstanding);
  real(this, inline_ondone);
}

void ServerCallbackCall::CallOnCancel(ServerReactor* reactor) {
  using Fn = void (*)(ServerCallbackCall*, ServerReactor*);
  static const auto real =
      Real<Fn>("_ZN4grpc8internal18ServerCallbackCall12CallOnCancelEPNS0_13ServerReactorE");
  __tsan_acquire(&Counters(this)->on_cancel_conditions_remaining);
  real(this, reactor);
}

}  // namespace grpc::internal
