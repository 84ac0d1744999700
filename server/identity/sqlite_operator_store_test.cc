#include "server/identity/sqlite_operator_store.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sqlite3.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>
#include <set>
#include <sstream>
#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/identity/operator_store.h"

namespace tether::identity {

// Reads the store's own connection settings (they are per connection, so a
// second connection would not see them).
class SqliteOperatorStoreTestPeer {
 public:
  static std::string Pragma(const SqliteOperatorStore& store, const std::string& name) {
    absl::MutexLock lock(&store.mu_);
    sqlite3_stmt* stmt = nullptr;
    std::string out = "<error>";
    const std::string sql = "PRAGMA " + name;
    if (sqlite3_prepare_v2(store.db_, sql.c_str(), -1, &stmt, nullptr) == SQLITE_OK &&
        sqlite3_step(stmt) == SQLITE_ROW) {
      const unsigned char* text = sqlite3_column_text(stmt, 0);
      out = text != nullptr ? reinterpret_cast<const char*>(text) : "";
    }
    sqlite3_finalize(stmt);
    return out;
  }
};

namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

OperatorRecord Op(const std::string& id, const std::string& name = "Someone",
                  std::vector<std::vector<float>> faces = {},
                  std::vector<std::vector<float>> bodies = {}, std::vector<std::string> images = {}) {
  OperatorRecord r;
  r.id = id;
  r.display_name = name;
  r.create_time = absl::UnixEpoch();
  r.face_templates = std::move(faces);
  r.body_templates = std::move(bodies);
  r.images = std::move(images);
  return r;
}

std::vector<std::string> Ids(const std::vector<OperatorRecord>& records) {
  std::vector<std::string> ids;
  for (const auto& r : records) ids.push_back(r.id);
  return ids;
}

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

void WriteAll(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

int Mode(const std::string& path) {
  struct stat st;
  if (::stat(path.c_str(), &st) != 0) return -1;
  return static_cast<int>(st.st_mode & 0777);
}

// A plain connection of the test's own, to inspect or damage a file.
class RawDb {
 public:
  explicit RawDb(const std::string& path) {
    if (sqlite3_open_v2(path.c_str(), &db_, SQLITE_OPEN_READWRITE, nullptr) != SQLITE_OK) {
      ADD_FAILURE() << "raw open of " << path << ": " << sqlite3_errmsg(db_);
    }
  }
  ~RawDb() { sqlite3_close_v2(db_); }
  // "" on success, else the error.
  std::string Exec(const std::string& sql) {
    char* message = nullptr;
    if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &message) == SQLITE_OK) return "";
    std::string out = message != nullptr ? message : "error";
    sqlite3_free(message);
    return out;
  }
  // The first column of every row, as text.
  std::vector<std::string> Query(const std::string& sql) {
    std::vector<std::string> rows;
    sqlite3_stmt* stmt = nullptr;
    if (sqlite3_prepare_v2(db_, sql.c_str(), -1, &stmt, nullptr) != SQLITE_OK) {
      ADD_FAILURE() << sql << ": " << sqlite3_errmsg(db_);
      return rows;
    }
    while (sqlite3_step(stmt) == SQLITE_ROW) {
      const unsigned char* text = sqlite3_column_text(stmt, 0);
      rows.push_back(text != nullptr ? reinterpret_cast<const char*>(text) : "NULL");
    }
    sqlite3_finalize(stmt);
    return rows;
  }
  sqlite3* get() { return db_; }

 private:
  sqlite3* db_ = nullptr;
};

// Each test gets a fresh directory, removed afterwards.
class TempDirTest : public ::testing::Test {
 protected:
  void SetUp() override {
    static std::atomic<int> counter{0};
    dir_ = absl::StrCat(::testing::TempDir(), "tether-sqlite-", ::getpid(), "-", counter++);
    std::filesystem::remove_all(dir_);
    ASSERT_TRUE(std::filesystem::create_directories(dir_)) << dir_;
  }
  void TearDown() override {
    std::error_code ignored;
    std::filesystem::remove_all(dir_, ignored);
  }
  std::string Path(const std::string& name) const { return dir_ + "/" + name; }
  const std::string& dir() const { return dir_; }

 private:
  std::string dir_;
};

// ---------------------------------------------------------------------------
// The contract every OperatorStoreInterface keeps, run against each one.

struct InMemoryFactory {
  static constexpr const char* kName = "InMemory";
  static std::unique_ptr<OperatorStoreInterface> Make(const std::string& dir) {
    return std::make_unique<InMemoryOperatorStore>();
  }
};

struct SqliteFactory {
  static constexpr const char* kName = "Sqlite";
  static std::unique_ptr<OperatorStoreInterface> Make(const std::string& dir) {
    auto store = SqliteOperatorStore::Open(dir + "/operators.db");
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
class OperatorStoreContractTest : public TempDirTest {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    store_ = Factory::Make(dir());
    ASSERT_NE(store_, nullptr);
  }
  void TearDown() override {
    store_.reset();
    TempDirTest::TearDown();
  }
  std::unique_ptr<OperatorStoreInterface> store_;
};

using StoreFactories = ::testing::Types<InMemoryFactory, SqliteFactory>;
TYPED_TEST_SUITE(OperatorStoreContractTest, StoreFactories, FactoryNames);

TYPED_TEST(OperatorStoreContractTest, CreateGetListDelete) {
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

TYPED_TEST(OperatorStoreContractTest, ListPagesInIdOrder) {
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
  // Strictly after, also for an `after` that is not an id.
  EXPECT_THAT(Ids(store.List("a0", 2)), ElementsAre("ab", "b"));
  EXPECT_THAT(Ids(store.List("a1", 2)), ElementsAre("ab", "b"));
}

TYPED_TEST(OperatorStoreContractTest, DuplicateCreateKeepsTheFirst) {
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

TYPED_TEST(OperatorStoreContractTest, MissingOperatorIsNotFound) {
  OperatorStoreInterface& store = *this->store_;
  EXPECT_EQ(store.Get("nobody").status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(store.Get("nobody").status().message(), HasSubstr("nobody"));
  EXPECT_EQ(store.Delete("nobody").code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store.AddTemplates("nobody", {{1}}, {{2}}, {"x"}).code(),
            absl::StatusCode::kNotFound);
  EXPECT_EQ(store.Get("nobody").status().code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(store.List("", 10).empty());
}

TYPED_TEST(OperatorStoreContractTest, CreateKeepsEverythingExactly) {
  OperatorStoreInterface& store = *this->store_;
  OperatorRecord r = Op("erin", "Erin \"E\" O'Neil", {{0.6f, -0.8f}, {}}, {{1e-30f, 3.5f, -0.0f}},
                        {std::string("\x00\xff\xd8 jpeg", 8), ""});
  r.create_time = absl::FromUnixNanos(1700000000123456789);
  ASSERT_TRUE(store.Create(r).ok());
  ASSERT_TRUE(store.Get("erin").ok());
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

TYPED_TEST(OperatorStoreContractTest, AddTemplatesAppendsInOrder) {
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

TYPED_TEST(OperatorStoreContractTest, DeleteForgetsTemplates) {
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

TYPED_TEST(OperatorStoreContractTest, ConcurrentUseIsSafe) {
  OperatorStoreInterface& store = *this->store_;
  constexpr int kThreads = 4;
  constexpr int kEach = 8;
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
// SQLite specifics.

class SqliteOperatorStoreTest : public TempDirTest {};

TEST_F(SqliteOperatorStoreTest, PersistsAcrossReopen) {
  const std::string path = Path("operators.db");
  OperatorRecord r = Op("hal", "Hal", {{0.25f, 0.5f}}, {{-1}}, {"jpeg"});
  r.create_time = absl::FromUnixNanos(1234567890987654321);
  {
    auto store = SqliteOperatorStore::Open(path);
    ASSERT_TRUE(store.ok()) << store.status();
    ASSERT_TRUE((*store)->Create(r).ok());
    ASSERT_TRUE((*store)->AddTemplates("hal", {{0.75f, 1}}, {}, {}).ok());
  }
  auto store = SqliteOperatorStore::Open(path);
  ASSERT_TRUE(store.ok()) << store.status();
  auto got = (*store)->Get("hal");
  ASSERT_TRUE(got.ok()) << got.status();
  EXPECT_EQ(got->create_time, r.create_time);
  EXPECT_THAT(got->face_templates,
              ElementsAre(std::vector<float>{0.25f, 0.5f}, std::vector<float>{0.75f, 1}));
  EXPECT_THAT(got->images, ElementsAre("jpeg"));
}

TEST_F(SqliteOperatorStoreTest, ConfiguresTheConnection) {
  auto store = SqliteOperatorStore::Open(Path("operators.db"));
  ASSERT_TRUE(store.ok()) << store.status();
  const SqliteOperatorStore& s = **store;
  EXPECT_EQ(SqliteOperatorStoreTestPeer::Pragma(s, "journal_mode"), "wal");
  EXPECT_EQ(SqliteOperatorStoreTestPeer::Pragma(s, "synchronous"), "2");  // FULL
  EXPECT_EQ(SqliteOperatorStoreTestPeer::Pragma(s, "foreign_keys"), "1");
  EXPECT_EQ(SqliteOperatorStoreTestPeer::Pragma(s, "secure_delete"), "1");
  EXPECT_GT(std::stoi(SqliteOperatorStoreTestPeer::Pragma(s, "busy_timeout")), 0);
  EXPECT_EQ(SqliteOperatorStoreTestPeer::Pragma(s, "user_version"),
            std::to_string(SqliteOperatorStore::kSchemaVersion));
}

TEST_F(SqliteOperatorStoreTest, FilesAreOwnerOnlyWhateverTheUmask) {
  const std::string path = Path("operators.db");
  const mode_t old_umask = ::umask(0);
  auto store = SqliteOperatorStore::Open(path);
  ::umask(old_umask);
  ASSERT_TRUE(store.ok()) << store.status();
  EXPECT_FALSE((*store)->permissions_tightened());
  ASSERT_TRUE((*store)->Create(Op("ivy", "Ivy", {{1, 2, 3}})).ok());
  // The WAL and shared-memory files exist while the store is open.
  EXPECT_EQ(Mode(path), 0600);
  EXPECT_EQ(Mode(path + "-wal"), 0600);
  EXPECT_EQ(Mode(path + "-shm"), 0600);
}

TEST_F(SqliteOperatorStoreTest, TightensALooserExistingFile) {
  const std::string path = Path("operators.db");
  { ASSERT_TRUE(SqliteOperatorStore::Open(path).ok()); }
  ASSERT_EQ(::chmod(path.c_str(), 0644), 0);
  auto store = SqliteOperatorStore::Open(path);
  ASSERT_TRUE(store.ok()) << store.status();
  EXPECT_TRUE((*store)->permissions_tightened());
  EXPECT_EQ(Mode(path), 0600);
  ASSERT_TRUE((*store)->Create(Op("jo")).ok());
  EXPECT_EQ(Mode(path + "-wal"), 0600);
}

TEST_F(SqliteOperatorStoreTest, RefusesANewerSchema) {
  const std::string path = Path("operators.db");
  { ASSERT_TRUE(SqliteOperatorStore::Open(path).ok()); }
  { EXPECT_EQ(RawDb(path).Exec("PRAGMA user_version = 99"), ""); }
  auto store = SqliteOperatorStore::Open(path);
  ASSERT_FALSE(store.ok());
  EXPECT_EQ(store.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(store.status().message(), HasSubstr(path));
  EXPECT_THAT(store.status().message(), HasSubstr("schema version 99"));
  EXPECT_THAT(store.status().message(),
              HasSubstr(absl::StrCat("(", SqliteOperatorStore::kSchemaVersion, ")")));
}

TEST_F(SqliteOperatorStoreTest, MigrationsRunOneTransactionEach) {
  const std::string path = Path("migrations.db");
  WriteAll(path, "");
  RawDb db(path);
  // Step 2 fails half way: its table must not survive, step 1 must.
  absl::Status s = internal::ApplyMigrations(
      db.get(), path, {"CREATE TABLE a (x INTEGER);",
                       "CREATE TABLE b (y INTEGER); INSERT INTO missing VALUES (1);"});
  EXPECT_FALSE(s.ok());
  EXPECT_THAT(s.message(), HasSubstr(path));
  EXPECT_THAT(s.message(), HasSubstr("schema version 2"));
  EXPECT_THAT(db.Query("PRAGMA user_version"), ElementsAre("1"));
  EXPECT_THAT(db.Query("SELECT name FROM sqlite_schema ORDER BY name"), ElementsAre("a"));

  const std::vector<std::string> fixed = {"CREATE TABLE a (x INTEGER);",
                                          "CREATE TABLE b (y INTEGER);"};
  ASSERT_TRUE(internal::ApplyMigrations(db.get(), path, fixed).ok());
  EXPECT_THAT(db.Query("PRAGMA user_version"), ElementsAre("2"));
  EXPECT_THAT(db.Query("SELECT name FROM sqlite_schema ORDER BY name"), ElementsAre("a", "b"));
  // Up to date: nothing runs again.
  EXPECT_TRUE(internal::ApplyMigrations(db.get(), path, fixed).ok());
  // Code that knows fewer steps than the file has: refused.
  EXPECT_EQ(internal::ApplyMigrations(db.get(), path, {fixed[0]}).code(),
            absl::StatusCode::kFailedPrecondition);
}

TEST_F(SqliteOperatorStoreTest, RefusesSomeoneElsesDatabaseUntouched) {
  const std::string path = Path("other.db");
  WriteAll(path, "");
  { EXPECT_EQ(RawDb(path).Exec("CREATE TABLE notes (text TEXT)"), ""); }
  auto store = SqliteOperatorStore::Open(path);
  ASSERT_FALSE(store.ok());
  EXPECT_EQ(store.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(store.status().message(), HasSubstr(path));
  EXPECT_THAT(store.status().message(), HasSubstr("not a Tether operator database"));
  RawDb db(path);
  EXPECT_THAT(db.Query("PRAGMA journal_mode"), ElementsAre("delete"));
  EXPECT_THAT(db.Query("SELECT name FROM sqlite_schema"), ElementsAre("notes"));
}

TEST_F(SqliteOperatorStoreTest, OpenErrorsNameThePath) {
  struct Case {
    std::string path;
    absl::StatusCode code;
  };
  WriteAll(Path("plain-file"), "x");
  for (const Case& c : {Case{dir(), absl::StatusCode::kFailedPrecondition},
                        Case{Path("no-such-dir/operators.db"), absl::StatusCode::kNotFound},
                        Case{Path("plain-file/operators.db"), absl::StatusCode::kNotFound}}) {
    auto store = SqliteOperatorStore::Open(c.path);
    ASSERT_FALSE(store.ok()) << c.path;
    EXPECT_EQ(store.status().code(), c.code) << store.status();
    EXPECT_THAT(store.status().message(), HasSubstr("\"" + c.path + "\""));
  }
  EXPECT_EQ(SqliteOperatorStore::Open("").status().code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(SqliteOperatorStoreTest, UnwritableDirectoryIsPermissionDenied) {
  // Root ignores file modes, so only an unprivileged run can check this.
  if (::geteuid() == 0) GTEST_SKIP() << "running as root; needs an unprivileged user";
  const std::string locked = Path("locked");
  ASSERT_EQ(::mkdir(locked.c_str(), 0500), 0);
  auto store = SqliteOperatorStore::Open(locked + "/operators.db");
  ASSERT_FALSE(store.ok());
  EXPECT_EQ(store.status().code(), absl::StatusCode::kPermissionDenied) << store.status();
  EXPECT_THAT(store.status().message(), HasSubstr(locked + "/operators.db"));
}

TEST_F(SqliteOperatorStoreTest, GarbageFileIsDataLossAtOpen) {
  const std::string path = Path("garbage.db");
  std::string garbage(64 * 1024, '\0');
  std::mt19937 rng(1);
  for (char& c : garbage) c = static_cast<char>(rng());
  WriteAll(path, garbage);
  auto store = SqliteOperatorStore::Open(path);
  ASSERT_FALSE(store.ok());
  EXPECT_EQ(store.status().code(), absl::StatusCode::kDataLoss) << store.status();
  EXPECT_THAT(store.status().message(), HasSubstr(path));
  EXPECT_EQ(ReadAll(path), garbage);  // left as it was, for whoever investigates
}

TEST_F(SqliteOperatorStoreTest, DamagedPagesAreDataLossAtOpen) {
  const std::string path = Path("damaged.db");
  {
    auto store = SqliteOperatorStore::Open(path);
    ASSERT_TRUE(store.ok()) << store.status();
    for (int i = 0; i < 40; ++i) {
      ASSERT_TRUE((*store)->Create(Op(absl::StrCat("op", i), "Name", {std::vector<float>(128, 0.1f)},
                                      {std::vector<float>(128, 0.2f)}))
                      .ok());
    }
  }
  std::string bytes = ReadAll(path);
  constexpr size_t kPage = 4096;
  ASSERT_GT(bytes.size(), 8 * kPage);
  // Keep page 1 (header and schema), scribble over the rest but the last.
  std::fill(bytes.begin() + kPage, bytes.end() - kPage, '\x5a');
  WriteAll(path, bytes);
  auto store = SqliteOperatorStore::Open(path);
  ASSERT_FALSE(store.ok());
  EXPECT_EQ(store.status().code(), absl::StatusCode::kDataLoss) << store.status();
  EXPECT_THAT(store.status().message(), HasSubstr(path));
}

TEST_F(SqliteOperatorStoreTest, MalformedTemplateIsDataLossNamingTheRow) {
  const std::string path = Path("operators.db");
  auto store = SqliteOperatorStore::Open(path);
  ASSERT_TRUE(store.ok()) << store.status();
  ASSERT_TRUE((*store)->Create(Op("kim", "Kim", {{1, 2, 3, 4}, {5, 6, 7, 8}})).ok());
  ASSERT_TRUE((*store)->Create(Op("lee", "Lee", {{1}})).ok());
  {
    // Damage behind the store's back: 10 bytes for a dim-4 template.
    RawDb raw(path);
    ASSERT_EQ(raw.Exec("PRAGMA ignore_check_constraints = ON;"
                       " UPDATE templates SET embedding = x'00112233445566778899'"
                       " WHERE operator_id = 'kim' AND seq = 1"),
              "");
  }
  auto got = (*store)->Get("kim");
  ASSERT_FALSE(got.ok());
  EXPECT_EQ(got.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(got.status().message(), HasSubstr("\"kim\""));
  EXPECT_THAT(got.status().message(), HasSubstr("face template (seq 1)"));
  EXPECT_THAT(got.status().message(), HasSubstr("10 bytes"));
  // List leaves the unreadable operator out rather than failing the page.
  EXPECT_THAT(Ids((*store)->List("", 10)), ElementsAre("lee"));
  store->reset();
  // At the next open, the CHECK constraint makes quick_check catch it.
  auto reopened = SqliteOperatorStore::Open(path);
  ASSERT_FALSE(reopened.ok());
  EXPECT_EQ(reopened.status().code(), absl::StatusCode::kDataLoss) << reopened.status();
}

// Little-endian float32 bytes, as the store writes them.
std::string Bytes(const std::vector<float>& v) {
  std::string out;
  for (float f : v) {
    uint32_t u = 0;
    std::memcpy(&u, &f, 4);
    for (int b = 0; b < 4; ++b) out.push_back(static_cast<char>((u >> (8 * b)) & 0xff));
  }
  return out;
}

// 64 values near `base`: 256 bytes that occur nowhere else by chance.
std::vector<float> Distinctive(float base) {
  std::vector<float> v(64);
  for (int i = 0; i < 64; ++i) v[i] = base + 0.000123f * static_cast<float>(i * i);
  return v;
}

TEST_F(SqliteOperatorStoreTest, DeleteErasesTheBytesFromTheFiles) {
  const std::string path = Path("operators.db");
  const std::vector<float> face = Distinctive(0.7123f);
  const std::vector<float> body = Distinctive(-0.3311f);
  const std::vector<float> later = Distinctive(0.1717f);
  const std::string image = "ALICE-PHOTO-" + std::string(300, 'q') + "-END";
  const std::string name = "Alice Distinctive-Name-8812";
  const std::vector<float> kept = Distinctive(0.4242f);
  const std::vector<std::string> erased = {Bytes(face), Bytes(body), Bytes(later), image, name};

  auto in_files = [&](const std::string& pattern) {
    return ReadAll(path).find(pattern) != std::string::npos ||
           ReadAll(path + "-wal").find(pattern) != std::string::npos;
  };

  auto store = SqliteOperatorStore::Open(path);
  ASSERT_TRUE(store.ok()) << store.status();
  ASSERT_TRUE((*store)->Create(Op("alice", name, {face}, {body}, {image})).ok());
  ASSERT_TRUE((*store)->Create(Op("bob", "Bob", {kept})).ok());
  ASSERT_TRUE((*store)->AddTemplates("alice", {later}, {}, {}).ok());
  // The scan can see them: otherwise the check below proves nothing.
  for (const auto& pattern : erased) EXPECT_TRUE(in_files(pattern)) << pattern.size();

  ASSERT_TRUE((*store)->Delete("alice").ok());
  EXPECT_EQ(ReadAll(path + "-wal").size(), 0u);  // checkpointed and truncated by Delete
  for (const auto& pattern : erased) EXPECT_FALSE(in_files(pattern)) << pattern.size();
  EXPECT_TRUE(in_files(Bytes(kept)));  // the neighbour is intact
  store->reset();
  for (const auto& pattern : erased) EXPECT_FALSE(in_files(pattern)) << pattern.size();
  EXPECT_TRUE(in_files(Bytes(kept)));
}

// --- Crash safety ----------------------------------------------------------

constexpr int kCrashFaces = 3;
constexpr int kCrashBodies = 2;

// What the child enrolls for `id`, reproducible by the parent.
void CrashEnrollment(const std::string& id, std::vector<std::vector<float>>* faces,
                     std::vector<std::vector<float>>* bodies, std::vector<std::string>* images) {
  std::seed_seq seed(id.begin(), id.end());
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-1, 1);
  faces->assign(kCrashFaces, std::vector<float>(512));
  bodies->assign(kCrashBodies, std::vector<float>(512));
  for (auto* set : {faces, bodies}) {
    for (auto& t : *set) {
      for (float& x : t) x = u(rng);
    }
  }
  images->assign(1, std::string(12000, '\0'));
  for (char& c : images->front()) c = static_cast<char>(rng());
}

// The child: enroll until killed, reporting each id once both commits returned.
[[noreturn]] void Enroll(const std::string& path, int round, int fd) {
  auto store = SqliteOperatorStore::Open(path);
  if (!store.ok()) _exit(10);
  for (int i = 0;; ++i) {
    const std::string id = absl::StrCat("r", round, "-op", i);
    std::vector<std::vector<float>> faces, bodies;
    std::vector<std::string> images;
    CrashEnrollment(id, &faces, &bodies, &images);
    if (!(*store)->Create(Op(id, "Crash " + id)).ok()) _exit(11);
    if (!(*store)->AddTemplates(id, faces, bodies, images).ok()) _exit(12);
    const std::string line = id + "\n";
    if (::write(fd, line.data(), line.size()) != static_cast<ssize_t>(line.size())) _exit(13);
  }
}

// Kills the child if the test bails out early.
struct ChildGuard {
  pid_t pid = -1;
  ~ChildGuard() {
    if (pid > 0) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, nullptr, 0);
    }
  }
};

TEST_F(SqliteOperatorStoreTest, CommittedEnrollmentsSurviveSigkill) {
  const std::string path = Path("crash.db");
  const unsigned seed = std::random_device{}();
  SCOPED_TRACE(absl::StrCat("seed ", seed));
  std::mt19937 rng(seed);
  std::set<std::string> reported;
  constexpr int kRounds = 12;
  for (int round = 0; round < kRounds; ++round) {
    int fds[2];
    ASSERT_EQ(::pipe(fds), 0);
    ChildGuard child;
    child.pid = ::fork();
    ASSERT_GE(child.pid, 0);
    if (child.pid == 0) {
      ::close(fds[0]);
      Enroll(path, round, fds[1]);
    }
    ::close(fds[1]);
    std::string received;
    char buffer[4096];
    auto read_some = [&](int timeout_ms) {
      pollfd p{fds[0], POLLIN, 0};
      if (::poll(&p, 1, timeout_ms) <= 0) return false;
      const ssize_t n = ::read(fds[0], buffer, sizeof buffer);
      if (n <= 0) return false;
      received.append(buffer, static_cast<size_t>(n));
      return true;
    };
    // Round 0 is killed within its first milliseconds (open, migration);
    // the others after their first enrollment, at a random point after it.
    if (round > 0) {
      while (received.find('\n') == std::string::npos) {
        ASSERT_TRUE(read_some(5000)) << "the child reported nothing in round " << round;
      }
    }
    std::this_thread::sleep_for(
        std::chrono::microseconds(std::uniform_int_distribution<int>(0, round == 0 ? 5000 : 40000)(rng)));
    ASSERT_EQ(::kill(child.pid, SIGKILL), 0);
    int status = 0;
    ASSERT_EQ(::waitpid(child.pid, &status, 0), child.pid);
    child.pid = -1;
    EXPECT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL)
        << "the child ended by itself (exit " << (WIFEXITED(status) ? WEXITSTATUS(status) : -1)
        << ") in round " << round;
    while (read_some(0)) {
    }
    ::close(fds[0]);
    // Only whole lines: each was written after its commits returned.
    const size_t end = received.rfind('\n');
    if (end != std::string::npos) {
      for (absl::string_view id : absl::StrSplit(received.substr(0, end), '\n')) {
        reported.insert(std::string(id));
      }
    }
  }
  ASSERT_FALSE(reported.empty());

  {
    RawDb raw(path);
    EXPECT_THAT(raw.Query("PRAGMA integrity_check"), ElementsAre("ok"));
  }
  auto store = SqliteOperatorStore::Open(path);
  ASSERT_TRUE(store.ok()) << store.status();
  for (const auto& id : reported) {
    auto got = (*store)->Get(id);
    ASSERT_TRUE(got.ok()) << id << ": " << got.status();
    std::vector<std::vector<float>> faces, bodies;
    std::vector<std::string> images;
    CrashEnrollment(id, &faces, &bodies, &images);
    EXPECT_EQ(got->face_templates, faces) << id;
    EXPECT_EQ(got->body_templates, bodies) << id;
    EXPECT_EQ(got->images, images) << id;
  }
  // Any operator at all has either no templates (killed between Create and
  // AddTemplates) or the complete set: AddTemplates is all or nothing.
  const std::vector<OperatorRecord> all = (*store)->List("", 100000);
  EXPECT_GE(all.size(), reported.size());
  for (const auto& r : all) {
    const bool none = r.face_templates.empty() && r.body_templates.empty() && r.images.empty();
    const bool full = r.face_templates.size() == kCrashFaces &&
                      r.body_templates.size() == kCrashBodies && r.images.size() == 1;
    EXPECT_TRUE(none || full) << r.id << ": " << r.face_templates.size() << " face, "
                              << r.body_templates.size() << " body, " << r.images.size()
                              << " images";
  }
  std::cout << "crash test: " << reported.size() << " committed enrollments over " << kRounds
            << " kills, " << all.size() << " operators in the file\n";
}

}  // namespace
}  // namespace tether::identity
