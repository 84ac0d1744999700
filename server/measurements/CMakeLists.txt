tether_library(NAME tether_measurements
  SRCS measurements.cc
  PUBLIC_DEPS tether_models absl::time)
