# One small library target per module, with explicit dependencies.
#   tether_library(NAME tether_models SRCS uwb.cc ... DEPS Eigen3::Eigen ...)
#   tether_test(NAME uwb_test SRCS uwb_test.cc DEPS tether_models)
#   tether_benchmark(NAME models_benchmark SRCS ... DEPS ...)

function(tether_set_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wshadow
                         -Wnon-virtual-dtor -Wno-unused-parameter)
  if(TETHER_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()

function(tether_library)
  cmake_parse_arguments(ARG "" "NAME" "SRCS;DEPS;PUBLIC_DEPS" ${ARGN})
  add_library(${ARG_NAME} STATIC ${ARG_SRCS})
  target_include_directories(${ARG_NAME} PUBLIC ${PROJECT_SOURCE_DIR})
  target_link_libraries(${ARG_NAME} PUBLIC ${ARG_PUBLIC_DEPS} PRIVATE ${ARG_DEPS})
  tether_set_warnings(${ARG_NAME})
endfunction()

function(tether_test)
  cmake_parse_arguments(ARG "" "NAME" "SRCS;DEPS" ${ARGN})
  add_executable(${ARG_NAME} ${ARG_SRCS})
  target_link_libraries(${ARG_NAME} PRIVATE ${ARG_DEPS} GTest::gmock GTest::gtest_main)
  target_compile_definitions(${ARG_NAME} PRIVATE
      TETHER_DEFAULT_ASSETS_DIR="${TETHER_DEFAULT_ASSETS_DIR}")
  tether_set_warnings(${ARG_NAME})
  # Each test carries its executable's name as a label: the sanitizer presets
  # (CMakePresets.json, docs/decisions/0009) select executables by label.
  gtest_discover_tests(${ARG_NAME} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS ${ARG_NAME})
endfunction()

function(tether_benchmark)
  cmake_parse_arguments(ARG "" "NAME" "SRCS;DEPS" ${ARGN})
  if(NOT TETHER_BUILD_BENCHMARKS)
    return()
  endif()
  add_executable(${ARG_NAME} ${ARG_SRCS})
  target_link_libraries(${ARG_NAME} PRIVATE ${ARG_DEPS} benchmark::benchmark benchmark::benchmark_main)
  tether_set_warnings(${ARG_NAME})
endfunction()

# Preset tsan (TETHER_SANITIZER=tsan): every target links the TSan annotations
# for Debian's uninstrumented Abseil synchronization (tests/sanitizers/
# tsan_absl_sync.cc, docs/decisions/0009); without them every absl::Mutex
# would look like a race. A shared library, first in each executable's
# DT_NEEDED list, so its definitions interpose libabsl_synchronization's for
# every caller (the project, libabsl, libgrpc).
if(TETHER_SANITIZER STREQUAL "tsan")
  add_library(tether_tsan_absl_sync SHARED ${PROJECT_SOURCE_DIR}/tests/sanitizers/tsan_absl_sync.cc)
  target_include_directories(tether_tsan_absl_sync PRIVATE ${PROJECT_SOURCE_DIR})
  link_libraries(tether_tsan_absl_sync)
endif()
