#include "server/uwb_analysis/cir_features.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"

namespace tether::uwb_analysis {
namespace {

constexpr int kMinTaps = 16;

double MeanSquare(const std::vector<double>& mag, int begin, int end) {
  if (end <= begin) return 0.0;
  double s = 0.0;
  for (int i = begin; i < end; ++i) s += mag[i] * mag[i];
  return s / (end - begin);
}

}  // namespace

absl::StatusOr<CirFeatures> ComputeCirFeatures(const std::vector<std::complex<double>>& cir,
                                               std::optional<double> first_path_index,
                                               const CirFeatureOptions& options) {
  const int n = static_cast<int>(cir.size());
  if (n < kMinTaps) {
    return absl::InvalidArgumentError(
        absl::StrCat("CIR has ", n, " taps; at least ", kMinTaps, " are needed"));
  }
  if (!(options.tap_ns > 0.0) || options.window_taps < 2) {
    return absl::InvalidArgumentError("tap_ns must be > 0 and window_taps >= 2");
  }
  std::vector<double> mag(n);
  for (int i = 0; i < n; ++i) {
    mag[i] = std::abs(cir[i]);
    if (!std::isfinite(mag[i])) {
      return absl::InvalidArgumentError(absl::StrCat("CIR tap ", i, " is not finite"));
    }
  }

  CirFeatures f;
  if (first_path_index) {
    const double fp = *first_path_index;
    if (!(fp >= 0.0) || !(fp < n)) {
      return absl::InvalidArgumentError(
          absl::StrCat("first-path index ", fp, " is outside the CIR [0, ", n, ")"));
    }
    f.first_path_index = fp;
    f.first_path_from_hardware = true;
    const int noise_end = std::max(0, static_cast<int>(std::floor(fp)) - options.noise_guard_taps);
    f.noise_rms = std::sqrt(MeanSquare(mag, 0, noise_end));
  } else {
    const int noise_end =
        std::clamp(static_cast<int>(options.noise_fraction * n), 0, n);
    f.noise_rms = std::sqrt(MeanSquare(mag, 0, noise_end));
    const int peak = static_cast<int>(std::max_element(mag.begin(), mag.end()) - mag.begin());
    const double threshold =
        std::max(options.noise_factor * f.noise_rms, options.min_fraction_of_peak * mag[peak]);
    int fp = -1;
    for (int i = std::max(0, peak - options.search_back_taps); i <= peak; ++i) {
      if (mag[i] > threshold) {
        fp = i;
        break;
      }
    }
    if (fp < 0) {
      return absl::InvalidArgumentError("no CIR tap above the noise: no first path found");
    }
    f.first_path_index = fp;
  }

  const int w0 = static_cast<int>(std::floor(f.first_path_index));
  const int w1 = std::min(n, w0 + options.window_taps);
  const int fp_tap = std::min(n - 1, static_cast<int>(std::lround(f.first_path_index)));
  f.first_path_magnitude = mag[fp_tap];
  f.peak_index = static_cast<int>(std::max_element(mag.begin() + w0, mag.begin() + w1) - mag.begin());
  f.peak_magnitude = mag[f.peak_index];
  f.rise_time_ns = std::max(0.0, (f.peak_index - f.first_path_index) * options.tap_ns);

  // Kurtosis of the magnitude over the window.
  const int m = w1 - w0;
  double mean = 0.0;
  for (int i = w0; i < w1; ++i) mean += mag[i];
  mean /= m;
  double m2 = 0.0, m4 = 0.0;
  for (int i = w0; i < w1; ++i) {
    const double d2 = (mag[i] - mean) * (mag[i] - mean);
    m2 += d2;
    m4 += d2 * d2;
  }
  m2 /= m;
  m4 /= m;
  f.kurtosis = m2 > 0.0 ? m4 / (m2 * m2) : 0.0;

  // Delay moments of the power above the noise, relative to the first path.
  const double noise_power = f.noise_rms * f.noise_rms;
  double p_sum = 0.0, p_tau = 0.0;
  for (int i = w0; i < w1; ++i) {
    const double p = std::max(0.0, mag[i] * mag[i] - noise_power);
    const double tau = (i - f.first_path_index) * options.tap_ns;
    p_sum += p;
    p_tau += p * tau;
  }
  if (!(p_sum > 0.0)) {
    return absl::InvalidArgumentError("no power above the noise in the CIR window");
  }
  f.mean_excess_delay_ns = p_tau / p_sum;
  double p_var = 0.0;
  for (int i = w0; i < w1; ++i) {
    const double p = std::max(0.0, mag[i] * mag[i] - noise_power);
    const double d = (i - f.first_path_index) * options.tap_ns - f.mean_excess_delay_ns;
    p_var += p * d * d;
  }
  f.rms_delay_spread_ns = std::sqrt(p_var / p_sum);
  return f;
}

}  // namespace tether::uwb_analysis
