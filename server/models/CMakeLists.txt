# The paper's measurement models. Links Eigen and Abseil only (no gRPC, no OpenCV).
tether_library(NAME tether_models
  SRCS gaussian.cc uwb.cc camera.cc fusion.cc
  PUBLIC_DEPS Eigen3::Eigen absl::status absl::statusor absl::strings absl::span)
