tether_library(NAME tether_common
  SRCS clock.cc cpu_latency.cc text.cc
  PUBLIC_DEPS absl::status absl::statusor absl::time absl::synchronization absl::strings
              absl::str_format)
tether_test(NAME common_test SRCS status_macros_test.cc clock_test.cc cpu_latency_test.cc text_test.cc DEPS tether_common)
