#include "server/identity/caching_operator_store.h"

#include <chrono>
#include <fstream>
#include <iterator>
#include <thread>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/identity/postgres_test_fixture.h"

namespace tether::identity {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

// Waits up to `timeout` for `done`; the seconds it took, or -1.
template <typename Fn>
double WaitFor(Fn done, absl::Duration timeout = absl::Seconds(5)) {
  const auto start = std::chrono::steady_clock::now();
  const auto deadline = start + absl::ToChronoMilliseconds(timeout);
  while (std::chrono::steady_clock::now() < deadline) {
    if (done()) return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return -1;
}

class CachingStoreTest : public PostgresTest {
 protected:
  std::unique_ptr<CachingOperatorStore> Robot(const std::string& name,
                                              absl::Duration retry = absl::Milliseconds(200)) {
    CachingStoreOptions options;
    options.conninfo = conninfo();
    options.cache_path = Path(name + ".db");
    options.retry_interval = retry;
    auto store = CachingOperatorStore::Open(options);
    EXPECT_TRUE(store.ok()) << store.status();
    return store.ok() ? std::move(*store) : nullptr;
  }
  std::unique_ptr<PostgresOperatorStore> Registry() {
    auto store = PostgresOperatorStore::Open(conninfo());
    EXPECT_TRUE(store.ok()) << store.status();
    return store.ok() ? std::move(*store) : nullptr;
  }
};

// Distinctive embedding values whose bytes a file scan can find.
std::vector<float> Marker(float base) { return {base, base + 0.0001234f, base + 0.0005678f, -base}; }
std::string MarkerBytes(float base) {
  std::vector<float> v = Marker(base);
  return std::string(reinterpret_cast<const char*>(v.data()), v.size() * 4);
}

TEST_F(CachingStoreTest, EnrollmentOnOneRobotReachesAnotherWithinASecond) {
  auto a = Robot("a");
  auto b = Robot("b");
  ASSERT_TRUE(a && b);
  EXPECT_TRUE(a->connected());
  ASSERT_TRUE(a->Create(Op("mia", "Mia", {Marker(0.31f)})).ok());
  // Read your writes on the enrolling robot.
  ASSERT_TRUE(a->Get("mia").ok());
  double latency = WaitFor([&] { return b->Get("mia").ok(); });
  std::cout << "enrollment reached the other robot in " << latency * 1000 << " ms\n";
  ASSERT_GE(latency, 0) << "never arrived";
  EXPECT_LT(latency, 1.0);
  ASSERT_TRUE(a->AddTemplates("mia", {Marker(0.47f)}, {}, {}).ok());
  latency = WaitFor([&] { return b->Get("mia").ok() && b->Get("mia")->face_templates.size() == 2; });
  ASSERT_GE(latency, 0);
  EXPECT_LT(latency, 1.0);

  ASSERT_TRUE(b->Delete("mia").ok());
  EXPECT_EQ(b->Get("mia").status().code(), absl::StatusCode::kNotFound);
  latency = WaitFor([&] { return absl::IsNotFound(a->Get("mia").status()); });
  std::cout << "deletion reached the other robot in " << latency * 1000 << " ms\n";
  ASSERT_GE(latency, 0);
  EXPECT_LT(latency, 1.0);
  // Gone from the cache files too (secure_delete and the WAL checkpoint).
  for (const auto& path : {Path("a.db"), Path("b.db")}) {
    const std::string bytes = ReadAll(path) + ReadAll(path + "-wal");
    EXPECT_EQ(bytes.find(MarkerBytes(0.31f)), std::string::npos) << path;
    EXPECT_EQ(bytes.find(MarkerBytes(0.47f)), std::string::npos) << path;
  }
  EXPECT_THAT(Query("SELECT count(*) FROM tether.templates"), ElementsAre("0"));
}

TEST_F(CachingStoreTest, ChangesBySomeoneElseAreFollowed) {
  auto robot = Robot("r");
  auto registry = Registry();
  ASSERT_TRUE(robot && registry);
  ASSERT_TRUE(registry->Create(Op("ned", "Ned", {{1, 0}})).ok());
  const double arrived = WaitFor([&] { return robot->Get("ned").ok() && robot->applied_seq() > 0; });
  ASSERT_GE(arrived, 0);
  EXPECT_LT(arrived, 1.0);
  // SQL straight into the registry, without a NOTIFY: the poll finds it.
  ASSERT_EQ(server().Psql("BEGIN; DELETE FROM tether.operators WHERE id = 'ned';"
                          " INSERT INTO tether.changes(seq, operator_id, op)"
                          " SELECT max(seq) + 1, 'ned', 'delete' FROM tether.changes; COMMIT"),
            "");
  const double latency = WaitFor([&] { return absl::IsNotFound(robot->Get("ned").status()); });
  ASSERT_GE(latency, 0);
  EXPECT_LT(latency, 1.0);
}

TEST_F(CachingStoreTest, NetworkLossServesTheCacheAndReconnectReconciles) {
  auto robot = Robot("r", absl::Milliseconds(100));
  auto registry = Registry();
  ASSERT_TRUE(robot && registry);
  ASSERT_TRUE(robot->Create(Op("oz", "Oz", {Marker(0.61f)})).ok());
  ASSERT_TRUE(robot->Create(Op("pam", "Pam", {{1}})).ok());

  ASSERT_TRUE(server().Stop().ok());
  ASSERT_GE(WaitFor([&] { return !robot->connected(); }), 0);
  // Reads still come from the cache; writes need the registry.
  ASSERT_TRUE(robot->Get("oz").ok());
  EXPECT_EQ(robot->List("", 10).size(), 2u);
  absl::Status s = robot->Create(Op("quin"));
  EXPECT_EQ(s.code(), absl::StatusCode::kUnavailable);
  EXPECT_THAT(s.message(), HasSubstr("unreachable"));
  EXPECT_EQ(robot->Delete("pam").code(), absl::StatusCode::kUnavailable);
  EXPECT_TRUE(robot->Get("pam").ok());

  ASSERT_TRUE(server().Restart().ok());
  ASSERT_GE(WaitFor([&] { return robot->connected(); }), 0) << robot->last_error();
  ASSERT_TRUE(robot->Create(Op("quin")).ok());
  EXPECT_TRUE(robot->Get("quin").ok());
}

TEST_F(CachingStoreTest, DeletionWhileTheRobotWasOfflineWins) {
  {
    auto robot = Robot("r");
    ASSERT_TRUE(robot);
    ASSERT_TRUE(robot->Create(Op("rex", "Rex", {Marker(0.77f)}, {}, {"rex-photo-bytes"})).ok());
    ASSERT_TRUE(robot->Create(Op("sue", "Sue", {{2}})).ok());
  }  // the robot is switched off
  // Meanwhile, at the registry: rex deleted, sue deleted and re-enrolled
  // (a different person under the same id), tom enrolled. The change log is
  // pruned too, so only the reconcile can tell.
  auto registry = Registry();
  ASSERT_TRUE(registry->Delete("rex").ok());
  ASSERT_TRUE(registry->Delete("sue").ok());
  ASSERT_TRUE(registry->Create(Op("sue", "Sue 2", {{3}})).ok());
  ASSERT_TRUE(registry->Create(Op("tom", "Tom", {{4}})).ok());
  ASSERT_EQ(server().Psql("DELETE FROM tether.changes"), "");

  // Offline start first: the robot identifies from the stale cache.
  ASSERT_TRUE(server().Stop().ok());
  {
    auto robot = Robot("r", absl::Milliseconds(100));
    ASSERT_TRUE(robot);
    EXPECT_FALSE(robot->connected());
    EXPECT_TRUE(robot->Get("rex").ok());
    ASSERT_TRUE(server().Restart().ok());
    ASSERT_GE(WaitFor([&] { return robot->connected(); }), 0) << robot->last_error();
    EXPECT_EQ(robot->Get("rex").status().code(), absl::StatusCode::kNotFound);
    auto sue = robot->Get("sue");
    ASSERT_TRUE(sue.ok());
    EXPECT_EQ(sue->display_name, "Sue 2");
    EXPECT_THAT(sue->face_templates, ElementsAre(std::vector<float>{3}));
    EXPECT_THAT(Ids(robot->List("", 10)), ElementsAre("sue", "tom"));
  }
  const std::string bytes = ReadAll(Path("r.db")) + ReadAll(Path("r.db-wal"));
  EXPECT_EQ(bytes.find(MarkerBytes(0.77f)), std::string::npos);
  EXPECT_EQ(bytes.find("rex-photo-bytes"), std::string::npos);
}

TEST_F(CachingStoreTest, RegistryRestartUnderAFollowingRobot) {
  auto a = Robot("a", absl::Milliseconds(100));
  auto b = Robot("b", absl::Milliseconds(100));
  ASSERT_TRUE(a && b);
  ASSERT_TRUE(a->Create(Op("uma", "Uma", {{1}})).ok());
  ASSERT_GE(WaitFor([&] { return b->Get("uma").ok(); }), 0);
  ASSERT_TRUE(server().Stop().ok());
  ASSERT_TRUE(server().Restart().ok());
  // The writer's connection is reset and the write retried transparently.
  ASSERT_TRUE(a->Delete("uma").ok());
  const double latency = WaitFor([&] { return absl::IsNotFound(b->Get("uma").status()); });
  ASSERT_GE(latency, 0) << b->last_error();
  std::cout << "deletion after a registry restart reached the other robot in " << latency * 1000
            << " ms\n";
  EXPECT_LT(latency, 2.0);  // includes the follower's reconnect
}

TEST_F(CachingStoreTest, BadCachePathFailsOpen) {
  CachingStoreOptions options;
  options.conninfo = conninfo();
  options.cache_path = Path("no-such-dir/cache.db");
  auto store = CachingOperatorStore::Open(options);
  ASSERT_FALSE(store.ok());
  EXPECT_THAT(store.status().message(), HasSubstr("no-such-dir"));
}

}  // namespace
}  // namespace tether::identity
