#pragma once
// The fleet operator registry: OperatorStoreInterface on PostgreSQL (libpq),
// with a change feed so every robot's cache follows enrollments and
// deletions. See docs/decisions/0007-postgres-fleet-store.md.
//
// Schema (in the PostgreSQL schema `tether`, version in
// tether.schema_version, raised by the numbered migrations in the .cc):
//   operators(id, display_name, create_time)
//   templates(operator_id, kind, seq, dim, embedding)   ON DELETE CASCADE
//   images(operator_id, seq, bytes)                      ON DELETE CASCADE
//   changes(seq, operator_id, op 'upsert'|'delete', change_time)
// Every mutation is one transaction that also appends a row to `changes`
// (seq gap-free and in commit order: writers take an EXCLUSIVE lock on
// `changes`) and sends NOTIFY tether_operators, '<seq>:<op>:<id>' (delivered
// at commit). A robot that missed notifications reads ChangesSince(its last
// seq).
//
// Thread-safe: one connection behind a mutex. A broken connection is reset at
// the next call; a write whose connection broke before COMMIT is retried once
// on the new connection. Errors while the server is unreachable are
// UNAVAILABLE.

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "server/identity/operator_store.h"

struct pg_conn;

namespace tether::identity {

// One row of the change feed.
struct OperatorChange {
  int64_t seq = 0;
  std::string operator_id;
  bool deleted = false;  // else created or templates added
};

struct PostgresStoreOptions {
  // libpq's connect_timeout and TCP keepalives, applied unless the conninfo
  // sets them: a dead network is noticed in seconds, not at the kernel's
  // default two hours.
  int connect_timeout_s = 2;
  int keepalives_idle_s = 5;
  int keepalives_interval_s = 2;
  int keepalives_count = 2;
};

class PostgresOperatorStore final : public OperatorStoreInterface {
 public:
  static constexpr int kSchemaVersion = 1;
  // The NOTIFY channel.
  static constexpr const char* kChannel = "tether_operators";

  // Connects (`conninfo`: libpq key=value string or postgresql:// URI) and
  // brings the schema up to kSchemaVersion. UNAVAILABLE when the server
  // cannot be reached; FAILED_PRECONDITION when the schema is newer than this
  // build; PERMISSION_DENIED / INVALID_ARGUMENT for authentication or a bad
  // conninfo. Errors name the server (host, port, database; never the password).
  static absl::StatusOr<std::unique_ptr<PostgresOperatorStore>> Open(
      const std::string& conninfo, const PostgresStoreOptions& options = {});

  ~PostgresOperatorStore() override;
  PostgresOperatorStore(const PostgresOperatorStore&) = delete;
  PostgresOperatorStore& operator=(const PostgresOperatorStore&) = delete;

  absl::Status Create(const OperatorRecord& record) override;
  absl::StatusOr<OperatorRecord> Get(const std::string& id) const override;
  // No error channel: an unreachable server gives an empty page (reported on
  // stderr).
  std::vector<OperatorRecord> List(const std::string& after, int limit) const override;
  absl::Status AddTemplates(const std::string& id,
                            const std::vector<std::vector<float>>& face_templates,
                            const std::vector<std::vector<float>>& body_templates,
                            const std::vector<std::string>& images) override;
  absl::Status Delete(const std::string& id) override;

  // --- Change feed.
  // The newest change's seq (0 when none).
  absl::StatusOr<int64_t> LatestChange() const;
  // Changes with seq > after, ascending, at most `limit`.
  absl::StatusOr<std::vector<OperatorChange>> ChangesSince(int64_t after, int limit) const;
  // Every operator with the newest change seq, from one snapshot (REPEATABLE
  // READ): applying the records and then the changes after `seq` is exact.
  struct Snapshot {
    int64_t seq = 0;
    std::vector<OperatorRecord> records;  // ascending id
  };
  absl::StatusOr<Snapshot> ReadSnapshot() const;
  // LISTEN on kChannel (again after every reconnect).
  absl::Status Listen();
  // Waits up to `timeout` for notifications on kChannel and drains them:
  // true if any came. UNAVAILABLE when the connection broke.
  absl::StatusOr<bool> WaitForNotification(absl::Duration timeout);
  // Raised by every successful (re)connection: notifications sent while the
  // connection was down are lost, so a follower reconciles when it changes.
  uint64_t connection_generation() const;

  // "host=... port=... dbname=..." for messages.
  const std::string& description() const { return description_; }

 private:
  friend class PostgresOperatorStoreTestPeer;
  PostgresOperatorStore(std::string description, pg_conn* conn);

  absl::Status EnsureConnectedLocked() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  template <typename Fn>
  absl::Status WriteTransactionLocked(const std::string& what, Fn&& fn)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  const std::string description_;
  mutable absl::Mutex mu_;
  pg_conn* const conn_ ABSL_GUARDED_BY(mu_);
  mutable uint64_t generation_ ABSL_GUARDED_BY(mu_) = 1;
  mutable bool listening_ ABSL_GUARDED_BY(mu_) = false;
};

namespace internal {
// The migrations Open applies (index i takes version i to i + 1).
const std::vector<std::string>& PostgresMigrations();
// Applies every step of `migrations` above the database's version, each in
// its own transaction with the version bump, under an advisory lock so two
// tetherds starting at once do not both run a step. FAILED_PRECONDITION when
// the database is newer. Exposed for the tests.
absl::Status ApplyPostgresMigrations(pg_conn* conn, const std::string& description,
                                     const std::vector<std::string>& migrations);
}  // namespace internal

}  // namespace tether::identity
