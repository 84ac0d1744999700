#include "server/drivers/uwb_line_parser.h"

#include <cmath>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/string_view.h"
#include "server/models/uwb.h"

namespace tether::drivers {

void LineFramer::Push(absl::string_view bytes, std::vector<Line>* out) {
  for (char c : bytes) {
    const uint64_t here = offset_++;
    const bool cr = c == '\r';
    if (c == '\n' && last_was_cr_) {  // second half of "\r\n"
      last_was_cr_ = false;
      continue;
    }
    last_was_cr_ = cr;
    if (c == '\n' || cr) {
      if (discarding_) {
        discarding_ = false;
      } else {
        out->push_back({std::move(partial_), partial_offset_});
      }
      partial_.clear();
      continue;
    }
    if (discarding_) continue;
    if (partial_.empty()) partial_offset_ = here;
    if (partial_.size() >= max_line_bytes_) {
      ++overlong_lines_;
      discarding_ = true;
      partial_.clear();
      continue;
    }
    partial_.push_back(c);
  }
}

void LineFramer::Reset() {
  partial_.clear();
  discarding_ = false;
  last_was_cr_ = false;
}

namespace {

using models::kMaxUwbRangeM;

absl::Status FieldError(uint64_t offset, size_t field, absl::string_view name,
                        absl::string_view why) {
  return absl::InvalidArgumentError(
      absl::StrCat("byte ", offset, ": field ", field + 1, " (", name, "): ", why));
}

std::string Quoted(absl::string_view s) {
  constexpr size_t kMax = 24;
  std::string shown(s.substr(0, kMax));
  for (char& c : shown) {
    if (!absl::ascii_isprint(static_cast<unsigned char>(c))) c = '?';
  }
  return absl::StrCat("\"", shown, s.size() > kMax ? "...\"" : "\"");
}

// A finite number; `name` and `field` for the error.
absl::StatusOr<double> Number(const std::vector<absl::string_view>& fields, size_t field,
                              absl::string_view name, uint64_t offset) {
  double v = 0.0;
  const absl::string_view text = absl::StripAsciiWhitespace(fields[field]);
  if (!absl::SimpleAtod(text, &v)) {
    return FieldError(offset, field, name, absl::StrCat("not a number: ", Quoted(text)));
  }
  if (!std::isfinite(v)) {
    return FieldError(offset, field, name, absl::StrCat("must be finite, got ", Quoted(text)));
  }
  return v;
}

absl::StatusOr<double> Range(const std::vector<absl::string_view>& fields, size_t field,
                             absl::string_view name, uint64_t offset) {
  auto v = Number(fields, field, name, offset);
  if (!v.ok()) return v;
  if (*v < 0.0 || *v > kMaxUwbRangeM) {
    return FieldError(offset, field, name,
                      absl::StrCat("must be in [0, ", kMaxUwbRangeM, "] m, got ", *v));
  }
  return v;
}

// A power in dBm: DW1000 estimates lie well within [-200, 0].
absl::StatusOr<double> Power(const std::vector<absl::string_view>& fields, size_t field,
                             absl::string_view name, uint64_t offset) {
  auto v = Number(fields, field, name, offset);
  if (!v.ok()) return v;
  if (*v < -200.0 || *v > 0.0) {
    return FieldError(offset, field, name, absl::StrCat("must be in [-200, 0] dBm, got ", *v));
  }
  return v;
}

bool Printable(absl::string_view line) {
  for (char c : line) {
    const auto u = static_cast<unsigned char>(c);
    if (!absl::ascii_isprint(u) && c != '\t') return false;
  }
  return true;
}

absl::Status LineError(uint64_t offset, absl::string_view why) {
  return absl::InvalidArgumentError(absl::StrCat("byte ", offset, ": ", why));
}

}  // namespace

absl::StatusOr<ParsedLine> ParseCsvLine(absl::string_view line, uint64_t offset) {
  const absl::string_view trimmed = absl::StripAsciiWhitespace(line);
  if (trimmed.empty() || trimmed[0] == '#') return ParsedLine{};
  if (!Printable(trimmed)) return LineError(offset, "not a text line (unprintable bytes)");
  const std::vector<absl::string_view> fields = absl::StrSplit(trimmed, ',');
  if (fields.size() != 3 && fields.size() != 7) {
    return LineError(offset, absl::StrCat("expected 3 fields (sequence,d1_m,d2_m) or 7 (with "
                                          "fp1_dbm,rx1_dbm,fp2_dbm,rx2_dbm), got ",
                                          fields.size()));
  }
  ParsedLine out;
  out.kind = LineKind::kCycle;
  uint64_t sequence = 0;
  if (!absl::SimpleAtoi(absl::StripAsciiWhitespace(fields[0]), &sequence)) {
    return FieldError(offset, 0, "sequence",
                      absl::StrCat("not an unsigned integer: ", Quoted(fields[0])));
  }
  out.cycle.sequence = sequence;
  for (int i = 0; i < 2; ++i) {
    ParsedRange r;
    auto d = Range(fields, 1 + i, i == 0 ? "d1_m" : "d2_m", offset);
    if (!d.ok()) return d.status();
    r.range_m = *d;
    if (fields.size() == 7) {
      auto fp = Power(fields, 3 + 2 * i, i == 0 ? "fp1_dbm" : "fp2_dbm", offset);
      if (!fp.ok()) return fp.status();
      auto rx = Power(fields, 4 + 2 * i, i == 0 ? "rx1_dbm" : "rx2_dbm", offset);
      if (!rx.ok()) return rx.status();
      r.first_path_power_dbm = *fp;
      r.rx_power_dbm = *rx;
    }
    out.cycle.ranges.push_back(r);
  }
  return out;
}

absl::StatusOr<ParsedLine> ParsePansLine(absl::string_view line,
                                         const std::vector<std::string>& anchor_ids,
                                         uint64_t offset) {
  absl::string_view trimmed = absl::StripAsciiWhitespace(line);
  // The shell's prompt may precede the first line after a command.
  while (absl::ConsumePrefix(&trimmed, "dwm>")) trimmed = absl::StripLeadingAsciiWhitespace(trimmed);
  if (!Printable(trimmed)) return LineError(offset, "not a text line (unprintable bytes)");
  // Banner, echo and help text of the shell: text that is not a DIST line.
  if (!absl::StartsWith(trimmed, "DIST,")) return ParsedLine{};

  const std::vector<absl::string_view> fields = absl::StrSplit(trimmed, ',');
  int count = 0;
  if (fields.size() < 2 || !absl::SimpleAtoi(fields[1], &count) || count < 0 || count > 64) {
    return FieldError(offset, 1, "count",
                      absl::StrCat("not an anchor count in [0, 64]: ",
                                   Quoted(fields.size() < 2 ? "" : fields[1])));
  }
  const size_t ranges_end = 2 + 6 * static_cast<size_t>(count);
  const bool has_pos = fields.size() == ranges_end + 5;
  if (fields.size() != ranges_end && !has_pos) {
    return LineError(offset, absl::StrCat("DIST with ", count, " anchors needs ", ranges_end,
                                          " fields (or ", ranges_end + 5, " with POS), got ",
                                          fields.size()));
  }
  ParsedLine out;
  out.kind = LineKind::kCycle;
  out.cycle.ranges.resize(anchor_ids.size());
  std::vector<bool> seen(anchor_ids.size(), false);
  for (int a = 0; a < count; ++a) {
    const size_t base = 2 + 6 * static_cast<size_t>(a);
    const std::string label = absl::StrCat("AN", a);
    if (fields[base] != label) {
      return FieldError(offset, base, "anchor label",
                        absl::StrCat("expected ", label, ", got ", Quoted(fields[base])));
    }
    const absl::string_view id = fields[base + 1];
    if (id.empty() || id.size() > 16) {
      return FieldError(offset, base + 1, "anchor id", absl::StrCat("bad id ", Quoted(id)));
    }
    for (size_t f = base + 2; f < base + 5; ++f) {  // the anchor's position: checked, unused
      auto v = Number(fields, f, "anchor position", offset);
      if (!v.ok()) return v.status();
    }
    auto d = Range(fields, base + 5, "range", offset);
    if (!d.ok()) return d.status();
    for (size_t k = 0; k < anchor_ids.size(); ++k) {
      if (absl::EqualsIgnoreCase(anchor_ids[k], id)) {
        out.cycle.ranges[k].range_m = *d;
        seen[k] = true;
      }
    }
  }
  if (has_pos) {
    if (fields[ranges_end] != "POS") {
      return FieldError(offset, ranges_end, "POS",
                        absl::StrCat("expected POS, got ", Quoted(fields[ranges_end])));
    }
    auto x = Number(fields, ranges_end + 1, "pos x", offset);
    auto y = Number(fields, ranges_end + 2, "pos y", offset);
    auto z = Number(fields, ranges_end + 3, "pos z", offset);
    int qf = 0;
    if (!x.ok()) return x.status();
    if (!y.ok()) return y.status();
    if (!z.ok()) return z.status();
    if (!absl::SimpleAtoi(fields[ranges_end + 4], &qf) || qf < 0 || qf > 100) {
      return FieldError(offset, ranges_end + 4, "pos quality",
                        absl::StrCat("not an integer in [0, 100]: ",
                                     Quoted(fields[ranges_end + 4])));
    }
    out.cycle.pos_x_m = *x;
    out.cycle.pos_y_m = *y;
    out.cycle.pos_z_m = *z;
    out.cycle.pos_quality = qf;
  }
  for (size_t k = 0; k < anchor_ids.size(); ++k) {
    if (!seen[k]) {
      return LineError(offset, absl::StrCat("no range from configured anchor \"", anchor_ids[k],
                                            "\" (uwb.anchors[", k, "].id) in this DIST line"));
    }
  }
  return out;
}

}  // namespace tether::drivers
