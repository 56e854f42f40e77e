// Trajectory conversion, 10 Hz interpolation and the PDM simulator (LQR tracker + kinematic bicycle),
// as NAVSIM's `pdm_score` / `PDMSimulator` (docs/navsim_scoring.md §2–3). Inputs are assumed checked
// (validation.hpp: finite, bounded, strictly increasing knot times); the scorer checks them first.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <vector>

namespace mojito::scoring {

/// NAVSIM state layout (pdm_enums.StateIndex).
enum StateIndex : int {
  X = 0, Y, HEADING, VX, VY, AX, AY, STEERING, STEERING_RATE, YAW_RATE, YAW_ACCEL, STATE_SIZE
};  // clang-format off
using State = std::array<double, STATE_SIZE>;
using Trajectory = std::vector<State>;

// Chrysler Pacifica (nuPlan get_pacifica_parameters).
struct Vehicle {
  static constexpr double width = 1.1485 * 2.0;
  static constexpr double front_length = 4.049;
  static constexpr double rear_length = 1.127;
  static constexpr double length = front_length + rear_length;
  static constexpr double wheel_base = 3.089;
  static double half_length() { return length / 2.0; }
  static double half_width() { return width / 2.0; }
  static double rear_axle_to_center() { return half_length() - rear_length; }
};

constexpr int kNumSteps = 41;  // 4 s at 10 Hz, t0 included

/// Trajectory poses (x, y, heading), one per row, row-major as numpy stores them: a Ref binds a numpy
/// buffer mapped by the binding, or an owned PoseMatrix, without a copy.
using PoseMatrix = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
using PosesRef = Eigen::Ref<const PoseMatrix>;

/// numpy-style principal value in [-pi, pi) (nuPlan principal_value).
double principal_value(double angle);
/// atan2(sin, cos) (PDM normalize_angle).
double normalize_angle(double angle);

/// Piecewise-linear state interpolation with nuPlan InterpolatedTrajectory semantics (heading unwrapped,
/// steering rate / yaw rate / yaw acceleration zero), at `count` query times t0 + k·step (s) converted to
/// integer µs by truncation and clipped into the knot range.
Trajectory interpolate_states(const std::vector<State>& knots, const std::vector<std::int64_t>& knot_us,
                              const std::vector<std::int64_t>& query_us);

/// The 41 query times of NAVSIM's get_trajectory_as_array: int((k·0.1 + t0_s)·1e6).
std::vector<std::int64_t> query_times_us(std::int64_t t0_us, int count = kNumSteps, double step = 0.1);

/// Agent poses (ego rear-axle frame, at dt, dt·2, …) to the reference list [initial state] + poses in the
/// global frame with their time stamps (transform_trajectory).
void reference_knots(const State& ego, std::int64_t t0_us, const PosesRef& poses, double dt,
                     std::vector<State>& knots, std::vector<std::int64_t>& knot_us);

/// Simulates tracking `reference` (41 states, poses used) from `initial` with the LQR tracker and the
/// kinematic bicycle model; returns 41 states.
Trajectory simulate(const Trajectory& reference, const State& initial);

}  // namespace mojito::scoring
