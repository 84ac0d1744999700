# tether_loadgen: StreamTargetPose load generator (gRPC C++ callback or
# completion-queue API), see
# docs/performance.md. Paths use CMAKE_CURRENT_LIST_DIR so the file also works
# when included rather than added as a subdirectory.
add_executable(tether_loadgen ${CMAKE_CURRENT_LIST_DIR}/loadgen.cc)
target_link_libraries(tether_loadgen PRIVATE tether_proto tether_common gRPC::grpc++ absl::flags
  absl::flags_parse absl::flags_usage absl::synchronization)
tether_set_warnings(tether_loadgen)

# Smoke test: a few subscribers for 2 s against a tetherd it starts itself
# (built-in simulator, free loopback port); --check fails on missing poses or
# insane latency / server figures.
if(TARGET tetherd)
  add_test(NAME tether_loadgen_smoke
    COMMAND tether_loadgen --spawn_server $<TARGET_FILE:tetherd> --subscribers 5 --stalled 1
            --warmup_s 1 --duration_s 2 --check --check_min_rate_hz 25
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(tether_loadgen_smoke PROPERTIES LABELS load TIMEOUT 15)
  # The same with one fan-out thread (the default is two): every reader is
  # served (--check fails on a failed stream or a reader under 25 Hz).
  add_test(NAME tether_loadgen_smoke_one_fanout_thread
    COMMAND tether_loadgen --spawn_server $<TARGET_FILE:tetherd>
            --spawn_config ${CMAKE_CURRENT_SOURCE_DIR}/one_fanout_thread.yaml
            --subscribers 7 --stalled 1 --warmup_s 1 --duration_s 2 --check --check_min_rate_hz 25
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(tether_loadgen_smoke_one_fanout_thread PROPERTIES LABELS load TIMEOUT 15)
  # Readers on completion queues (--reader_api cq), stalled subscribers with
  # 64 KB windows (no BDP probing): --check fails on a failed stream, a
  # reader under 25 Hz, or a stalled subscriber that got a pose.
  add_test(NAME tether_loadgen_smoke_cq_readers
    COMMAND tether_loadgen --spawn_server $<TARGET_FILE:tetherd> --subscribers 5 --stalled 2
            --reader_api cq --reader_threads 2 --stalled_bdp_probe=false
            --warmup_s 1 --duration_s 2 --check --check_min_rate_hz 25
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(tether_loadgen_smoke_cq_readers PROPERTIES LABELS load TIMEOUT 15)
  # Over a Unix socket (--spawn_listen unix; service.listen unix:PATH): the
  # same checks, and the server's pid found by the socket (/proc/net/unix).
  add_test(NAME tether_loadgen_smoke_unix
    COMMAND tether_loadgen --spawn_server $<TARGET_FILE:tetherd> --spawn_listen unix
            --subscribers 5 --stalled 1 --stalled_bdp_probe=false --warmup_s 1 --duration_s 2
            --check --check_min_rate_hz 25
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(tether_loadgen_smoke_unix PROPERTIES LABELS load TIMEOUT 15)
  # Pinned (--server_cpus, --cpus; CPU 0 exists everywhere): --check fails
  # unless the kernel reports the affinity asked for.
  add_test(NAME tether_loadgen_smoke_pinned
    COMMAND tether_loadgen --spawn_server $<TARGET_FILE:tetherd> --server_cpus 0 --cpus 0
            --subscribers 3 --warmup_s 1 --duration_s 2 --check --check_min_rate_hz 25
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(tether_loadgen_smoke_pinned PROPERTIES LABELS load TIMEOUT 15)
  # Stalled subscribers in a frozen (SIGSTOPped) child process: nothing reads
  # their sockets; the readers must still be served (--check).
  add_test(NAME tether_loadgen_smoke_frozen_stalled
    COMMAND tether_loadgen --spawn_server $<TARGET_FILE:tetherd> --subscribers 5 --stalled 3
            --stalled_frozen --warmup_s 1 --duration_s 2 --check --check_min_rate_hz 25
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(tether_loadgen_smoke_frozen_stalled PROPERTIES LABELS load TIMEOUT 20)
  # With a 1 s keepalive (1 s timeout) the server closes the frozen
  # connections within the 4 s window, and the readers carry on.
  add_test(NAME tether_loadgen_keepalive_closes_frozen
    COMMAND tether_loadgen --spawn_server $<TARGET_FILE:tetherd>
            --spawn_config ${CMAKE_CURRENT_SOURCE_DIR}/keepalive_1s.yaml
            --subscribers 5 --stalled 3 --stalled_frozen --warmup_s 1 --duration_s 4 --check
            --check_min_rate_hz 25 --check_frozen_closed
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(tether_loadgen_keepalive_closes_frozen PROPERTIES LABELS load TIMEOUT 25)
endif()

# tether_socket_floor: the same fan-out with bare sockets between two
# processes, no gRPC: the machine's own floor for the load generator's
# figures (docs/performance.md). Smoke test: 20 connections of each kind for
# 1 s; --check fails on a connection under half the rate or insane figures.
add_executable(tether_socket_floor ${CMAKE_CURRENT_LIST_DIR}/socket_floor.cc)
target_include_directories(tether_socket_floor PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(tether_socket_floor PRIVATE absl::flags absl::flags_parse absl::flags_usage
  absl::synchronization Threads::Threads)
tether_set_warnings(tether_socket_floor)
foreach(transport unix tcp)
  add_test(NAME tether_socket_floor_smoke_${transport}
    COMMAND tether_socket_floor --transport ${transport} --connections 20 --warmup_s 0.5
            --duration_s 1 --check)
  set_tests_properties(tether_socket_floor_smoke_${transport} PROPERTIES LABELS load TIMEOUT 15)
endforeach()

# tools/loadgen/load_targets.py, the runs docs/performance.md holds to the
# targets, at a twentieth of the readers and 1 s windows: every run completes
# and yields the figures the table needs (exit 1 otherwise).
if(TARGET tetherd)
  find_program(TETHER_PYTHON3 python3 PATHS /usr/bin NO_DEFAULT_PATH)
  if(TETHER_PYTHON3)
    add_test(NAME tether_load_targets_smoke
      COMMAND ${TETHER_PYTHON3} ${CMAKE_CURRENT_LIST_DIR}/load_targets.py
              --loadgen $<TARGET_FILE:tether_loadgen> --tetherd $<TARGET_FILE:tetherd>
              --socket_floor $<TARGET_FILE:tether_socket_floor>
              --scale 0.05 --rounds 1 --duration_s 1 --stalled_duration_s 1 --warmup_s 1
      WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
    set_tests_properties(tether_load_targets_smoke PROPERTIES LABELS load TIMEOUT 90)
  endif()
endif()

# tools/loadgen/cpu_per_pose.py, which relates the load runs' p99 to the CPU
# one pose costs: its arithmetic and its choice of runs, on made-up results.
find_program(TETHER_PYTHON3 python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(TETHER_PYTHON3)
  add_test(NAME tether_cpu_per_pose
    COMMAND ${TETHER_PYTHON3} ${CMAKE_CURRENT_LIST_DIR}/cpu_per_pose_test.py)
  set_tests_properties(tether_cpu_per_pose PROPERTIES LABELS load TIMEOUT 30)
endif()
