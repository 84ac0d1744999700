# Accuracy evaluation against the simulator's or a recording's ground truth
# (`tether evaluate`, docs/accuracy.md): sensors alone, the per-frame pipeline
# and the tracker.
tether_library(NAME tether_evaluation
  SRCS evaluation.cc evaluate_command.cc
  PUBLIC_DEPS tether_engine tether_recording tether_tracking tether_sim tether_tools tether_config
              tether_models tether_measurements tether_common absl::status absl::statusor absl::strings
              absl::str_format absl::span absl::time)
tether_test(NAME evaluation_test SRCS evaluation_test.cc DEPS tether_evaluation tether_protoconv)
