// The NAVSIM PDM scorer: PDMS (NAVSIM v1.1) and EPDMS (NAVSIM v2.2 + human-filter fix), rule for rule as
// `navsim_scoring.md` describes the official code, quirks included.
//
// A `Scene` holds one metric cache's content as plain arrays. `PreparedScene` adds what does not depend
// on the submitted trajectory (spatial index, the simulated and scored PDM-Closed reference, the human
// filter's scores); it is immutable, so any number of threads can score proposals against it at once.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "scoring/geometry.hpp"
#include "scoring/savgol.hpp"
#include "scoring/simulation.hpp"

namespace mojito::scoring {

enum class Version { V1 = 1, V2 = 2 };

// nuPlan SemanticMapLayer / TrackedObjectType values used by the rules.
namespace layer {
constexpr int LANE = 0, INTERSECTION = 1, DRIVABLE_AREA = 5, LANE_CONNECTOR = 11, CARPARK_AREA = 15, ROADBLOCK = 17;
}
namespace object_type {
constexpr int VEHICLE = 0, PEDESTRIAN = 1, BICYCLE = 2, EGO = 7;
}

/// Flat polygon storage (exterior first, then holes; open rings).
struct PolygonSet {
  std::vector<Vec2> xy;
  std::vector<std::int64_t> ring_start{0};       // R + 1
  std::vector<std::int64_t> poly_ring_start{0};  // P + 1
  std::size_t size() const { return poly_ring_start.size() - 1; }
  PolygonView view(std::size_t p) const;
};

/// One scene (units: m, rad, s, µs; global frame; see python/mojito/scoring/scene.py field by field).
struct Scene {
  Version version = Version::V1;
  bool original = true;  // SceneFrameType ORIGINAL (the v2 human filter applies)
  std::int64_t t0_us = 0;
  State ego;  // initial ego state (rear axle)
  std::vector<State> pdm_states;
  std::vector<std::int64_t> pdm_times_us;

  // tracks (first occurrence) and per-step boxes (CSR over steps)
  std::vector<int> track_type;
  std::vector<std::uint8_t> track_is_agent;
  std::vector<Vec2> track_velocity;
  int num_steps = 0;
  std::vector<std::int64_t> step_box_start;  // num_steps + 1
  std::vector<int> box_track;
  std::vector<std::array<Vec2, 4>> box_corners;

  // map
  PolygonSet map;
  std::vector<int> map_layer;
  std::vector<std::uint8_t> map_on_route;  // lane / lane connector whose id is a route lane id
  std::vector<Vec2> centerline;

  // red lights per step (CSR over steps into red_lights)
  PolygonSet red_lights;
  std::vector<std::int64_t> step_red_start;  // num_steps + 1

  // human (v2)
  std::vector<std::array<double, 3>> human_poses;  // empty: none
  double human_interval = 0.5;                     // s between human poses
  std::vector<State> past_states;                  // empty: none
  std::vector<std::int64_t> past_times_us;
};

/// The sub-metrics of one proposal (before EP normalisation and aggregation).
struct ProposalMetrics {
  double nc = 1, dac = 1, ddc = 1, tlc = 1, ttc = 1, lk = 1, comfort = 1, hc = 1;
  double progress_raw = 0;
  int first_collision = -1, first_ttc = -1;
  double multiplier(Version v) const { return v == Version::V1 ? nc * dac : nc * dac * ddc * tlc; }
};

/// Scores of the agent proposal, with the official column values.
struct Result {
  Version version = Version::V1;
  double nc = 1, dac = 1, ddc = 1, tlc = 1, ep = 1, ttc = 1, lk = 1, hc = 1, comfort = 1;
  double multiplicative_prod = 1;
  double pdm_score = 0;  // v2: NAVSIM's pre-filter S14 column; v1: PDMS
  double score = 0;      // v1: PDMS; v2: post-filter S14 (the one-stage final score without EC)
  double progress_raw = 0, pdm_progress_raw = 0;
  int first_collision = -1, first_ttc = -1;
  // no-filter (raw) v2 sub-metrics and human values, for diagnostics
  ProposalMetrics raw, human;
  bool human_filtered = false;
  Trajectory states;  // simulated agent states (41 x 11)
};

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

/// Kernels for n samples: the common lengths (v1: 41; v2: 41 + 14/15 history states; EC: 36) are built once
/// per process as immutable constants (thread-safe static initialisation); others are built on demand.
std::shared_ptr<const ComfortKernels> comfort_kernels(int n, Version version);

class PreparedScene {
 public:
  /// How map point queries (the ego corners and centre against the drivable-map polygons) are answered;
  /// both give the same answers, only the cost differs.
  enum class IndexRegion {
    kMap,    // a classified grid over the whole map (and banded polygon edges), built once: for many
             // proposals
    kNone,  // no index: each evaluation walks the edges of every polygon once for all its points in the
             // polygon's box (points sorted by y): far cheaper to set up, for one or a few proposals
  };

  /// index_cells: cells along the longer side of the kMap grid (finer grids answer more point queries
  /// without an edge test but take longer to build); unused for kNone.
  PreparedScene(Scene scene, Version version, int index_cells = 64, IndexRegion region = IndexRegion::kMap);

  /// The same scene, and its first proposal scored on the way: `first` = score(poses, dt) exactly. The
  /// PDM-Closed reference is simulated and scored as by the constructor above; the reference and the proposal
  /// share one pass over the map polygons (the ego-area flags of each state depend only on that state).
  PreparedScene(Scene scene, Version version, int index_cells, IndexRegion region,
                const std::vector<std::array<double, 3>>& poses, double dt, Result& first);

  /// Scores one trajectory (T poses (x, y, heading), interval dt seconds, ego rear-axle frame).
  Result score(const std::vector<std::array<double, 3>>& poses, double dt) const;

  const Scene& scene() const { return scene_; }
  Version version() const { return version_; }
  const Trajectory& pdm_simulated() const { return pdm_sim_; }
  const ProposalMetrics& pdm_metrics() const { return pdm_metrics_; }
  const Trajectory& human_simulated() const { return human_sim_; }

  /// Which sub-metrics evaluate() computes (the others stay 1).
  enum Needs : unsigned { kMultipliers = 1, kTtc = 2, kLaneKeeping = 4, kComfort = 8, kAll = 15 };

  /// Sub-metrics of one simulated proposal (41 states); `history` adds HC with the past trajectory (v2).
  /// The PDM-Closed reference needs only NC, DAC, DDC, TLC and progress (its role is EP normalisation);
  /// the human of the v2 filter everything but comfort (it is scored without history, HC = 1).
  ProposalMetrics evaluate(const Trajectory& states, bool history, unsigned needs = kAll) const;

 private:
  struct EgoAreas;
  struct AreaFlags;  // a view of one trajectory's part of EgoAreas
  /// Everything but the reference's metrics (shared by both constructors).
  void init(int index_cells, IndexRegion region);
  /// The reference's (and human's) metrics, and those of `proposal` if given, from one map pass.
  void evaluate_references(const Trajectory* proposal, ProposalMetrics* proposal_metrics);
  Trajectory simulate_poses(const std::vector<std::array<double, 3>>& poses, double dt) const;
  Result finish(Trajectory states, const ProposalMetrics& a) const;
  /// Ego corners and centre of every state, and the corners' box.
  static void ego_geometry(const Trajectory& states, std::array<Vec2, 5>* coords, AABB* boxes);
  void areas(const std::vector<std::array<Vec2, 5>>& coords, EgoAreas& out) const;
  ProposalMetrics evaluate_rules(const Trajectory& states, const std::array<Vec2, 5>* coords, const AABB* ego_box,
                                 const AreaFlags& areas, bool history, unsigned needs) const;
  void build_index(int cells);
  void point_hits(const Vec2& p, std::vector<int>& hits) const;
  void areas_by_grid(const std::vector<std::array<Vec2, 5>>& coords, EgoAreas& out) const;
  void areas_by_polygon(const std::vector<std::array<Vec2, 5>>& coords, EgoAreas& out) const;
  bool in_intersection(const Vec2& p) const;

  Scene scene_;
  Version version_;
  std::vector<std::uint8_t> track_removed_;  // v2 log replay: tracks overlapping the ego at t0
  std::vector<AABB> box_aabb_;
  std::vector<IndexedPolygon> map_index_;  // kMap: banded; kNone: unbanded (views only)
  std::vector<PolygonView> red_views_;
  std::vector<int> intersection_polys_;
  // kMap: uniform grid over the map polygons' boxes (grid_nx_ = 0: none)
  double grid_x0_ = 0, grid_y0_ = 0, grid_cell_ = 1;
  int grid_nx_ = 0, grid_ny_ = 0;
  std::vector<std::int64_t> grid_start_;
  std::vector<std::int32_t> grid_items_;  // polygon id (boundary cell) or ~id (cell wholly inside)
  Polyline centerline_;
  Trajectory pdm_sim_;
  ProposalMetrics pdm_metrics_;
  Trajectory human_sim_;
  ProposalMetrics human_metrics_;
  bool has_human_ = false;
  Trajectory history_;  // interpolated past states (v2 HC), empty if none
  std::shared_ptr<const ComfortKernels> kernels_;  // for 41 states (v1) or history + 41 (v2)
};

/// Two-frame extended comfort of the current and previous frame's simulated states (0.5 s apart).
double extended_comfort(const Trajectory& now, const Trajectory& prev, double dt_s);

/// The six comfort checks (lon acc, lat acc, jerk, lon jerk, yaw acc, yaw rate) of a state series with
/// time step 0.1 s (v1 or v2 filters).
std::array<bool, 6> comfort_checks(const Trajectory& states, Version version);
std::array<bool, 6> comfort_checks(const Trajectory& states, const ComfortKernels& kernels);

}  // namespace mojito::scoring
