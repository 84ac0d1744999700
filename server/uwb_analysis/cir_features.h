#pragma once
// Features of a UWB channel impulse response (CIR) that tell line of sight from
// obstructed channels (docs/uwb-obstruction.md):
//   - rise time: first path to the strongest tap [ns] (an obstructed direct
//     path is weak, so the peak comes from a later reflection);
//   - kurtosis of the CIR magnitude in the analysis window (one dominant
//     path: peaked, high; many comparable paths: low);
//   - mean excess delay and RMS delay spread of the power above the noise,
//     relative to the first path [ns].
// Pure functions; thread-compatible.

#include <complex>
#include <optional>
#include <vector>

#include "absl/status/statusor.h"

namespace tether::uwb_analysis {

struct CirFeatureOptions {
  // DW1000 accumulator sampling period: half a chip at 499.2 MHz, 1.0016 ns.
  double tap_ns = 1.0016;
  // Taps from the first path that the window covers (about 100 ns, 30 m of
  // excess path: indoor multipath has decayed into the noise by then).
  int window_taps = 100;
  // The noise is estimated from the taps before (first path - guard).
  int noise_guard_taps = 10;
  // Without a hardware first-path index: the first path is the earliest tap,
  // at most search_back_taps before the peak, whose magnitude exceeds
  // max(noise_factor x noise RMS, min_fraction_of_peak x peak); the noise then
  // comes from the first noise_fraction of the CIR (the DW1000 puts the first
  // path at about three quarters of the accumulator).
  int search_back_taps = 60;
  double noise_factor = 6.0;
  double min_fraction_of_peak = 0.1;
  double noise_fraction = 0.5;
};

struct CirFeatures {
  double first_path_index = 0.0;   // taps (fractional when from the hardware)
  bool first_path_from_hardware = false;
  int peak_index = 0;              // strongest tap at or after the first path, in the window
  double peak_magnitude = 0.0;
  double first_path_magnitude = 0.0;  // |h| at the tap nearest the first-path index
  double noise_rms = 0.0;          // RMS magnitude of the noise taps
  double rise_time_ns = 0.0;       // (peak - first path) x tap_ns, >= 0
  double kurtosis = 0.0;           // of |h| over the window (3 for Gaussian-like)
  double mean_excess_delay_ns = 0.0;
  double rms_delay_spread_ns = 0.0;
};

// `first_path_index` is the hardware's (HLP / FP_INDEX) when known; it must
// lie inside the CIR. Errors (InvalidArgument): fewer than 16 taps, a
// non-finite tap, a first-path index outside the CIR, no tap above the noise
// (leading-edge search), a window with no power above the noise.
absl::StatusOr<CirFeatures> ComputeCirFeatures(const std::vector<std::complex<double>>& cir,
                                               std::optional<double> first_path_index,
                                               const CirFeatureOptions& options = {});

}  // namespace tether::uwb_analysis
