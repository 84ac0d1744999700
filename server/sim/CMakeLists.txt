# The built-in simulator (docs/simulator.md): scenes and simulated sensors.
tether_library(NAME tether_sim
  SRCS simulator.cc scenarios.cc
  PUBLIC_DEPS tether_measurements tether_config tether_models
              absl::status absl::statusor absl::strings absl::time)
tether_test(NAME sim_test SRCS simulator_test.cc scenarios_test.cc DEPS tether_sim)
