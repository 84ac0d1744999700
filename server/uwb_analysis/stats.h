#pragma once
// Small statistics helpers for the UWB analyses. Pure functions.

#include <string>
#include "absl/strings/string_view.h"
#include <vector>

namespace tether::uwb_analysis {

// Summary of signed errors (measured - true) [m].
struct ErrorStats {
  int n = 0;
  double mean = 0.0;
  double std = 0.0;      // sample standard deviation (n - 1); 0 for n < 2
  double rms = 0.0;
  double p95_abs = 0.0;  // 95th percentile of |error| (linear interpolation)
};
ErrorStats ComputeErrorStats(const std::vector<double>& errors);

// Sample standard deviation (n - 1); 0 for fewer than two values.
double SampleStd(const std::vector<double>& values);
double Mean(const std::vector<double>& values);
// Quantile q in [0, 1] by linear interpolation between order statistics; 0 when empty.
double Quantile(std::vector<double> values, double q);

// Chi-square(k) quantile (Wilson-Hilferty; relative error below 1e-3 for k >= 10).
double ChiSquareQuantile(double p, double k);
// Standard normal quantile (Acklam's rational approximation, |error| < 1.2e-9).
double NormalQuantile(double p);

// Splits one CSV line at commas (no quoting: the data sets here have none);
// fields are stripped of surrounding white space and CR.
std::vector<std::string> SplitCsvLine(absl::string_view line);

}  // namespace tether::uwb_analysis
