# Go client (module tether.dev/tether/clients/go, package tether), its
# conformance runner and the example follow controller.
#
# Offline, from Debian 12's packages only (clients/go/debian-packages): the
# target go_client runs clients/go/generate (protoc + protoc-gen-go +
# protoc-gen-go-grpc into clients/go/tetherpb/, and clients/go/vendor/ linking
# /usr/share/gocode/src; both gitignored), then `go build`s
#   <build>/clients/go/tether-conformance   (a TETHER_CONFORMANCE_RUNNERS entry)
#   <build>/clients/go/follow
# with GOFLAGS=-mod=vendor, GOPROXY=off and GOCACHE/GOPATH in this build tree.
# ctest -R go_client runs `go test ./...` against the real tetherd.
find_program(GO_EXECUTABLE go)
find_program(PROTOC_GEN_GO protoc-gen-go)
find_program(PROTOC_GEN_GO_GRPC protoc-gen-go-grpc)
set(TETHER_GOCODE_SRC /usr/share/gocode/src CACHE PATH
    "Where Debian's golang-*-dev packages install Go sources")

set(go_missing)
if(NOT GO_EXECUTABLE)
  list(APPEND go_missing "go (golang-go)")
endif()
if(NOT TARGET protobuf::protoc)
  list(APPEND go_missing "protoc (protobuf-compiler)")
endif()
if(NOT PROTOC_GEN_GO)
  list(APPEND go_missing "protoc-gen-go")
endif()
if(NOT PROTOC_GEN_GO_GRPC)
  list(APPEND go_missing "protoc-gen-go-grpc")
endif()
foreach(mod google.golang.org/grpc google.golang.org/protobuf github.com/golang/protobuf
            golang.org/x/net golang.org/x/sys golang.org/x/text google.golang.org/genproto)
  if(NOT EXISTS ${TETHER_GOCODE_SRC}/${mod}/go.mod)
    list(APPEND go_missing "${TETHER_GOCODE_SRC}/${mod}")
  endif()
endforeach()
if(go_missing)
  list(JOIN go_missing ", " go_missing)
  message(WARNING "Go client skipped: missing ${go_missing} "
                  "(Debian: the packages in clients/go/debian-packages)")
  return()
endif()

if(NOT DEFINED TETHER_PROTO_DIR)
  set(TETHER_PROTO_DIR ${PROJECT_SOURCE_DIR}/proto)
endif()

set(go_src ${CMAKE_CURRENT_SOURCE_DIR})
set(go_bin ${CMAKE_CURRENT_BINARY_DIR})
# Offline, hermetic Go: no proxy, no user configuration, caches in the build tree.
set(go_env_list
  GOFLAGS=-mod=vendor GOPROXY=off GOSUMDB=off GO111MODULE=on GOWORK=off GOTOOLCHAIN=local
  GOENV=off GOCACHE=${go_bin}/gocache GOPATH=${go_bin}/gopath GOTELEMETRY=off)
set(go_env ${CMAKE_COMMAND} -E env ${go_env_list})

file(GLOB_RECURSE go_sources CONFIGURE_DEPENDS ${go_src}/*.go)
list(FILTER go_sources EXCLUDE REGEX "^${go_src}/(tetherpb|vendor)/")
set(go_protos ${TETHER_PROTO_DIR}/tether/v1/types.proto ${TETHER_PROTO_DIR}/tether/v1/tracker.proto
              ${TETHER_PROTO_DIR}/tether/v1/recording.proto)

add_custom_command(
  OUTPUT ${go_bin}/generate.stamp
  COMMAND ${go_env}
    PROTOC=$<TARGET_FILE:protobuf::protoc> PROTOC_GEN_GO=${PROTOC_GEN_GO}
    PROTOC_GEN_GO_GRPC=${PROTOC_GEN_GO_GRPC} GO=${GO_EXECUTABLE}
    TETHER_PROTO_DIR=${TETHER_PROTO_DIR} GOCODE_SRC=${TETHER_GOCODE_SRC}
    ${go_src}/generate
  COMMAND ${CMAKE_COMMAND} -E touch ${go_bin}/generate.stamp
  DEPENDS ${go_src}/generate ${go_src}/go.mod ${go_protos} ${go_sources} protobuf::protoc
  COMMENT "Go client: protoc-gen-go stubs (clients/go/tetherpb) and vendor/"
  VERBATIM)

add_custom_command(
  OUTPUT ${go_bin}/tether-conformance ${go_bin}/follow
  COMMAND ${go_env} ${GO_EXECUTABLE} build -o ${go_bin}/ ./cmd/tether-conformance ./cmd/follow
  WORKING_DIRECTORY ${go_src}
  DEPENDS ${go_bin}/generate.stamp ${go_sources}
  COMMENT "go build tether-conformance follow"
  VERBATIM)

add_custom_target(go_client ALL DEPENDS ${go_bin}/tether-conformance ${go_bin}/follow)

add_test(NAME go_client
  COMMAND ${GO_EXECUTABLE} test -count=1 ./...
  WORKING_DIRECTORY ${go_src})
set(go_test_env ${go_env_list}
  TETHER_SOURCE_DIR=${PROJECT_SOURCE_DIR}
  TETHER_DEFAULT_ASSETS_DIR=${TETHER_DEFAULT_ASSETS_DIR})
if(TARGET tetherd)
  list(APPEND go_test_env TETHERD=$<TARGET_FILE:tetherd>)
endif()
set_tests_properties(go_client PROPERTIES
  ENVIRONMENT "${go_test_env}"
  LABELS clients
  RUN_SERIAL TRUE
  TIMEOUT 600)

set_property(GLOBAL APPEND PROPERTY TETHER_CONFORMANCE_RUNNERS "go=${go_bin}/tether-conformance")
