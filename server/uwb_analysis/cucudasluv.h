#pragma once
// Reader for the static DWM1001 ranging logs of the cucudasluv UWB data set
// (outdoor, single-sided two-way ranging, 2-60 m in 2 m steps):
//   DIR/{LOS,NLOS}/height_{50.0,100.0,137.5}cm/{2..60}m.csv
// Each file: a header line naming the columns (Distance, RSSI(dBm),
// RSSI_fp(dBm), ...), about 90 samples, then a blank line and summary lines
// ("Distance Mean,1.93", ...), which are skipped. The tag stands at 100 cm,
// the anchor at the folder's height h, d metres away on the ground:
//   true range = sqrt(d^2 + ((h - 100 cm) / 100)^2).
// Thread-compatible; no global state.

#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "server/uwb_analysis/decaranging_log.h"

namespace tether::uwb_analysis {

struct CucudasluvSample {
  int line = 0;
  double measured_m = 0.0;              // Distance
  std::optional<double> rssi_dbm;       // RSSI(dBm): received power
  std::optional<double> rssi_fp_dbm;    // RSSI_fp(dBm): first-path power
};

struct CucudasluvFile {
  std::string path;
  bool los = true;
  double height_cm = 100.0;
  double distance_m = 0.0;    // from the file name
  double true_range_m = 0.0;
  std::vector<CucudasluvSample> samples;
  int summary_lines = 0;      // skipped: not blank, not starting with a number
  std::vector<LogProblem> problems;  // rows that start with a number but do not parse
};

double CucudasluvTrueRange(double distance_m, double height_cm);

// One file; `los`, `height_cm` and `distance_m` describe where it sits.
// Errors: the file cannot be read, or its header lacks a Distance column.
// A header-only file has no samples (not an error).
absl::StatusOr<CucudasluvFile> ReadCucudasluvFile(const std::string& path, bool los,
                                                  double height_cm, double distance_m);

// Every file under DIR/{LOS,NLOS}/height_*cm/*m.csv, sorted by condition
// (LOS first), height, distance. Errors: no such file at all, a folder or
// file name that does not parse, or a file that cannot be read.
absl::StatusOr<std::vector<CucudasluvFile>> ReadCucudasluvDir(const std::string& dir);

// "50.0", "100.0", "137.5": the folder spelling of a height.
std::string HeightLabel(double height_cm);

}  // namespace tether::uwb_analysis
