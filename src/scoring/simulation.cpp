#include "scoring/simulation.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>

namespace mojito::scoring {
namespace {

constexpr double kPi = 3.14159265358979311600;
constexpr double kTwoPi = 2.0 * kPi;

/// numpy.remainder for floats (result has the sign of the divisor).
double np_mod(double a, double b) {
  double m = std::fmod(a, b);
  if (m != 0.0 && ((b < 0) != (m < 0))) m += b;
  return m;
}

/// numpy.unwrap along a sequence (period 2π).
void unwrap(std::vector<double>& p) {
  if (p.size() < 2) return;
  double correction = 0.0;
  std::vector<double> raw = p;
  for (std::size_t i = 1; i < raw.size(); ++i) {
    const double dd = raw[i] - raw[i - 1];
    double ddmod = np_mod(dd + kPi, kTwoPi) - kPi;
    if (ddmod == -kPi && dd > 0) ddmod = kPi;
    double ph = ddmod - dd;
    if (std::fabs(dd) < kPi) ph = 0.0;
    correction += ph;
    p[i] = raw[i] + correction;
  }
}

// LQR / estimation parameters (batch_lqr.py defaults, discretisation 0.1 s set by the simulator)
constexpr double kDt = 0.1;
constexpr int kHorizon = 10;
constexpr double kQLon = 10.0, kRLon = 1.0;
constexpr double kQLat[3] = {1.0, 10.0, 0.0};
constexpr double kRLat = 1.0;
constexpr double kJerkPenalty = 1e-4;
constexpr double kCurvatureRatePenalty = 1e-2;
constexpr double kInitialCurvaturePenalty = 1e-10;
constexpr double kStoppingGain = 0.5;
constexpr double kStoppingVelocity = 0.2;
// bicycle
constexpr double kMaxSteering = kPi / 3.0;
constexpr double kAccelTimeConstant = 0.2;
constexpr double kSteeringTimeConstant = 0.05;

struct Profiles {
  std::vector<double> velocity;   // 40
  std::vector<double> curvature;  // 40
};

constexpr int kMaxFit = 64;  // fits of up to this many unknowns use stack storage

/// Scratch space of n doubles for one fit: on the stack for fits up to kMaxFit unknowns, else on the heap.
class Scratch {
 public:
  explicit Scratch(std::size_t n) {
    if (n > stack_.size()) heap_.resize(n);
  }
  double* data() { return heap_.empty() ? stack_.data() : heap_.data(); }

 private:
  std::array<double, 3 * kMaxFit> stack_;
  std::vector<double> heap_;
};

/// Solves the regularised least squares (AᵀWA + P) x = AᵀWz' of both fits of batch_lqr_utils, whose design
/// is lower-triangular with column j covering rows i >= j with coefficient f_j (f_0 = dt, f_j = dt²
/// otherwise) times the row weight: A = U L F with L the lower-triangular matrix of ones, F = diag(f) and
/// U the row weights (w_i = u_i², z_i = u_i z'_i). The penalty P is diagonal (diag0 at (0, 0), diag
/// elsewhere) plus `last` at (n-1, n-2) and (n-2, n-1).
///
/// With y = L F x (so x = F⁻¹ D y, D = L⁻¹ the first-difference matrix) the normal equations
/// F Lᵀ (W L F x) + P x = F Lᵀ z become, after multiplying by (F Lᵀ)⁻¹, the banded system
/// (W + Dᵀ Q D) y = z with Q = F⁻¹ P F⁻¹: tridiagonal from the diagonal of Q, bandwidth 2 in the last rows
/// from `last`. It is solved by a banded Cholesky factorisation in O(n) (instead of the O(n³) dense one of
/// the normal matrix, whose condition number it also avoids). Returns y in `y` (n values): the fitted
/// cumulative sums y_i = Σ_{j<=i} f_j x_j, from which both profiles follow as y_i / dt (the official
/// x_0 + dt·Σ_{j<i} x_{j+1} telescopes to that).
void solve_cumulative_fit(const double* w, const double* z, int n, double diag0, double diag, double last,
                          double* y) {
  Scratch scratch(static_cast<std::size_t>(3) * n);
  double* buf = scratch.data();
  // T's lower band: t0[i] = T(i, i), t1[i] = T(i, i-1), t2[i] = T(i, i-2); factorised in place into L
  double* t0 = buf;
  double* t1 = buf + n;
  double* t2 = buf + 2 * n;
  const double f0 = kDt, f = kDt * kDt;
  const double q0 = diag0 / (f0 * f0), q = diag / (f * f);
  for (int i = 0; i < n; ++i) {
    const double qi = i == 0 ? q0 : q, qn = i + 1 < n ? q : 0.0;
    t0[i] = w[i] + (qi + qn);
    t1[i] = i > 0 ? -qi : 0.0;
    t2[i] = 0.0;
  }
  if (last != 0.0 && n >= 3) {
    // Q's off-diagonal pair c at (n-1, n-2): c (d_{n-1} d_{n-2}ᵀ + d_{n-2} d_{n-1}ᵀ), d_j = e_j - e_{j-1}
    const double c = last / (f * f);
    t0[n - 2] += -2.0 * c;
    t1[n - 1] += c;
    t1[n - 2] += c;
    t2[n - 1] += -c;
  }
  for (int i = 0; i < n; ++i) {
    const double l2 = i >= 2 ? t2[i] / t0[i - 2] : 0.0;
    const double l1 = i >= 1 ? (t1[i] - (i >= 2 ? l2 * t1[i - 1] : 0.0)) / t0[i - 1] : 0.0;
    t2[i] = l2;
    t1[i] = l1;
    t0[i] = std::sqrt(t0[i] - l2 * l2 - l1 * l1);
  }
  // L g = z, then Lᵀ y = g
  for (int i = 0; i < n; ++i) {
    double r = z[i];
    if (i >= 1) r -= t1[i] * y[i - 1];
    if (i >= 2) r -= t2[i] * y[i - 2];
    y[i] = r / t0[i];
  }
  for (int i = n - 1; i >= 0; --i) {
    double r = y[i];
    if (i + 1 < n) r -= t1[i + 1] * y[i + 1];
    if (i + 2 < n) r -= t2[i + 2] * y[i + 2];
    y[i] = r / t0[i];
  }
}

/// Velocity and curvature profiles of the reference poses (batch_lqr_utils, §3.3 incl. the banded-matrix bug).
Profiles fit_profiles(const Trajectory& ref) {
  const int M = static_cast<int>(ref.size()) - 1;  // displacements (40)
  Profiles out;
  out.velocity.resize(M);
  out.curvature.resize(M);
  Scratch scratch(static_cast<std::size_t>(2) * M);
  double* buf = scratch.data();
  double* w = buf;
  double* z = buf + M;
  // --- velocity / acceleration fit: unknowns v0, a_0 .. a_{M-2}; rows (cos h_i, sin h_i)·(...)
  for (int i = 0; i < M; ++i) {
    const double c = std::cos(ref[i][HEADING]), s = std::sin(ref[i][HEADING]);
    w[i] = c * c + s * s;
    z[i] = c * (ref[i + 1][X] - ref[i][X]) + s * (ref[i + 1][Y] - ref[i][Y]);
  }
  // jerk penalty λ·RᵀR with R = [0 | banded(M-2)] as the official code builds it: the overwrite leaves -1 on
  // the diagonal (columns 1 .. M-2) and a single +1 at (M-3, M-1), so RᵀR = diag(0, 1, …, 1) plus ∓1 at
  // the last 2 x 2 block.
  double* y = out.velocity.data();
  solve_cumulative_fit(w, z, M, 0.0, kJerkPenalty, -kJerkPenalty, y);
  for (int i = 0; i < M; ++i) y[i] /= kDt;  // v_i = v0 + dt·Σ_{j<i} a_j

  // --- curvature / curvature-rate fit: rows v_i·(dt, dt², …)
  for (int i = 0; i < M; ++i) {
    const double v = out.velocity[i];
    w[i] = v * v;
    z[i] = v * normalize_angle(ref[i + 1][HEADING] - ref[i][HEADING]);
  }
  // curvature-rate penalty λ·I with the first entry replaced (no off-diagonal term)
  double* k = out.curvature.data();
  solve_cumulative_fit(w, z, M, kInitialCurvaturePenalty, kCurvatureRatePenalty, 0.0, k);
  for (int i = 0; i < M; ++i) k[i] /= kDt;  // κ_i = κ0 + dt·Σ_{j<i} r_j
  return out;
}

}  // namespace

double principal_value(double angle) { return np_mod(angle + kPi, kTwoPi) - kPi; }

double normalize_angle(double angle) { return std::atan2(std::sin(angle), std::cos(angle)); }

std::vector<std::int64_t> query_times_us(std::int64_t t0_us, int count, double step) {
  const double t0_s = static_cast<double>(t0_us) * 1e-6;
  std::vector<std::int64_t> out(count);
  for (int k = 0; k < count; ++k) out[k] = static_cast<std::int64_t>((k * step + t0_s) * 1e6);
  return out;
}

Trajectory interpolate_states(const std::vector<State>& knots, const std::vector<std::int64_t>& knot_us,
                              const std::vector<std::int64_t>& query_us) {
  const std::size_t n = knots.size();
  if (n < 2 || knot_us.size() != n) throw std::invalid_argument("interpolation needs >= 2 knots with times");
  std::vector<double> xs(n), heading(n);
  for (std::size_t i = 0; i < n; ++i) {
    xs[i] = static_cast<double>(knot_us[i]);
    heading[i] = knots[i][HEADING];
  }
  unwrap(heading);
  static constexpr int kLinear[] = {X, Y, VX, VY, AX, AY, STEERING};
  Trajectory out(query_us.size());
  for (std::size_t q = 0; q < query_us.size(); ++q) {
    const std::int64_t t_us = std::clamp(query_us[q], knot_us.front(), knot_us.back());
    const double t = static_cast<double>(t_us);
    // scipy interp1d: idx = searchsorted(x, t, 'left') clipped to [1, n-1]
    std::size_t idx = static_cast<std::size_t>(std::lower_bound(xs.begin(), xs.end(), t) - xs.begin());
    idx = std::clamp<std::size_t>(idx, 1, n - 1);
    const std::size_t lo = idx - 1, hi = idx;
    const double dx = xs[hi] - xs[lo];
    const double off = t - xs[lo];
    State s{};
    for (int c : kLinear) {
      const double slope = (knots[hi][c] - knots[lo][c]) / dx;
      s[c] = slope * off + knots[lo][c];
    }
    const double slope_h = (heading[hi] - heading[lo]) / dx;
    s[HEADING] = principal_value(slope_h * off + heading[lo]);
    out[q] = s;
  }
  return out;
}

void reference_knots(const State& ego, std::int64_t t0_us, const PosesRef& poses, double dt,
                     std::vector<State>& knots, std::vector<std::int64_t>& knot_us) {
  knots.assign(1, ego);
  knot_us.assign(1, t0_us);
  const double t0_s = static_cast<double>(t0_us) * 1e-6;
  const double c0 = std::cos(ego[HEADING]), s0 = std::sin(ego[HEADING]);
  for (Eigen::Index k = 0; k < poses.rows(); ++k) {
    const double x = poses(k, 0), y = poses(k, 1), h = poses(k, 2);
    const double c = std::cos(h), s = std::sin(h);
    // origin matrix @ relative matrix, then StateSE2.from_matrix
    const double m00 = c0 * c + (-s0) * s;
    const double m10 = s0 * c + c0 * s;
    State st{};
    st[X] = c0 * x + (-s0) * y + ego[X];
    st[Y] = s0 * x + c0 * y + ego[Y];
    st[HEADING] = std::atan2(m10, m00);
    knots.push_back(st);
    // _get_fixed_timesteps: arange(0, horizon, dt) + dt + t0_s, then int(t * 1e6)
    const double t = (static_cast<double>(k) * dt + dt) + t0_s;
    knot_us.push_back(static_cast<std::int64_t>(t * 1e6));
  }
}

Trajectory simulate(const Trajectory& reference, const State& initial) {
  const int n = static_cast<int>(reference.size());
  if (n < 3) throw std::invalid_argument("simulate: the reference needs at least 3 states");
  const Profiles prof = fit_profiles(reference);
  const int np = static_cast<int>(prof.velocity.size());  // n - 1
  const double L = Vehicle::wheel_base;
  const double sim_dt = 100000 * 1e-6;  // TimePoint(100000).time_s, as the simulator's sampling time

  Trajectory sim(n);
  sim[0] = initial;
  for (int k = 1; k < n; ++k) {
    const State& s = sim[k - 1];
    const int it = k - 1;  // current iteration index
    // --- tracker
    const State& r = reference[it];
    const double x_err = s[X] - r[X], y_err = s[Y] - r[Y];
    const double h_ref = r[HEADING];
    const double lat_err = -x_err * std::sin(h_ref) + y_err * std::cos(h_ref);
    const double head_err = normalize_angle(s[HEADING] - h_ref);
    const double v = s[VX];
    const int ref_idx = std::min(it + kHorizon, np - 1);
    const double v_ref = prof.velocity[ref_idx];
    double curv[kHorizon];
    const int ref_len = ref_idx - it;
    for (int j = 0; j < kHorizon; ++j) curv[j] = j < ref_len ? prof.curvature[it + j] : prof.curvature[ref_idx];

    double accel_cmd, steer_rate_cmd;
    if (v_ref <= kStoppingVelocity && v <= kStoppingVelocity) {
      accel_cmd = -kStoppingGain * (v - v_ref);
      steer_rate_cmd = 0.0;
    } else {
      const double B = kHorizon * kDt;
      const double err = 1.0 * v + 0.0 - v_ref;
      const double inverse = -1.0 / (B * kQLon * B + kRLon);
      accel_cmd = inverse * B * kQLon * err;
      // lateral: accumulate A <- M_j A, B <- M_j B + b, g <- M_j g + g_j over the horizon, with the velocity
      // sequence v + cumsum(accel*dt). M_j = I + (u dt) e0 e1ᵀ + (u dt / L) e1 e2ᵀ, so each product is two
      // row updates (bit-identical to the dense 3 x 3 product: the other terms are exact zeros and ones).
      double A[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
      double Bv[3] = {0, 0, 0}, g[3] = {0, 0, 0};
      double cum = 0.0;
      for (int j = 0; j < kHorizon; ++j) {
        const double u = v + cum;
        cum += accel_cmd * kDt;
        const double m01 = u * kDt, m12 = u * kDt / L;
        for (int c = 0; c < 3; ++c) {
          A[0][c] = A[0][c] + m01 * A[1][c];
          A[1][c] = A[1][c] + m12 * A[2][c];
        }
        Bv[0] = (Bv[0] + m01 * Bv[1]) + 0.0;
        Bv[1] = (Bv[1] + m12 * Bv[2]) + 0.0;
        Bv[2] = Bv[2] + kDt;
        g[0] = g[0] + m01 * g[1];
        g[1] = (g[1] + m12 * g[2]) + (-u * curv[j] * kDt);
      }
      const double x0[3] = {lat_err, head_err, s[STEERING]};
      double e[3];
      for (int i = 0; i < 3; ++i) e[i] = (A[i][0] * x0[0] + A[i][1] * x0[1] + A[i][2] * x0[2]) + g[i];
      e[1] = std::atan2(std::sin(e[1]), std::cos(e[1]));
      e[2] = std::atan2(std::sin(e[2]), std::cos(e[2]));
      double btqb = 0.0, tail = 0.0;
      for (int i = 0; i < 3; ++i) {
        const double bq = Bv[i] * kQLat[i];
        btqb += bq * Bv[i];
        tail += bq * e[i];
      }
      const double inv = -1.0 / (btqb + kRLat);
      steer_rate_cmd = inv * tail;
    }
    // --- bicycle
    const double accel = s[AX], steer = s[STEERING];
    const double ideal_steer = sim_dt * steer_rate_cmd + steer;
    const double new_accel = sim_dt / (sim_dt + kAccelTimeConstant) * (accel_cmd - accel) + accel;
    const double new_steer = sim_dt / (sim_dt + kSteeringTimeConstant) * (ideal_steer - steer) + steer;
    const double new_steer_rate = (new_steer - steer) / sim_dt;
    State o = s;
    o[X] = s[X] + v * std::cos(s[HEADING]) * sim_dt;
    o[Y] = s[Y] + v * std::sin(s[HEADING]) * sim_dt;
    o[HEADING] = principal_value(s[HEADING] + v * std::tan(steer) / L * sim_dt);
    o[VX] = s[VX] + new_accel * sim_dt;
    o[VY] = 0.0;
    o[STEERING] = std::clamp(steer + new_steer_rate * sim_dt, -kMaxSteering, kMaxSteering);
    o[YAW_RATE] = o[VX] * std::tan(o[STEERING]) / L;
    o[AX] = new_accel;
    o[AY] = 0.0;
    o[YAW_ACCEL] = (o[YAW_RATE] - s[YAW_RATE]) / sim_dt;
    o[STEERING_RATE] = new_steer_rate;
    sim[k] = o;
  }
  return sim;
}

}  // namespace mojito::scoring
