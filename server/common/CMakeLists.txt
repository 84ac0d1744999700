tether_library(NAME tether_common
  SRCS clock.cc
  PUBLIC_DEPS absl::status absl::statusor absl::time absl::synchronization)
tether_test(NAME common_test SRCS status_macros_test.cc clock_test.cc DEPS tether_common)
