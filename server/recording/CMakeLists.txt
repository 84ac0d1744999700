tether_library(NAME tether_recording
  SRCS recording.cc recording_command.cc
  PUBLIC_DEPS tether_proto absl::status absl::statusor absl::strings absl::span)
tether_test(NAME recording_test SRCS recording_test.cc DEPS tether_recording)
