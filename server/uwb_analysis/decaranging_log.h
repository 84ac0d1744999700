#pragma once
// Reader for Decawave DecaRanging "AllAccum" logs (DW1000, EVK1000), as in the
// Kolakowski & Modelski 2018 CIR data set (docs/uwb-obstruction.md).
//
// A log is text with CR-LF line ends and occasional stray bytes (NUL). Per
// received frame:
//
//   RX OK WInd(0735), HLP(0745.3125), PSC(0274), ..., RSL(-078.9641), FSL(-081.7507), RSMPL(31)
//   Accum Len 1016
//   -24, 100            <- 1016 lines "re, im": the complex channel impulse response
//   ...
//
// ("RX E..." instead of "RX OK" for a frame received with an error; it has no
// HLP). HLP is the hardware's first-path index in taps (FP_INDEX / 64), RSL
// and FSL the received and first-path signal levels in dBm (DW1000 user
// manual 4.7.1-4.7.2), PSC the preamble symbol count. After the two frames of
// a ranging exchange (poll and final, received by the anchor) comes
//
//   Anchor ToF: 8.986 ns Dist: 2.693148 m DistRaw: 2.603148 m DistScal: ... Bias: -0.090 m ...
//
// Every other line is skipped. The parser never fails and never crashes on
// malformed input: each problem (a field that is not a number, a CIR cut
// short, a tap line that is garbage, non-text bytes, a range line without
// Dist) is reported with its 1-based line number and parsing goes on.
// Pure functions; thread-compatible.

#include <complex>
#include <optional>
#include <string>
#include "absl/strings/string_view.h"
#include <vector>

#include "absl/status/statusor.h"

namespace tether::uwb_analysis {

// One received frame: its diagnostics header and its CIR.
struct CirFrame {
  int line = 0;          // line of the "RX" header (or of "Accum Len" without a header)
  bool rx_ok = false;    // "RX OK"; false for an error frame or a CIR without a header
  std::optional<double> rsl_dbm;             // RSL: received signal level
  std::optional<double> fsl_dbm;             // FSL: first-path signal level
  std::optional<double> first_path_index;    // HLP, in taps
  std::optional<int> preamble_count;         // PSC
  int declared_taps = 0;                     // "Accum Len N" (0: no CIR)
  std::vector<std::complex<double>> cir;     // taps read
  bool cir_complete = false;                 // cir.size() == declared_taps > 0
};

// One "Dist:" line.
struct RangeLine {
  int line = 0;
  double dist_m = 0.0;                 // "Dist": the application's range (bias-corrected)
  std::optional<double> dist_raw_m;    // "DistRaw"
  std::optional<double> bias_m;        // "Bias": DecaRanging's range-bias correction
  // Index in DecaRangingLog::frames of the last "RX OK" frame after the
  // previous range line (the exchange's final message), -1 if none.
  int frame = -1;
};

struct LogProblem {
  int line = 0;  // 1-based; 0 for the whole file
  std::string message;
};

struct DecaRangingLog {
  std::vector<CirFrame> frames;
  std::vector<RangeLine> ranges;
  std::vector<LogProblem> problems;
  int lines = 0;
};

// Parses the text of a log. Never fails.
DecaRangingLog ParseDecaRangingLog(absl::string_view text);

// The bytes of a file, gunzipped when it is gzip (zlib; a plain file is
// returned as it is). NotFound / DataLoss (corrupt or truncated gzip) errors
// name the file.
absl::StatusOr<std::string> ReadMaybeGzipFile(const std::string& path);

// ReadMaybeGzipFile + ParseDecaRangingLog.
absl::StatusOr<DecaRangingLog> ReadDecaRangingLog(const std::string& path);

}  // namespace tether::uwb_analysis
