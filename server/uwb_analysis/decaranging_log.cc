#include "server/uwb_analysis/decaranging_log.h"

#include <cmath>
#include <cstdint>
#include <cstdio>

#include "absl/status/status.h"
#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "zlib.h"

namespace tether::uwb_analysis {
namespace {

// Beyond this many problems only a count is kept (a binary file fed by
// mistake would otherwise give one problem per line).
constexpr size_t kMaxProblems = 1000;
// "Accum Len N" above this is refused (the DW1000 has 992 or 1016 taps).
constexpr int kMaxTaps = 1 << 16;

class Parser {
 public:
  DecaRangingLog Parse(absl::string_view text) {
    size_t pos = 0;
    int line_no = 0;
    while (pos < text.size()) {
      size_t end = text.find('\n', pos);
      if (end == absl::string_view::npos) end = text.size();
      ++line_no;
      Line(line_no, text.substr(pos, end - pos));
      pos = end + 1;
    }
    if (cir_frame_ >= 0) {
      const CirFrame& f = log_.frames[cir_frame_];
      Problem(line_no, absl::StrCat("file ends inside the CIR of line ", f.line, ": ",
                                    f.cir.size(), " of ", f.declared_taps, " taps"));
    }
    log_.lines = line_no;
    if (dropped_problems_ > 0) {
      log_.problems.push_back(
          {0, absl::StrCat(dropped_problems_, " more problems not listed")});
    }
    return std::move(log_);
  }

 private:
  void Problem(int line, std::string message) {
    if (log_.problems.size() >= kMaxProblems) {
      ++dropped_problems_;
      return;
    }
    log_.problems.push_back({line, std::move(message)});
  }

  // Removes bytes that are not printable ASCII (or tab); reports them.
  std::string Clean(int line_no, absl::string_view raw) {
    std::string s;
    s.reserve(raw.size());
    int bad = 0;
    for (char c : raw) {
      const unsigned char u = static_cast<unsigned char>(c);
      if (u == '\r') continue;
      if (u == '\t' || (u >= 0x20 && u < 0x7f)) {
        s.push_back(c);
      } else {
        ++bad;
      }
    }
    if (bad > 0) Problem(line_no, absl::StrCat(bad, " non-text byte(s) ignored"));
    return s;
  }

  // "re, im" (integers or decimals).
  static bool ParseTap(absl::string_view s, std::complex<double>* out) {
    const size_t comma = s.find(',');
    if (comma == absl::string_view::npos) return false;
    double re = 0.0, im = 0.0;
    if (!absl::SimpleAtod(absl::StripAsciiWhitespace(s.substr(0, comma)), &re)) return false;
    if (!absl::SimpleAtod(absl::StripAsciiWhitespace(s.substr(comma + 1)), &im)) return false;
    if (!std::isfinite(re) || !std::isfinite(im)) return false;
    *out = {re, im};
    return true;
  }

  // The text inside "KEY(...)"; nullopt when the key is absent.
  static std::optional<absl::string_view> Field(absl::string_view s, absl::string_view key) {
    size_t from = 0;
    while (true) {
      const size_t at = s.find(key, from);
      if (at == absl::string_view::npos) return std::nullopt;
      // A whole key: not the tail of a longer name (e.g. "SLP" in "RSLP").
      const bool boundary = at == 0 || !absl::ascii_isalnum(static_cast<unsigned char>(s[at - 1]));
      const size_t open = at + key.size();
      if (boundary && open < s.size() && s[open] == '(') {
        const size_t close = s.find(')', open);
        if (close == absl::string_view::npos) return s.substr(open + 1);
        return s.substr(open + 1, close - open - 1);
      }
      from = at + 1;
    }
  }

  // The whitespace-delimited token after "KEY:".
  static std::optional<absl::string_view> Token(absl::string_view s, absl::string_view key) {
    const size_t at = s.find(key);
    if (at == absl::string_view::npos) return std::nullopt;
    absl::string_view rest = absl::StripLeadingAsciiWhitespace(s.substr(at + key.size()));
    size_t end = 0;
    while (end < rest.size() && !absl::ascii_isspace(static_cast<unsigned char>(rest[end]))) ++end;
    return rest.substr(0, end);
  }

  std::optional<double> Number(int line_no, absl::string_view s, absl::string_view key,
                               bool required) {
    const std::optional<absl::string_view> v = Field(s, key);
    if (!v) {
      if (required) Problem(line_no, absl::StrCat("frame header without ", key, "(...)"));
      return std::nullopt;
    }
    double d = 0.0;
    if (!absl::SimpleAtod(absl::StripAsciiWhitespace(*v), &d) || !std::isfinite(d)) {
      Problem(line_no, absl::StrCat(key, "(", *v, "): not a finite number"));
      return std::nullopt;
    }
    return d;
  }

  void Header(int line_no, absl::string_view s) {
    CirFrame f;
    f.line = line_no;
    f.rx_ok = absl::StartsWith(s, "RX OK");
    f.rsl_dbm = Number(line_no, s, "RSL", /*required=*/true);
    f.fsl_dbm = Number(line_no, s, "FSL", /*required=*/true);
    f.first_path_index = Number(line_no, s, "HLP", /*required=*/f.rx_ok);
    if (f.first_path_index && *f.first_path_index < 0.0) {
      Problem(line_no, absl::StrCat("HLP ", *f.first_path_index, ": negative tap index"));
      f.first_path_index.reset();
    }
    if (const std::optional<double> psc = Number(line_no, s, "PSC", /*required=*/false)) {
      if (*psc >= 0.0 && *psc < 1e6 && *psc == std::floor(*psc)) {
        f.preamble_count = static_cast<int>(*psc);
      } else {
        Problem(line_no, absl::StrCat("PSC ", *psc, ": not a preamble count"));
      }
    }
    log_.frames.push_back(std::move(f));
    header_frame_ = static_cast<int>(log_.frames.size()) - 1;
    if (log_.frames.back().rx_ok) last_ok_frame_ = header_frame_;
  }

  void AccumLen(int line_no, absl::string_view s) {
    const absl::string_view n_text =
        absl::StripAsciiWhitespace(s.substr(absl::string_view("Accum Len").size()));
    int n = 0;
    if (!absl::SimpleAtoi(n_text, &n) || n <= 0 || n > kMaxTaps) {
      Problem(line_no, absl::StrCat("\"Accum Len ", n_text, "\": expected a tap count in [1, ",
                                    kMaxTaps, "]; CIR skipped"));
      header_frame_ = -1;
      return;
    }
    int index = header_frame_;
    if (index < 0 || log_.frames[index].declared_taps != 0) {
      Problem(line_no, "CIR without a frame header (RX ...)");
      CirFrame f;
      f.line = line_no;
      log_.frames.push_back(std::move(f));
      index = static_cast<int>(log_.frames.size()) - 1;
    }
    CirFrame& f = log_.frames[index];
    f.declared_taps = n;
    f.cir.reserve(n);
    cir_frame_ = index;
    header_frame_ = -1;
  }

  void Range(int line_no, absl::string_view s) {
    RangeLine r;
    r.line = line_no;
    const std::optional<absl::string_view> dist = Token(s, "Dist:");
    double d = 0.0;
    if (!dist || !absl::SimpleAtod(*dist, &d) || !std::isfinite(d)) {
      Problem(line_no, dist ? absl::StrCat("Dist: \"", *dist, "\": not a finite number; range skipped")
                            : std::string("range line without Dist:; range skipped"));
      last_ok_frame_ = -1;
      return;
    }
    r.dist_m = d;
    if (const std::optional<absl::string_view> raw = Token(s, "DistRaw:")) {
      double v = 0.0;
      if (absl::SimpleAtod(*raw, &v) && std::isfinite(v)) {
        r.dist_raw_m = v;
      } else {
        Problem(line_no, absl::StrCat("DistRaw: \"", *raw, "\": not a finite number"));
      }
    }
    if (const std::optional<absl::string_view> bias = Token(s, "Bias:")) {
      double v = 0.0;
      if (absl::SimpleAtod(*bias, &v) && std::isfinite(v)) {
        r.bias_m = v;
      } else {
        Problem(line_no, absl::StrCat("Bias: \"", *bias, "\": not a finite number"));
      }
    }
    r.frame = last_ok_frame_;
    last_ok_frame_ = -1;
    log_.ranges.push_back(r);
  }

  void Line(int line_no, absl::string_view raw) {
    const std::string s = Clean(line_no, raw);
    if (cir_frame_ >= 0) {
      CirFrame& f = log_.frames[cir_frame_];
      std::complex<double> tap;
      if (ParseTap(s, &tap)) {
        f.cir.push_back(tap);
        if (static_cast<int>(f.cir.size()) == f.declared_taps) {
          f.cir_complete = true;
          cir_frame_ = -1;
        }
        return;
      }
      Problem(line_no, absl::StrCat("CIR of line ", f.line, " cut short: ", f.cir.size(), " of ",
                                    f.declared_taps, " taps (this line is not a \"re, im\" pair)"));
      cir_frame_ = -1;
      // The line is read as an ordinary line below.
    }
    const absl::string_view v = absl::StripLeadingAsciiWhitespace(s);
    if (absl::StartsWith(v, "RX ") &&
        (absl::StrContains(v, "RSL(") || absl::StrContains(v, "FSL(") ||
         absl::StrContains(v, "WInd("))) {
      Header(line_no, v);
    } else if (absl::StartsWith(v, "Accum Len")) {
      AccumLen(line_no, v);
    } else if (absl::StrContains(v, "Dist:") || absl::StartsWith(v, "Anchor ToF")) {
      Range(line_no, v);
    }
    // Anything else (timestamps, RX DATA, Ra/Db, blank lines) is not needed.
  }

  DecaRangingLog log_;
  size_t dropped_problems_ = 0;
  int header_frame_ = -1;   // frame whose header was the last frame line (awaiting its CIR)
  int cir_frame_ = -1;      // frame whose CIR is being read
  int last_ok_frame_ = -1;  // last RX OK frame since the previous range line
};

}  // namespace

DecaRangingLog ParseDecaRangingLog(absl::string_view text) { return Parser().Parse(text); }

absl::StatusOr<std::string> ReadMaybeGzipFile(const std::string& path) {
  std::FILE* probe = std::fopen(path.c_str(), "rb");
  if (probe == nullptr) return absl::NotFoundError(absl::StrCat(path, ": cannot open the file"));
  std::fclose(probe);
  // gzread reads a file that is not gzip as it is (transparent mode).
  gzFile gz = gzopen(path.c_str(), "rb");
  if (gz == nullptr) return absl::NotFoundError(absl::StrCat(path, ": cannot open the file"));
  std::string data;
  char buffer[1 << 16];
  while (true) {
    const int n = gzread(gz, buffer, sizeof(buffer));
    if (n < 0) {
      int code = 0;
      const std::string message = gzerror(gz, &code);
      gzclose_r(gz);
      return absl::DataLossError(absl::StrCat(path, ": ", message));
    }
    if (n == 0) break;
    data.append(buffer, static_cast<size_t>(n));
  }
  int code = Z_OK;
  const std::string message = gzerror(gz, &code);
  gzclose_r(gz);
  if (code != Z_OK && code != Z_STREAM_END) {
    return absl::DataLossError(absl::StrCat(path, ": ", message));
  }
  return data;
}

absl::StatusOr<DecaRangingLog> ReadDecaRangingLog(const std::string& path) {
  absl::StatusOr<std::string> text = ReadMaybeGzipFile(path);
  if (!text.ok()) return text.status();
  return ParseDecaRangingLog(*text);
}

}  // namespace tether::uwb_analysis
