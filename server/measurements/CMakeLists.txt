tether_library(NAME tether_measurements
  SRCS measurements.cc
  PUBLIC_DEPS tether_models absl::time)
tether_test(NAME measurements_test SRCS measurements_test.cc DEPS tether_measurements)
