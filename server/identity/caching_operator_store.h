#pragma once
// A robot's view of the fleet registry: writes go to PostgreSQL, reads come
// from a local SQLite cache that a background thread keeps in step with the
// registry's change feed (LISTEN/NOTIFY, polled as well), so the robot still
// identifies its operator while the network to the database is down.
// See docs/decisions/0007-postgres-fleet-store.md.
//
// - Writes (Create, AddTemplates, Delete) need the registry: UNAVAILABLE
//   when it cannot be reached (nothing is queued). After a successful write
//   the cache is updated before the call returns (read your writes).
// - Reads (Get, List) are served from the cache only.
// - Following: every notification, and every poll_interval without one, the
//   changes after the last applied seq are applied (each changed operator is
//   re-read from the registry; gone there = erased here).
// - (Re)connection: the whole set is reconciled against a snapshot of the
//   registry; anything absent centrally is erased from the cache with its
//   templates (deletions win; the cache is SQLite with secure_delete and a
//   WAL checkpoint on delete).
// Thread-safe.

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "server/identity/operator_store.h"
#include "server/identity/postgres_operator_store.h"
#include "server/identity/sqlite_operator_store.h"

namespace tether::identity {

struct CachingStoreOptions {
  std::string conninfo;    // libpq conninfo of the registry
  std::string cache_path;  // the local SQLite cache (created 0600)
  // Without a notification the feed is polled this often: the bound on how
  // late a change is seen when a notification is lost.
  absl::Duration poll_interval = absl::Milliseconds(250);
  // How often an unreachable registry is retried.
  absl::Duration retry_interval = absl::Milliseconds(500);
  PostgresStoreOptions postgres;
};

class CachingOperatorStore final : public OperatorStoreInterface {
 public:
  // Opens the cache (its errors are fatal: see SqliteOperatorStore::Open) and
  // tries the registry once: when it is reachable the cache is reconciled
  // before Open returns; when not, Open still succeeds (the cache serves
  // reads) and the background thread keeps trying.
  static absl::StatusOr<std::unique_ptr<CachingOperatorStore>> Open(
      const CachingStoreOptions& options);
  ~CachingOperatorStore() override;

  absl::Status Create(const OperatorRecord& record) override;
  absl::StatusOr<OperatorRecord> Get(const std::string& id) const override;
  std::vector<OperatorRecord> List(const std::string& after, int limit) const override;
  absl::Status AddTemplates(const std::string& id,
                            const std::vector<std::vector<float>>& face_templates,
                            const std::vector<std::vector<float>>& body_templates,
                            const std::vector<std::string>& images) override;
  absl::Status Delete(const std::string& id) override;

  // Whether the follower is connected and has reconciled since it connected.
  bool connected() const { return connected_.load(); }
  // The registry change seq the cache reflects.
  int64_t applied_seq() const { return applied_seq_.load(); }
  // Reconciles the whole set now (tests; the follower does it on connect).
  absl::Status ReconcileNow();
  // The last follower error (empty when healthy), for status output.
  std::string last_error() const;
  const SqliteOperatorStore& cache() const { return *cache_; }

 private:
  CachingOperatorStore(CachingStoreOptions options, std::unique_ptr<SqliteOperatorStore> cache);

  // The writer's connection, opened on demand; null + the error when down.
  absl::StatusOr<PostgresOperatorStore*> Writer();
  void Follow();
  absl::Status ConnectFollowerLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(follow_mu_);
  absl::Status ReconcileLocked(PostgresOperatorStore& central) ABSL_EXCLUSIVE_LOCKS_REQUIRED(apply_mu_);
  absl::Status ApplyChangesLocked(PostgresOperatorStore& central)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(apply_mu_);
  // Makes the cache's copy of `id` equal the registry's (erased if absent there).
  absl::Status SyncOneLocked(PostgresOperatorStore& central, const std::string& id)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(apply_mu_);
  absl::Status PutLocked(const OperatorRecord& record) ABSL_EXCLUSIVE_LOCKS_REQUIRED(apply_mu_);
  absl::Status EraseLocked(const std::string& id) ABSL_EXCLUSIVE_LOCKS_REQUIRED(apply_mu_);
  void SetError(const absl::Status& status);

  const CachingStoreOptions options_;
  const std::unique_ptr<SqliteOperatorStore> cache_;

  absl::Mutex writer_mu_;
  std::unique_ptr<PostgresOperatorStore> writer_ ABSL_GUARDED_BY(writer_mu_);

  // Serialises every change to the cache (follower and write-through), so a
  // stale registry read never overwrites a newer one.
  absl::Mutex apply_mu_ ABSL_ACQUIRED_AFTER(writer_mu_);

  // The follower's own connection (LISTEN) and state.
  absl::Mutex follow_mu_ ABSL_ACQUIRED_BEFORE(apply_mu_);
  std::unique_ptr<PostgresOperatorStore> follower_ ABSL_GUARDED_BY(follow_mu_);
  uint64_t reconciled_generation_ ABSL_GUARDED_BY(follow_mu_) = 0;

  std::atomic<bool> connected_{false};
  std::atomic<int64_t> applied_seq_{0};
  mutable absl::Mutex error_mu_;
  std::string last_error_ ABSL_GUARDED_BY(error_mu_);

  absl::Mutex stop_mu_;
  bool stop_ ABSL_GUARDED_BY(stop_mu_) = false;
  std::thread thread_;
};

}  // namespace tether::identity
