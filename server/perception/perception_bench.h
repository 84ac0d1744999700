#pragma once
// `tether perception-bench`: per-stage latency of the perception pipeline on
// one real photo resized to the camera resolution (848x480 by default), the
// figures of the paper's Table 1 (docs/perception.md):
//
//   tether perception-bench [--config FILE] [--image FILE] [--iterations N]
//                           [--warmup N] [--threads N] [--no-alternatives]
//
// Runs the configured pipeline (a synthetic 2 m depth image so the 3-D stage
// runs too) and, unless --no-alternatives, each other adapter of every role
// alone (blazeface, rfb320, histogram, hog, ...), and prints the median and
// 90th percentile of every stage per frame and per face / person. A model
// path of the configuration that does not exist is looked up in the shared
// assets and in the fetched-models directory (TETHER_ASSETS_DIR,
// TETHER_MODELS_DIR), so the default configuration runs from a checkout.
//
// Exit status: 0 success; 1 a model or the image cannot be loaded or a frame
// fails; 2 bad arguments.

#include <ostream>
#include <string>

#include "absl/types/span.h"

namespace tether::perception {

int RunPerceptionBenchCommand(absl::Span<const std::string> args, std::ostream& out,
                              std::ostream& err);
// The same with main()'s arguments after the subcommand name (argv[0] is the
// subcommand, as in `tether perception-bench ...`).
int RunPerceptionBenchCommand(int argc, char** argv);

std::string PerceptionBenchUsage();

}  // namespace tether::perception
