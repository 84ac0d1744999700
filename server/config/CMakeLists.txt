# Configuration: the YAML schema (docs/configuration.md) read into TetherConfig.
tether_library(NAME tether_config
  SRCS config.cc
  PUBLIC_DEPS tether_models absl::status absl::statusor absl::time absl::strings
  DEPS yaml-cpp)

tether_test(NAME config_test SRCS config_test.cc DEPS tether_config)
# The example configurations under deploy/config/ are parsed by config_test.
target_compile_definitions(config_test PRIVATE
    TETHER_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
