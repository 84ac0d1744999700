#pragma once
// The embedded operator database: OperatorStoreInterface on one SQLite file.
// See docs/decisions/0005-sqlite-operator-store.md for the choices (WAL,
// synchronous=FULL, secure_delete, the checkpoint on Delete, migrations).
//
// The file and its -wal/-shm side files are 0600: they hold biometric
// templates. Thread-safe: one connection behind a mutex.

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "server/identity/operator_store.h"

struct sqlite3;

namespace tether::identity {

class SqliteOperatorStore final : public OperatorStoreInterface {
 public:
  // The schema version this code writes (PRAGMA user_version).
  static constexpr int kSchemaVersion = 1;

  // Opens `path`, creating it (0600) when absent, and brings its schema up to
  // kSchemaVersion. Errors name the path:
  //   NOT_FOUND / PERMISSION_DENIED / FAILED_PRECONDITION: cannot open or
  //     create it (missing directory, no access, a directory);
  //   DATA_LOSS: not a database or corrupt (a quick_check runs at open);
  //   FAILED_PRECONDITION: written by a newer version, or not an operator
  //     database.
  // An existing file (or side file) readable by group or others is tightened
  // to 0600; permissions_tightened() then says so, for the caller to log.
  static absl::StatusOr<std::unique_ptr<SqliteOperatorStore>> Open(const std::string& path);

  ~SqliteOperatorStore() override;
  SqliteOperatorStore(const SqliteOperatorStore&) = delete;
  SqliteOperatorStore& operator=(const SqliteOperatorStore&) = delete;

  absl::Status Create(const OperatorRecord& record) override;
  // DATA_LOSS (naming the operator and row) when a stored template is malformed.
  absl::StatusOr<OperatorRecord> Get(const std::string& id) const override;
  // The interface has no error channel here: an operator that cannot be read
  // is left out of the page and reported on stderr.
  std::vector<OperatorRecord> List(const std::string& after, int limit) const override;
  absl::Status AddTemplates(const std::string& id,
                            const std::vector<std::vector<float>>& face_templates,
                            const std::vector<std::vector<float>>& body_templates,
                            const std::vector<std::string>& images) override;
  // Deletes the operator, its templates and images, and then checkpoints the
  // WAL (TRUNCATE) so the erased bytes are in neither file. UNAVAILABLE when
  // the operator was deleted but another process's reader kept the checkpoint
  // from finishing (the bytes go at the next checkpoint).
  absl::Status Delete(const std::string& id) override;

  const std::string& path() const { return path_; }
  // True when Open found the file or a side file readable by others and set it to 0600.
  bool permissions_tightened() const { return permissions_tightened_; }

 private:
  friend class SqliteOperatorStoreTestPeer;

  SqliteOperatorStore(std::string path, sqlite3* db, bool permissions_tightened);

  absl::StatusOr<OperatorRecord> GetLocked(const std::string& id) const
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status InsertTemplatesLocked(const std::string& id,
                                     const std::vector<std::vector<float>>& face_templates,
                                     const std::vector<std::vector<float>>& body_templates,
                                     const std::vector<std::string>& images)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  const std::string path_;
  const bool permissions_tightened_;
  mutable absl::Mutex mu_;
  sqlite3* const db_ ABSL_GUARDED_BY(mu_);
};

namespace internal {
// Applies `migrations[i]` (SQL) for every schema version i + 1 above the
// file's user_version, each in its own transaction together with the version
// bump; a failure rolls that step back and names the file and version. Exposed
// for the tests; Open uses it with the real list.
absl::Status ApplyMigrations(sqlite3* db, const std::string& path,
                             const std::vector<std::string>& migrations);
}  // namespace internal

}  // namespace tether::identity
