#include "scoring/comfort.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <vector>

#include "scoring/numeric.hpp"

namespace mojito::scoring {
namespace {

constexpr double kPi = 3.14159265358979311600;

// comfort bounds (pdm_comfort_metrics.py)
constexpr double kMaxAbsMagJerk = 8.37, kMaxAbsLatAccel = 4.89, kMaxLonAccel = 2.40, kMinLonAccel = -4.05;
constexpr double kMaxAbsYawAccel = 1.93, kMaxAbsLonJerk = 4.13, kMaxAbsYawRate = 0.95;
// extended comfort thresholds
constexpr double kEcAccel = 0.7, kEcJerk = 0.5, kEcYawRate = 0.1, kEcYawAccel = 0.1;
constexpr double kEcMaxGap = 0.55;  // s: the scene aggregator's assert 0 < dt < 0.55
constexpr double kEcInterval = 0.1;  // s: the proposal sampling's interval_length

std::vector<double> unwrap_headings(const Trajectory& s) {
  // pdm_comfort_metrics._phase_unwrap: headings - 2π·cumsum(round(diff / 2π))
  const double two_pi = 2.0 * kPi;
  std::vector<double> out(s.size());
  double adj = 0.0;
  out[0] = s[0][HEADING];
  for (std::size_t i = 1; i < s.size(); ++i) {
    adj += std::nearbyint((s[i][HEADING] - s[i - 1][HEADING]) / two_pi);
    out[i] = s[i][HEADING] - two_pi * adj;
  }
  return out;
}

double mean_dt(int n) {
  // np.diff(arange(n) * 0.1).mean()
  std::vector<double> d(n - 1);
  for (int i = 0; i + 1 < n; ++i) d[i] = (i + 1) * 0.1 - i * 0.1;
  return np_sum(d.data(), n - 1) / (n - 1);
}

std::vector<double> filtered(const SavgolFilter& f, const std::vector<double>& x) {
  std::vector<double> y(x.size());
  f.apply(x.data(), y.data(), static_cast<int>(x.size()));
  for (double& v : y) v = round8(v);
  return y;
}

bool within(const std::vector<double>& v, double lo, double hi) {
  for (double x : v)
    if (!(x > lo && x < hi)) return false;
  return true;
}

}  // namespace

ComfortKernels::ComfortKernels(int n_, Version v)
    : n(n_),
      version(v),
      dx(mean_dt(n_)),
      whole(n_, 2, 0, 1.0),
      whole_deriv(n_, 2, 1, dx),
      acc8(std::min(8, n_), 2, 0, 1.0),
      jerk15(std::min(15, n_), 2, 1, dx),
      yaw_acc(std::min(5, n_), 3, 2, dx),
      yaw_acc2(std::min(5, n_), 2, 2, dx),
      yaw_rate(std::min(5, n_), 2, 1, dx) {}

std::shared_ptr<const ComfortKernels> comfort_kernels(int n, Version version) {
  auto make = [](int len, Version v) { return std::make_shared<const ComfortKernels>(len, v); };
  if (version == Version::V1 && n == kNumSteps) {
    static const auto v1_41 = make(kNumSteps, Version::V1);
    return v1_41;
  }
  if (version == Version::V2) {
    if (n == kNumSteps + 14) {
      static const auto v2_55 = make(kNumSteps + 14, Version::V2);
      return v2_55;
    }
    if (n == kNumSteps + 15) {
      static const auto v2_56 = make(kNumSteps + 15, Version::V2);
      return v2_56;
    }
    if (n == kNumSteps - 5) {
      static const auto ec_36 = make(kNumSteps - 5, Version::V2);
      return ec_36;
    }
  }
  return make(n, version);
}

std::array<bool, 6> comfort_checks(const Trajectory& s, Version version) {
  return comfort_checks(s, *comfort_kernels(static_cast<int>(s.size()), version));
}

std::array<bool, 6> comfort_checks(const Trajectory& s, const ComfortKernels& k) {
  const int n = static_cast<int>(s.size());
  if (n != k.n) throw std::invalid_argument("comfort kernels built for another series length");
  std::vector<double> ax(n), ay(n), mag(n);
  for (int i = 0; i < n; ++i) {
    ax[i] = s[i][AX];
    ay[i] = s[i][AY];
    mag[i] = std::hypot(s[i][AX], s[i][AY]);
  }
  const std::vector<double> heading = unwrap_headings(s);
  std::array<bool, 6> ok{};
  if (k.version == Version::V1) {
    // v1.1: accelerations smoothed over the whole series; jerk = window-8 accel, then window-n derivative
    ok[0] = within(filtered(k.whole, ax), kMinLonAccel, kMaxLonAccel);
    ok[1] = within(filtered(k.whole, ay), -kMaxAbsLatAccel, kMaxAbsLatAccel);
    ok[2] = within(filtered(k.whole_deriv, filtered(k.acc8, mag)), -kMaxAbsMagJerk, kMaxAbsMagJerk);
    ok[3] = within(filtered(k.whole_deriv, filtered(k.acc8, ax)), -kMaxAbsLonJerk, kMaxAbsLonJerk);
  } else {
    // centre accelerations (nuPlan shift: x gains d·ω² + d·α, y unchanged); jerk magnitude stays rear-axle
    const double d = Vehicle::rear_axle_to_center();
    std::vector<double> cax(n);
    for (int i = 0; i < n; ++i) {
      const double w = s[i][YAW_RATE];
      cax[i] = s[i][AX] + (d * (w * w) + d * s[i][YAW_ACCEL]);
    }
    ok[0] = within(filtered(k.acc8, cax), kMinLonAccel, kMaxLonAccel);
    ok[1] = within(filtered(k.acc8, ay), -kMaxAbsLatAccel, kMaxAbsLatAccel);
    ok[2] = within(filtered(k.jerk15, filtered(k.acc8, mag)), -kMaxAbsMagJerk, kMaxAbsMagJerk);
    ok[3] = within(filtered(k.jerk15, filtered(k.acc8, cax)), -kMaxAbsLonJerk, kMaxAbsLonJerk);
  }
  ok[4] = within(filtered(k.yaw_acc, heading), -kMaxAbsYawAccel, kMaxAbsYawAccel);
  ok[5] = within(filtered(k.yaw_rate, heading), -kMaxAbsYawRate, kMaxAbsYawRate);
  return ok;
}

int extended_comfort_shift(double dt_s) {
  if (!(dt_s > 0.0 && dt_s < kEcMaxGap)) return 0;
  return static_cast<int>(std::nearbyint(dt_s / kEcInterval));
}

double comfort(const Trajectory& states, const ComfortKernels& kernels) {
  const auto ok = comfort_checks(states, kernels);
  return std::all_of(ok.begin(), ok.end(), [](bool b) { return b; }) ? 1.0 : 0.0;
}

double extended_comfort(const Trajectory& now, const Trajectory& prev, double dt_s) {
  const int shift = extended_comfort_shift(dt_s);
  if (shift < 1)
    throw std::invalid_argument("extended comfort: the previous frame must be 0 < dt < 0.55 s earlier and at least "
                                "one overlap shift (round(dt / 0.1) >= 1), got dt = " + std::to_string(dt_s) + " s");
  const int n = static_cast<int>(std::min(now.size(), prev.size()));
  const int m = n - shift;
  if (m < 8) throw std::invalid_argument("extended comfort: overlap too short");
  const auto kernels = comfort_kernels(m, Version::V2);
  const ComfortKernels& k = *kernels;
  auto features = [&](const Trajectory& s, int off) {
    Trajectory part(s.begin() + off, s.begin() + off + m);
    std::vector<double> mag(m);
    for (int i = 0; i < m; ++i) mag[i] = std::hypot(part[i][AX], part[i][AY]);
    const std::vector<double> h = unwrap_headings(part);
    std::array<std::vector<double>, 4> f;
    f[0] = filtered(k.acc8, mag);
    f[1] = filtered(k.jerk15, f[0]);
    f[2] = filtered(k.yaw_rate, h);
    f[3] = filtered(k.yaw_acc2, h);
    return f;
  };
  const auto a = features(now, 0);
  const auto b = features(prev, shift);
  const double thresholds[4] = {kEcAccel, kEcJerk, kEcYawRate, kEcYawAccel};
  for (int k = 0; k < 4; ++k) {
    std::vector<double> sq(m);
    for (int i = 0; i < m; ++i) {
      const double diff = a[k][i] - b[k][i];
      sq[i] = diff * diff;
    }
    const double rms = std::sqrt(np_sum(sq.data(), m) / m);
    if (!(rms <= thresholds[k])) return 0.0;
  }
  return 1.0;
}

}  // namespace mojito::scoring
