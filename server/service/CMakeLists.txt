tether_library(NAME tether_service
  SRCS tracker_service.cc identity_rpcs.cc image_analysis.cc status_util.cc auth.cc
    listen_address.cc
  PUBLIC_DEPS tether_engine tether_identity tether_identity_scorer tether_perception tether_proto gRPC::grpc++ absl::synchronization)
target_compile_definitions(tether_service PUBLIC TETHER_VERSION="${PROJECT_VERSION}")

tether_test(NAME listen_address_test SRCS listen_address_test.cc DEPS tether_service)
