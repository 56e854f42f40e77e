// One scene as the NAVSIM PDM scorer reads it (units: m, rad, s, µs; global frame; the field-by-field
// contract of python/mojito/scoring/scene.py): plain owning arrays, no Python. A Scene holds data only;
// validate_scene (validation.hpp) checks it, and PreparedScene (scorer.hpp) calls that before reading it.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "scoring/geometry.hpp"
#include "scoring/simulation.hpp"

namespace mojito::scoring {

enum class Version { V1 = 1, V2 = 2 };

// nuPlan SemanticMapLayer / TrackedObjectType values used by the rules.
namespace layer {
constexpr int LANE = 0, INTERSECTION = 1, DRIVABLE_AREA = 5, LANE_CONNECTOR = 11, CARPARK_AREA = 15, ROADBLOCK = 17;
inline bool is_lane(int l) { return l == LANE || l == LANE_CONNECTOR; }
inline bool is_drivable(int l) {
  return l == ROADBLOCK || l == INTERSECTION || l == DRIVABLE_AREA || l == CARPARK_AREA;
}
}  // namespace layer
namespace object_type {
constexpr int VEHICLE = 0, PEDESTRIAN = 1, BICYCLE = 2, EGO = 7;
/// nuPlan AGENT_TYPES: an at-fault collision with one of these scores NC 0 (other objects 0.5).
inline bool is_agent(int t) { return t == VEHICLE || t == PEDESTRIAN || t == BICYCLE || t == EGO; }
}  // namespace object_type

/// Flat polygon storage: every ring's vertices back to back (exterior first, then holes; open rings, no
/// repeated closing vertex). Ring r is xy[ring_start[r], ring_start[r+1]); polygon p owns rings
/// [poly_ring_start[p], poly_ring_start[p+1]).
struct PolygonSet {
  std::vector<Vec2> xy;
  std::vector<std::int64_t> ring_start{0};       // R + 1
  std::vector<std::int64_t> poly_ring_start{0};  // P + 1
  std::size_t size() const { return poly_ring_start.size() - 1; }
  /// A view of polygon p (p < size()); valid while the set is alive and unchanged.
  PolygonView view(std::size_t p) const;
};

/// One scene. Per-step tables are CSR: the items of observation step k are [start[k], start[k+1]).
struct Scene {
  bool original = true;  // SceneFrameType ORIGINAL (the v2 human filter applies)
  std::int64_t t0_us = 0;
  State ego{};  // initial ego state (rear axle)
  std::vector<State> pdm_states;  // PDM-Closed reference, re-simulated by the scorer
  std::vector<std::int64_t> pdm_times_us;

  // tracks (first occurrence) and per-step boxes
  std::vector<std::int8_t> track_type;       // TrackedObjectType
  std::vector<std::uint8_t> track_is_agent;  // nuPlan Agent (moving class) vs StaticObject
  std::vector<Vec2> track_velocity;          // global frame, first occurrence (collision typing)
  int num_steps = 0;                         // observation steps at 10 Hz, step 0 = t0
  std::vector<std::int64_t> step_box_start;  // num_steps + 1
  std::vector<std::int32_t> box_track;       // index into the track table
  std::vector<std::array<Vec2, 4>> box_corners;  // FL, RL, RR, FR

  // map
  PolygonSet map;
  std::vector<std::int8_t> map_layer;      // SemanticMapLayer per polygon
  std::vector<std::uint8_t> map_on_route;  // lane / lane connector whose id is a route lane id
  std::vector<Vec2> centerline;

  // red lights per step (CSR over steps into red_lights)
  PolygonSet red_lights;
  std::vector<std::int64_t> step_red_start;  // num_steps + 1

  // human (v2)
  PoseMatrix human_poses;       // (H, 3) logged future poses, ego rear-axle frame of t0; 0 rows: none
  double human_interval = 0.5;  // s between human poses
  std::vector<State> past_states;  // empty: none
  std::vector<std::int64_t> past_times_us;
};

/// CSR offsets (num_steps + 1) of n items tagged with observation steps, ascending within [0, num_steps).
/// Throws std::invalid_argument naming `name` otherwise (num_steps must lie in [1, kMaxSteps]).
std::vector<std::int64_t> step_offsets(const std::int32_t* step, std::size_t n, int num_steps, const char* name);

/// Per map polygon: whether it is a lane or lane connector whose id is one of route_lane_ids.
std::vector<std::uint8_t> route_flags(const std::vector<std::int8_t>& layers, const std::vector<std::string>& ids,
                                      const std::vector<std::string>& route_lane_ids);

}  // namespace mojito::scoring
