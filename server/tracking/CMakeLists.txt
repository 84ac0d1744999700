# Tracking over time: Kalman filters, assignment, track lifecycle, the
# followed operator's state machine. No gRPC, no OpenCV.
tether_library(NAME tether_tracking
  SRCS cv_filter.cc imm_filter.cc assignment.cc tracker.cc
  PUBLIC_DEPS tether_models tether_measurements tether_config tether_identity_scorer absl::status absl::statusor
              absl::strings absl::str_format absl::time)
tether_test(NAME tracking_test SRCS cv_filter_test.cc imm_filter_test.cc assignment_test.cc tracker_test.cc
  DEPS tether_tracking tether_sim)
tether_benchmark(NAME tracking_benchmark SRCS tracking_benchmark.cc DEPS tether_tracking)
# Fixed-size Eigen against cv::KalmanFilter (the benchmark only links OpenCV; the library does not).
tether_benchmark(NAME kalman_benchmark SRCS kalman_benchmark.cc DEPS tether_tracking opencv_core opencv_video)
