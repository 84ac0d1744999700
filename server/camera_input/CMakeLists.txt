# Camera input (docs/camera-input.md): recorded RGB-D sequences (a plain
# folder or the TUM RGB-D layout) and, when librealsense2 is found, the Intel
# RealSense driver, behind one CameraSourceInterface; the camera step into
# perception; capture-time stamping for live cameras.

# The RealSense driver: AUTO builds it when librealsense2 is found (it is not
# in Debian 12; Intel's apt repository has librealsense2-dev), ON requires
# it, OFF never builds it. Without it the factory answers kind realsense with
# "built without librealsense2".
set(TETHER_WITH_REALSENSE AUTO CACHE STRING
    "Build the Intel RealSense camera driver: AUTO (when librealsense2 is found), ON, OFF")
set_property(CACHE TETHER_WITH_REALSENSE PROPERTY STRINGS AUTO ON OFF)
set(TETHER_HAVE_REALSENSE OFF)
if(NOT TETHER_WITH_REALSENSE STREQUAL "OFF")
  find_package(realsense2 QUIET)
  if(realsense2_FOUND)
    set(TETHER_HAVE_REALSENSE ON)
    message(STATUS "camera_input: librealsense2 ${realsense2_VERSION} found; building the RealSense driver")
  elseif(TETHER_WITH_REALSENSE STREQUAL "ON")
    message(FATAL_ERROR "camera_input: TETHER_WITH_REALSENSE=ON but librealsense2 was not found "
                        "(install librealsense2-dev or set realsense2_DIR)")
  else()
    message(STATUS "camera_input: librealsense2 not found; building without the RealSense driver "
                   "(camera kind realsense will be refused; docs/camera-input.md)")
  endif()
else()
  message(STATUS "camera_input: TETHER_WITH_REALSENSE=OFF; building without the RealSense driver")
endif()

if(TETHER_HAVE_REALSENSE)
  set(realsense_srcs realsense_camera.cc)
  set(realsense_deps realsense2::realsense2)
else()
  set(realsense_srcs realsense_unavailable.cc)
  set(realsense_deps)
endif()

tether_library(NAME tether_camera_input
  SRCS intrinsics.cc rgbd_sequence.cc capture_time.cc camera_perception.cc camera_factory.cc
       ${realsense_srcs}
  PUBLIC_DEPS tether_perception tether_config tether_measurements tether_models tether_common
              opencv_core absl::status absl::statusor absl::strings absl::synchronization
              absl::time Threads::Threads
  DEPS opencv_imgcodecs yaml-cpp ${realsense_deps})
target_include_directories(tether_camera_input SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})

# Without the library, the driver is still compiled (not linked) against the
# librealsense2 headers that scripts/fetch-realsense-headers takes from npm,
# so it keeps compiling against the real API (-Werror in CI). Not linked into
# anything; docs/camera-input.md#realsense.
set(TETHER_REALSENSE_HEADERS_DIR "${PROJECT_SOURCE_DIR}/third_party/librealsense2/include"
    CACHE PATH "librealsense2 headers for the RealSense driver's compile check")
if(NOT TETHER_HAVE_REALSENSE AND NOT TETHER_WITH_REALSENSE STREQUAL "OFF")
  if(EXISTS "${TETHER_REALSENSE_HEADERS_DIR}/librealsense2/rs.hpp")
    add_library(tether_realsense_compile_check OBJECT realsense_camera.cc)
    target_include_directories(tether_realsense_compile_check SYSTEM PRIVATE
        "${TETHER_REALSENSE_HEADERS_DIR}")
    target_link_libraries(tether_realsense_compile_check PRIVATE
        tether_perception tether_config tether_measurements tether_models tether_common
        opencv_core absl::status absl::statusor absl::strings absl::time)
    tether_set_warnings(tether_realsense_compile_check)
    message(STATUS "camera_input: compiling the RealSense driver against the headers in "
                   "${TETHER_REALSENSE_HEADERS_DIR} (compile check only, not linked)")
  else()
    message(STATUS "camera_input: no librealsense2 headers at ${TETHER_REALSENSE_HEADERS_DIR}; "
                   "the RealSense driver is not compiled (scripts/fetch-realsense-headers)")
  endif()
endif()

# Readers, association, intrinsics, time: no models or photos needed.
tether_test(NAME camera_input_test
  SRCS intrinsics_test.cc rgbd_sequence_test.cc capture_time_test.cc camera_factory_test.cc
  DEPS tether_camera_input opencv_imgcodecs opencv_imgproc)
# The whole camera path on sequences built from the shared photos (skips
# without them or the models).
tether_test(NAME camera_input_pipeline_test
  SRCS camera_perception_test.cc
  DEPS tether_camera_input opencv_imgcodecs opencv_imgproc)
target_compile_definitions(camera_input_pipeline_test PRIVATE
    TETHER_DEFAULT_MODELS_DIR="${TETHER_DEFAULT_MODELS_DIR}")
