# `tether`: the command-line tools (subcommands in tether_main.cc).
add_executable(tether tether_main.cc)
target_link_libraries(tether PRIVATE tether_tools tether_recording tether_evaluation
  tether_perception absl::span)
target_link_libraries(tether PRIVATE tether_uwb_analysis)
tether_set_warnings(tether)

# Smoke run of the design tool with the built-in defaults.
add_test(NAME tether_uncertainty_cli COMMAND tether uncertainty --at 4,0 --at 6,-2)
# Smoke run of the accuracy evaluation (docs/accuracy.md).
add_test(NAME tether_evaluate_cli COMMAND tether evaluate --scenario straight_walk --duration 10)
# The several-seed summary (tools/evaluation/seeds.py, decisions/0011) on two seeds.
find_program(TETHER_PYTHON3 python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(TETHER_PYTHON3)
  add_test(NAME tether_evaluate_seeds
    COMMAND ${TETHER_PYTHON3} ${PROJECT_SOURCE_DIR}/tools/evaluation/seeds.py
            --tether $<TARGET_FILE:tether> --seeds 2 --scenario behind --oracle_scale)
  set_tests_properties(tether_evaluate_seeds PROPERTIES
    PASS_REGULAR_EXPRESSION "behind .*in band [0-2]/2, pooled 0[.][0-9]+, RMSE > 0.5 m: 0.*behind +x[0-9.]+ +0[.][0-9]+-[01][.][0-9]+ +in band [0-2]/2"
    FAIL_REGULAR_EXPRESSION "Traceback")
  # The split of a trace by state and motion (tools/evaluation/trace_split.py).
  add_test(NAME tether_trace_split
    COMMAND ${TETHER_PYTHON3} ${PROJECT_SOURCE_DIR}/tools/evaluation/trace_split_test.py
            --tether $<TARGET_FILE:tether>)
endif()

# `tetherd`: the service.
add_executable(tetherd tetherd_main.cc)
# Preset tsan: the happens-before edges that Debian's uninstrumented gRPC
# hides (tests/sanitizers/tsan_grpc_sync.cc, docs/decisions/0009); first, so
# that it comes before libgrpc++ and libgrpc in DT_NEEDED and interposes them.
if(TETHER_SANITIZER STREQUAL "tsan")
  add_library(tether_tsan_grpc_sync SHARED ${PROJECT_SOURCE_DIR}/tests/sanitizers/tsan_grpc_sync.cc)
  target_link_libraries(tether_tsan_grpc_sync PRIVATE gRPC::grpc++ ${CMAKE_DL_LIBS})
  target_include_directories(tether_tsan_grpc_sync PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(tetherd PRIVATE tether_tsan_grpc_sync)
endif()
target_link_libraries(tetherd PRIVATE tether_service tether_engine tether_config tether_identity
  tether_common
  tether_perception
  gRPC::grpc++_reflection absl::flags absl::flags_parse absl::flags_usage)
if(TARGET tether_identity_postgres)
  target_link_libraries(tetherd PRIVATE tether_identity_postgres)
endif()
tether_set_warnings(tetherd)
