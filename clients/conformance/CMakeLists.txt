# Client conformance: one tetherd, every client's runner, the shared cases.
#
#   ctest --test-dir build -R client_conformance --output-on-failure
#
# Runners: Python (tether_client.conformance) when the Python stubs are built,
# plus every "lang=command" string other clients append, in their own
# CMakeLists.txt, to the global property TETHER_CONFORMANCE_RUNNERS:
#   set_property(GLOBAL APPEND PROPERTY TETHER_CONFORMANCE_RUNNERS
#                "typescript=node ${CMAKE_CURRENT_BINARY_DIR}/dist/conformance.js")
# (generator expressions such as $<TARGET_FILE:x> are fine). A client whose
# runner needs a ctest fixture first appends its name to the global property
# TETHER_CONFORMANCE_FIXTURES. This directory is added last (top-level
# CMakeLists.txt), after every client has registered. Each runner gets
# "--target ADDR --cases FILE --assets DIR" appended; see README.md.
if(NOT TARGET tetherd)
  message(STATUS "client_conformance: skipped (no tetherd target)")
  return()
endif()

set(TETHER_TEST_PYTHON /usr/bin/python3 CACHE FILEPATH
    "Python with grpcio, protobuf and pytest for the integration tests")

set(conformance_runners)
set(conformance_fixtures)
if(TARGET python_stubs)
  list(APPEND conformance_runners "python=${TETHER_TEST_PYTHON} -m tether_client.conformance")
  list(APPEND conformance_fixtures tether_python_stubs)
endif()
get_property(other_runners GLOBAL PROPERTY TETHER_CONFORMANCE_RUNNERS)
list(APPEND conformance_runners ${other_runners})
get_property(other_fixtures GLOBAL PROPERTY TETHER_CONFORMANCE_FIXTURES)
list(APPEND conformance_fixtures ${other_fixtures})
list(REMOVE_DUPLICATES conformance_fixtures)

if(NOT conformance_runners)
  message(STATUS "client_conformance: skipped (no client registered a runner)")
  return()
endif()

set(runner_args)
set(runner_names)
foreach(runner IN LISTS conformance_runners)
  list(APPEND runner_args --runner "${runner}")
  string(REGEX REPLACE "=.*" "" lang "${runner}")
  list(APPEND runner_names ${lang})
endforeach()
list(JOIN runner_names ", " runner_names)
message(STATUS "client_conformance: runners ${runner_names}")

add_test(NAME client_conformance
  COMMAND ${TETHER_TEST_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/run_conformance.py
          --cases ${CMAKE_CURRENT_SOURCE_DIR}/cases.json ${runner_args}
  WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
set_tests_properties(client_conformance PROPERTIES
  ENVIRONMENT
    "PYTHONPATH=${TETHER_PYTHON_STUBS_DIR}:${PROJECT_SOURCE_DIR}/clients/python;PYTHONDONTWRITEBYTECODE=1;TETHERD=$<TARGET_FILE:tetherd>;TETHER_SOURCE_DIR=${PROJECT_SOURCE_DIR};TETHER_DEFAULT_ASSETS_DIR=${TETHER_DEFAULT_ASSETS_DIR}"
  TIMEOUT 600
  RUN_SERIAL TRUE
  LABELS clients)
if(conformance_fixtures)
  set_tests_properties(client_conformance PROPERTIES FIXTURES_REQUIRED "${conformance_fixtures}")
endif()
