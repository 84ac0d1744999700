// ThreadSanitizer happens-before annotations for Debian's uninstrumented
// Abseil synchronization library (preset `tsan` only; docs/decisions/0009).
//
// Debian 12's libabsl_synchronization.so is not built with -fsanitize=thread:
// absl::Mutex, absl::CondVar and absl::Notification synchronize with atomics
// and futexes that TSan cannot see, so every access guarded by an absl::Mutex
// would be reported as a race. This file defines those member functions in
// the executable, which interposes the library's definitions (for the
// project's calls and for the calls inside libabsl and libgrpc, which go
// through the PLT); each one calls the real function (dlsym RTLD_NEXT) and
// tells TSan about the acquire / release it implies. That is what Abseil does
// itself when it is compiled with TSan (ABSL_TSAN_MUTEX_* in mutex.cc), in a
// simpler form: plain acquire/release edges, no lock-order (deadlock)
// detection and no "mutex held" in reports.
//
// Reader locks get the same edges as writer locks, which orders readers
// among themselves: it can hide a race between two readers, never invent one.
//
// Built as a shared library that cmake/TetherHelpers.cmake links first into
// every executable of the tsan preset, so the dynamic linker finds these
// definitions before libabsl_synchronization's.

#include "absl/synchronization/mutex.h"
#include "absl/synchronization/notification.h"
#include "absl/time/time.h"
#include "tests/sanitizers/tsan_interpose.h"

namespace {

using tether::tsan::Real;

#define TETHER_REAL(type, mangled)                      \
  static const auto real = Real<type>(mangled)

void Acquire(const void* p) { __tsan_acquire(const_cast<void*>(p)); }
void Release(const void* p) { __tsan_release(const_cast<void*>(p)); }

// absl::Notification's notified_yet_ follows its Mutex (notification.h);
// HasBeenNotified() is inline (instrumented) and loads it with acquire.
static_assert(sizeof(absl::Mutex) == sizeof(void*), "absl::Mutex layout changed");
static_assert(sizeof(absl::Notification) == 2 * sizeof(void*), "absl::Notification layout changed");
const void* NotifiedFlag(const absl::Notification* n) {
  return reinterpret_cast<const char*>(n) + sizeof(absl::Mutex);
}

// absl evaluates the Condition of Await / LockWhen with the mutex held, but
// in whichever thread holds it then (the waiter, or another thread in its
// Unlock), inside the uninstrumented library: the evaluation is bracketed by
// an acquire and a release of the mutex so that what the predicate reads is
// ordered with the mutex's other critical sections.
struct AnnotatedCondition {
  const absl::Condition* cond;
  absl::Mutex* mu;
};
bool EvalAnnotated(void* arg) {
  const auto* a = static_cast<const AnnotatedCondition*>(arg);
  Acquire(a->mu);
  const bool r = a->cond->Eval();
  Release(a->mu);
  return r;
}

}  // namespace

// Declares `annotated`, a Condition that evaluates `cond` (of mutex `mu`)
// with the annotations above; valid for the enclosing call.
#define TETHER_ANNOTATED(cond, mu)                 \
  AnnotatedCondition annotated_arg{&(cond), (mu)}; \
  const Condition annotated(&EvalAnnotated, &annotated_arg)

namespace absl {
ABSL_NAMESPACE_BEGIN

using MuFn = void (*)(Mutex*);
using MuTryFn = bool (*)(Mutex*);
using MuCondFn = void (*)(Mutex*, const Condition&);
using MuCondTimeoutFn = bool (*)(Mutex*, const Condition&, Duration);
using MuCondDeadlineFn = bool (*)(Mutex*, const Condition&, Time);

void Mutex::Lock() {
  TETHER_REAL(MuFn, "_ZN4absl7debian35Mutex4LockEv");
  real(this);
  Acquire(this);
}

void Mutex::ReaderLock() {
  TETHER_REAL(MuFn, "_ZN4absl7debian35Mutex10ReaderLockEv");
  real(this);
  Acquire(this);
}

bool Mutex::TryLock() {
  TETHER_REAL(MuTryFn, "_ZN4absl7debian35Mutex7TryLockEv");
  const bool locked = real(this);
  if (locked) Acquire(this);
  return locked;
}

bool Mutex::ReaderTryLock() {
  TETHER_REAL(MuTryFn, "_ZN4absl7debian35Mutex13ReaderTryLockEv");
  const bool locked = real(this);
  if (locked) Acquire(this);
  return locked;
}

void Mutex::Unlock() {
  TETHER_REAL(MuFn, "_ZN4absl7debian35Mutex6UnlockEv");
  Release(this);
  real(this);
}

void Mutex::ReaderUnlock() {
  TETHER_REAL(MuFn, "_ZN4absl7debian35Mutex12ReaderUnlockEv");
  Release(this);
  real(this);
}

void Mutex::LockWhen(const Condition& cond) {
  TETHER_REAL(MuCondFn, "_ZN4absl7debian35Mutex8LockWhenERKNS0_9ConditionE");
  TETHER_ANNOTATED(cond, this);
  real(this, annotated);
  Acquire(this);
}

void Mutex::ReaderLockWhen(const Condition& cond) {
  TETHER_REAL(MuCondFn, "_ZN4absl7debian35Mutex14ReaderLockWhenERKNS0_9ConditionE");
  TETHER_ANNOTATED(cond, this);
  real(this, annotated);
  Acquire(this);
}

// The *WithTimeout / *WithDeadline variants hold the mutex on return whatever
// they answer.
bool Mutex::LockWhenWithTimeout(const Condition& cond, Duration timeout) {
  TETHER_REAL(MuCondTimeoutFn,
              "_ZN4absl7debian35Mutex19LockWhenWithTimeoutERKNS0_9ConditionENS0_8DurationE");
  TETHER_ANNOTATED(cond, this);
  const bool r = real(this, annotated, timeout);
  Acquire(this);
  return r;
}

bool Mutex::LockWhenWithDeadline(const Condition& cond, Time deadline) {
  TETHER_REAL(MuCondDeadlineFn,
              "_ZN4absl7debian35Mutex20LockWhenWithDeadlineERKNS0_9ConditionENS0_4TimeE");
  TETHER_ANNOTATED(cond, this);
  const bool r = real(this, annotated, deadline);
  Acquire(this);
  return r;
}

bool Mutex::ReaderLockWhenWithTimeout(const Condition& cond, Duration timeout) {
  TETHER_REAL(MuCondTimeoutFn,
              "_ZN4absl7debian35Mutex25ReaderLockWhenWithTimeoutERKNS0_9ConditionENS0_8DurationE");
  TETHER_ANNOTATED(cond, this);
  const bool r = real(this, annotated, timeout);
  Acquire(this);
  return r;
}

bool Mutex::ReaderLockWhenWithDeadline(const Condition& cond, Time deadline) {
  TETHER_REAL(MuCondDeadlineFn,
              "_ZN4absl7debian35Mutex26ReaderLockWhenWithDeadlineERKNS0_9ConditionENS0_4TimeE");
  TETHER_ANNOTATED(cond, this);
  const bool r = real(this, annotated, deadline);
  Acquire(this);
  return r;
}

// Await* release the mutex while they wait and hold it again on return.
void Mutex::Await(const Condition& cond) {
  TETHER_REAL(MuCondFn, "_ZN4absl7debian35Mutex5AwaitERKNS0_9ConditionE");
  TETHER_ANNOTATED(cond, this);
  Release(this);
  real(this, annotated);
  Acquire(this);
}

bool Mutex::AwaitWithTimeout(const Condition& cond, Duration timeout) {
  TETHER_REAL(MuCondTimeoutFn,
              "_ZN4absl7debian35Mutex16AwaitWithTimeoutERKNS0_9ConditionENS0_8DurationE");
  TETHER_ANNOTATED(cond, this);
  Release(this);
  const bool r = real(this, annotated, timeout);
  Acquire(this);
  return r;
}

bool Mutex::AwaitWithDeadline(const Condition& cond, Time deadline) {
  TETHER_REAL(MuCondDeadlineFn,
              "_ZN4absl7debian35Mutex17AwaitWithDeadlineERKNS0_9ConditionENS0_4TimeE");
  TETHER_ANNOTATED(cond, this);
  Release(this);
  const bool r = real(this, annotated, deadline);
  Acquire(this);
  return r;
}

using CvWaitFn = void (*)(CondVar*, Mutex*);
using CvTimeoutFn = bool (*)(CondVar*, Mutex*, Duration);
using CvDeadlineFn = bool (*)(CondVar*, Mutex*, Time);

void CondVar::Wait(Mutex* mu) {
  TETHER_REAL(CvWaitFn, "_ZN4absl7debian37CondVar4WaitEPNS0_5MutexE");
  Release(mu);
  real(this, mu);
  Acquire(mu);
}

bool CondVar::WaitWithTimeout(Mutex* mu, Duration timeout) {
  TETHER_REAL(CvTimeoutFn, "_ZN4absl7debian37CondVar15WaitWithTimeoutEPNS0_5MutexENS0_8DurationE");
  Release(mu);
  const bool r = real(this, mu, timeout);
  Acquire(mu);
  return r;
}

bool CondVar::WaitWithDeadline(Mutex* mu, Time deadline) {
  TETHER_REAL(CvDeadlineFn, "_ZN4absl7debian37CondVar16WaitWithDeadlineEPNS0_5MutexENS0_4TimeE");
  Release(mu);
  const bool r = real(this, mu, deadline);
  Acquire(mu);
  return r;
}

using NotifyFn = void (*)(Notification*);
using NWaitFn = void (*)(const Notification*);
using NTimeoutFn = bool (*)(const Notification*, Duration);
using NDeadlineFn = bool (*)(const Notification*, Time);

void Notification::Notify() {
  TETHER_REAL(NotifyFn, "_ZN4absl7debian312Notification6NotifyEv");
  Release(this);
  Release(NotifiedFlag(this));
  real(this);
}

void Notification::WaitForNotification() const {
  TETHER_REAL(NWaitFn, "_ZNK4absl7debian312Notification19WaitForNotificationEv");
  real(this);
  Acquire(this);
}

bool Notification::WaitForNotificationWithTimeout(Duration timeout) const {
  TETHER_REAL(NTimeoutFn,
              "_ZNK4absl7debian312Notification30WaitForNotificationWithTimeoutENS0_8DurationE");
  const bool r = real(this, timeout);
  if (r) Acquire(this);
  return r;
}

bool Notification::WaitForNotificationWithDeadline(Time deadline) const {
  TETHER_REAL(NDeadlineFn,
              "_ZNK4absl7debian312Notification31WaitForNotificationWithDeadlineENS0_4TimeE");
  const bool r = real(this, deadline);
  if (r) Acquire(this);
  return r;
}

ABSL_NAMESPACE_END
}  // namespace absl
