#include "server/identity/postgres_operator_store.h"

#include <algorithm>
#include <chrono>
#include <random>
#include <thread>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/identity/caching_operator_store.h"
#include "server/identity/operator_store_contract_test.h"
#include "server/identity/postgres_test_fixture.h"

namespace tether::identity {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

// ---------------------------------------------------------------------------
// The OperatorStoreInterface contract (operator_store_contract_test.h), for
// the registry itself and for a robot's caching store in front of it.

struct PostgresEnv : PostgresTest {
  static constexpr const char* kName = "Postgres";
  std::unique_ptr<OperatorStoreInterface> MakeStore() {
    auto store = PostgresOperatorStore::Open(conninfo());
    if (!store.ok()) {
      ADD_FAILURE() << store.status();
      return nullptr;
    }
    return std::move(*store);
  }
};

struct CachingEnv : PostgresTest {
  static constexpr const char* kName = "Caching";
  std::unique_ptr<OperatorStoreInterface> MakeStore() {
    CachingStoreOptions options;
    options.conninfo = conninfo();
    options.cache_path = Path("cache.db");
    auto store = CachingOperatorStore::Open(options);
    if (!store.ok()) {
      ADD_FAILURE() << store.status();
      return nullptr;
    }
    return std::move(*store);
  }
};

using FleetStoreEnvs = ::testing::Types<PostgresEnv, CachingEnv>;
INSTANTIATE_TYPED_TEST_SUITE_P(Fleet, OperatorStoreContractTest, FleetStoreEnvs, ContractEnvNames);

// ---------------------------------------------------------------------------
// PostgreSQL specifics.

class PostgresStoreTest : public PostgresTest {
 protected:
  std::unique_ptr<PostgresOperatorStore> OpenOrDie() {
    auto store = PostgresOperatorStore::Open(conninfo());
    EXPECT_TRUE(store.ok()) << store.status();
    return store.ok() ? std::move(*store) : nullptr;
  }
};

TEST_F(PostgresStoreTest, MigratesAnEmptyDatabase) {
  auto store = OpenOrDie();
  ASSERT_NE(store, nullptr);
  EXPECT_THAT(Query("SELECT version FROM tether.schema_version"), ElementsAre("1"));
  EXPECT_THAT(Query("SELECT table_name FROM information_schema.tables WHERE table_schema = "
                    "'tether' ORDER BY 1"),
              ElementsAre("changes", "images", "operators", "schema_version", "templates"));
  // Opening again (a second tetherd) changes nothing.
  auto again = OpenOrDie();
  EXPECT_THAT(Query("SELECT count(*) FROM tether.schema_version"), ElementsAre("1"));
}

TEST_F(PostgresStoreTest, MigratesAnOlderDatabaseKeepingItsData) {
  // A database at version 1 with an operator, then a build with a step 2.
  PGconn* c = PQconnectdb(conninfo().c_str());
  ASSERT_EQ(PQstatus(c), CONNECTION_OK);
  std::vector<std::string> v1 = {internal::PostgresMigrations().at(0)};
  ASSERT_TRUE(internal::ApplyPostgresMigrations(c, "test", v1).ok());
  {
    auto store = OpenOrDie();  // already at its version: nothing to do
    ASSERT_TRUE(store->Create(Op("olga", "Olga", {{1, 2}})).ok());
  }
  std::vector<std::string> v2 = v1;
  v2.push_back("ALTER TABLE tether.operators ADD COLUMN note text NOT NULL DEFAULT ''");
  ASSERT_TRUE(internal::ApplyPostgresMigrations(c, "test", v2).ok());
  EXPECT_THAT(Query("SELECT version FROM tether.schema_version"), ElementsAre("2"));
  EXPECT_THAT(Query("SELECT id || ':' || note || ':' || display_name FROM tether.operators"),
              ElementsAre("olga::Olga"));
  // A failing step rolls back whole and leaves the version.
  std::vector<std::string> bad = v2;
  bad.push_back("CREATE TABLE tether.half(x int); SELECT no_such_function()");
  absl::Status s = internal::ApplyPostgresMigrations(c, "test", bad);
  EXPECT_FALSE(s.ok());
  EXPECT_THAT(s.message(), HasSubstr("schema version 3"));
  EXPECT_THAT(Query("SELECT version FROM tether.schema_version"), ElementsAre("2"));
  EXPECT_TRUE(Query("SELECT 1 FROM information_schema.tables WHERE table_name = 'half'").empty());
  PQfinish(c);
  // This build (version 1) refuses the newer database.
  auto refused = PostgresOperatorStore::Open(conninfo());
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(refused.status().message(), HasSubstr("schema version 2 is newer"));
}

TEST_F(PostgresStoreTest, ConcurrentFirstOpensMigrateOnce) {
  std::vector<std::thread> threads;
  std::atomic<int> ok{0};
  for (int i = 0; i < 4; ++i) {
    threads.emplace_back([&] {
      auto s = PostgresOperatorStore::Open(conninfo());
      if (s.ok()) {
        ++ok;
      } else {
        ADD_FAILURE() << s.status();
      }
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(ok, 4);
  EXPECT_THAT(Query("SELECT version FROM tether.schema_version"), ElementsAre("1"));
}

TEST_F(PostgresStoreTest, DeleteCascadesAndIsFedWithAnIncreasingSeq) {
  auto store = OpenOrDie();
  ASSERT_TRUE(store->Create(Op("hal", "Hal", {{1}}, {{2}}, {"img"})).ok());
  ASSERT_TRUE(store->AddTemplates("hal", {{3}}, {}, {}).ok());
  ASSERT_TRUE(store->Create(Op("ivy")).ok());
  EXPECT_THAT(Query("SELECT count(*) FROM tether.templates WHERE operator_id = 'hal'"),
              ElementsAre("3"));
  ASSERT_TRUE(store->Delete("hal").ok());
  for (const char* table : {"templates", "images"}) {
    EXPECT_THAT(Query(absl::StrCat("SELECT count(*) FROM tether.", table,
                                   " WHERE operator_id = 'hal'")),
                ElementsAre("0"));
  }
  // The cascade alone (someone deleting with SQL) also takes the templates.
  ASSERT_TRUE(store->AddTemplates("ivy", {{5}}, {{6}}, {"x"}).ok());
  ASSERT_EQ(server().Psql("DELETE FROM tether.operators WHERE id = 'ivy'"), "");
  EXPECT_THAT(Query("SELECT count(*) FROM tether.templates"), ElementsAre("0"));
  EXPECT_THAT(Query("SELECT count(*) FROM tether.images"), ElementsAre("0"));

  auto changes = store->ChangesSince(0, 100);
  ASSERT_TRUE(changes.ok()) << changes.status();
  ASSERT_EQ(changes->size(), 5u);
  std::vector<std::string> seen;
  for (size_t i = 0; i < changes->size(); ++i) {
    EXPECT_EQ((*changes)[i].seq, static_cast<int64_t>(i + 1));
    seen.push_back(absl::StrCat((*changes)[i].operator_id, (*changes)[i].deleted ? "-" : "+"));
  }
  EXPECT_THAT(seen, ElementsAre("hal+", "hal+", "ivy+", "hal-", "ivy+"));
  EXPECT_EQ(*store->LatestChange(), 5);
  EXPECT_EQ(store->ChangesSince(3, 1)->size(), 1u);
}

TEST_F(PostgresStoreTest, SecondInstanceIsNotifiedWithinASecond) {
  auto a = OpenOrDie();
  auto b = OpenOrDie();
  ASSERT_TRUE(b->Listen().ok());
  const auto start = std::chrono::steady_clock::now();
  ASSERT_TRUE(a->Create(Op("jo", "Jo", {{0.5f, 0.5f}})).ok());
  auto notified = b->WaitForNotification(absl::Seconds(1));
  const double latency_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  ASSERT_TRUE(notified.ok()) << notified.status();
  EXPECT_TRUE(*notified);
  EXPECT_LT(latency_s, 1.0);
  std::cout << "notification latency " << latency_s * 1000 << " ms\n";
  ASSERT_TRUE(b->Get("jo").ok());
  EXPECT_EQ(b->Get("jo")->face_templates.size(), 1u);
  ASSERT_TRUE(a->Delete("jo").ok());
  notified = b->WaitForNotification(absl::Seconds(1));
  ASSERT_TRUE(notified.ok());
  EXPECT_TRUE(*notified);
  EXPECT_EQ(b->Get("jo").status().code(), absl::StatusCode::kNotFound);
  // Nothing more: a quiet wait times out.
  notified = b->WaitForNotification(absl::Milliseconds(100));
  ASSERT_TRUE(notified.ok());
  EXPECT_FALSE(*notified);
}

TEST_F(PostgresStoreTest, SurvivesAServerRestart) {
  auto store = OpenOrDie();
  ASSERT_TRUE(store->Listen().ok());
  ASSERT_TRUE(store->Create(Op("kim")).ok());
  const uint64_t generation = store->connection_generation();
  ASSERT_TRUE(server().Stop().ok());
  EXPECT_EQ(store->Create(Op("lee")).code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(store->Get("kim").status().code(), absl::StatusCode::kUnavailable);
  ASSERT_TRUE(server().Restart().ok());
  // The next call reconnects (and listens again).
  ASSERT_TRUE(store->Create(Op("lee")).ok());
  EXPECT_GT(store->connection_generation(), generation);
  ASSERT_TRUE(store->Get("kim").ok());
  auto other = OpenOrDie();
  ASSERT_TRUE(other->Delete("kim").ok());
  auto notified = store->WaitForNotification(absl::Seconds(1));
  ASSERT_TRUE(notified.ok()) << notified.status();
  EXPECT_TRUE(*notified);
}

TEST_F(PostgresStoreTest, UnreachableServerIsUnavailableNamingIt) {
  auto s = PostgresOperatorStore::Open("host=127.0.0.1 port=1 user=tether dbname=postgres");
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_THAT(s.status().message(), HasSubstr("host=127.0.0.1 port=1"));
}

}  // namespace
}  // namespace tether::identity
