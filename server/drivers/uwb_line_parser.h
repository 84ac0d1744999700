#pragma once
// Line protocols of the UWB boards on a serial port (docs/sensors.md):
//
//   (a) "csv": the paper's set-up, the master anchor reports both ranges of one
//       ranging cycle per line:
//         <sequence>,<d1_m>,<d2_m>[,<fp1_dbm>,<rx1_dbm>,<fp2_dbm>,<rx2_dbm>]
//       d1 = generic anchor (anchors[0]), d2 = master (anchors[1]); the four
//       optional fields are the DW1000 first-path and received power of each
//       range (user manual 4.7.1, 4.7.2). Lines starting with '#' are comments.
//   (b) "pans": Decawave DWM1001 PANS firmware, UART shell, `lec` output:
//         DIST,<count>,AN0,<id>,<x>,<y>,<z>,<range>,AN1,...[,POS,<x>,<y>,<z>,<qf>]
//       Ranges are matched to the configured anchors by id (case-insensitive).
//
// The framer and the parsers never crash and never stall: partial lines wait
// for their end, garbage and overlong lines are counted and skipped, and every
// rejected line gets an error naming the byte offset and the field.
// Thread-compatible.

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include "absl/strings/string_view.h"
#include <vector>

#include "absl/status/statusor.h"

namespace tether::drivers {

// Splits a byte stream into lines ("\n", "\r\n" or "\r" end a line). A line
// longer than `max_line_bytes` is dropped whole (up to its end) and counted.
class LineFramer {
 public:
  struct Line {
    std::string text;     // without the line ending
    uint64_t offset = 0;  // stream offset of its first byte
  };

  explicit LineFramer(size_t max_line_bytes = 512) : max_line_bytes_(max_line_bytes) {}

  // Appends the complete lines found in `bytes` to `out`.
  void Push(absl::string_view bytes, std::vector<Line>* out);
  // Forgets a partial line (after a reconnect: its rest will never come).
  void Reset();

  uint64_t overlong_lines() const { return overlong_lines_; }
  uint64_t bytes() const { return offset_; }

 private:
  const size_t max_line_bytes_;
  std::string partial_;
  uint64_t partial_offset_ = 0;
  uint64_t offset_ = 0;
  bool discarding_ = false;  // inside an overlong line
  bool last_was_cr_ = false; // the "\n" of a "\r\n" is not an empty line
  uint64_t overlong_lines_ = 0;
};

// One range of a parsed line, with the diagnostics the line carried.
struct ParsedRange {
  double range_m = 0.0;
  std::optional<double> first_path_power_dbm;
  std::optional<double> rx_power_dbm;
};

// One ranging cycle: ranges in the order of the configured anchors.
struct ParsedCycle {
  std::optional<uint64_t> sequence;  // the device's counter, when the protocol has one
  std::vector<ParsedRange> ranges;
  // PANS only: the board's own position estimate, when the line had POS.
  std::optional<double> pos_x_m, pos_y_m, pos_z_m;
  std::optional<int> pos_quality;
};

// What a line turned out to be.
enum class LineKind {
  kCycle,    // a ranging cycle
  kIgnored,  // a comment, an empty line, the PANS shell's prompt or echo
};

struct ParsedLine {
  LineKind kind = LineKind::kIgnored;
  ParsedCycle cycle;  // kind == kCycle
};

// Protocol (a). Errors: InvalidArgument "byte <offset>: field <n> (<name>): ...".
absl::StatusOr<ParsedLine> ParseCsvLine(absl::string_view line, uint64_t offset = 0);

// Protocol (b). `anchor_ids` are the configured anchors' ids, in order; every
// one must be in the line (a cycle that misses one is rejected). Ranges in the
// line from unknown anchors are ignored.
absl::StatusOr<ParsedLine> ParsePansLine(absl::string_view line,
                                         const std::vector<std::string>& anchor_ids,
                                         uint64_t offset = 0);

}  // namespace tether::drivers
