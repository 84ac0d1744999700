#pragma once
// The `tether` subcommands of the UWB analyses:
//
//   tether evaluate-obstruction [--assets DIR] [--markdown FILE] [--csv FILE]
//     Loads the Kolakowski CIR logs (DIR/uwb/kolakowski_cirs_2018) and, when
//     present, the cucudasluv static logs (DIR/uwb/cucudasluv_static), and
//     prints the obstruction-rule report (docs/uwb-obstruction.md).
//
//   tether calibrate uwb [--cucudasluv DIR] [--fit-heights H[,H...]]
//                        [--recording FILE ...] [--config FILE]
//                        [--cucudasluv-anchors ID[,ID...]] [--out FILE] [--markdown FILE]
//     Fits each anchor's range offset and sigma on LOS data and writes the
//     `uwb:` configuration section (docs/uwb-calibration.md).
//
// DIR for --assets defaults to $TETHER_ASSETS_DIR, else the build's
// TETHER_DEFAULT_ASSETS_DIR (../shared/assets from the repository root).
// Exit status: 0 success; 1 data that cannot be read or a file that cannot be
// written; 2 bad arguments. Thread-compatible.

#include <ostream>
#include <string>

#include "absl/types/span.h"

namespace tether::uwb_analysis {

// $TETHER_ASSETS_DIR, else TETHER_DEFAULT_ASSETS_DIR.
std::string DefaultAssetsDir();

int RunEvaluateObstructionCommand(absl::Span<const std::string> args, std::ostream& out,
                                  std::ostream& err);
int RunCalibrateCommand(absl::Span<const std::string> args, std::ostream& out, std::ostream& err);

}  // namespace tether::uwb_analysis
