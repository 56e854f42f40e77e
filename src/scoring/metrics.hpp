// The sub-metrics of one simulated proposal, one function per metric, rule for rule as docs/navsim_scoring.md
// describes the official PDMScorer (section numbers below). Each reads one EgoTrajectory (41 states at
// 10 Hz, t0 first) and what it needs of the scene; none keeps state, so any number of threads may call them.
#pragma once

#include "scoring/ego.hpp"
#include "scoring/map_index.hpp"
#include "scoring/observations.hpp"
#include "scoring/polyline.hpp"
#include "scoring/scene.hpp"

namespace mojito::scoring {

/// One simulated trajectory as the metrics read it: states, per state the ego corners + centre and the
/// corners' box, and the ego-area flags (§5.1). All arrays have states.size() entries.
struct EgoTrajectory {
  const Trajectory& states;
  const EgoCoords* coords;
  const AABB* boxes;
  AreaFlags areas;
  int size() const { return static_cast<int>(states.size()); }
};

/// A metric that fails at a first step: its value and that step (-1: none).
struct StepMetric {
  double value = 1.0;
  int first_step = -1;
};

/// NC (§5.2): 0 for an at-fault collision with an agent (vehicle, pedestrian, bicycle), 0.5 with a static
/// object, else 1. Collisions are classified by nuPlan's typing (stopped ego, stopped track, active rear /
/// front / lateral); a track met but not at fault is ignored from then on. Touching boxes collide (G4).
StepMetric no_at_fault_collisions(const EgoTrajectory& ego, const Observations& obs);

/// DAC (§5.3): 0 if some state has a corner outside every drivable polygon, else 1.
double drivable_area_compliance(const EgoTrajectory& ego);

/// DDC (§5.7 v1, §6.1 v2): the centre's progress while off route (v2: not counting steps with the centre
/// in an intersection), summed over sliding 1 s windows; worst window < 2 m: 1, < 6 m: 0.5, else 0.
double driving_direction_compliance(const EgoTrajectory& ego, Version version);

/// TLC (§6.2, v2): 0 if the ego box meets a red-light polygon of its step, else 1.
double traffic_light_compliance(const EgoTrajectory& ego, const Observations& obs);

/// Raw progress (§5.5): centreline arc length of the last centre minus that of the first, at least 0.
double progress_raw(const EgoTrajectory& ego, const Polyline& centerline);

/// TTC (§5.4, §6.3): 0 if the ego box, moved at constant velocity 0, 0.3, 0.6, 0.9 s ahead, meets a box
/// of that step that lies ahead (or not behind while the ego spans lanes, leaves the drivable area or is in
/// an intersection); stopped states (< 5 mm/s) are skipped; v2 stops 0.9 s before the horizon.
StepMetric time_to_collision(const EgoTrajectory& ego, const Observations& obs, const MapIndex& map, Version version);

/// LK (§6.5, v2): 0 if the centre stays > 0.5 m from the centreline for 20 consecutive steps (steps with
/// the centre in an intersection neither count nor reset), else 1.
double lane_keeping(const EgoTrajectory& ego, const Polyline& centerline);

}  // namespace mojito::scoring
