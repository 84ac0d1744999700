#include "server/identity/caching_operator_store.h"

#include <iostream>
#include <set>
#include <utility>

#include "absl/memory/memory.h"
#include "absl/strings/str_cat.h"
#include "server/common/status_macros.h"

namespace tether::identity {
namespace {

// Changes read per round trip while catching up.
constexpr int kChangeBatch = 1000;
// The cache is listed in pages of this many operators.
constexpr int kListPage = 500;

bool SameRecord(const OperatorRecord& a, const OperatorRecord& b) {
  return a.id == b.id && a.display_name == b.display_name && a.create_time == b.create_time &&
         a.face_templates == b.face_templates && a.body_templates == b.body_templates &&
         a.images == b.images;
}

absl::Status Unreachable(const absl::Status& cause) {
  return absl::UnavailableError(absl::StrCat(
      "the central operator registry is unreachable; enrollment changes need it (the robot "
      "keeps identifying from its local cache): ",
      cause.message()));
}

}  // namespace

absl::StatusOr<std::unique_ptr<CachingOperatorStore>> CachingOperatorStore::Open(
    const CachingStoreOptions& options) {
  if (options.conninfo.empty()) {
    return absl::InvalidArgumentError("operator registry: the conninfo is empty");
  }
  ASSIGN_OR_RETURN(std::unique_ptr<SqliteOperatorStore> cache,
                   SqliteOperatorStore::Open(options.cache_path));
  auto store = absl::WrapUnique(new CachingOperatorStore(options, std::move(cache)));
  {
    absl::MutexLock lock(&store->follow_mu_);
    absl::Status s = store->ConnectFollowerLocked();
    if (!s.ok()) {
      // A wrong password or a newer schema will not fix itself: fail start-up.
      if (s.code() != absl::StatusCode::kUnavailable) return s;
      store->SetError(s);
      std::cerr << "tetherd: operator registry unreachable, serving the local cache "
                << options.cache_path << ": " << s.message() << "\n";
    }
  }
  store->thread_ = std::thread([raw = store.get()] { raw->Follow(); });
  return store;
}

CachingOperatorStore::CachingOperatorStore(CachingStoreOptions options,
                                           std::unique_ptr<SqliteOperatorStore> cache)
    : options_(std::move(options)), cache_(std::move(cache)) {}

CachingOperatorStore::~CachingOperatorStore() {
  {
    absl::MutexLock lock(&stop_mu_);
    stop_ = true;
  }
  if (thread_.joinable()) thread_.join();
}

void CachingOperatorStore::SetError(const absl::Status& status) {
  absl::MutexLock lock(&error_mu_);
  last_error_ = status.ok() ? "" : std::string(status.message());
}

std::string CachingOperatorStore::last_error() const {
  absl::MutexLock lock(&error_mu_);
  return last_error_;
}

absl::Status CachingOperatorStore::ConnectFollowerLocked() {
  if (follower_ == nullptr) {
    ASSIGN_OR_RETURN(follower_, PostgresOperatorStore::Open(options_.conninfo, options_.postgres));
    RETURN_IF_ERROR(follower_->Listen());
  }
  // Notifications sent while the connection was down are lost: reconcile.
  const uint64_t generation = follower_->connection_generation();
  if (generation != reconciled_generation_ || !connected_) {
    absl::MutexLock apply(&apply_mu_);
    // LISTEN comes first (above, and again on every reconnect): a change
    // committed after the snapshot is then notified or found by the poll.
    RETURN_IF_ERROR(ReconcileLocked(*follower_));
    reconciled_generation_ = generation;
    connected_ = true;
    SetError(absl::OkStatus());
  }
  return absl::OkStatus();
}

void CachingOperatorStore::Follow() {
  bool was_connected = connected_;
  while (true) {
    {
      absl::MutexLock lock(&stop_mu_);
      if (stop_) return;
    }
    absl::Status status;
    bool idle_wait = false;
    {
      absl::MutexLock lock(&follow_mu_);
      status = ConnectFollowerLocked();
      if (status.ok()) {
        absl::StatusOr<bool> notified = follower_->WaitForNotification(options_.poll_interval);
        if (!notified.ok()) {
          status = notified.status();
        } else {
          absl::MutexLock apply(&apply_mu_);
          status = ApplyChangesLocked(*follower_);
        }
        // A reconnect inside the calls above raised the generation: the next
        // round reconciles.
      }
      if (!status.ok()) {
        connected_ = false;
        idle_wait = true;
        if (status.code() != absl::StatusCode::kUnavailable) {
          // Not a lost connection (e.g. the schema moved on): start afresh.
          follower_.reset();
        }
      }
    }
    if (!status.ok()) {
      SetError(status);
      if (was_connected) {
        std::cerr << "tetherd: operator registry: " << status.message()
                  << "; serving the local cache\n";
      }
    } else if (!was_connected) {
      std::cerr << "tetherd: operator registry connected; cache reconciled at change "
                << applied_seq_.load() << "\n";
    }
    was_connected = status.ok();
    if (idle_wait) {
      absl::MutexLock lock(&stop_mu_);
      stop_mu_.AwaitWithTimeout(absl::Condition(&stop_), options_.retry_interval);
    }
  }
}

absl::Status CachingOperatorStore::ReconcileNow() {
  absl::MutexLock lock(&follow_mu_);
  if (follower_ == nullptr) return ConnectFollowerLocked();
  absl::MutexLock apply(&apply_mu_);
  return ReconcileLocked(*follower_);
}

absl::Status CachingOperatorStore::ReconcileLocked(PostgresOperatorStore& central) {
  ASSIGN_OR_RETURN(PostgresOperatorStore::Snapshot snapshot, central.ReadSnapshot());
  std::set<std::string> wanted;
  for (const auto& r : snapshot.records) wanted.insert(r.id);
  // Deletions win: whatever the registry no longer has is erased here.
  std::vector<std::string> stale;
  std::string after;
  while (true) {
    std::vector<OperatorRecord> page = cache_->List(after, kListPage);
    if (page.empty()) break;
    for (const auto& r : page) {
      if (wanted.count(r.id) == 0) stale.push_back(r.id);
    }
    after = page.back().id;
  }
  for (const auto& id : stale) RETURN_IF_ERROR(EraseLocked(id));
  for (const auto& r : snapshot.records) RETURN_IF_ERROR(PutLocked(r));
  applied_seq_ = snapshot.seq;
  return absl::OkStatus();
}

absl::Status CachingOperatorStore::ApplyChangesLocked(PostgresOperatorStore& central) {
  while (true) {
    const int64_t from = applied_seq_;
    ASSIGN_OR_RETURN(std::vector<OperatorChange> changes, central.ChangesSince(from, kChangeBatch));
    if (changes.empty()) return absl::OkStatus();
    if (changes.front().seq != from + 1) {
      // Older changes were pruned (or the registry was rebuilt): the feed
      // cannot say what happened in between.
      return ReconcileLocked(central);
    }
    // Each operator once: its current state covers all its changes.
    std::set<std::string> done;
    for (const auto& c : changes) {
      if (!done.insert(c.operator_id).second) continue;
      RETURN_IF_ERROR(SyncOneLocked(central, c.operator_id));
    }
    applied_seq_ = changes.back().seq;
    if (static_cast<int>(changes.size()) < kChangeBatch) return absl::OkStatus();
  }
}

absl::Status CachingOperatorStore::SyncOneLocked(PostgresOperatorStore& central,
                                                 const std::string& id) {
  absl::StatusOr<OperatorRecord> record = central.Get(id);
  if (absl::IsNotFound(record.status())) return EraseLocked(id);
  RETURN_IF_ERROR(record.status());
  return PutLocked(*record);
}

absl::Status CachingOperatorStore::PutLocked(const OperatorRecord& record) {
  absl::StatusOr<OperatorRecord> local = cache_->Get(record.id);
  if (local.ok() && SameRecord(*local, record)) return absl::OkStatus();
  if (local.ok()) {
    // Templates are only appended centrally, but a different record under
    // the same id (deleted and re-enrolled while offline) must not keep the
    // old one's templates: replace it whole.
    RETURN_IF_ERROR(EraseLocked(record.id));
  } else if (!absl::IsNotFound(local.status())) {
    return local.status();
  }
  return cache_->Create(record);
}

absl::Status CachingOperatorStore::EraseLocked(const std::string& id) {
  absl::Status s = cache_->Delete(id);
  if (s.ok() || absl::IsNotFound(s)) return absl::OkStatus();
  if (s.code() == absl::StatusCode::kUnavailable && !cache_->Get(id).ok()) {
    // Deleted; only the WAL checkpoint was blocked by another reader. The
    // bytes go at the next checkpoint (see SqliteOperatorStore::Delete).
    std::cerr << "tetherd: operator cache: " << s.message() << "\n";
    return absl::OkStatus();
  }
  return s;
}

absl::StatusOr<PostgresOperatorStore*> CachingOperatorStore::Writer() {
  if (writer_ == nullptr) {
    absl::StatusOr<std::unique_ptr<PostgresOperatorStore>> opened =
        PostgresOperatorStore::Open(options_.conninfo, options_.postgres);
    if (!opened.ok()) {
      return opened.status().code() == absl::StatusCode::kUnavailable
                 ? Unreachable(opened.status())
                 : opened.status();
    }
    writer_ = *std::move(opened);
  }
  return writer_.get();
}

absl::Status CachingOperatorStore::Create(const OperatorRecord& record) {
  absl::MutexLock lock(&writer_mu_);
  ASSIGN_OR_RETURN(PostgresOperatorStore * central, Writer());
  absl::Status s = central->Create(record);
  if (s.code() == absl::StatusCode::kUnavailable) return Unreachable(s);
  RETURN_IF_ERROR(s);
  absl::MutexLock apply(&apply_mu_);
  // Read back rather than cache `record`: the registry's copy is the truth.
  if (absl::Status synced = SyncOneLocked(*central, record.id); !synced.ok()) {
    // Committed centrally; the follower brings it within a poll.
    std::cerr << "tetherd: operator cache: " << synced.message() << "\n";
  }
  return absl::OkStatus();
}

absl::Status CachingOperatorStore::AddTemplates(
    const std::string& id, const std::vector<std::vector<float>>& face_templates,
    const std::vector<std::vector<float>>& body_templates, const std::vector<std::string>& images) {
  absl::MutexLock lock(&writer_mu_);
  ASSIGN_OR_RETURN(PostgresOperatorStore * central, Writer());
  absl::Status s = central->AddTemplates(id, face_templates, body_templates, images);
  if (s.code() == absl::StatusCode::kUnavailable) return Unreachable(s);
  if (absl::IsNotFound(s)) {
    absl::MutexLock apply(&apply_mu_);
    EraseLocked(id).IgnoreError();  // deleted elsewhere: not here either
    return s;
  }
  RETURN_IF_ERROR(s);
  absl::MutexLock apply(&apply_mu_);
  if (absl::Status synced = SyncOneLocked(*central, id); !synced.ok()) {
    std::cerr << "tetherd: operator cache: " << synced.message() << "\n";
  }
  return absl::OkStatus();
}

absl::Status CachingOperatorStore::Delete(const std::string& id) {
  absl::MutexLock lock(&writer_mu_);
  ASSIGN_OR_RETURN(PostgresOperatorStore * central, Writer());
  absl::Status s = central->Delete(id);
  if (s.code() == absl::StatusCode::kUnavailable) return Unreachable(s);
  if (!s.ok() && !absl::IsNotFound(s)) return s;
  absl::MutexLock apply(&apply_mu_);
  RETURN_IF_ERROR(EraseLocked(id));
  return s;
}

absl::StatusOr<OperatorRecord> CachingOperatorStore::Get(const std::string& id) const {
  return cache_->Get(id);
}

std::vector<OperatorRecord> CachingOperatorStore::List(const std::string& after, int limit) const {
  return cache_->List(after, limit);
}

}  // namespace tether::identity
