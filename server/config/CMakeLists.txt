# Configuration: the YAML schema (docs/configuration.md) read into TetherConfig.
tether_library(NAME tether_config
  SRCS config.cc yaml_describe.cc
  PUBLIC_DEPS tether_models absl::status absl::statusor absl::time absl::strings absl::str_format
  DEPS yaml-cpp)

# The parser's fuzz entry point (config_fuzz.h): the libFuzzer target below
# and config_test's corpus replay share it.
tether_library(NAME tether_config_fuzz SRCS config_fuzz.cc
  PUBLIC_DEPS tether_config absl::status absl::statusor absl::strings absl::time)

tether_test(NAME config_test SRCS config_test.cc config_corpus_test.cc
  DEPS tether_config tether_config_fuzz)
# The example configurations under deploy/config/ are parsed by config_test.
target_compile_definitions(config_test PRIVATE
    TETHER_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    TETHER_CONFIG_FUZZ_CORPUS="${CMAKE_CURRENT_SOURCE_DIR}/fuzz_corpus")

# The libFuzzer target needs clang: configure with preset `fuzz`, then
#   cmake --build build-fuzz --target config_fuzzer
#   build-fuzz/server/config/config_fuzzer -max_total_time=300 \
#       /tmp/config-corpus server/config/fuzz_corpus
# (new inputs go to the first folder; docs/reliability.md).
if(TETHER_FUZZERS)
  add_executable(config_fuzzer config_fuzzer.cc)
  target_link_libraries(config_fuzzer PRIVATE tether_config_fuzz)
  target_compile_options(config_fuzzer PRIVATE -fsanitize=fuzzer)
  target_link_options(config_fuzzer PRIVATE -fsanitize=fuzzer)
endif()
