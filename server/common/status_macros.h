#pragma once
// Small status-propagation macros: this Abseil (20220623) ships none.

#include "absl/status/status.h"
#include "absl/status/statusor.h"

#define TETHER_STATUS_CONCAT_INNER_(a, b) a##b
#define TETHER_STATUS_CONCAT_(a, b) TETHER_STATUS_CONCAT_INNER_(a, b)

// Returns from the enclosing function if `expr` (an absl::Status) is not OK.
#define RETURN_IF_ERROR(expr)                    \
  do {                                           \
    ::absl::Status tether_status_ = (expr);      \
    if (!tether_status_.ok()) return tether_status_; \
  } while (0)

// ASSIGN_OR_RETURN(auto x, Foo()); declares or assigns `lhs` from a StatusOr,
// returning its status from the enclosing function on error.
#define ASSIGN_OR_RETURN(lhs, rexpr) \
  TETHER_ASSIGN_OR_RETURN_IMPL_(TETHER_STATUS_CONCAT_(tether_statusor_, __LINE__), lhs, rexpr)

#define TETHER_ASSIGN_OR_RETURN_IMPL_(statusor, lhs, rexpr) \
  auto statusor = (rexpr);                                  \
  if (!statusor.ok()) return std::move(statusor).status();  \
  lhs = std::move(statusor).value()
