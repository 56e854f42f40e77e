// Comfort (v1, docs/navsim_scoring.md §5.6), history comfort (v2 HC, §6.6) and two-frame extended comfort
// (v2 EC, §6.6), with the Savitzky–Golay filters of pdm_comfort_metrics.py and numpy's rounding.
#pragma once

#include <array>
#include <memory>

#include "scoring/savgol.hpp"
#include "scoring/scene.hpp"
#include "scoring/simulation.hpp"

namespace mojito::scoring {

/// The Savitzky–Golay filters of the comfort metrics for series of n samples at 0.1 s, built once.
struct ComfortKernels {
  ComfortKernels(int n, Version version);
  int n;
  Version version;
  double dx;                     // mean time step, as np.diff(t).mean()
  SavgolFilter whole;            // v1 accelerations: window n, poly 2
  SavgolFilter whole_deriv;      // v1 jerk: window n, poly 2, deriv 1
  SavgolFilter acc8;             // window min(8, n), poly 2
  SavgolFilter jerk15;           // window min(15, n), poly 2, deriv 1
  SavgolFilter yaw_acc;          // window min(5, n), poly 3, deriv 2
  SavgolFilter yaw_acc2;         // window min(5, n), poly 2, deriv 2 (extended comfort)
  SavgolFilter yaw_rate;         // window min(5, n), poly 2, deriv 1
};

/// Kernels for n samples (8 <= n <= SavgolFilter::kMaxWindow): the common lengths (v1: 41; v2: 41 + 14/15
/// history states; EC: 36) are built once per process as immutable constants (thread-safe static
/// initialisation); others are built on demand.
std::shared_ptr<const ComfortKernels> comfort_kernels(int n, Version version);

/// The six comfort checks (lon acc, lat acc, jerk, lon jerk, yaw acc, yaw rate) of a state series with
/// time step 0.1 s (v1 or v2 filters). Each check passes iff every filtered sample lies strictly inside
/// its bounds.
std::array<bool, 6> comfort_checks(const Trajectory& states, Version version);
std::array<bool, 6> comfort_checks(const Trajectory& states, const ComfortKernels& kernels);

/// 1 if all six checks pass, else 0 (v1 comfort of the 41 simulated states; v2 HC of history + states).
double comfort(const Trajectory& states, const ComfortKernels& kernels);

/// The overlap shift, in 0.1 s samples, of two frames dt_s apart for extended comfort: round(dt_s / 0.1)
/// (half to even, as Python's round), or 0 where NAVSIM cannot compare them: its scene aggregator asserts
/// 0 < dt < 0.55 s, and a shift of 0 leaves no overlap (`states[:-0]` is empty). The one-stage pairing
/// (python/mojito/scoring/metrics.py) asks this function which pairs can be scored.
int extended_comfort_shift(double dt_s);

/// Two-frame extended comfort (1 or 0) of the current and previous frame's simulated states, dt_s apart:
/// RMS differences of acceleration, jerk, yaw rate and yaw acceleration over the overlapping samples,
/// against 0.7, 0.5, 0.1, 0.1 (non-strict). Throws std::invalid_argument where extended_comfort_shift is
/// 0 or the overlap is shorter than 8 samples.
double extended_comfort(const Trajectory& now, const Trajectory& prev, double dt_s);

}  // namespace mojito::scoring
