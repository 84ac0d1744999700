#pragma once
// `tether evaluate`: runs seeded simulator scenarios, or recordings with
// ground truth, as fast as possible and prints one JSON object per scenario or
// recording per line (server/evaluation/evaluation.h, docs/accuracy.md):
//
//   tether evaluate [--scenario NAME ...] [--seed N] [--duration S]
//                   [--config FILE] [--markdown FILE] [--trace FILE]
//   tether evaluate --recording FILE ... [--config FILE] [--markdown FILE]
//                   [--trace FILE]
//
// Exit status: 0 success; 1 a scenario failed to run or the Markdown file
// could not be written; 2 bad arguments or a configuration that cannot be
// read, with a message naming the argument.
// Thread-compatible (no global state).

#include <cstdint>
#include <ostream>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/types/span.h"

namespace tether::evaluation {

struct EvaluateArgs {
  std::vector<std::string> scenarios;  // --scenario NAME (repeatable); empty: all seven
  std::vector<std::string> recordings; // --recording FILE (repeatable; instead of scenarios)
  uint64_t seed = 1;                   // --seed N
  double duration_s = 60.0;            // --duration S (> 0)
  std::string config_path;             // --config FILE ("" = DefaultConfig())
  std::string markdown_path;           // --markdown FILE ("" = none)
  std::string trace_path;              // --trace FILE ("" = none): per-output CSV
  bool help = false;                   // --help / -h
};

// Parses the arguments after the subcommand name; `--flag value` and
// `--flag=value` both work. Errors (InvalidArgument) name the argument:
// unknown flags, missing values, an unknown scenario (listing the known
// ones), a seed that is not an integer in [0, 2^63 - 1], a duration that is not a
// positive finite number of seconds, --recording with --scenario, --seed or
// --duration (a recording has its own).
absl::StatusOr<EvaluateArgs> ParseEvaluateArgs(absl::Span<const std::string> args);

std::string EvaluateUsage();

int RunEvaluateCommand(absl::Span<const std::string> args, std::ostream& out, std::ostream& err);

}  // namespace tether::evaluation
