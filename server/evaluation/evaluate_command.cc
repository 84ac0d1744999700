#include "server/evaluation/evaluate_command.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <optional>

#include "absl/status/status.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "server/config/config.h"
#include "server/evaluation/evaluation.h"
#include "server/common/status_macros.h"
#include "server/sim/scenarios.h"
#include "server/tools/flags.h"

namespace tether::evaluation {
namespace {

std::vector<std::string> KnownScenarios() {
  std::vector<std::string> names;
  for (const sim::ScenarioInfo& s : sim::Scenarios()) names.push_back(s.name);
  return names;
}

}  // namespace

std::string EvaluateUsage() {
  return absl::StrCat(
      "Usage: tether evaluate [--scenario NAME ...] [--seed N] [--duration S]\n"
      "                       [--config FILE] [--markdown FILE] [--trace FILE]\n"
      "       tether evaluate --recording FILE ... [--config FILE] [--markdown FILE]\n"
      "                       [--trace FILE]\n"
      "Runs simulator scenarios (or tetherd recordings) as fast as possible and\n"
      "prints one JSON object per scenario per line: sensor, per-frame fusion and\n"
      "tracker accuracy against the ground truth (a recording without any: only the\n"
      "time in each state), and the accuracy targets (docs/accuracy.md).\n\n"
      "  --scenario NAME  a scenario to run (repeatable; default: all of ",
      absl::StrJoin(KnownScenarios(), ", "),
      ")\n"
      "  --seed N         simulator seed (default 1)\n"
      "  --duration S     simulated seconds per scenario (default 60)\n"
      "  --recording FILE a recording to evaluate instead (repeatable): its inputs in\n"
      "                   arrival order against its ground-truth records\n"
      "  --config FILE    configuration file (default: the built-in defaults; for a\n"
      "                   recording, the configuration in its header)\n"
      "  --markdown FILE  also write the whole report as Markdown\n"
      "  --trace FILE     also write one CSV row per scored output (error, covariance,\n"
      "                   NEES, state) for every estimator\n"
      "  --help           this text\n");
}

absl::StatusOr<EvaluateArgs> ParseEvaluateArgs(absl::Span<const std::string> args) {
  EvaluateArgs parsed;
  bool seen_seed = false, seen_duration = false, seen_config = false, seen_markdown = false,
       seen_trace = false;
  ASSIGN_OR_RETURN(const tools::Flags flags,
                   tools::SplitFlags(args, {"--scenario", "--seed", "--duration", "--config",
                                            "--markdown", "--trace", "--recording"}));
  parsed.help = flags.help;
  for (const tools::Flag& flag : flags.flags) {
    const std::string& name = flag.name;
    const std::string* value = &flag.value;
    if (value->empty()) return absl::InvalidArgumentError(absl::StrCat(name, ": missing value"));
    auto once = [&](bool* seen) -> absl::Status {
      if (*seen) return absl::InvalidArgumentError(absl::StrCat(name, ": given more than once"));
      *seen = true;
      return absl::OkStatus();
    };
    if (name == "--scenario") {
      const std::vector<std::string> known = KnownScenarios();
      if (std::find(known.begin(), known.end(), *value) == known.end()) {
        return absl::InvalidArgumentError(absl::StrCat(
            "--scenario \"", *value, "\": unknown scenario; known: ", absl::StrJoin(known, ", ")));
      }
      parsed.scenarios.push_back(*value);
    } else if (name == "--recording") {
      parsed.recordings.push_back(*value);
    } else if (name == "--seed") {
      if (absl::Status s = once(&seen_seed); !s.ok()) return s;
      uint64_t seed = 0;
      if (absl::StartsWith(*value, "-") || absl::StartsWith(*value, "+") ||
          !absl::SimpleAtoi(*value, &seed) ||
          seed > static_cast<uint64_t>(std::numeric_limits<int64_t>::max())) {
        return absl::InvalidArgumentError(absl::StrCat(
            "--seed \"", *value, "\": expected an integer in [0, 2^63 - 1] (e.g. --seed 1)"));
      }
      parsed.seed = seed;
    } else if (name == "--duration") {
      if (absl::Status s = once(&seen_duration); !s.ok()) return s;
      double d = 0.0;
      if (!absl::SimpleAtod(*value, &d) || !std::isfinite(d) || !(d > 0.0)) {
        return absl::InvalidArgumentError(absl::StrCat(
            "--duration \"", *value,
            "\": expected a positive number of simulated seconds (e.g. --duration 60)"));
      }
      parsed.duration_s = d;
    } else if (name == "--config") {
      if (absl::Status s = once(&seen_config); !s.ok()) return s;
      parsed.config_path = *value;
    } else if (name == "--trace") {
      if (absl::Status s = once(&seen_trace); !s.ok()) return s;
      parsed.trace_path = *value;
    } else {
      if (absl::Status s = once(&seen_markdown); !s.ok()) return s;
      parsed.markdown_path = *value;
    }
  }
  if (!parsed.recordings.empty()) {
    if (!parsed.scenarios.empty() || seen_seed || seen_duration) {
      return absl::InvalidArgumentError(
          "--recording: not with --scenario, --seed or --duration (a recording brings its own "
          "inputs and length)");
    }
    return parsed;
  }
  if (parsed.scenarios.empty()) parsed.scenarios = KnownScenarios();
  return parsed;
}

int RunEvaluateCommand(absl::Span<const std::string> args, std::ostream& out, std::ostream& err) {
  const absl::StatusOr<EvaluateArgs> parsed = ParseEvaluateArgs(args);
  if (!parsed.ok()) {
    err << "tether evaluate: " << parsed.status().message() << "\n"
        << "Run 'tether evaluate --help' for usage.\n";
    return 2;
  }
  if (parsed->help) {
    out << EvaluateUsage();
    return 0;
  }
  config::TetherConfig base;
  if (!config::LoadToolConfig("tether evaluate", parsed->config_path, err, &base)) return 2;
  // A recording runs with its own configuration unless --config names one.
  const std::optional<config::TetherConfig> recording_config =
      parsed->config_path.empty() ? std::nullopt : std::optional<config::TetherConfig>(base);

  std::ofstream trace;
  if (!parsed->trace_path.empty()) {
    trace.open(parsed->trace_path, std::ios::binary | std::ios::trunc);
    if (!trace) {
      err << "tether evaluate: --trace " << parsed->trace_path << ": cannot write the file\n";
      return 1;
    }
    trace << TraceHeader();
  }

  std::vector<ScenarioResult> results;
  // Prints one result's line and keeps it; on failure, the exit status.
  auto take = [&](const char* what, const std::string& name,
                  absl::StatusOr<ScenarioResult> result) -> std::optional<int> {
    if (!result.ok()) {
      err << "tether evaluate: " << what << " " << name << ": " << result.status().message()
          << "\n";
      return absl::IsInvalidArgument(result.status()) ? 2 : 1;
    }
    out << ScenarioJson(*result) << "\n";
    out.flush();
    results.push_back(*std::move(result));
    return std::nullopt;
  };
  for (const std::string& path : parsed->recordings) {
    std::optional<int> failed = take(
        "recording", path, RunRecording(path, recording_config, trace.is_open() ? &trace : nullptr));
    if (failed) return *failed;
  }
  for (const std::string& scenario : parsed->scenarios) {
    EvaluationOptions options;
    options.scenario = scenario;
    options.seed = parsed->seed;
    options.duration_s = parsed->duration_s;
    if (trace.is_open()) options.trace = &trace;
    std::optional<int> failed = take("scenario", scenario, RunScenario(base, options));
    if (failed) return *failed;
  }

  if (trace.is_open()) {
    trace.close();
    if (!trace) {
      err << "tether evaluate: --trace " << parsed->trace_path << ": cannot write the file\n";
      return 1;
    }
  }

  if (!parsed->markdown_path.empty()) {
    std::vector<std::string> words = {"tether", "evaluate"};
    words.insert(words.end(), args.begin(), args.end());
    std::ofstream md(parsed->markdown_path, std::ios::binary | std::ios::trunc);
    md << MarkdownReport(results, absl::StrJoin(words, " "));
    md.close();
    if (!md) {
      err << "tether evaluate: --markdown " << parsed->markdown_path << ": cannot write the file\n";
      return 1;
    }
  }
  return 0;
}

}  // namespace tether::evaluation
