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
