# UWB analyses on real data (docs/uwb-obstruction.md, docs/uwb-calibration.md):
# the DecaRanging log reader, CIR features and the obstruction-rule evaluation
# (`tether evaluate-obstruction`), and the range-offset and sigma calibration
# (`tether calibrate uwb`). Links neither gRPC nor OpenCV; zlib for the logs.
find_package(ZLIB REQUIRED)

tether_library(NAME tether_uwb_analysis
  SRCS stats.cc decaranging_log.cc cir_features.cc obstruction.cc obstruction_report.cc
       cucudasluv.cc calibration.cc calibration_report.cc uwb_commands.cc
  PUBLIC_DEPS tether_models tether_config tether_recording tether_tools Eigen3::Eigen
              absl::status absl::statusor absl::strings absl::str_format absl::span absl::time
  DEPS ZLIB::ZLIB)
# The shared assets (TETHER_ASSETS_DIR overrides at run time).
target_compile_definitions(tether_uwb_analysis PRIVATE
    TETHER_DEFAULT_ASSETS_DIR="${TETHER_DEFAULT_ASSETS_DIR}")

# Unit tests on synthetic data; the real-data tests skip when the assets are absent.
tether_test(NAME uwb_analysis_test
  SRCS decaranging_log_test.cc cir_features_test.cc obstruction_test.cc calibration_test.cc
  DEPS tether_uwb_analysis tether_sim tether_protoconv ZLIB::ZLIB)
