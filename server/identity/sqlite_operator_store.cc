#include "server/identity/sqlite_operator_store.h"

#include <fcntl.h>
#include <sqlite3.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <iostream>
#include <system_error>
#include <utility>

#include "absl/memory/memory.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"
#include "server/common/status_macros.h"

namespace tether::identity {
namespace {

// How long a statement waits for another process's lock (the sqlite3 shell,
// a backup) before failing with UNAVAILABLE.
constexpr int kBusyTimeoutMs = 2000;
// PRAGMA application_id of an operator database ("TTHR"), so Open refuses
// some other program's SQLite file instead of adding tables to it.
constexpr int64_t kApplicationId = 0x54544852;

// Migration i (0-based) takes the schema from version i to i + 1. Append
// only: a released step is never edited, since files already ran it.
const std::vector<std::string>& Migrations() {
  static const auto* const kMigrations = new std::vector<std::string>{
      // 1: operators with their templates and images.
      R"sql(
CREATE TABLE operators (
  id TEXT PRIMARY KEY NOT NULL,
  display_name TEXT NOT NULL,
  create_time INTEGER NOT NULL  -- Unix time in nanoseconds
);
CREATE TABLE templates (
  operator_id TEXT NOT NULL REFERENCES operators(id) ON DELETE CASCADE,
  kind TEXT NOT NULL CHECK (kind IN ('face', 'body')),
  seq INTEGER NOT NULL,  -- order of enrollment within (operator, kind)
  dim INTEGER NOT NULL CHECK (dim >= 0),
  embedding BLOB NOT NULL CHECK (length(embedding) = 4 * dim),  -- little-endian float32
  PRIMARY KEY (operator_id, kind, seq)
);
CREATE TABLE images (
  operator_id TEXT NOT NULL REFERENCES operators(id) ON DELETE CASCADE,
  seq INTEGER NOT NULL,
  bytes BLOB NOT NULL,  -- encoded JPEG/PNG
  PRIMARY KEY (operator_id, seq)
);
PRAGMA application_id = 1414809682;
)sql",
  };
  return *kMigrations;
}

std::string Quoted(const std::string& path) { return absl::StrCat("\"", path, "\""); }

absl::StatusCode CodeForSqlite(int rc) {
  switch (rc & 0xff) {
    case SQLITE_BUSY:
    case SQLITE_LOCKED:
    case SQLITE_IOERR:
    case SQLITE_PROTOCOL:
    case SQLITE_CANTOPEN:
      return absl::StatusCode::kUnavailable;
    case SQLITE_FULL:
      return absl::StatusCode::kResourceExhausted;
    case SQLITE_CORRUPT:
    case SQLITE_NOTADB:
      return absl::StatusCode::kDataLoss;
    case SQLITE_PERM:
    case SQLITE_AUTH:
      return absl::StatusCode::kPermissionDenied;
    case SQLITE_READONLY:
      return absl::StatusCode::kFailedPrecondition;
    default:
      return absl::StatusCode::kInternal;
  }
}

absl::Status ErrnoError(int err, const std::string& path, absl::string_view what) {
  absl::StatusCode code = absl::StatusCode::kUnavailable;
  switch (err) {
    case ENOENT:
    case ENOTDIR:
      code = absl::StatusCode::kNotFound;
      break;
    case EACCES:
    case EPERM:
    case EROFS:
      code = absl::StatusCode::kPermissionDenied;
      break;
    case EISDIR:
      code = absl::StatusCode::kFailedPrecondition;
      break;
    default:
      break;
  }
  return absl::Status(code, absl::StrCat("operator database ", Quoted(path), ": ", what, ": ",
                                         std::error_code(err, std::generic_category()).message()));
}

// A connection and the path it is for, so every error names the file.
class Conn {
 public:
  Conn(sqlite3* db, const std::string& path) : db_(db), path_(path) {}
  sqlite3* db() const { return db_; }
  const std::string& path() const { return path_; }

  absl::Status Error(int rc, absl::string_view what) const {
    const char* detail = db_ != nullptr ? sqlite3_errmsg(db_) : sqlite3_errstr(rc);
    return absl::Status(CodeForSqlite(rc),
                        absl::StrCat("operator database ", Quoted(path_), ": ", what, ": ", detail));
  }
  absl::Status DataLoss(absl::string_view what) const {
    return absl::DataLossError(absl::StrCat("operator database ", Quoted(path_), ": ", what));
  }

  absl::Status Exec(const std::string& sql, absl::string_view what) const {
    char* message = nullptr;
    const int rc = sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &message);
    if (rc == SQLITE_OK) return absl::OkStatus();
    std::string detail = message != nullptr ? message : sqlite3_errstr(rc);
    sqlite3_free(message);
    return absl::Status(CodeForSqlite(rc),
                        absl::StrCat("operator database ", Quoted(path_), ": ", what, ": ", detail));
  }

 private:
  sqlite3* db_;
  const std::string& path_;
};

// A prepared statement. Binds borrow the caller's buffers (SQLITE_STATIC):
// they must live until the statement is stepped or reset.
class Stmt {
 public:
  Stmt(const Conn& conn, const char* sql, std::string what) : conn_(conn), what_(std::move(what)) {
    rc_ = sqlite3_prepare_v2(conn.db(), sql, -1, &stmt_, nullptr);
  }
  ~Stmt() { sqlite3_finalize(stmt_); }
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;

  Stmt& Text(int i, const std::string& s) {
    return Check(sqlite3_bind_text64(stmt_, i, s.data(), s.size(), SQLITE_STATIC, SQLITE_UTF8));
  }
  Stmt& Int64(int i, int64_t v) { return Check(sqlite3_bind_int64(stmt_, i, v)); }
  Stmt& Blob(int i, const void* data, size_t size) {
    // A null pointer would bind NULL, not an empty blob.
    static const char kEmpty = 0;
    return Check(sqlite3_bind_blob64(stmt_, i, size > 0 ? data : &kEmpty, size, SQLITE_STATIC));
  }

  // true: a row is ready; false: done.
  absl::StatusOr<bool> Step() {
    if (rc_ != SQLITE_OK) return conn_.Error(rc_, what_);
    const int rc = sqlite3_step(stmt_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    rc_ = rc;
    return conn_.Error(rc, what_);
  }
  // Steps a statement that returns no rows.
  absl::Status Run() { return Step().status(); }
  // For running again with new bindings.
  void Reset() {
    sqlite3_reset(stmt_);
    sqlite3_clear_bindings(stmt_);
  }

  int Type(int col) const { return sqlite3_column_type(stmt_, col); }
  int64_t ColumnInt64(int col) const { return sqlite3_column_int64(stmt_, col); }
  std::string ColumnText(int col) const {
    const unsigned char* p = sqlite3_column_text(stmt_, col);
    const int n = sqlite3_column_bytes(stmt_, col);
    return p != nullptr ? std::string(reinterpret_cast<const char*>(p), n) : std::string();
  }
  // Valid until the next Step or Reset.
  absl::string_view ColumnBlob(int col) const {
    const void* p = sqlite3_column_blob(stmt_, col);
    const int n = sqlite3_column_bytes(stmt_, col);
    return p != nullptr ? absl::string_view(static_cast<const char*>(p), n) : absl::string_view();
  }

 private:
  Stmt& Check(int rc) {
    if (rc_ == SQLITE_OK && rc != SQLITE_OK) rc_ = rc;
    return *this;
  }

  const Conn& conn_;
  std::string what_;
  sqlite3_stmt* stmt_ = nullptr;
  int rc_ = SQLITE_OK;  // the first prepare, bind or step error
};

// Rolls back unless committed, so an early return leaves nothing half written.
class Transaction {
 public:
  explicit Transaction(const Conn& conn) : conn_(conn) {}
  ~Transaction() {
    // An I/O error may already have rolled it back.
    if (!sqlite3_get_autocommit(conn_.db())) {
      sqlite3_exec(conn_.db(), "ROLLBACK", nullptr, nullptr, nullptr);
    }
  }
  Transaction(const Transaction&) = delete;
  Transaction& operator=(const Transaction&) = delete;

  // IMMEDIATE takes the write lock up front, so a busy database fails at
  // BEGIN rather than in the middle of the work.
  absl::Status BeginWrite() { return conn_.Exec("BEGIN IMMEDIATE", "cannot start a transaction"); }
  absl::Status BeginRead() { return conn_.Exec("BEGIN", "cannot start a transaction"); }
  absl::Status Commit() { return conn_.Exec("COMMIT", "cannot commit"); }

 private:
  const Conn& conn_;
};

absl::StatusOr<int64_t> IntPragma(const Conn& conn, const std::string& name) {
  const std::string sql = absl::StrCat("PRAGMA ", name);
  Stmt s(conn, sql.c_str(), absl::StrCat("cannot read ", name));
  ASSIGN_OR_RETURN(bool row, s.Step());
  if (!row) return conn.DataLoss(absl::StrCat("PRAGMA ", name, " returned nothing"));
  return s.ColumnInt64(0);
}

absl::StatusOr<int64_t> CountSchemaObjects(const Conn& conn) {
  Stmt s(conn, "SELECT count(*) FROM sqlite_schema", "cannot read the schema");
  ASSIGN_OR_RETURN(bool row, s.Step());
  return row ? s.ColumnInt64(0) : 0;
}

// Creates the file 0600 before SQLite sees it (SQLite would use 0644 less the
// umask); SQLite then gives the -wal and -shm files the database's mode.
// Looser existing files are tightened.
absl::Status PrepareFile(const std::string& path, bool* tightened) {
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0600);
  if (fd < 0) return ErrnoError(errno, path, "cannot open or create it");
  struct stat st;
  absl::Status status;
  if (::fstat(fd, &st) != 0) {
    status = ErrnoError(errno, path, "cannot stat it");
  } else if (!S_ISREG(st.st_mode)) {
    status = absl::FailedPreconditionError(
        absl::StrCat("operator database ", Quoted(path), ": is not a regular file"));
  } else if ((st.st_mode & 077) != 0) {
    if (::fchmod(fd, 0600) != 0) {
      status = ErrnoError(errno, path, "cannot restrict it to mode 0600");
    } else {
      *tightened = true;
    }
  }
  ::close(fd);
  RETURN_IF_ERROR(status);
  for (const char* suffix : {"-wal", "-shm", "-journal"}) {
    const std::string side = path + suffix;
    struct stat side_st;
    if (::stat(side.c_str(), &side_st) != 0 || !S_ISREG(side_st.st_mode)) continue;
    if ((side_st.st_mode & 077) == 0) continue;
    if (::chmod(side.c_str(), 0600) != 0) {
      return ErrnoError(errno, side, "cannot restrict it to mode 0600");
    }
    *tightened = true;
  }
  return absl::OkStatus();
}

// Connection settings, checks and migrations, in the order that gives the
// clearest error for a bad file.
absl::Status Configure(const Conn& conn) {
  sqlite3* db = conn.db();
  sqlite3_busy_timeout(db, kBusyTimeoutMs);
  // No SQL (here or from a corrupt schema) may write the schema directly.
  sqlite3_db_config(db, SQLITE_DBCONFIG_DEFENSIVE, 1, nullptr);
  sqlite3_db_config(db, SQLITE_DBCONFIG_TRUSTED_SCHEMA, 0, nullptr);
  // secure_delete: freed cells and pages are zeroed, so a deleted template
  // does not linger in free space. cell_size_check: catch corrupt pages on
  // read instead of trusting them.
  RETURN_IF_ERROR(conn.Exec("PRAGMA foreign_keys = ON; PRAGMA secure_delete = ON;"
                            " PRAGMA cell_size_check = ON;",
                            "cannot configure the connection"));

  // The first read of the file: garbage fails here (NOTADB) and a damaged
  // b-tree shows up as rows other than "ok".
  {
    Stmt check(conn, "PRAGMA quick_check(5)", "not a readable SQLite database");
    std::string problems;
    while (true) {
      ASSIGN_OR_RETURN(bool row, check.Step());
      if (!row) break;
      const std::string line = check.ColumnText(0);
      if (line == "ok") continue;
      absl::StrAppend(&problems, problems.empty() ? "" : "; ", line);
    }
    if (!problems.empty()) return conn.DataLoss(absl::StrCat("corrupt (quick_check: ", problems, ")"));
  }

  // Before anything is written (WAL mode is persistent): is it ours?
  ASSIGN_OR_RETURN(int64_t app, IntPragma(conn, "application_id"));
  if (app != kApplicationId) {
    ASSIGN_OR_RETURN(int64_t version, IntPragma(conn, "user_version"));
    ASSIGN_OR_RETURN(int64_t objects, CountSchemaObjects(conn));
    if (app != 0 || version != 0 || objects != 0) {
      return absl::FailedPreconditionError(
          absl::StrCat("operator database ", Quoted(conn.path()),
                       ": is an SQLite database but not a Tether operator database (application_id ",
                       app, ", ", objects, " schema objects)"));
    }
  }

  {
    Stmt wal(conn, "PRAGMA journal_mode = WAL", "cannot switch to WAL journal mode");
    ASSIGN_OR_RETURN(bool row, wal.Step());
    const std::string mode = row ? wal.ColumnText(0) : "";
    if (mode != "wal") {
      return absl::FailedPreconditionError(absl::StrCat(
          "operator database ", Quoted(conn.path()), ": cannot use WAL journal mode (got \"", mode,
          "\"); the file system must support shared memory (not NFS)"));
    }
  }
  // FULL: in WAL mode every commit is synced, so a commit that returned
  // survives power loss as well as a crash.
  RETURN_IF_ERROR(conn.Exec("PRAGMA synchronous = FULL", "cannot set synchronous"));

  RETURN_IF_ERROR(internal::ApplyMigrations(db, conn.path(), Migrations()));

  // A crash between a Delete's commit and its checkpoint leaves erased bytes
  // in the WAL: flush them now. Another process's reader may block it; the
  // next Delete retries.
  sqlite3_wal_checkpoint_v2(db, nullptr, SQLITE_CHECKPOINT_TRUNCATE, nullptr, nullptr);
  return absl::OkStatus();
}

absl::Status NotFound(const std::string& id) {
  return absl::NotFoundError(absl::StrCat("operator \"", id, "\" not found"));
}

// Whether the operator exists (inside the caller's transaction).
absl::StatusOr<bool> Exists(const Conn& conn, const std::string& id) {
  Stmt s(conn, "SELECT 1 FROM operators WHERE id = ?", "cannot look up the operator");
  s.Text(1, id);
  return s.Step();
}

}  // namespace

namespace internal {

absl::Status ApplyMigrations(sqlite3* db, const std::string& path,
                             const std::vector<std::string>& migrations) {
  const Conn conn(db, path);
  const int64_t latest = static_cast<int64_t>(migrations.size());
  while (true) {
    // The version is read inside the write transaction, so two processes
    // opening a new file at once do not both run a step.
    Transaction tx(conn);
    RETURN_IF_ERROR(tx.BeginWrite());
    ASSIGN_OR_RETURN(int64_t version, IntPragma(conn, "user_version"));
    if (version > latest) {
      return absl::FailedPreconditionError(absl::StrCat(
          "operator database ", Quoted(path), ": schema version ", version,
          " is newer than this build supports (", latest,
          "); use the tetherd that wrote it or a newer one"));
    }
    if (version == latest) return tx.Commit();
    const int64_t next = version + 1;
    RETURN_IF_ERROR(conn.Exec(migrations[version],
                              absl::StrCat("migration to schema version ", next, " failed")));
    RETURN_IF_ERROR(conn.Exec(absl::StrCat("PRAGMA user_version = ", next),
                              absl::StrCat("cannot record schema version ", next)));
    RETURN_IF_ERROR(tx.Commit());
  }
}

}  // namespace internal

absl::StatusOr<std::unique_ptr<SqliteOperatorStore>> SqliteOperatorStore::Open(
    const std::string& path) {
  if (path.empty()) return absl::InvalidArgumentError("operator database: the path is empty");
  bool tightened = false;
  RETURN_IF_ERROR(PrepareFile(path, &tightened));

  sqlite3* db = nullptr;
  // No SQLITE_OPEN_CREATE: PrepareFile made it. NOMUTEX: mu_ serialises use.
  const int rc = sqlite3_open_v2(
      path.c_str(), &db, SQLITE_OPEN_READWRITE | SQLITE_OPEN_NOMUTEX | SQLITE_OPEN_EXRESCODE,
      nullptr);
  struct Closer {
    void operator()(sqlite3* d) const { sqlite3_close_v2(d); }
  };
  std::unique_ptr<sqlite3, Closer> owned(db);  // a failed open still allocates
  const Conn conn(db, path);
  if (rc != SQLITE_OK) return conn.Error(rc, "cannot open");
  RETURN_IF_ERROR(Configure(conn));
  return absl::WrapUnique(new SqliteOperatorStore(path, owned.release(), tightened));
}

SqliteOperatorStore::SqliteOperatorStore(std::string path, sqlite3* db, bool permissions_tightened)
    : path_(std::move(path)), permissions_tightened_(permissions_tightened), db_(db) {}

SqliteOperatorStore::~SqliteOperatorStore() {
  absl::MutexLock lock(&mu_);
  // The last connection to close checkpoints and removes the WAL.
  sqlite3_close_v2(db_);
}

absl::Status SqliteOperatorStore::InsertTemplatesLocked(
    const std::string& id, const std::vector<std::vector<float>>& face_templates,
    const std::vector<std::vector<float>>& body_templates, const std::vector<std::string>& images) {
  const Conn conn(db_, path_);
  auto next_seq = [&](const char* sql, const std::string& kind) -> absl::StatusOr<int64_t> {
    Stmt s(conn, sql, "cannot read the next sequence number");
    s.Text(1, id);
    if (!kind.empty()) s.Text(2, kind);
    ASSIGN_OR_RETURN(bool row, s.Step());
    return row ? s.ColumnInt64(0) : 0;
  };

  Stmt insert_template(
      conn, "INSERT INTO templates(operator_id, kind, seq, dim, embedding) VALUES(?, ?, ?, ?, ?)",
      absl::StrCat("cannot store a template of operator \"", id, "\""));
  for (const auto& [kind, templates] :
       {std::pair<std::string, const std::vector<std::vector<float>>*>{"face", &face_templates},
        {"body", &body_templates}}) {
    if (templates->empty()) continue;
    ASSIGN_OR_RETURN(
        int64_t seq,
        next_seq("SELECT coalesce(max(seq) + 1, 0) FROM templates WHERE operator_id = ? AND kind = ?",
                 kind));
    for (const auto& t : *templates) {
      const std::string bytes = EncodeTemplate(t);
      insert_template.Reset();
      insert_template.Text(1, id)
          .Text(2, kind)
          .Int64(3, seq++)
          .Int64(4, static_cast<int64_t>(t.size()))
          .Blob(5, bytes.data(), bytes.size());
      RETURN_IF_ERROR(insert_template.Run());
    }
  }

  if (images.empty()) return absl::OkStatus();
  ASSIGN_OR_RETURN(int64_t seq,
                   next_seq("SELECT coalesce(max(seq) + 1, 0) FROM images WHERE operator_id = ?", ""));
  Stmt insert_image(conn, "INSERT INTO images(operator_id, seq, bytes) VALUES(?, ?, ?)",
                    absl::StrCat("cannot store an image of operator \"", id, "\""));
  for (const auto& image : images) {
    insert_image.Reset();
    insert_image.Text(1, id).Int64(2, seq++).Blob(3, image.data(), image.size());
    RETURN_IF_ERROR(insert_image.Run());
  }
  return absl::OkStatus();
}

absl::Status SqliteOperatorStore::Create(const OperatorRecord& record) {
  absl::MutexLock lock(&mu_);
  const Conn conn(db_, path_);
  Transaction tx(conn);
  RETURN_IF_ERROR(tx.BeginWrite());
  ASSIGN_OR_RETURN(bool exists, Exists(conn, record.id));
  if (exists) {
    return absl::AlreadyExistsError(absl::StrCat("operator \"", record.id, "\" already exists"));
  }
  Stmt insert(conn, "INSERT INTO operators(id, display_name, create_time) VALUES(?, ?, ?)",
              absl::StrCat("cannot store operator \"", record.id, "\""));
  insert.Text(1, record.id)
      .Text(2, record.display_name)
      .Int64(3, absl::ToUnixNanos(record.create_time));
  RETURN_IF_ERROR(insert.Run());
  RETURN_IF_ERROR(InsertTemplatesLocked(record.id, record.face_templates, record.body_templates,
                                        record.images));
  return tx.Commit();
}

absl::StatusOr<OperatorRecord> SqliteOperatorStore::GetLocked(const std::string& id) const {
  const Conn conn(db_, path_);
  OperatorRecord record;
  record.id = id;
  {
    Stmt s(conn, "SELECT display_name, create_time FROM operators WHERE id = ?",
           absl::StrCat("cannot read operator \"", id, "\""));
    s.Text(1, id);
    ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) return NotFound(id);
    record.display_name = s.ColumnText(0);
    record.create_time = absl::FromUnixNanos(s.ColumnInt64(1));
  }
  {
    Stmt s(conn,
           "SELECT kind, seq, dim, embedding FROM templates WHERE operator_id = ? ORDER BY kind, seq",
           absl::StrCat("cannot read the templates of operator \"", id, "\""));
    s.Text(1, id);
    while (true) {
      ASSIGN_OR_RETURN(bool row, s.Step());
      if (!row) break;
      const std::string kind = s.ColumnText(0);
      const int64_t seq = s.ColumnInt64(1);
      const int64_t dim = s.ColumnInt64(2);
      const bool is_blob = s.Type(3) == SQLITE_BLOB;  // before ColumnBlob converts it
      const absl::string_view bytes = s.ColumnBlob(3);
      const std::string where =
          absl::StrCat("operator \"", id, "\": ", kind, " template (seq ", seq, ")");
      if (kind != "face" && kind != "body") {
        return conn.DataLoss(absl::StrCat("operator \"", id, "\": template (seq ", seq,
                                          ") has unknown kind \"", kind, "\""));
      }
      if (!is_blob || dim < 0 || bytes.size() % 4 != 0 ||
          static_cast<int64_t>(bytes.size() / 4) != dim) {
        return conn.DataLoss(absl::StrCat(where, " is ", bytes.size(), " bytes, expected 4 x dim ",
                                          dim));
      }
      (kind == "face" ? record.face_templates : record.body_templates)
          .push_back(DecodeTemplate(bytes));
    }
  }
  {
    Stmt s(conn, "SELECT seq, bytes FROM images WHERE operator_id = ? ORDER BY seq",
           absl::StrCat("cannot read the images of operator \"", id, "\""));
    s.Text(1, id);
    while (true) {
      ASSIGN_OR_RETURN(bool row, s.Step());
      if (!row) break;
      if (s.Type(1) != SQLITE_BLOB) {
        return conn.DataLoss(absl::StrCat("operator \"", id, "\": image (seq ", s.ColumnInt64(0),
                                          ") is not a blob"));
      }
      const absl::string_view bytes = s.ColumnBlob(1);
      record.images.emplace_back(bytes.data(), bytes.size());
    }
  }
  return record;
}

absl::StatusOr<OperatorRecord> SqliteOperatorStore::Get(const std::string& id) const {
  absl::MutexLock lock(&mu_);
  const Conn conn(db_, path_);
  // One read transaction: the operator and its templates from one snapshot.
  Transaction tx(conn);
  RETURN_IF_ERROR(tx.BeginRead());
  ASSIGN_OR_RETURN(OperatorRecord record, GetLocked(id));
  RETURN_IF_ERROR(tx.Commit());
  return record;
}

std::vector<OperatorRecord> SqliteOperatorStore::List(const std::string& after, int limit) const {
  std::vector<OperatorRecord> out;
  if (limit <= 0) return out;
  absl::MutexLock lock(&mu_);
  const Conn conn(db_, path_);
  auto report = [](const absl::Status& s) { std::cerr << "tether: List: " << s << "\n"; };
  Transaction tx(conn);
  if (absl::Status s = tx.BeginRead(); !s.ok()) {
    report(s);
    return out;
  }
  std::vector<std::string> ids;
  {
    // BINARY collation orders like std::string's operator<.
    Stmt s(conn, "SELECT id FROM operators WHERE id > ? ORDER BY id LIMIT ?", "cannot list operators");
    s.Text(1, after).Int64(2, limit);
    while (true) {
      absl::StatusOr<bool> row = s.Step();
      if (!row.ok()) {
        report(row.status());
        break;
      }
      if (!*row) break;
      ids.push_back(s.ColumnText(0));
    }
  }
  for (const auto& id : ids) {
    absl::StatusOr<OperatorRecord> record = GetLocked(id);
    if (record.ok()) {
      out.push_back(*std::move(record));
    } else {
      report(record.status());
    }
  }
  return out;
}

absl::Status SqliteOperatorStore::AddTemplates(
    const std::string& id, const std::vector<std::vector<float>>& face_templates,
    const std::vector<std::vector<float>>& body_templates, const std::vector<std::string>& images) {
  absl::MutexLock lock(&mu_);
  const Conn conn(db_, path_);
  Transaction tx(conn);
  RETURN_IF_ERROR(tx.BeginWrite());
  ASSIGN_OR_RETURN(bool exists, Exists(conn, id));
  if (!exists) return NotFound(id);
  RETURN_IF_ERROR(InsertTemplatesLocked(id, face_templates, body_templates, images));
  return tx.Commit();
}

absl::Status SqliteOperatorStore::Delete(const std::string& id) {
  absl::MutexLock lock(&mu_);
  const Conn conn(db_, path_);
  {
    Transaction tx(conn);
    RETURN_IF_ERROR(tx.BeginWrite());
    ASSIGN_OR_RETURN(bool exists, Exists(conn, id));
    if (!exists) return NotFound(id);
    // Explicit deletes as well as ON DELETE CASCADE: erasure must not depend
    // on the foreign_keys setting of whoever opened the file.
    for (const char* sql : {"DELETE FROM templates WHERE operator_id = ?",
                            "DELETE FROM images WHERE operator_id = ?",
                            "DELETE FROM operators WHERE id = ?"}) {
      Stmt s(conn, sql, absl::StrCat("cannot delete operator \"", id, "\""));
      s.Text(1, id);
      RETURN_IF_ERROR(s.Run());
    }
    RETURN_IF_ERROR(tx.Commit());
  }
  // secure_delete zeroed the freed space in the new page versions, but the
  // WAL still holds the old ones: copy the new ones into the database and
  // truncate the WAL to nothing.
  const int rc = sqlite3_wal_checkpoint_v2(db_, nullptr, SQLITE_CHECKPOINT_TRUNCATE, nullptr,
                                           nullptr);
  if (rc != SQLITE_OK) {
    return absl::UnavailableError(absl::StrCat(
        "operator database ", Quoted(path_), ": operator \"", id,
        "\" was deleted, but the WAL could not be checkpointed (", sqlite3_errmsg(db_),
        "); its old bytes stay in ", Quoted(path_ + "-wal"), " until the next checkpoint"));
  }
  return absl::OkStatus();
}

}  // namespace tether::identity
