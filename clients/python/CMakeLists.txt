# Python client (tether_client) and its generated stubs.
#
# The stubs are generated at build time into ${CMAKE_BINARY_DIR}/python and
# never committed: protoc --python_out for the messages, grpc_python_plugin for
# the service stubs. Use them with
#   PYTHONPATH=<build>/python:<src>/clients/python /usr/bin/python3 -m tether_client ...
# (or TETHER_PYTHON_STUBS=<build>/python; see tether_client/_stubs.py).
find_program(GRPC_PYTHON_PLUGIN grpc_python_plugin)
if(NOT GRPC_PYTHON_PLUGIN)
  message(WARNING "grpc_python_plugin not found (Debian: protobuf-compiler-grpc): "
                  "no Python stubs, no Python integration tests")
  return()
endif()
if(NOT DEFINED TETHER_PROTO_DIR)
  message(FATAL_ERROR "clients/python needs TETHER_PROTO_DIR (set by proto/CMakeLists.txt)")
endif()

set(TETHER_PYTHON_STUBS_DIR ${CMAKE_BINARY_DIR}/python CACHE INTERNAL
    "Where the generated Python stubs go")

set(python_protos tether/v1/types.proto tether/v1/tracker.proto tether/v1/recording.proto)
set(proto_files)
set(outputs)
foreach(rel ${python_protos})
  string(REGEX REPLACE "\\.proto$" "" stem ${rel})
  list(APPEND proto_files ${TETHER_PROTO_DIR}/${rel})
  list(APPEND outputs ${TETHER_PYTHON_STUBS_DIR}/${stem}_pb2.py
                      ${TETHER_PYTHON_STUBS_DIR}/${stem}_pb2_grpc.py)
endforeach()

add_custom_command(
  OUTPUT ${outputs}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${TETHER_PYTHON_STUBS_DIR}
  COMMAND protobuf::protoc
    -I${TETHER_PROTO_DIR}
    --python_out=${TETHER_PYTHON_STUBS_DIR}
    --grpc_python_out=${TETHER_PYTHON_STUBS_DIR}
    --plugin=protoc-gen-grpc_python=${GRPC_PYTHON_PLUGIN}
    ${proto_files}
  DEPENDS ${proto_files} protobuf::protoc
  COMMENT "protoc (Python) tether/v1/*.proto"
  VERBATIM)

add_custom_target(python_stubs ALL DEPENDS ${outputs})

# The client's own tests (pytest, clients/python/tests): the CLI as
# subprocesses, reconnection across a tetherd restart, deadlines, and TLS and
# bearer tokens against a small Python gRPC server. Needs tetherd (added
# before this directory) and /usr/bin/python3 with grpc, protobuf and pytest.
#   ctest --test-dir build -R python_client --output-on-failure
set(TETHER_TEST_PYTHON /usr/bin/python3 CACHE FILEPATH
    "Python with grpcio, protobuf and pytest for the integration tests")
if(NOT TARGET tetherd)
  message(STATUS "python_client tests: skipped (no tetherd target)")
  return()
endif()
execute_process(
  COMMAND ${TETHER_TEST_PYTHON} -c "import grpc, google.protobuf, pytest"
  RESULT_VARIABLE python_client_ok OUTPUT_QUIET ERROR_QUIET)
if(NOT python_client_ok EQUAL 0)
  message(WARNING "python_client tests: skipped (${TETHER_TEST_PYTHON} lacks grpc, protobuf or "
                  "pytest; Debian: python3-grpcio python3-protobuf python3-pytest)")
  return()
endif()

add_test(NAME python_client
  COMMAND ${TETHER_TEST_PYTHON} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/tests
  WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
set_tests_properties(python_client PROPERTIES
  ENVIRONMENT
    "PYTHONPATH=${TETHER_PYTHON_STUBS_DIR}:${CMAKE_CURRENT_SOURCE_DIR};PYTHONDONTWRITEBYTECODE=1;TETHERD=$<TARGET_FILE:tetherd>;TETHER_SOURCE_DIR=${PROJECT_SOURCE_DIR};TETHER_DEFAULT_ASSETS_DIR=${TETHER_DEFAULT_ASSETS_DIR}"
  # tests/CMakeLists.txt defines the fixture (it brings the stubs up to date);
  # ctest resolves fixtures when it runs, so the later add_subdirectory is fine.
  FIXTURES_REQUIRED tether_python_stubs
  TIMEOUT 180
  # It restarts tetherd and times reconnections: keep other tests off the cores.
  RUN_SERIAL TRUE
  LABELS clients)
