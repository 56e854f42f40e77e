// The NAVSIM PDM scorer: PDMS (NAVSIM v1.1) and EPDMS (NAVSIM v2.2 + human-filter fix), rule for rule as
// docs/navsim_scoring.md describes the official code, quirks included.
//
// Rooms: scene.hpp (the data), validation.hpp (its checks and bounds), simulation.hpp (LQR + bicycle),
// map_index.hpp (ego-area flags), metrics.hpp (one function per sub-metric), comfort.hpp (comfort, HC, EC),
// aggregation.hpp (EP normalisation, human filter, PDMS / EPDMS), batch.hpp (many proposals or scenes).
// This header joins them: a PreparedScene holds what does not depend on the submitted trajectory.
#pragma once

#include <memory>

#include "scoring/aggregation.hpp"
#include "scoring/comfort.hpp"
#include "scoring/map_index.hpp"
#include "scoring/metrics.hpp"
#include "scoring/observations.hpp"
#include "scoring/polyline.hpp"
#include "scoring/scene.hpp"
#include "scoring/simulation.hpp"
#include "scoring/validation.hpp"

namespace mojito::scoring {

/// How map point queries are answered (MapIndex); both give the same answers, only the cost differs.
struct IndexOptions {
  MapIndex::Region region = MapIndex::Region::kMap;  // kMap: grid for many proposals; kNone: for a few
  int cells = 64;  // kMap grid cells along the map's longer side (finer: more queries without an edge test)
};

/// A scene ready for scoring: the validated scene (shared, never copied), its spatial index, the simulated
/// and scored PDM-Closed reference and (v2, original scenes) the human of the filter. Immutable once built,
/// so any number of threads may score proposals against it at once.
class PreparedScene {
 public:
  /// Validates `scene` for `version` (validate_scene; std::invalid_argument naming the field) and prepares it.
  PreparedScene(std::shared_ptr<const Scene> scene, Version version, IndexOptions index = {});

  /// The same, and its first proposal scored on the way: `first` = score(poses, dt) exactly. The reference
  /// and the proposal share one pass over the map polygons (a state's ego-area flags depend only on it).
  PreparedScene(std::shared_ptr<const Scene> scene, Version version, IndexOptions index, const PosesRef& poses,
                double dt, Result& first);

  /// Scores one trajectory: T poses (x, y, heading) at dt, 2dt, ... seconds, in the ego rear-axle frame of
  /// t0 (validate_poses, validate_interval: std::invalid_argument otherwise).
  Result score(const PosesRef& poses, double dt) const;

  const Scene& scene() const { return *scene_; }
  Version version() const { return version_; }
  const Trajectory& pdm_simulated() const { return pdm_sim_; }
  const ProposalMetrics& pdm_metrics() const { return pdm_metrics_; }
  const Trajectory& human_simulated() const { return human_sim_; }
  /// Whether map queries use the grid (IndexOptions kMap within MapIndex's budget) or the walk.
  bool has_map_grid() const { return map_.has_grid(); }

  /// Which sub-metrics evaluate() computes (the others stay 1).
  enum Needs : unsigned { kMultipliers = 1, kTtc = 2, kLaneKeeping = 4, kComfort = 8, kAll = 15 };

  /// Sub-metrics of one simulated proposal (41 states); `history` adds HC with the past trajectory (v2).
  /// The PDM-Closed reference needs only NC, DAC, DDC, TLC and progress (its role is EP normalisation);
  /// the human of the v2 filter everything but comfort (it is scored without history, HC = 1).
  ProposalMetrics evaluate(const Trajectory& states, bool history, unsigned needs = kAll) const;

 private:
  /// Everything but the references' metrics (shared by both constructors).
  void init(IndexOptions index);
  /// The reference's (and human's) metrics, and those of `proposal` if given, from one map pass.
  void evaluate_references(const Trajectory* proposal, ProposalMetrics* proposal_metrics);
  Trajectory simulate_poses(const PosesRef& poses, double dt) const;
  ProposalMetrics evaluate_metrics(const EgoTrajectory& ego, bool history, unsigned needs) const;
  Result finish(Trajectory states, const ProposalMetrics& a) const;

  std::shared_ptr<const Scene> scene_;
  Version version_;
  Observations obs_;  // boxes, v2 log-replay removals, red lights
  MapIndex map_;
  Polyline centerline_;
  Trajectory pdm_sim_;
  ProposalMetrics pdm_metrics_;
  Trajectory human_sim_;
  ProposalMetrics human_metrics_;
  bool has_human_ = false;
  Trajectory history_;  // interpolated past states (v2 HC), empty if none
  std::shared_ptr<const ComfortKernels> kernels_;  // for 41 states (v1) or history + 41 (v2)
};

}  // namespace mojito::scoring
