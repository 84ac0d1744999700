#pragma once
// Enrolled operators. An interface so the embedded store can be swapped for a
// persistent (SQLite) or fleet (PostgreSQL) one; this file has the in-memory
// implementation used until the identity module adds those.
// Implementations are thread-safe.

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"

#include "absl/strings/string_view.h"

namespace tether::identity {

struct OperatorRecord {
  std::string id;            // [a-z][a-z0-9-]{0,62}
  std::string display_name;  // 1-128 characters
  absl::Time create_time;
  // Biometric templates: L2-normalised embeddings only, never images.
  std::vector<std::vector<float>> face_templates;
  std::vector<std::vector<float>> body_templates;
  // Encoded enrollment images (JPEG/PNG bytes); empty unless the config's
  // database.store_images is true.
  std::vector<std::string> images;
};

class OperatorStoreInterface {
 public:
  virtual ~OperatorStoreInterface() = default;
  // ALREADY_EXISTS when the id is taken.
  virtual absl::Status Create(const OperatorRecord& record) = 0;
  // NOT_FOUND when absent.
  virtual absl::StatusOr<OperatorRecord> Get(const std::string& id) const = 0;
  // Ids in ascending order, strictly after `after` (""= from the start), at most `limit`.
  virtual std::vector<OperatorRecord> List(const std::string& after, int limit) const = 0;
  // Appends templates (and images) to an existing operator, atomically: all or
  // nothing. NOT_FOUND when absent.
  virtual absl::Status AddTemplates(const std::string& id,
                                    const std::vector<std::vector<float>>& face_templates,
                                    const std::vector<std::vector<float>>& body_templates,
                                    const std::vector<std::string>& images) = 0;
  // Erases the operator and every template. NOT_FOUND when absent.
  virtual absl::Status Delete(const std::string& id) = 0;
};

class InMemoryOperatorStore final : public OperatorStoreInterface {
 public:
  absl::Status Create(const OperatorRecord& record) override;
  absl::StatusOr<OperatorRecord> Get(const std::string& id) const override;
  std::vector<OperatorRecord> List(const std::string& after, int limit) const override;
  absl::Status AddTemplates(const std::string& id,
                            const std::vector<std::vector<float>>& face_templates,
                            const std::vector<std::vector<float>>& body_templates,
                            const std::vector<std::string>& images) override;
  absl::Status Delete(const std::string& id) override;

 private:
  mutable absl::Mutex mu_;
  std::vector<OperatorRecord> records_ ABSL_GUARDED_BY(mu_);  // sorted by id
};

// OK when `id` is a valid operator id; the error names `field`.
absl::Status ValidateOperatorId(const std::string& id, const std::string& field);
// "operators/{id}" -> id, or INVALID_ARGUMENT naming `field`.
absl::StatusOr<std::string> ParseOperatorName(const std::string& name, const std::string& field);
std::string OperatorName(const std::string& id);

// A template as stored: float32 little-endian, 4 bytes per value, whatever
// the host's byte order (the SQLite file and the fleet registry share it).
std::string EncodeTemplate(const std::vector<float>& v);
// The inverse; a trailing partial value is ignored.
std::vector<float> DecodeTemplate(absl::string_view bytes);

}  // namespace tether::identity
