tether_library(NAME tether_identity
  SRCS operator_store.cc
  PUBLIC_DEPS absl::status absl::statusor absl::synchronization absl::time absl::strings)
tether_test(NAME identity_test SRCS operator_store_test.cc DEPS tether_identity)
