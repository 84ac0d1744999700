# TypeScript client (clients/typescript): @grpc/grpc-js with messages generated
# from proto/ by ts-proto at build time, never committed.
#
#   clients/typescript/setup                      # npm ci from package-lock.json (scripts/setup runs it)
#   cmake --build build --target typescript_client   # generated/ + tsc -> clients/typescript/dist
#   ctest --test-dir build -R typescript_client --output-on-failure
#
# The generated code (generated/) and the compiled package (dist/) live in the
# package's own gitignored folders, next to its node_modules, so that Node
# resolves @grpc/grpc-js from them.
find_program(TETHER_NODE node)
find_program(TETHER_NPM npm)
set(ts_dir ${CMAKE_CURRENT_SOURCE_DIR})
if(NOT TETHER_NODE OR NOT TETHER_NPM)
  message(WARNING "TypeScript client: skipped (node and npm not found; Debian: nodejs npm)")
  return()
endif()
if(NOT EXISTS ${ts_dir}/node_modules/.bin/protoc-gen-ts_proto)
  message(WARNING "TypeScript client: skipped (clients/typescript/node_modules is missing: "
                  "run clients/typescript/setup, then configure again)")
  return()
endif()

if(DEFINED TETHER_PROTO_DIR)
  set(ts_proto_dir ${TETHER_PROTO_DIR})
else()
  set(ts_proto_dir ${PROJECT_SOURCE_DIR}/proto)
endif()
if(TARGET protobuf::protoc)
  set(ts_protoc $<TARGET_FILE:protobuf::protoc>)
else()
  find_program(ts_protoc protoc REQUIRED)
endif()

file(GLOB ts_sources CONFIGURE_DEPENDS ${ts_dir}/src/*.ts ${ts_dir}/test/*.ts)
set(ts_protos
  ${ts_proto_dir}/tether/v1/types.proto
  ${ts_proto_dir}/tether/v1/tracker.proto
  ${ts_proto_dir}/tether/v1/recording.proto)
set(ts_stamp ${CMAKE_CURRENT_BINARY_DIR}/typescript_client.stamp)

add_custom_command(
  OUTPUT ${ts_stamp}
  COMMAND ${CMAKE_COMMAND} -E env PROTOC=${ts_protoc}
          ${TETHER_NODE} scripts/generate.js --proto-dir ${ts_proto_dir}
  # From scratch, so that a removed source leaves no stale .js behind.
  COMMAND ${CMAKE_COMMAND} -E rm -rf dist
  COMMAND ${TETHER_NODE} node_modules/typescript/bin/tsc -p tsconfig.json
  COMMAND ${CMAKE_COMMAND} -E touch ${ts_stamp}
  WORKING_DIRECTORY ${ts_dir}
  DEPENDS ${ts_sources} ${ts_protos}
          ${ts_dir}/scripts/generate.js ${ts_dir}/tsconfig.json ${ts_dir}/package-lock.json
  COMMENT "TypeScript client: ts-proto (tether/v1/*.proto) and tsc -> clients/typescript/dist"
  VERBATIM)
add_custom_target(typescript_client ALL DEPENDS ${ts_stamp})

# `ctest` alone brings the compiled client up to date first.
add_test(NAME typescript_client_build
  COMMAND ${CMAKE_COMMAND} --build ${CMAKE_BINARY_DIR} --target typescript_client)
# RESOURCE_LOCK: two ninja runs in one build tree race on .ninja_log.
set_tests_properties(typescript_client_build PROPERTIES
  RESOURCE_LOCK tether_build_tree
  FIXTURES_SETUP tether_typescript_client
  LABELS clients)

set(ts_test_env
  "TETHER_SOURCE_DIR=${PROJECT_SOURCE_DIR}"
  "TETHER_DEFAULT_ASSETS_DIR=${TETHER_DEFAULT_ASSETS_DIR}")
if(TARGET tetherd)
  list(APPEND ts_test_env "TETHERD=$<TARGET_FILE:tetherd>")
else()
  message(WARNING "TypeScript client: no tetherd target; the tests that need the server skip")
endif()

add_test(NAME typescript_client
  COMMAND ${TETHER_NODE} ${ts_dir}/scripts/run-tests.js
  WORKING_DIRECTORY ${ts_dir})
set_tests_properties(typescript_client PROPERTIES
  ENVIRONMENT "${ts_test_env}"
  FIXTURES_REQUIRED tether_typescript_client
  LABELS clients
  # It starts tetherd (and restarts it) and measures stream behaviour.
  RUN_SERIAL TRUE
  TIMEOUT 180)

# The conformance driver (clients/conformance) appends
# "--target ADDR --cases FILE --assets DIR"; the runner needs the build above
# (tests: FIXTURES_REQUIRED tether_typescript_client).
set_property(GLOBAL APPEND PROPERTY TETHER_CONFORMANCE_RUNNERS
  "typescript=${TETHER_NODE} ${ts_dir}/dist/src/conformance.js")
