# The paper's measurement models. Links Eigen and Abseil only (no gRPC, no OpenCV).
tether_library(NAME tether_models
  SRCS gaussian.cc uwb.cc camera.cc fusion.cc similarity.cc
  PUBLIC_DEPS Eigen3::Eigen absl::status absl::statusor absl::strings absl::span)

tether_test(NAME models_test
  SRCS gaussian_test.cc uwb_test.cc camera_test.cc fusion_test.cc similarity_test.cc
  DEPS tether_models)

tether_benchmark(NAME models_benchmark SRCS models_benchmark.cc DEPS tether_models)
