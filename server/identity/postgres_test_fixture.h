#pragma once
// Shared by the PostgreSQL store tests: one throwaway server per test binary
// (initdb takes seconds), the `tether` schema dropped before each test.

#include <libpq-fe.h>

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "gtest/gtest.h"
#include "server/identity/operator_store.h"
#include "server/identity/operator_store_test_util.h"
#include "server/identity/postgres_test_server.h"

namespace tether::identity {

inline testing::PostgresTestServer* g_postgres = nullptr;
inline std::string g_postgres_skip;

class PostgresTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (g_postgres != nullptr || !g_postgres_skip.empty()) return;
    auto server = testing::PostgresTestServer::Start();
    if (!server.ok()) {
      g_postgres_skip = std::string(server.status().message());
      if (!absl::IsNotFound(server.status())) {
        ADD_FAILURE() << "cannot start PostgreSQL: " << server.status();
      }
      return;
    }
    g_postgres = server->release();  // lives until exit; removed by the atexit below
    std::atexit([] { delete g_postgres; });
  }
  void SetUp() override {
    if (g_postgres == nullptr) {
      GTEST_SKIP() << "no PostgreSQL server: " << g_postgres_skip;
    }
    if (!g_postgres->running()) {
      ASSERT_TRUE(g_postgres->Restart().ok());
    }
    ASSERT_EQ(g_postgres->Psql("DROP SCHEMA IF EXISTS tether CASCADE"), "");
    static int counter = 0;
    dir_ = absl::StrCat(::testing::TempDir(), "tether-pgtest-", ::getpid(), "-", counter++);
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override {
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }
  static std::string conninfo() { return g_postgres->conninfo(); }
  static testing::PostgresTestServer& server() { return *g_postgres; }
  std::string Path(const std::string& name) const { return dir_ + "/" + name; }

  // The first column of each row, through a connection of the test's own.
  static std::vector<std::string> Query(const std::string& sql) {
    std::vector<std::string> rows;
    PGconn* c = PQconnectdb(conninfo().c_str());
    PGresult* r = PQexec(c, sql.c_str());
    if (PQresultStatus(r) != PGRES_TUPLES_OK) {
      ADD_FAILURE() << sql << ": " << PQerrorMessage(c);
    } else {
      for (int i = 0; i < PQntuples(r); ++i) rows.push_back(PQgetvalue(r, i, 0));
    }
    PQclear(r);
    PQfinish(c);
    return rows;
  }

 private:
  std::string dir_;
};

}  // namespace tether::identity
