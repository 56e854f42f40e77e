#include "scoring/batch.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>
#include <thread>

#include "common/parallel.hpp"

namespace mojito::scoring {

int batch_threads(int requested) {
  const int cores = std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  return requested <= 0 ? cores : std::min(requested, cores);
}

void score_rows(const PreparedScene& scene, const PosesRef& poses, Eigen::Index t, double dt, int num_threads,
                double* out) {
  if (t < 1 || poses.rows() % t != 0)
    throw std::invalid_argument("trajectories: " + std::to_string(poses.rows()) + " poses are no whole number of " +
                                std::to_string(t) + "-pose trajectories");
  validate_interval(dt, "interval");
  const Eigen::Index k = poses.rows() / t;
  for (Eigen::Index i = 0; i < k; ++i)
    validate_poses(poses.middleRows(i * t, t), ("trajectories[" + std::to_string(i) + "]").c_str());
  constexpr std::size_t nc = kRowColumns.size();
  parallel_for(static_cast<std::size_t>(k), batch_threads(num_threads), [&](std::size_t i) {
    const Result r = scene.score(poses.middleRows(static_cast<Eigen::Index>(i) * t, t), dt);
    const double v[nc] = {r.nc, r.dac, r.ddc, r.tlc, r.ep, r.ttc, r.lk, r.hc, r.comfort, r.multiplicative_prod,
                          r.pdm_score, r.score, r.progress_raw};
    std::copy(v, v + nc, out + i * nc);
  });
}

std::vector<Result> score_each(const std::vector<const PreparedScene*>& scenes,
                               const std::vector<Eigen::Map<const PoseMatrix>>& trajectories, double dt,
                               int num_threads) {
  if (scenes.size() != trajectories.size())
    throw std::invalid_argument(std::to_string(scenes.size()) + " scenes but " + std::to_string(trajectories.size()) +
                                " trajectories: one trajectory per scene is required");
  validate_interval(dt, "interval");
  for (std::size_t i = 0; i < scenes.size(); ++i) {
    if (!scenes[i]) throw std::invalid_argument("scenes[" + std::to_string(i) + "] is None");
    validate_poses(trajectories[i], ("trajectories[" + std::to_string(i) + "]").c_str());
  }
  std::vector<Result> results(scenes.size());
  parallel_for(scenes.size(), batch_threads(num_threads),
               [&](std::size_t i) { results[i] = scenes[i]->score(trajectories[i], dt); });
  return results;
}

}  // namespace mojito::scoring
