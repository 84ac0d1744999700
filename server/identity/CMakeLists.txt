tether_library(NAME tether_identity
  SRCS operator_store.cc sqlite_operator_store.cc
  PUBLIC_DEPS absl::status absl::statusor absl::synchronization absl::time absl::strings
  DEPS SQLite::SQLite3)
tether_test(NAME identity_test SRCS operator_store_test.cc DEPS tether_identity)
# Links SQLite itself too: the tests damage files behind the store's back.
tether_test(NAME sqlite_operator_store_test SRCS sqlite_operator_store_test.cc
  DEPS tether_identity SQLite::SQLite3)

# Identity scores from face, body and UWB evidence (used by the tracker, so
# this module comes before tracking).
tether_library(NAME tether_identity_scorer
  SRCS identity_scorer.cc
  PUBLIC_DEPS tether_config absl::time
  DEPS tether_models)
tether_test(NAME identity_scorer_test SRCS identity_scorer_test.cc DEPS tether_identity_scorer)
