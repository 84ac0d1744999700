#pragma once
// Cosine similarity of two appearance embeddings (Luchetti et al. 2021, eq. 1).
// Pure function: thread-compatible.

#include "absl/types/span.h"

namespace tether::models {

// A . B / (|A| |B|) in [-1, 1]; -1 when the vectors are empty, of different
// lengths or zero (nothing to compare counts as no match).
double CosineSimilarity(absl::Span<const float> a, absl::Span<const float> b);

}  // namespace tether::models
