# Command-line tools behind the `tether` executable (server/main).
tether_library(NAME tether_tools
  SRCS flags.cc json_writer.cc uncertainty.cc uncertainty_svg.cc
  PUBLIC_DEPS tether_config tether_models absl::status absl::statusor absl::strings absl::span)

tether_test(NAME tools_test SRCS tools_test.cc DEPS tether_tools)
