#include "server/drivers/uwb_parser_fuzz.h"

#include <cmath>
#include <cstdlib>
#include "absl/strings/string_view.h"
#include <vector>

#include "server/drivers/uwb_line_parser.h"
#include "server/models/uwb.h"

namespace tether::drivers {
namespace {

void Check(bool ok) {
  if (!ok) std::abort();
}

void CheckCycle(const absl::StatusOr<ParsedLine>& line) {
  if (!line.ok() || line->kind != LineKind::kCycle) return;
  for (const ParsedRange& r : line->cycle.ranges) {
    Check(std::isfinite(r.range_m) && r.range_m >= 0.0 && r.range_m <= models::kMaxUwbRangeM);
    if (r.first_path_power_dbm) Check(std::isfinite(*r.first_path_power_dbm));
    if (r.rx_power_dbm) Check(std::isfinite(*r.rx_power_dbm));
  }
}

}  // namespace

void FuzzUwbParsers(const uint8_t* data, size_t size) {
  constexpr size_t kMaxLine = 256;
  LineFramer framer(kMaxLine);
  std::vector<LineFramer::Line> lines;
  // Two pushes, split in the middle: framing must not depend on read sizes.
  const absl::string_view bytes(reinterpret_cast<const char*>(data), size);
  framer.Push(bytes.substr(0, size / 2), &lines);
  framer.Push(bytes.substr(size / 2), &lines);
  static const std::vector<std::string> kAnchors = {"0C1B", "1151"};
  for (const LineFramer::Line& line : lines) {
    Check(line.text.size() <= kMaxLine);
    Check(line.offset < size);
    CheckCycle(ParseCsvLine(line.text, line.offset));
    CheckCycle(ParsePansLine(line.text, kAnchors, line.offset));
  }
}

}  // namespace tether::drivers
