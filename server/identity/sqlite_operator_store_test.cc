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
#include "server/identity/operator_store_contract_test.h"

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
// The OperatorStoreInterface contract (operator_store_contract_test.h).

struct InMemoryEnv : TempDirTest {
  static constexpr const char* kName = "InMemory";
  std::unique_ptr<OperatorStoreInterface> MakeStore() {
    return std::make_unique<InMemoryOperatorStore>();
  }
};

struct SqliteEnv : TempDirTest {
  static constexpr const char* kName = "Sqlite";
  std::unique_ptr<OperatorStoreInterface> MakeStore() {
    auto store = SqliteOperatorStore::Open(Path("operators.db"));
    if (!store.ok()) {
      ADD_FAILURE() << store.status();
      return nullptr;
    }
    return std::move(*store);
  }
};

using LocalStoreEnvs = ::testing::Types<InMemoryEnv, SqliteEnv>;
INSTANTIATE_TYPED_TEST_SUITE_P(Local, OperatorStoreContractTest, LocalStoreEnvs,
                               ContractEnvNames);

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
