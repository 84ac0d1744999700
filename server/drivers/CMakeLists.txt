# Sensor drivers: the UWB board on a serial port. POSIX termios; no gRPC, no OpenCV.
tether_library(NAME tether_drivers
  SRCS uwb_line_parser.cc serial_port.cc uwb_serial_driver.cc
  PUBLIC_DEPS tether_common tether_measurements absl::status absl::statusor absl::strings
              absl::synchronization absl::time Threads::Threads)

tether_library(NAME tether_uwb_parser_fuzz SRCS uwb_parser_fuzz.cc PUBLIC_DEPS tether_drivers)

tether_test(NAME drivers_test
  SRCS uwb_line_parser_test.cc uwb_serial_driver_test.cc uwb_parser_corpus_test.cc
  DEPS tether_drivers tether_uwb_parser_fuzz)
target_compile_definitions(drivers_test PRIVATE
  TETHER_UWB_FUZZ_CORPUS="${CMAKE_CURRENT_SOURCE_DIR}/fuzz_corpus/uwb")

# The libFuzzer target needs clang: configure with CXX=clang++-14 and
# -DTETHER_FUZZERS=ON (preset `fuzz`), then
#   build-fuzz/server/drivers/uwb_parser_fuzzer server/drivers/fuzz_corpus/uwb -max_total_time=60
if(TETHER_FUZZERS)
  add_executable(uwb_parser_fuzzer uwb_parser_fuzzer.cc)
  target_link_libraries(uwb_parser_fuzzer PRIVATE tether_uwb_parser_fuzz)
  target_compile_options(uwb_parser_fuzzer PRIVATE -fsanitize=fuzzer)
  target_link_options(uwb_parser_fuzzer PRIVATE -fsanitize=fuzzer)
endif()
