tether_library(NAME tether_identity
  SRCS operator_store.cc sqlite_operator_store.cc
  PUBLIC_DEPS absl::status absl::statusor absl::synchronization absl::time absl::strings
  DEPS tether_common SQLite::SQLite3)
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

# The fleet registry on PostgreSQL (libpq; Debian libpq-dev) and the robot's
# caching store in front of it. Tests start a real PostgreSQL server (Debian
# postgresql; skipped with a message when its binaries are absent).
find_package(PostgreSQL QUIET)
if(PostgreSQL_FOUND)
  tether_library(NAME tether_identity_postgres
    SRCS postgres_operator_store.cc caching_operator_store.cc
    PUBLIC_DEPS tether_identity absl::status absl::statusor absl::synchronization absl::time
    DEPS PostgreSQL::PostgreSQL absl::strings)
  target_compile_definitions(tether_identity_postgres PUBLIC TETHER_HAVE_POSTGRES=1)
  add_library(tether_postgres_test_server STATIC postgres_test_server.cc)
  target_include_directories(tether_postgres_test_server PUBLIC ${PROJECT_SOURCE_DIR})
  target_link_libraries(tether_postgres_test_server PUBLIC absl::status absl::statusor absl::strings)
  tether_set_warnings(tether_postgres_test_server)
  tether_test(NAME postgres_operator_store_test SRCS postgres_operator_store_test.cc
    DEPS tether_identity_postgres tether_postgres_test_server PostgreSQL::PostgreSQL)
  tether_test(NAME caching_operator_store_test SRCS caching_operator_store_test.cc
    DEPS tether_identity_postgres tether_postgres_test_server PostgreSQL::PostgreSQL)
else()
  message(STATUS "identity: PostgreSQL fleet store skipped (libpq not found; Debian: libpq-dev)")
endif()
