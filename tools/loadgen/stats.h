#pragma once
// Small helpers the load tools share: a quantile of samples and a number as
// JSON writes it.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

namespace tether::loadgen {

// The q-quantile (0 <= q <= 1) of *v, nearest rank; NaN when empty. Reorders
// *v (nth_element).
inline float Quantile(std::vector<float>* v, double q) {
  if (v->empty()) return NAN;
  const size_t k = std::min(v->size() - 1, static_cast<size_t>(q * (v->size() - 1) + 0.5));
  std::nth_element(v->begin(), v->begin() + k, v->end());
  return (*v)[k];
}

// A JSON number, or null for NaN and infinities.
inline std::string JsonNumber(double x) {
  if (!std::isfinite(x)) return "null";
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.6g", x);
  return buf;
}

}  // namespace tether::loadgen
