#pragma once
// Small helpers for the operator store tests.

#include <string>
#include <vector>

#include "server/identity/operator_store.h"

namespace tether::identity {

// A record with the given fields and create_time at the Unix epoch.
inline OperatorRecord Op(const std::string& id, const std::string& name = "Someone",
                         std::vector<std::vector<float>> faces = {},
                         std::vector<std::vector<float>> bodies = {},
                         std::vector<std::string> images = {}) {
  OperatorRecord r;
  r.id = id;
  r.display_name = name;
  r.create_time = absl::UnixEpoch();
  r.face_templates = std::move(faces);
  r.body_templates = std::move(bodies);
  r.images = std::move(images);
  return r;
}

inline std::vector<std::string> Ids(const std::vector<OperatorRecord>& records) {
  std::vector<std::string> ids;
  for (const auto& r : records) ids.push_back(r.id);
  return ids;
}

}  // namespace tether::identity
