#include "server/identity/operator_store.h"

#include <algorithm>
#include <cstdint>
#include <cstring>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "server/common/text.h"

namespace tether::identity {

absl::Status ValidateOperatorId(const std::string& id, const std::string& field) {
  if (id.empty() || id.size() > 63) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ": must be 1-63 characters, got ", id.size()));
  }
  if (!(id[0] >= 'a' && id[0] <= 'z')) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": must start with a letter a-z"));
  }
  for (size_t i = 0; i < id.size(); ++i) {
    const char c = id[i];
    if (!((c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '-')) {
      return absl::InvalidArgumentError(absl::StrCat(
          field, ": character ", i + 1, " is not one of [a-z0-9-]"));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<std::string> ParseOperatorName(const std::string& name, const std::string& field) {
  constexpr absl::string_view kPrefix = "operators/";
  if (!absl::StartsWith(name, kPrefix)) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ": must look like \"operators/{operator_id}\", got ",
                     QuoteForMessage(name)));
  }
  std::string id = name.substr(kPrefix.size());
  absl::Status s = ValidateOperatorId(id, field);
  if (!s.ok()) return s;
  return id;
}

std::string OperatorName(const std::string& id) { return absl::StrCat("operators/", id); }

absl::Status InMemoryOperatorStore::Create(const OperatorRecord& record) {
  absl::MutexLock lock(&mu_);
  auto it = std::lower_bound(records_.begin(), records_.end(), record.id,
                             [](const OperatorRecord& r, const std::string& id) { return r.id < id; });
  if (it != records_.end() && it->id == record.id) {
    return absl::AlreadyExistsError(absl::StrCat("operator \"", record.id, "\" already exists"));
  }
  records_.insert(it, record);
  return absl::OkStatus();
}

absl::StatusOr<OperatorRecord> InMemoryOperatorStore::Get(const std::string& id) const {
  absl::MutexLock lock(&mu_);
  for (const auto& r : records_) {
    if (r.id == id) return r;
  }
  return absl::NotFoundError(absl::StrCat("operator \"", id, "\" not found"));
}

std::vector<OperatorRecord> InMemoryOperatorStore::List(const std::string& after, int limit) const {
  absl::MutexLock lock(&mu_);
  std::vector<OperatorRecord> out;
  for (const auto& r : records_) {
    if (static_cast<int>(out.size()) >= limit) break;
    if (after.empty() || r.id > after) out.push_back(r);
  }
  return out;
}

absl::Status InMemoryOperatorStore::AddTemplates(
    const std::string& id, const std::vector<std::vector<float>>& face_templates,
    const std::vector<std::vector<float>>& body_templates, const std::vector<std::string>& images) {
  absl::MutexLock lock(&mu_);
  for (auto& r : records_) {
    if (r.id != id) continue;
    r.face_templates.insert(r.face_templates.end(), face_templates.begin(), face_templates.end());
    r.body_templates.insert(r.body_templates.end(), body_templates.begin(), body_templates.end());
    r.images.insert(r.images.end(), images.begin(), images.end());
    return absl::OkStatus();
  }
  return absl::NotFoundError(absl::StrCat("operator \"", id, "\" not found"));
}

absl::Status InMemoryOperatorStore::Delete(const std::string& id) {
  absl::MutexLock lock(&mu_);
  auto it = std::find_if(records_.begin(), records_.end(),
                         [&](const OperatorRecord& r) { return r.id == id; });
  if (it == records_.end()) return absl::NotFoundError(absl::StrCat("operator \"", id, "\" not found"));
  records_.erase(it);
  return absl::OkStatus();
}

std::string EncodeTemplate(const std::vector<float>& v) {
  std::string out(v.size() * 4, '\0');
  for (size_t i = 0; i < v.size(); ++i) {
    uint32_t u = 0;
    std::memcpy(&u, &v[i], 4);
    for (int b = 0; b < 4; ++b) out[4 * i + b] = static_cast<char>((u >> (8 * b)) & 0xff);
  }
  return out;
}

std::vector<float> DecodeTemplate(absl::string_view bytes) {
  std::vector<float> v(bytes.size() / 4);
  for (size_t i = 0; i < v.size(); ++i) {
    uint32_t u = 0;
    for (int b = 0; b < 4; ++b) {
      u |= static_cast<uint32_t>(static_cast<unsigned char>(bytes[4 * i + b])) << (8 * b);
    }
    std::memcpy(&v[i], &u, 4);
  }
  return v;
}

}  // namespace tether::identity
