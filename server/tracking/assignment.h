#pragma once
// Minimum-cost assignment (Hungarian / Kuhn-Munkres, O(n^3)) for associating
// detections with tracks. Pairs whose cost is +infinity (outside the gate) are
// never assigned. Pure function.

#include <vector>

#include "Eigen/Core"

namespace tether::tracking {

// cost: rows = tracks, cols = detections. Returns, per row, the assigned column
// or -1.
std::vector<int> SolveAssignment(const Eigen::MatrixXd& cost);

}  // namespace tether::tracking
