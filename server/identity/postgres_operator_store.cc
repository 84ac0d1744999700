#include "server/identity/postgres_operator_store.h"

#include <libpq-fe.h>
#include <sys/select.h>

#include <cstring>
#include <iostream>
#include <limits>
#include <map>
#include <utility>

#include "absl/memory/memory.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "server/common/status_macros.h"

namespace tether::identity {
namespace {

// Serialises migrations across processes (pg_advisory_xact_lock key, "TTHR").
constexpr int64_t kMigrationLockKey = 0x54544852;

absl::StatusCode CodeForSqlState(const char* state) {
  const absl::string_view s = state != nullptr ? state : "";
  if (s.substr(0, 2) == "08" || s == "57P01" || s == "57P02" || s == "57P03") {
    return absl::StatusCode::kUnavailable;  // connection, shutdown, cannot connect now
  }
  if (s == "23505") return absl::StatusCode::kAlreadyExists;
  if (s == "40001" || s == "40P01") return absl::StatusCode::kAborted;
  if (s.substr(0, 2) == "53") return absl::StatusCode::kResourceExhausted;
  if (s.substr(0, 2) == "28" || s == "42501") return absl::StatusCode::kPermissionDenied;
  if (s.substr(0, 2) == "23") return absl::StatusCode::kFailedPrecondition;
  return absl::StatusCode::kInternal;
}

std::string Trimmed(const char* message) {
  std::string m = message != nullptr ? message : "";
  while (!m.empty() && (m.back() == '\n' || m.back() == ' ')) m.pop_back();
  return m;
}

std::string Describe(PGconn* conn) {
  const char* host = PQhost(conn);
  const char* port = PQport(conn);
  const char* db = PQdb(conn);
  return absl::StrCat("host=", host != nullptr ? host : "?", " port=", port != nullptr ? port : "?",
                      " dbname=", db != nullptr ? db : "?");
}

// A query result (binary format), freed on destruction.
class Result {
 public:
  explicit Result(PGresult* r) : r_(r) {}
  ~Result() { PQclear(r_); }
  Result(Result&& o) noexcept : r_(o.r_) { o.r_ = nullptr; }
  Result(const Result&) = delete;
  Result& operator=(const Result&) = delete;
  const PGresult* get() const { return r_; }
  int rows() const { return PQntuples(r_); }
  bool null(int row, int col) const { return PQgetisnull(r_, row, col) != 0; }
  absl::string_view Bytes(int row, int col) const {
    return absl::string_view(PQgetvalue(r_, row, col), PQgetlength(r_, row, col));
  }
  std::string Text(int row, int col) const { return std::string(Bytes(row, col)); }
  // int2/int4/int8 in binary format (network byte order).
  int64_t Int(int row, int col) const {
    const absl::string_view b = Bytes(row, col);
    uint64_t u = 0;
    for (char c : b) u = (u << 8) | static_cast<unsigned char>(c);
    if (b.size() == 4) return static_cast<int32_t>(static_cast<uint32_t>(u));
    if (b.size() == 2) return static_cast<int16_t>(static_cast<uint16_t>(u));
    return static_cast<int64_t>(u);
  }

 private:
  PGresult* r_;
};

// Parameters: text (format 0) or binary (bytea, format 1); the values must
// outlive the call.
struct Params {
  std::vector<std::string> values;
  std::vector<int> formats;
  Params& Text(std::string v) {
    values.push_back(std::move(v));
    formats.push_back(0);
    return *this;
  }
  Params& Int(int64_t v) { return Text(absl::StrCat(v)); }
  Params& Binary(std::string v) {
    values.push_back(std::move(v));
    formats.push_back(1);
    return *this;
  }
};

class Conn {
 public:
  Conn(PGconn* conn, const std::string& description) : conn_(conn), description_(description) {}
  PGconn* get() const { return conn_; }
  bool broken() const { return PQstatus(conn_) != CONNECTION_OK; }

  absl::Status Error(const PGresult* r, absl::string_view what) const {
    absl::StatusCode code = absl::StatusCode::kInternal;
    std::string detail;
    if (broken() || r == nullptr) {
      code = absl::StatusCode::kUnavailable;
      detail = Trimmed(PQerrorMessage(conn_));
      if (detail.empty()) detail = "the connection to the server was lost";
    } else {
      code = CodeForSqlState(PQresultErrorField(r, PG_DIAG_SQLSTATE));
      detail = Trimmed(PQresultErrorMessage(r));
    }
    return absl::Status(code, absl::StrCat("operator registry (", description_, "): ", what, ": ",
                                           detail));
  }

  // Runs `sql` with `params`; binary results.
  absl::StatusOr<Result> Query(const char* sql, const Params& params, absl::string_view what) const {
    std::vector<const char*> values;
    std::vector<int> lengths;
    for (const auto& v : params.values) {
      values.push_back(v.data());
      lengths.push_back(static_cast<int>(v.size()));
    }
    Result r(PQexecParams(conn_, sql, static_cast<int>(values.size()), nullptr, values.data(),
                          lengths.data(), params.formats.data(), /*resultFormat=*/1));
    const ExecStatusType st = PQresultStatus(r.get());
    if (st != PGRES_COMMAND_OK && st != PGRES_TUPLES_OK) return Error(r.get(), what);
    return r;
  }
  absl::StatusOr<Result> Query(const char* sql, absl::string_view what) const {
    return Query(sql, Params(), what);
  }
  // Several statements, no parameters (migrations).
  absl::Status Exec(const std::string& sql, absl::string_view what) const {
    Result r(PQexec(conn_, sql.c_str()));
    const ExecStatusType st = PQresultStatus(r.get());
    if (st != PGRES_COMMAND_OK && st != PGRES_TUPLES_OK) return Error(r.get(), what);
    return absl::OkStatus();
  }

 private:
  PGconn* conn_;
  const std::string& description_;
};

// Rolls back unless committed.
class Transaction {
 public:
  explicit Transaction(const Conn& conn) : conn_(conn) {}
  ~Transaction() {
    if (!conn_.broken() && PQtransactionStatus(conn_.get()) != PQTRANS_IDLE) {
      PQclear(PQexec(conn_.get(), "ROLLBACK"));
    }
  }
  absl::Status Begin(const char* sql = "BEGIN") { return conn_.Exec(sql, "cannot start a transaction"); }
  absl::Status Commit() {
    committing_ = true;
    return conn_.Exec("COMMIT", "cannot commit");
  }
  bool committing() const { return committing_; }

 private:
  const Conn& conn_;
  bool committing_ = false;
};

absl::Status NotFound(const std::string& id) {
  return absl::NotFoundError(absl::StrCat("operator \"", id, "\" not found"));
}

absl::StatusOr<bool> Exists(const Conn& conn, const std::string& id) {
  ASSIGN_OR_RETURN(Result r, conn.Query("SELECT 1 FROM tether.operators WHERE id = $1",
                                        Params().Text(id), "cannot look up the operator"));
  return r.rows() > 0;
}

// Appends the change row and its notification (sent at commit).
absl::Status RecordChange(const Conn& conn, const std::string& id, bool deleted) {
  ASSIGN_OR_RETURN(
      Result r,
      conn.Query("INSERT INTO tether.changes(seq, operator_id, op)"
                 " SELECT coalesce(max(seq), 0) + 1, $1, $2 FROM tether.changes RETURNING seq",
                 Params().Text(id).Text(deleted ? "delete" : "upsert"),
                 "cannot record the change"));
  const int64_t seq = r.Int(0, 0);
  const std::string payload = absl::StrCat(seq, ":", deleted ? "delete" : "upsert", ":", id);
  ASSIGN_OR_RETURN(Result n, conn.Query("SELECT pg_notify($1, $2)",
                                        Params().Text(PostgresOperatorStore::kChannel).Text(payload),
                                        "cannot notify the change"));
  return absl::OkStatus();
}

absl::Status InsertTemplates(const Conn& conn, const std::string& id,
                             const std::vector<std::vector<float>>& face_templates,
                             const std::vector<std::vector<float>>& body_templates,
                             const std::vector<std::string>& images) {
  for (const auto& [kind, templates] :
       {std::pair<std::string, const std::vector<std::vector<float>>*>{"face", &face_templates},
        {"body", &body_templates}}) {
    if (templates->empty()) continue;
    ASSIGN_OR_RETURN(Result next,
                     conn.Query("SELECT (coalesce(max(seq) + 1, 0))::int8 FROM tether.templates"
                                " WHERE operator_id = $1 AND kind = $2",
                                Params().Text(id).Text(kind), "cannot read the next sequence number"));
    int64_t seq = next.Int(0, 0);
    for (const auto& t : *templates) {
      ASSIGN_OR_RETURN(Result ignored,
                       conn.Query("INSERT INTO tether.templates(operator_id, kind, seq, dim, embedding)"
                                  " VALUES($1, $2, $3, $4, $5)",
                                  Params()
                                      .Text(id)
                                      .Text(kind)
                                      .Int(seq++)
                                      .Int(static_cast<int64_t>(t.size()))
                                      .Binary(EncodeTemplate(t)),
                                  absl::StrCat("cannot store a template of operator \"", id, "\"")));
    }
  }
  if (images.empty()) return absl::OkStatus();
  ASSIGN_OR_RETURN(Result next,
                   conn.Query("SELECT (coalesce(max(seq) + 1, 0))::int8 FROM tether.images"
                              " WHERE operator_id = $1",
                              Params().Text(id), "cannot read the next sequence number"));
  int64_t seq = next.Int(0, 0);
  for (const auto& image : images) {
    ASSIGN_OR_RETURN(Result ignored,
                     conn.Query("INSERT INTO tether.images(operator_id, seq, bytes) VALUES($1, $2, $3)",
                                Params().Text(id).Int(seq++).Binary(image),
                                absl::StrCat("cannot store an image of operator \"", id, "\"")));
  }
  return absl::OkStatus();
}

// Reads up to `limit` operators with id > `after`, ascending, inside the
// caller's transaction.
absl::StatusOr<std::vector<OperatorRecord>> ReadRecords(const Conn& conn, const std::string& after,
                                                        int64_t limit) {
  ASSIGN_OR_RETURN(Result ops,
                   conn.Query("SELECT id, display_name, create_time FROM tether.operators"
                              " WHERE id > $1 ORDER BY id LIMIT $2",
                              Params().Text(after).Int(limit), "cannot list operators"));
  std::vector<OperatorRecord> out;
  std::map<std::string, size_t> index;
  for (int i = 0; i < ops.rows(); ++i) {
    OperatorRecord r;
    r.id = ops.Text(i, 0);
    r.display_name = ops.Text(i, 1);
    r.create_time = absl::FromUnixNanos(ops.Int(i, 2));
    index[r.id] = out.size();
    out.push_back(std::move(r));
  }
  if (out.empty()) return out;
  const std::string first = out.front().id;
  const std::string last = out.back().id;
  ASSIGN_OR_RETURN(Result t,
                   conn.Query("SELECT operator_id, kind, seq, dim, embedding FROM tether.templates"
                              " WHERE operator_id >= $1 AND operator_id <= $2"
                              " ORDER BY operator_id, kind, seq",
                              Params().Text(first).Text(last), "cannot read templates"));
  for (int i = 0; i < t.rows(); ++i) {
    auto it = index.find(t.Text(i, 0));
    if (it == index.end()) continue;
    OperatorRecord& r = out[it->second];
    const std::string kind = t.Text(i, 1);
    const int64_t dim = t.Int(i, 3);
    const absl::string_view bytes = t.Bytes(i, 4);
    if ((kind != "face" && kind != "body") || dim < 0 ||
        static_cast<int64_t>(bytes.size()) != 4 * dim) {
      return absl::DataLossError(absl::StrCat("operator \"", r.id, "\": ", kind, " template (seq ",
                                              t.Int(i, 2), ") is ", bytes.size(),
                                              " bytes, expected 4 x dim ", dim));
    }
    (kind == "face" ? r.face_templates : r.body_templates).push_back(DecodeTemplate(bytes));
  }
  ASSIGN_OR_RETURN(Result im,
                   conn.Query("SELECT operator_id, bytes FROM tether.images"
                              " WHERE operator_id >= $1 AND operator_id <= $2"
                              " ORDER BY operator_id, seq",
                              Params().Text(first).Text(last), "cannot read images"));
  for (int i = 0; i < im.rows(); ++i) {
    auto it = index.find(im.Text(i, 0));
    if (it != index.end()) out[it->second].images.push_back(im.Text(i, 1));
  }
  return out;
}

}  // namespace

namespace internal {

const std::vector<std::string>& PostgresMigrations() {
  // Append only: a released step is never edited, since databases ran it.
  static const auto* const kMigrations = new std::vector<std::string>{
      // 1: operators, templates, images, the change feed.
      R"sql(
CREATE TABLE tether.operators (
  id text COLLATE "C" PRIMARY KEY,
  display_name text NOT NULL,
  create_time bigint NOT NULL  -- Unix time in nanoseconds
);
CREATE TABLE tether.templates (
  operator_id text COLLATE "C" NOT NULL REFERENCES tether.operators(id) ON DELETE CASCADE,
  kind text NOT NULL CHECK (kind IN ('face', 'body')),
  seq integer NOT NULL,
  dim integer NOT NULL CHECK (dim >= 0),
  embedding bytea NOT NULL CHECK (length(embedding) = 4 * dim),  -- little-endian float32
  PRIMARY KEY (operator_id, kind, seq)
);
CREATE TABLE tether.images (
  operator_id text COLLATE "C" NOT NULL REFERENCES tether.operators(id) ON DELETE CASCADE,
  seq integer NOT NULL,
  bytes bytea NOT NULL,
  PRIMARY KEY (operator_id, seq)
);
CREATE TABLE tether.changes (
  seq bigint PRIMARY KEY,
  operator_id text COLLATE "C" NOT NULL,
  op text NOT NULL CHECK (op IN ('upsert', 'delete')),
  change_time timestamptz NOT NULL DEFAULT now()
);
)sql",
  };
  return *kMigrations;
}

absl::Status ApplyPostgresMigrations(PGconn* pg, const std::string& description,
                                     const std::vector<std::string>& migrations) {
  const Conn conn(pg, description);
  const int64_t latest = static_cast<int64_t>(migrations.size());
  while (true) {
    Transaction tx(conn);
    RETURN_IF_ERROR(tx.Begin());
    ASSIGN_OR_RETURN(Result lock, conn.Query("SELECT pg_advisory_xact_lock($1)",
                                             Params().Int(kMigrationLockKey),
                                             "cannot take the migration lock"));
    RETURN_IF_ERROR(conn.Exec(
        "SET LOCAL client_min_messages = warning;"
        " CREATE SCHEMA IF NOT EXISTS tether;"
        " CREATE TABLE IF NOT EXISTS tether.schema_version (version integer NOT NULL);"
        " INSERT INTO tether.schema_version SELECT 0"
        "   WHERE NOT EXISTS (SELECT 1 FROM tether.schema_version);",
        "cannot create the schema_version table"));
    ASSIGN_OR_RETURN(Result v, conn.Query("SELECT max(version)::int8 FROM tether.schema_version",
                                          "cannot read the schema version"));
    const int64_t version = v.Int(0, 0);
    if (version > latest) {
      return absl::FailedPreconditionError(absl::StrCat(
          "operator registry (", description, "): schema version ", version,
          " is newer than this build supports (", latest,
          "); use the tetherd that wrote it or a newer one"));
    }
    if (version == latest) return tx.Commit();
    const int64_t next = version + 1;
    RETURN_IF_ERROR(conn.Exec(migrations[version],
                              absl::StrCat("migration to schema version ", next, " failed")));
    ASSIGN_OR_RETURN(Result bump, conn.Query("UPDATE tether.schema_version SET version = $1",
                                             Params().Int(next),
                                             absl::StrCat("cannot record schema version ", next)));
    RETURN_IF_ERROR(tx.Commit());
  }
}

}  // namespace internal

absl::StatusOr<std::unique_ptr<PostgresOperatorStore>> PostgresOperatorStore::Open(
    const std::string& conninfo, const PostgresStoreOptions& options) {
  // Defaults first: with expand_dbname the conninfo's own settings, coming
  // later, override them.
  const std::string timeout = absl::StrCat(options.connect_timeout_s);
  const std::string idle = absl::StrCat(options.keepalives_idle_s);
  const std::string interval = absl::StrCat(options.keepalives_interval_s);
  const std::string count = absl::StrCat(options.keepalives_count);
  const std::string user_timeout =
      absl::StrCat(1000 * (options.keepalives_idle_s +
                           options.keepalives_interval_s * options.keepalives_count));
  const char* keys[] = {"connect_timeout", "keepalives",     "keepalives_idle", "keepalives_interval",
                        "keepalives_count", "tcp_user_timeout", "application_name", "dbname",
                        nullptr};
  const char* values[] = {timeout.c_str(), "1", idle.c_str(), interval.c_str(), count.c_str(),
                          user_timeout.c_str(), "tetherd", conninfo.c_str(), nullptr};
  PGconn* pg = PQconnectdbParams(keys, values, /*expand_dbname=*/1);
  if (pg == nullptr) return absl::ResourceExhaustedError("operator registry: out of memory");
  struct Closer {
    void operator()(PGconn* c) const { PQfinish(c); }
  };
  std::unique_ptr<PGconn, Closer> owned(pg);
  // Server notices (and libpq's "FATAL: terminating connection" on a server
  // shutdown) would go to stderr: errors reach the caller as statuses instead.
  PQsetNoticeProcessor(pg, [](void*, const char*) {}, nullptr);
  const std::string description = Describe(pg);
  if (PQstatus(pg) != CONNECTION_OK) {
    const std::string detail = Trimmed(PQerrorMessage(pg));
    absl::StatusCode code = absl::StatusCode::kUnavailable;
    if (detail.find("password") != std::string::npos ||
        detail.find("authentication") != std::string::npos) {
      code = absl::StatusCode::kPermissionDenied;
    } else if (detail.find("invalid") != std::string::npos &&
               detail.find("option") != std::string::npos) {
      code = absl::StatusCode::kInvalidArgument;
    }
    return absl::Status(code, absl::StrCat("operator registry (", description,
                                           "): cannot connect: ", detail));
  }
  RETURN_IF_ERROR(internal::ApplyPostgresMigrations(pg, description, internal::PostgresMigrations()));
  return absl::WrapUnique(new PostgresOperatorStore(description, owned.release()));
}

PostgresOperatorStore::PostgresOperatorStore(std::string description, PGconn* conn)
    : description_(std::move(description)), conn_(conn) {}

PostgresOperatorStore::~PostgresOperatorStore() {
  absl::MutexLock lock(&mu_);
  PQfinish(conn_);
}

absl::Status PostgresOperatorStore::EnsureConnectedLocked() const {
  if (PQstatus(conn_) == CONNECTION_OK) return absl::OkStatus();
  PQreset(conn_);
  if (PQstatus(conn_) != CONNECTION_OK) {
    return absl::UnavailableError(absl::StrCat("operator registry (", description_,
                                               "): cannot connect: ",
                                               Trimmed(PQerrorMessage(conn_))));
  }
  ++generation_;
  if (listening_) {
    const Conn conn(conn_, description_);
    RETURN_IF_ERROR(conn.Exec(absl::StrCat("LISTEN ", kChannel), "cannot listen"));
  }
  return absl::OkStatus();
}

template <typename Fn>
absl::Status PostgresOperatorStore::WriteTransactionLocked(const std::string& what, Fn&& fn) {
  const Conn conn(conn_, description_);
  for (int attempt = 0;; ++attempt) {
    RETURN_IF_ERROR(EnsureConnectedLocked());
    bool committing = false;
    absl::Status status = [&]() -> absl::Status {
      Transaction tx(conn);
      RETURN_IF_ERROR(tx.Begin());
      // Writers one at a time, so change seqs are assigned in commit order
      // (a follower reading seq > N never misses a later-committing N + 1).
      // Readers are not blocked.
      RETURN_IF_ERROR(conn.Exec("LOCK TABLE tether.changes IN EXCLUSIVE MODE",
                                "cannot lock the change feed"));
      RETURN_IF_ERROR(fn(conn));
      absl::Status commit = tx.Commit();
      committing = tx.committing();
      return commit;
    }();
    // A connection lost before COMMIT rolled the work back: run it once more
    // on a fresh connection (the server restarted, a proxy dropped it).
    if (status.ok() || !conn.broken() || committing || attempt > 0) {
      if (!status.ok() && committing && conn.broken()) {
        return absl::UnavailableError(absl::StrCat(
            "operator registry (", description_, "): the connection was lost while committing (",
            what, "); the change may or may not have been made"));
      }
      return status;
    }
  }
}

absl::Status PostgresOperatorStore::Create(const OperatorRecord& record) {
  absl::MutexLock lock(&mu_);
  return WriteTransactionLocked("create", [&](const Conn& conn) -> absl::Status {
    ASSIGN_OR_RETURN(bool exists, Exists(conn, record.id));
    if (exists) {
      return absl::AlreadyExistsError(absl::StrCat("operator \"", record.id, "\" already exists"));
    }
    ASSIGN_OR_RETURN(Result r,
                     conn.Query("INSERT INTO tether.operators(id, display_name, create_time)"
                                " VALUES($1, $2, $3)",
                                Params()
                                    .Text(record.id)
                                    .Text(record.display_name)
                                    .Int(absl::ToUnixNanos(record.create_time)),
                                absl::StrCat("cannot store operator \"", record.id, "\"")));
    RETURN_IF_ERROR(InsertTemplates(conn, record.id, record.face_templates, record.body_templates,
                                    record.images));
    return RecordChange(conn, record.id, /*deleted=*/false);
  });
}

absl::StatusOr<OperatorRecord> PostgresOperatorStore::Get(const std::string& id) const {
  absl::MutexLock lock(&mu_);
  RETURN_IF_ERROR(EnsureConnectedLocked());
  const Conn conn(conn_, description_);
  Transaction tx(conn);
  RETURN_IF_ERROR(tx.Begin("BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY"));
  ASSIGN_OR_RETURN(std::vector<OperatorRecord> records, [&]() -> absl::StatusOr<std::vector<OperatorRecord>> {
    ASSIGN_OR_RETURN(Result one, conn.Query("SELECT id, display_name, create_time FROM tether.operators"
                                            " WHERE id = $1",
                                            Params().Text(id),
                                            absl::StrCat("cannot read operator \"", id, "\"")));
    if (one.rows() == 0) return NotFound(id);
    OperatorRecord r;
    r.id = one.Text(0, 0);
    r.display_name = one.Text(0, 1);
    r.create_time = absl::FromUnixNanos(one.Int(0, 2));
    ASSIGN_OR_RETURN(Result t, conn.Query("SELECT kind, seq, dim, embedding FROM tether.templates"
                                          " WHERE operator_id = $1 ORDER BY kind, seq",
                                          Params().Text(id), "cannot read templates"));
    for (int i = 0; i < t.rows(); ++i) {
      const std::string kind = t.Text(i, 0);
      const int64_t dim = t.Int(i, 2);
      const absl::string_view bytes = t.Bytes(i, 3);
      if ((kind != "face" && kind != "body") || static_cast<int64_t>(bytes.size()) != 4 * dim) {
        return absl::DataLossError(absl::StrCat("operator \"", id, "\": ", kind, " template (seq ",
                                                t.Int(i, 1), ") is malformed"));
      }
      (kind == "face" ? r.face_templates : r.body_templates).push_back(DecodeTemplate(bytes));
    }
    ASSIGN_OR_RETURN(Result im, conn.Query("SELECT bytes FROM tether.images WHERE operator_id = $1"
                                           " ORDER BY seq",
                                           Params().Text(id), "cannot read images"));
    for (int i = 0; i < im.rows(); ++i) r.images.push_back(im.Text(i, 0));
    return std::vector<OperatorRecord>{std::move(r)};
  }());
  RETURN_IF_ERROR(tx.Commit());
  return std::move(records.front());
}

std::vector<OperatorRecord> PostgresOperatorStore::List(const std::string& after, int limit) const {
  if (limit <= 0) return {};
  absl::MutexLock lock(&mu_);
  auto result = [&]() -> absl::StatusOr<std::vector<OperatorRecord>> {
    RETURN_IF_ERROR(EnsureConnectedLocked());
    const Conn conn(conn_, description_);
    Transaction tx(conn);
    RETURN_IF_ERROR(tx.Begin("BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY"));
    ASSIGN_OR_RETURN(std::vector<OperatorRecord> records, ReadRecords(conn, after, limit));
    RETURN_IF_ERROR(tx.Commit());
    return records;
  }();
  if (!result.ok()) {
    std::cerr << "tether: List: " << result.status() << "\n";
    return {};
  }
  return *std::move(result);
}

absl::Status PostgresOperatorStore::AddTemplates(
    const std::string& id, const std::vector<std::vector<float>>& face_templates,
    const std::vector<std::vector<float>>& body_templates, const std::vector<std::string>& images) {
  absl::MutexLock lock(&mu_);
  return WriteTransactionLocked("add templates", [&](const Conn& conn) -> absl::Status {
    ASSIGN_OR_RETURN(bool exists, Exists(conn, id));
    if (!exists) return NotFound(id);
    if (face_templates.empty() && body_templates.empty() && images.empty()) {
      return absl::OkStatus();
    }
    RETURN_IF_ERROR(InsertTemplates(conn, id, face_templates, body_templates, images));
    return RecordChange(conn, id, /*deleted=*/false);
  });
}

absl::Status PostgresOperatorStore::Delete(const std::string& id) {
  absl::MutexLock lock(&mu_);
  return WriteTransactionLocked("delete", [&](const Conn& conn) -> absl::Status {
    ASSIGN_OR_RETURN(bool exists, Exists(conn, id));
    if (!exists) return NotFound(id);
    // Templates and images go by ON DELETE CASCADE; explicit deletes as well,
    // so erasure does not depend on the constraint having been kept.
    for (const char* sql : {"DELETE FROM tether.templates WHERE operator_id = $1",
                            "DELETE FROM tether.images WHERE operator_id = $1",
                            "DELETE FROM tether.operators WHERE id = $1"}) {
      ASSIGN_OR_RETURN(Result r, conn.Query(sql, Params().Text(id),
                                            absl::StrCat("cannot delete operator \"", id, "\"")));
    }
    return RecordChange(conn, id, /*deleted=*/true);
  });
}

absl::StatusOr<int64_t> PostgresOperatorStore::LatestChange() const {
  absl::MutexLock lock(&mu_);
  RETURN_IF_ERROR(EnsureConnectedLocked());
  const Conn conn(conn_, description_);
  ASSIGN_OR_RETURN(Result r, conn.Query("SELECT coalesce(max(seq), 0)::int8 FROM tether.changes",
                                        "cannot read the change feed"));
  return r.Int(0, 0);
}

absl::StatusOr<std::vector<OperatorChange>> PostgresOperatorStore::ChangesSince(int64_t after,
                                                                                 int limit) const {
  absl::MutexLock lock(&mu_);
  RETURN_IF_ERROR(EnsureConnectedLocked());
  const Conn conn(conn_, description_);
  ASSIGN_OR_RETURN(Result r, conn.Query("SELECT seq, operator_id, op FROM tether.changes"
                                        " WHERE seq > $1 ORDER BY seq LIMIT $2",
                                        Params().Int(after).Int(limit),
                                        "cannot read the change feed"));
  std::vector<OperatorChange> out;
  for (int i = 0; i < r.rows(); ++i) {
    out.push_back({r.Int(i, 0), r.Text(i, 1), r.Text(i, 2) == "delete"});
  }
  return out;
}

absl::StatusOr<PostgresOperatorStore::Snapshot> PostgresOperatorStore::ReadSnapshot() const {
  absl::MutexLock lock(&mu_);
  RETURN_IF_ERROR(EnsureConnectedLocked());
  const Conn conn(conn_, description_);
  Transaction tx(conn);
  RETURN_IF_ERROR(tx.Begin("BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY"));
  Snapshot snapshot;
  ASSIGN_OR_RETURN(Result r, conn.Query("SELECT coalesce(max(seq), 0)::int8 FROM tether.changes",
                                        "cannot read the change feed"));
  snapshot.seq = r.Int(0, 0);
  ASSIGN_OR_RETURN(snapshot.records, ReadRecords(conn, "", std::numeric_limits<int32_t>::max()));
  RETURN_IF_ERROR(tx.Commit());
  return snapshot;
}

absl::Status PostgresOperatorStore::Listen() {
  absl::MutexLock lock(&mu_);
  RETURN_IF_ERROR(EnsureConnectedLocked());
  const Conn conn(conn_, description_);
  RETURN_IF_ERROR(conn.Exec(absl::StrCat("LISTEN ", kChannel), "cannot listen"));
  listening_ = true;
  return absl::OkStatus();
}

absl::StatusOr<bool> PostgresOperatorStore::WaitForNotification(absl::Duration timeout) {
  absl::MutexLock lock(&mu_);
  RETURN_IF_ERROR(EnsureConnectedLocked());
  auto drain = [&]() {
    bool any = false;
    while (PGnotify* n = PQnotifies(conn_)) {
      any = true;
      PQfreemem(n);
    }
    return any;
  };
  auto lost = [&]() {
    return absl::UnavailableError(absl::StrCat("operator registry (", description_,
                                               "): connection lost: ",
                                               Trimmed(PQerrorMessage(conn_))));
  };
  if (PQconsumeInput(conn_) == 0) return lost();
  if (drain()) return true;
  const int fd = PQsocket(conn_);
  if (fd < 0) return lost();
  fd_set fds;
  FD_ZERO(&fds);
  FD_SET(fd, &fds);
  const int64_t us = absl::ToInt64Microseconds(timeout);
  timeval tv{static_cast<time_t>(us / 1000000), static_cast<suseconds_t>(us % 1000000)};
  const int ready = ::select(fd + 1, &fds, nullptr, nullptr, &tv);
  if (ready <= 0) return false;  // timeout (or EINTR: the caller polls anyway)
  if (PQconsumeInput(conn_) == 0) return lost();
  const bool any = drain();
  if (PQstatus(conn_) != CONNECTION_OK) return lost();
  return any;
}

uint64_t PostgresOperatorStore::connection_generation() const {
  absl::MutexLock lock(&mu_);
  return generation_;
}

}  // namespace tether::identity
