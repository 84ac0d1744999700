# Fleet tests: two tetherd processes on one real PostgreSQL server (Debian
# postgresql; the tests start it, as `nobody` when run as root, and skip when
# its binaries are absent). Needs tetherd built with the fleet store
# (operator_store.kind: postgres).
#
#   ctest --test-dir build -R fleet --output-on-failure
if(NOT TARGET tetherd OR NOT TARGET python_stubs OR NOT TARGET tether_identity_postgres)
  message(STATUS "fleet tests: skipped (they need tetherd, python_stubs and the PostgreSQL store)")
  return()
endif()
set(TETHER_TEST_PYTHON /usr/bin/python3 CACHE FILEPATH
    "Python with grpcio, protobuf and pytest for the integration tests")

add_test(NAME fleet
  COMMAND ${TETHER_TEST_PYTHON} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}
  WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
set(fleet_env "PYTHONPATH=${TETHER_PYTHON_STUBS_DIR}:${PROJECT_SOURCE_DIR}/clients/python;PYTHONDONTWRITEBYTECODE=1;TETHERD=$<TARGET_FILE:tetherd>;TETHER_BUILD_DIR=${CMAKE_BINARY_DIR};TETHER_SOURCE_DIR=${PROJECT_SOURCE_DIR};TETHER_DEFAULT_ASSETS_DIR=${TETHER_DEFAULT_ASSETS_DIR}")
if(TETHER_TSAN_SERVICE_ENV)
  list(APPEND fleet_env "${TETHER_TSAN_SERVICE_ENV}")
endif()
set_tests_properties(fleet PROPERTIES
  ENVIRONMENT "${fleet_env}"
  FIXTURES_REQUIRED tether_python_stubs
  TIMEOUT 600
  RUN_SERIAL TRUE
  LABELS "integration;fleet")
