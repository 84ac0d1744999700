// `tether`: command-line tools. `tether SUBCOMMAND [ARGS...]`.
//
// To add a subcommand, write `int RunFooCommand(absl::Span<const std::string>
// args, std::ostream& out, std::ostream& err)` in its module (returning the exit
// code: 0 success, 1 failure, 2 usage or configuration error) and add one row
// to kSubcommands below.

#include <iostream>
#include <string>
#include <vector>

#include "absl/types/span.h"
#include "server/evaluation/evaluate_command.h"
#include "server/perception/perception_bench.h"
#include "server/recording/recording_command.h"
#include "server/tools/uncertainty.h"
#include "server/uwb_analysis/uwb_commands.h"

namespace {

using RunFunction = int (*)(absl::Span<const std::string> args, std::ostream& out,
                            std::ostream& err);

struct Subcommand {
  const char* name;
  const char* summary;
  RunFunction run;
};

constexpr Subcommand kSubcommands[] = {
    {"uncertainty", "predict UWB, camera and fused 95 % ellipses at operator positions",
     &tether::tools::RunUncertaintyCommand},
    {"recording", "print a tetherd recording as JSON lines (recording dump FILE)",
     &tether::recording::RunRecordingCommand},
    {"evaluate", "accuracy of the sensors, per-frame fusion and tracker on simulated scenarios",
     &tether::evaluation::RunEvaluateCommand},
    {"perception-bench", "per-stage perception latency on a photo at 848x480 (docs/perception.md)",
     &tether::perception::RunPerceptionBenchCommand},
    {"evaluate-obstruction", "UWB NLOS rule on real DW1000 logs (docs/uwb-obstruction.md)",
     &tether::uwb_analysis::RunEvaluateObstructionCommand},
    {"calibrate", "fit UWB range offsets and sigmas: calibrate uwb ... (docs/uwb-calibration.md)",
     &tether::uwb_analysis::RunCalibrateCommand},
};

void PrintUsage(std::ostream& out) {
  out << "Usage: tether SUBCOMMAND [ARGS...]\n\nSubcommands:\n";
  for (const Subcommand& s : kSubcommands) {
    const std::string name = s.name;
    out << "  " << name << std::string(name.size() < 14 ? 14 - name.size() : 1, ' ') << s.summary
        << "\n";
  }
  out << "\nRun 'tether SUBCOMMAND --help' for a subcommand's arguments.\n";
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    PrintUsage(std::cerr);
    return 2;
  }
  const std::string name = argv[1];
  if (name == "--help" || name == "-h" || name == "help") {
    PrintUsage(std::cout);
    return 0;
  }
  const std::vector<std::string> args(argv + 2, argv + argc);
  for (const Subcommand& s : kSubcommands) {
    if (name == s.name) return s.run(args, std::cout, std::cerr);
  }
  std::cerr << "tether: unknown subcommand \"" << name << "\"\n\n";
  PrintUsage(std::cerr);
  return 2;
}
