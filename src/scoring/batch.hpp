// Many proposals of one scene, or one proposal per scene, scored in parallel (src/common/parallel.hpp:
// per-call threads, each result in its own slot, so results do not depend on the thread count).
#pragma once

#include <array>
#include <vector>

#include "scoring/scorer.hpp"

namespace mojito::scoring {

/// The columns of score_rows' table, in order: the official column names.
constexpr std::array<const char*, 13> kRowColumns = {
    "no_at_fault_collisions", "drivable_area_compliance", "driving_direction_compliance",
    "traffic_light_compliance", "ego_progress", "time_to_collision_within_bound", "lane_keeping",
    "history_comfort", "comfort", "multiplicative_metrics_prod", "pdm_score", "score", "progress_raw"};

/// Threads for a batch: requested <= 0 means every core; more than the cores are never started.
int batch_threads(int requested);

/// K trajectories of T poses each (poses: K·T rows, trajectory i in rows [i·T, (i+1)·T)) scored against
/// one scene; row i of `out` (K x kRowColumns.size(), row-major) gets trajectory i's columns. Every
/// trajectory is validated before any is scored.
void score_rows(const PreparedScene& scene, const PosesRef& poses, Eigen::Index poses_per_trajectory, double dt,
                int num_threads, double* out);

/// Trajectory i scored against scenes[i] (one per scene, none null), every trajectory validated first.
std::vector<Result> score_each(const std::vector<const PreparedScene*>& scenes,
                               const std::vector<Eigen::Map<const PoseMatrix>>& trajectories, double dt,
                               int num_threads);

}  // namespace mojito::scoring
