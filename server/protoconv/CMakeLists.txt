tether_library(NAME tether_protoconv
  SRCS protoconv.cc
  PUBLIC_DEPS tether_proto tether_measurements absl::statusor absl::strings)
