// The ego's footprint (docs/navsim_scoring.md §4, G1) and the angular relations of nuPlan's collision typing.
#pragma once

#include <array>

#include "scoring/geometry.hpp"
#include "scoring/simulation.hpp"

namespace mojito::scoring {

/// Ego corners FL, RL, RR, FR (indices 0-3) and centre (kCentre) of one rear-axle state.
using EgoCoords = std::array<Vec2, 5>;
constexpr int kCentre = 4;

/// The Pacifica box of a rear-axle state: centre rear_axle_to_center() ahead of the axle, corners at
/// ±half length, ±half width (nuPlan OrientedBox order).
EgoCoords ego_coords(const State& s);

/// Corners and centre of every state, and each corners' box (coords and boxes: states.size() each).
void ego_footprints(const Trajectory& states, EgoCoords* coords, AABB* boxes);

/// nuPlan idm utils: |angle| in degrees between the ego heading and the direction to `agent` (NaN if the
/// points coincide, which makes both tests below false).
double relative_angle_deg(const State& ego, const Vec2& agent);
inline bool is_ahead(const State& ego, const Vec2& agent) { return relative_angle_deg(ego, agent) < 30.0; }
inline bool is_behind(const State& ego, const Vec2& agent) { return relative_angle_deg(ego, agent) > 150.0; }

}  // namespace mojito::scoring
