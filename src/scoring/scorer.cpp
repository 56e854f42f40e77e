#include "scoring/scorer.hpp"

#include <stdexcept>
#include <utility>

namespace mojito::scoring {

PreparedScene::PreparedScene(std::shared_ptr<const Scene> scene, Version version, IndexOptions index)
    : scene_(std::move(scene)), version_(version) {
  init(index);
  evaluate_references(nullptr, nullptr);
}

PreparedScene::PreparedScene(std::shared_ptr<const Scene> scene, Version version, IndexOptions index,
                             const PosesRef& poses, double dt, Result& first)
    : scene_(std::move(scene)), version_(version) {
  validate_poses(poses, "trajectory");
  validate_interval(dt, "interval");
  init(index);
  Trajectory states = simulate_poses(poses, dt);
  ProposalMetrics a;
  evaluate_references(&states, &a);
  first = finish(std::move(states), a);
}

void PreparedScene::init(IndexOptions index) {
  if (!scene_) throw std::invalid_argument("PreparedScene: no scene");
  const Scene& sc = *scene_;
  validate_scene(sc, version_);
  if (index.region == MapIndex::Region::kMap) validate_index_cells(index.cells);
  obs_ = Observations(sc, version_);
  // v1 only projects onto the centerline (progress); the distance grid serves v2's lane keeping
  centerline_ = Polyline(sc.centerline, version_ == Version::V2);

  // PDM-Closed reference, re-simulated from the initial state (pitfall 13)
  const auto query = query_times_us(sc.t0_us);
  pdm_sim_ = simulate(interpolate_states(sc.pdm_states, sc.pdm_times_us, query), sc.ego);
  validate_simulated(pdm_sim_, "pdm_states");
  // v2 human filter: the logged human future, simulated (scored below, without history)
  has_human_ = version_ == Version::V2 && sc.original && sc.human_poses.rows() > 0;
  if (has_human_) {
    std::vector<State> knots;
    std::vector<std::int64_t> knot_us;
    reference_knots(sc.ego, sc.t0_us, sc.human_poses, sc.human_interval, knots, knot_us);
    human_sim_ = simulate(interpolate_states(knots, knot_us, query), sc.ego);
    validate_simulated(human_sim_, "human_trajectory");
  }
  map_ = MapIndex(sc, version_, index.region, index.cells);

  // v2 history for HC: arange(start, end, 0.1 s) without its last element (t-0.1 s missing, pitfall 7); the
  // span is bounded by validate_scene, so are the samples
  if (version_ == Version::V2 && sc.past_states.size() >= 2) {
    const std::int64_t start = sc.past_times_us.front(), end = sc.past_times_us.back();
    std::vector<std::int64_t> times;
    for (std::int64_t t = start; t < end; t += 100000) times.push_back(t);
    if (!times.empty()) times.pop_back();
    if (!times.empty()) history_ = interpolate_states(sc.past_states, sc.past_times_us, times);
  }
  const int comfort_n = kNumSteps + (version_ == Version::V2 ? static_cast<int>(history_.size()) : 0);
  kernels_ = comfort_kernels(comfort_n, version_);
}

void PreparedScene::evaluate_references(const Trajectory* proposal, ProposalMetrics* proposal_metrics) {
  // the states of the reference, the human (v2) and the proposal (if any) in one list: one map pass gives
  // all their ego-area flags (a state's flags depend on that state only)
  const std::size_t np = pdm_sim_.size(), nh = has_human_ ? human_sim_.size() : 0;
  const std::size_t na = proposal ? proposal->size() : 0;
  std::vector<EgoCoords> coords(np + nh + na);
  std::vector<AABB> boxes(np + nh + na);
  ego_footprints(pdm_sim_, coords.data(), boxes.data());
  if (nh > 0) ego_footprints(human_sim_, coords.data() + np, boxes.data() + np);
  if (na > 0) ego_footprints(*proposal, coords.data() + np + nh, boxes.data() + np + nh);
  EgoAreas all;
  map_.areas(coords, all);
  // the reference needs NC, DAC, DDC, TLC and progress; the human of the v2 filter everything but comfort
  pdm_metrics_ = evaluate_metrics({pdm_sim_, coords.data(), boxes.data(), all.part(0)}, false, kMultipliers);
  if (has_human_)
    human_metrics_ = evaluate_metrics({human_sim_, coords.data() + np, boxes.data() + np, all.part(np)}, false,
                                      kMultipliers | kTtc | kLaneKeeping);
  if (proposal)
    *proposal_metrics = evaluate_metrics(
        {*proposal, coords.data() + np + nh, boxes.data() + np + nh, all.part(np + nh)}, true, kAll);
}

ProposalMetrics PreparedScene::evaluate(const Trajectory& states, bool history, unsigned needs) const {
  const std::size_t n = states.size();
  std::vector<EgoCoords> coords(n);
  std::vector<AABB> boxes(n);
  ego_footprints(states, coords.data(), boxes.data());
  EgoAreas flags;
  map_.areas(coords, flags);
  return evaluate_metrics({states, coords.data(), boxes.data(), flags.part(0)}, history, needs);
}

ProposalMetrics PreparedScene::evaluate_metrics(const EgoTrajectory& ego, bool history, unsigned needs) const {
  ProposalMetrics m;
  const StepMetric nc = no_at_fault_collisions(ego, obs_);
  m.nc = nc.value, m.first_collision = nc.first_step;
  m.dac = drivable_area_compliance(ego);
  m.ddc = driving_direction_compliance(ego, version_);
  if (version_ == Version::V2) m.tlc = traffic_light_compliance(ego, obs_);
  m.progress_raw = progress_raw(ego, centerline_);
  if (needs & kTtc) {
    const StepMetric ttc = time_to_collision(ego, obs_, map_, version_);
    m.ttc = ttc.value, m.first_ttc = ttc.first_step;
  }
  if (version_ == Version::V2 && (needs & kLaneKeeping)) m.lk = lane_keeping(ego, centerline_);
  if (!(needs & kComfort)) return m;
  const Trajectory& states = ego.states;
  const int n = ego.size();
  if (version_ == Version::V1) {  // comfort (§5.6)
    m.comfort = kernels_->n == n ? comfort(states, *kernels_) : comfort(states, *comfort_kernels(n, Version::V1));
  } else if (history && !history_.empty()) {  // history comfort (§6.6)
    Trajectory padded(history_);
    padded.insert(padded.end(), states.begin(), states.end());
    const int np = static_cast<int>(padded.size());
    m.hc = kernels_->n == np ? comfort(padded, *kernels_) : comfort(padded, *comfort_kernels(np, Version::V2));
  }
  return m;
}

Trajectory PreparedScene::simulate_poses(const PosesRef& poses, double dt) const {
  const Scene& sc = *scene_;
  std::vector<State> knots;
  std::vector<std::int64_t> knot_us;
  reference_knots(sc.ego, sc.t0_us, poses, dt, knots, knot_us);
  Trajectory states = simulate(interpolate_states(knots, knot_us, query_times_us(sc.t0_us)), sc.ego);
  validate_simulated(states, "trajectory");
  return states;
}

Result PreparedScene::score(const PosesRef& poses, double dt) const {
  validate_poses(poses, "trajectory");
  validate_interval(dt, "interval");
  Trajectory states = simulate_poses(poses, dt);
  const ProposalMetrics a = evaluate(states, true);
  return finish(std::move(states), a);
}

Result PreparedScene::finish(Trajectory states, const ProposalMetrics& a) const {
  return aggregate(version_, a, pdm_metrics_, has_human_ ? &human_metrics_ : nullptr, std::move(states));
}

}  // namespace mojito::scoring
