#include "server/models/similarity.h"

#include <cmath>

namespace tether::models {

double CosineSimilarity(absl::Span<const float> a, absl::Span<const float> b) {
  if (a.empty() || a.size() != b.size()) return -1.0;
  double dot = 0, na = 0, nb = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    dot += double(a[i]) * b[i];
    na += double(a[i]) * a[i];
    nb += double(b[i]) * b[i];
  }
  if (na <= 0 || nb <= 0) return -1.0;
  return dot / std::sqrt(na * nb);
}

}  // namespace tether::models
