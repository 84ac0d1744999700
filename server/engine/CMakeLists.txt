tether_library(NAME tether_engine
  SRCS ordered_queue.cc pipeline.cc engine.cc replay_source.cc simulator_source.cc live_source.cc
  PUBLIC_DEPS tether_config tether_measurements tether_models tether_recording tether_protoconv
              tether_sim tether_tracking tether_common tether_drivers tether_camera_input absl::synchronization
              absl::time)
target_compile_definitions(tether_engine PUBLIC TETHER_VERSION="${PROJECT_VERSION}")
tether_test(NAME engine_test SRCS ordered_queue_test.cc pipeline_test.cc engine_test.cc
  DEPS tether_engine)
# Clock jumps (docs/reliability.md): measurements stamped by a clock that steps
# forward and back, through the tracker.
tether_test(NAME clock_jump_test SRCS clock_jump_test.cc DEPS tether_engine)
# Recordings with hostile values (docs/reliability.md): mutated simulator
# records through the engine, either estimator.
tether_test(NAME hostile_replay_test SRCS hostile_replay_test.cc DEPS tether_engine)
