#include "server/identity/postgres_operator_store.h"

#include <algorithm>
#include <chrono>
#include <random>
#include <thread>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/identity/caching_operator_store.h"
#include "server/identity/postgres_test_fixture.h"

namespace tether::identity {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

// ---------------------------------------------------------------------------
// The OperatorStoreInterface contract (as in sqlite_operator_store_test.cc),
// for the registry itself and for a robot's caching store in front of it.

struct PostgresFactory {
  static constexpr const char* kName = "Postgres";
  static std::unique_ptr<OperatorStoreInterface> Make(const std::string& conninfo,
                                                      const std::string& dir) {
    auto store = PostgresOperatorStore::Open(conninfo);
    if (!store.ok()) {
      ADD_FAILURE() << store.status();
      return nullptr;
    }
    return std::move(*store);
  }
};

struct CachingFactory {
  static constexpr const char* kName = "Caching";
  static std::unique_ptr<OperatorStoreInterface> Make(const std::string& conninfo,
                                                      const std::string& dir) {
    CachingStoreOptions options;
    options.conninfo = conninfo;
    options.cache_path = dir + "/cache.db";
    auto store = CachingOperatorStore::Open(options);
    if (!store.ok()) {
      ADD_FAILURE() << store.status();
      return nullptr;
    }
    return std::move(*store);
  }
};

class FactoryNames {
 public:
  template <typename T>
  static std::string GetName(int) {
    return T::kName;
  }
};

template <typename Factory>
class FleetContractTest : public PostgresTest {
 protected:
  void SetUp() override {
    PostgresTest::SetUp();
    if (IsSkipped() || HasFatalFailure()) return;
    store_ = Factory::Make(conninfo(), Path(""));
    ASSERT_NE(store_, nullptr);
  }
  void TearDown() override {
    store_.reset();
    PostgresTest::TearDown();
  }
  std::unique_ptr<OperatorStoreInterface> store_;
};

using Factories = ::testing::Types<PostgresFactory, CachingFactory>;
TYPED_TEST_SUITE(FleetContractTest, Factories, FactoryNames);

TYPED_TEST(FleetContractTest, CreateGetListDelete) {
  OperatorStoreInterface& store = *this->store_;
  ASSERT_TRUE(store.Create(Op("carol", "Carol")).ok());
  ASSERT_TRUE(store.Create(Op("alice", "Alice")).ok());
  ASSERT_TRUE(store.Create(Op("bob", "Bob")).ok());
  EXPECT_EQ(store.Create(Op("bob", "Bob 2")).code(), absl::StatusCode::kAlreadyExists);
  EXPECT_EQ(store.Get("bob")->display_name, "Bob");
  EXPECT_THAT(Ids(store.List("", 2)), ElementsAre("alice", "bob"));
  EXPECT_THAT(Ids(store.List("bob", 2)), ElementsAre("carol"));
  ASSERT_TRUE(store.Delete("bob").ok());
  EXPECT_EQ(store.Get("bob").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store.Delete("bob").code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(Ids(store.List("", 10)), ElementsAre("alice", "carol"));
}

TYPED_TEST(FleetContractTest, ListPagesInIdOrder) {
  OperatorStoreInterface& store = *this->store_;
  std::vector<std::string> ids = {"b", "a-2", "a", "a0", "z9", "m-m", "a-10", "ab", "c", "y"};
  std::shuffle(ids.begin(), ids.end(), std::mt19937(7));
  for (const auto& id : ids) ASSERT_TRUE(store.Create(Op(id)).ok()) << id;
  std::sort(ids.begin(), ids.end());
  std::vector<std::string> paged;
  std::string after;
  for (int pages = 0; pages < 10; ++pages) {
    std::vector<OperatorRecord> page = store.List(after, 3);
    EXPECT_LE(page.size(), 3u);
    if (page.empty()) break;
    for (const auto& r : page) paged.push_back(r.id);
    after = page.back().id;
  }
  EXPECT_EQ(paged, ids);
  EXPECT_TRUE(store.List("", 0).empty());
  EXPECT_TRUE(store.List("z9", 5).empty());
  EXPECT_THAT(Ids(store.List("a0", 2)), ElementsAre("ab", "b"));
  EXPECT_THAT(Ids(store.List("a1", 2)), ElementsAre("ab", "b"));
}

TYPED_TEST(FleetContractTest, DuplicateCreateKeepsTheFirst) {
  OperatorStoreInterface& store = *this->store_;
  ASSERT_TRUE(store.Create(Op("dana", "Dana", {{1, 0}})).ok());
  absl::Status s = store.Create(Op("dana", "Impostor", {{0, 1}, {0, 1}}, {{1}}, {"img"}));
  EXPECT_EQ(s.code(), absl::StatusCode::kAlreadyExists);
  EXPECT_THAT(s.message(), HasSubstr("dana"));
  auto got = store.Get("dana");
  ASSERT_TRUE(got.ok()) << got.status();
  EXPECT_EQ(got->display_name, "Dana");
  EXPECT_THAT(got->face_templates, ElementsAre(std::vector<float>{1, 0}));
  EXPECT_TRUE(got->body_templates.empty());
  EXPECT_TRUE(got->images.empty());
}

TYPED_TEST(FleetContractTest, MissingOperatorIsNotFound) {
  OperatorStoreInterface& store = *this->store_;
  EXPECT_EQ(store.Get("nobody").status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(store.Get("nobody").status().message(), HasSubstr("nobody"));
  EXPECT_EQ(store.Delete("nobody").code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store.AddTemplates("nobody", {{1}}, {{2}}, {"x"}).code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(store.List("", 10).empty());
}

TYPED_TEST(FleetContractTest, CreateKeepsEverythingExactly) {
  OperatorStoreInterface& store = *this->store_;
  OperatorRecord r = Op("erin", "Erin \"E\" O'Neil", {{0.6f, -0.8f}, {}}, {{1e-30f, 3.5f, -0.0f}},
                        {std::string("\x00\xff\xd8 jpeg", 8), ""});
  r.create_time = absl::FromUnixNanos(1700000000123456789);
  ASSERT_TRUE(store.Create(r).ok());
  ASSERT_TRUE(store.Get("erin").ok()) << store.Get("erin").status();
  ASSERT_EQ(store.List("", 1).size(), 1u);
  for (const OperatorRecord& got : {*store.Get("erin"), store.List("", 1).at(0)}) {
    EXPECT_EQ(got.id, r.id);
    EXPECT_EQ(got.display_name, r.display_name);
    EXPECT_EQ(got.create_time, r.create_time);
    EXPECT_EQ(got.face_templates, r.face_templates);
    EXPECT_EQ(got.body_templates, r.body_templates);
    EXPECT_EQ(got.images, r.images);
  }
}

TYPED_TEST(FleetContractTest, AddTemplatesAppendsInOrder) {
  OperatorStoreInterface& store = *this->store_;
  ASSERT_TRUE(store.Create(Op("fay", "Fay", {{1}})).ok());
  ASSERT_TRUE(store.AddTemplates("fay", {{2}, {3}}, {{10}}, {"i0"}).ok());
  ASSERT_TRUE(store.AddTemplates("fay", {}, {}, {}).ok());
  ASSERT_TRUE(store.AddTemplates("fay", {{4}}, {{11}, {12}}, {"i1", "i2"}).ok());
  auto got = store.Get("fay");
  ASSERT_TRUE(got.ok()) << got.status();
  using V = std::vector<float>;
  EXPECT_THAT(got->face_templates, ElementsAre(V{1}, V{2}, V{3}, V{4}));
  EXPECT_THAT(got->body_templates, ElementsAre(V{10}, V{11}, V{12}));
  EXPECT_THAT(got->images, ElementsAre("i0", "i1", "i2"));
}

TYPED_TEST(FleetContractTest, DeleteForgetsTemplates) {
  OperatorStoreInterface& store = *this->store_;
  ASSERT_TRUE(store.Create(Op("gus", "Gus", {{1}}, {{2}}, {"photo"})).ok());
  ASSERT_TRUE(store.AddTemplates("gus", {{3}}, {}, {"photo2"}).ok());
  ASSERT_TRUE(store.Delete("gus").ok());
  ASSERT_TRUE(store.Create(Op("gus", "Gus again")).ok());
  auto got = store.Get("gus");
  ASSERT_TRUE(got.ok()) << got.status();
  EXPECT_EQ(got->display_name, "Gus again");
  EXPECT_TRUE(got->face_templates.empty());
  EXPECT_TRUE(got->body_templates.empty());
  EXPECT_TRUE(got->images.empty());
}

TYPED_TEST(FleetContractTest, ConcurrentUseIsSafe) {
  OperatorStoreInterface& store = *this->store_;
  constexpr int kThreads = 4;
  constexpr int kEach = 6;
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&store, t] {
      for (int i = 0; i < kEach; ++i) {
        const std::string id = absl::StrCat("t", t, "-", i);
        EXPECT_TRUE(store.Create(Op(id)).ok());
        EXPECT_TRUE(store.AddTemplates(id, {{float(t), float(i)}}, {}, {}).ok());
        EXPECT_TRUE(store.Get(id).ok());
        store.List("", 5);
      }
    });
  }
  for (auto& th : threads) th.join();
  std::vector<OperatorRecord> all = store.List("", 1000);
  ASSERT_EQ(all.size(), size_t{kThreads * kEach});
  for (const auto& r : all) EXPECT_EQ(r.face_templates.size(), 1u) << r.id;
}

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
