#include "server/uwb_analysis/cucudasluv.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <tuple>

#include "absl/status/status.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "server/uwb_analysis/stats.h"

namespace tether::uwb_analysis {
namespace {

int Column(const std::vector<std::string>& header, const std::string& name) {
  for (size_t i = 0; i < header.size(); ++i) {
    if (header[i] == name) return static_cast<int>(i);
  }
  return -1;
}

std::optional<double> OptionalField(const std::vector<std::string>& row, int column) {
  if (column < 0 || column >= static_cast<int>(row.size())) return std::nullopt;
  double v = 0.0;
  if (!absl::SimpleAtod(row[column], &v) || !std::isfinite(v)) return std::nullopt;
  return v;
}

}  // namespace

double CucudasluvTrueRange(double distance_m, double height_cm) {
  const double dz = (height_cm - 100.0) / 100.0;
  return std::sqrt(distance_m * distance_m + dz * dz);
}

std::string HeightLabel(double height_cm) { return absl::StrFormat("%.1f", height_cm); }

absl::StatusOr<CucudasluvFile> ReadCucudasluvFile(const std::string& path, bool los,
                                                  double height_cm, double distance_m) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot open the file"));
  std::stringstream ss;
  ss << in.rdbuf();
  CucudasluvFile f;
  f.path = path;
  f.los = los;
  f.height_cm = height_cm;
  f.distance_m = distance_m;
  f.true_range_m = CucudasluvTrueRange(distance_m, height_cm);

  int line_no = 0;
  int distance_col = -1, rssi_col = -1, fp_col = -1;
  size_t columns = 0;
  bool header_seen = false;
  for (absl::string_view line : absl::StrSplit(ss.str(), '\n')) {
    ++line_no;
    const std::vector<std::string> row = SplitCsvLine(line);
    if (!header_seen) {
      if (row.size() == 1 && row[0].empty()) continue;
      distance_col = Column(row, "Distance");
      if (distance_col < 0) {
        return absl::InvalidArgumentError(
            absl::StrCat(path, ":", line_no, ": the header has no \"Distance\" column"));
      }
      rssi_col = Column(row, "RSSI(dBm)");
      fp_col = Column(row, "RSSI_fp(dBm)");
      columns = row.size();
      header_seen = true;
      continue;
    }
    if (row.size() == 1 && row[0].empty()) continue;  // blank
    double first = 0.0;
    if (!absl::SimpleAtod(row[0], &first)) {  // "Distance Mean,1.93" ...
      ++f.summary_lines;
      continue;
    }
    if (row.size() != columns) {
      f.problems.push_back(
          {line_no, absl::StrCat(row.size(), " fields, the header has ", columns)});
      continue;
    }
    const std::optional<double> d = OptionalField(row, distance_col);
    if (!d || *d < 0.0) {
      f.problems.push_back({line_no, absl::StrCat("Distance \"", row[distance_col],
                                                  "\" is not a non-negative number")});
      continue;
    }
    CucudasluvSample s;
    s.line = line_no;
    s.measured_m = *d;
    s.rssi_dbm = OptionalField(row, rssi_col);
    s.rssi_fp_dbm = OptionalField(row, fp_col);
    f.samples.push_back(s);
  }
  if (!header_seen) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": empty file (no header)"));
  }
  return f;
}

absl::StatusOr<std::vector<CucudasluvFile>> ReadCucudasluvDir(const std::string& dir) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    return absl::NotFoundError(absl::StrCat(dir, ": not a directory"));
  }
  struct Entry {
    bool los;
    double height_cm;
    double distance_m;
    std::string path;
  };
  std::vector<Entry> entries;
  for (const char* condition : {"LOS", "NLOS"}) {
    const fs::path cond_dir = fs::path(dir) / condition;
    if (!fs::is_directory(cond_dir, ec)) continue;
    for (const fs::directory_entry& h : fs::directory_iterator(cond_dir, ec)) {
      const std::string name = h.path().filename().string();
      if (!h.is_directory() || !absl::StartsWith(name, "height_")) continue;
      double height_cm = 0.0;
      if (!absl::EndsWith(name, "cm") ||
          !absl::SimpleAtod(name.substr(7, name.size() - 9), &height_cm) ||
          !std::isfinite(height_cm)) {
        return absl::InvalidArgumentError(
            absl::StrCat(h.path().string(), ": expected a folder height_<cm>cm"));
      }
      for (const fs::directory_entry& file : fs::directory_iterator(h.path(), ec)) {
        const std::string fname = file.path().filename().string();
        if (!file.is_regular_file() || !absl::EndsWith(fname, "m.csv")) continue;
        double d = 0.0;
        if (!absl::SimpleAtod(fname.substr(0, fname.size() - 5), &d) || !(d >= 0.0)) {
          return absl::InvalidArgumentError(
              absl::StrCat(file.path().string(), ": expected a file name <metres>m.csv"));
        }
        entries.push_back({std::string(condition) == "LOS", height_cm, d, file.path().string()});
      }
    }
  }
  if (entries.empty()) {
    return absl::NotFoundError(
        absl::StrCat(dir, ": no {LOS,NLOS}/height_<cm>cm/<d>m.csv files there"));
  }
  std::sort(entries.begin(), entries.end(), [](const Entry& a, const Entry& b) {
    return std::make_tuple(!a.los, a.height_cm, a.distance_m) <
           std::make_tuple(!b.los, b.height_cm, b.distance_m);
  });
  std::vector<CucudasluvFile> out;
  for (const Entry& e : entries) {
    absl::StatusOr<CucudasluvFile> f = ReadCucudasluvFile(e.path, e.los, e.height_cm, e.distance_m);
    if (!f.ok()) return f.status();
    out.push_back(*std::move(f));
  }
  return out;
}

}  // namespace tether::uwb_analysis
