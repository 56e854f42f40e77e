#include "scoring/scorer.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "scoring/savgol.hpp"

namespace mojito::scoring {
namespace {

constexpr double kPi = 3.14159265358979311600;

// PDMScorerConfig (v1.1 default_scoring_parameters.yaml, v2.2 pdm_scorer.yaml)
constexpr double kStoppedSpeed = 5e-3;         // TTC
constexpr double kCollisionStopped = 5e-2;     // nuPlan collision typing
constexpr double kProgressThreshold = 5.0;     // m
constexpr double kDdcCompliance = 2.0, kDdcViolation = 6.0;
constexpr int kDdcHorizon = 10;                // int(1.0 / 0.1)
constexpr double kLaneDeviation = 0.5;
constexpr int kLaneSteps = 20;                 // ceil(2.0 / 0.1)
constexpr int kTtcOffsets[4] = {0, 3, 6, 9};

// comfort bounds (pdm_comfort_metrics.py)
constexpr double kMaxAbsMagJerk = 8.37, kMaxAbsLatAccel = 4.89, kMaxLonAccel = 2.40, kMinLonAccel = -4.05;
constexpr double kMaxAbsYawAccel = 1.93, kMaxAbsLonJerk = 4.13, kMaxAbsYawRate = 0.95;
// extended comfort thresholds
constexpr double kEcAccel = 0.7, kEcJerk = 0.5, kEcYawRate = 0.1, kEcYawAccel = 0.1;

bool is_agent_type(int t) {
  return t == object_type::VEHICLE || t == object_type::PEDESTRIAN || t == object_type::BICYCLE ||
         t == object_type::EGO;
}

/// nuPlan idm utils: |angle| in degrees between the ego heading and the direction to the agent (NaN if
/// the points coincide, which makes both tests false).
double relative_angle_deg(const State& ego, const Vec2& agent) {
  const double dx = agent.x - ego[X], dy = agent.y - ego[Y];
  const double norm = std::sqrt(dx * dx + dy * dy);
  const double dot = std::cos(ego[HEADING]) * (dx / norm) + std::sin(ego[HEADING]) * (dy / norm);
  return std::fabs(std::acos(dot) * (180.0 / kPi));
}
bool is_ahead(const State& ego, const Vec2& agent) { return relative_angle_deg(ego, agent) < 30.0; }
bool is_behind(const State& ego, const Vec2& agent) { return relative_angle_deg(ego, agent) > 150.0; }

/// Ego corners FL, RL, RR, FR and centre of a rear-axle state (G1).
std::array<Vec2, 5> ego_coords(const State& s) {
  const double c = std::cos(s[HEADING]), sn = std::sin(s[HEADING]);
  const double d = Vehicle::rear_axle_to_center();
  const Vec2 ctr{s[X] + d * c, s[Y] + d * sn};
  const double hl = Vehicle::half_length(), hw = Vehicle::half_width();
  auto at = [&](double lon, double lat) { return Vec2{ctr.x + lon * c - lat * sn, ctr.y + lon * sn + lat * c}; };
  return {at(hl, hw), at(-hl, hw), at(-hl, -hw), at(hl, -hw), ctr};
}

AABB box_of(const Vec2* v, std::size_t n) {
  // the same min / max as AABB::expand, in locals (the compiler cannot keep a struct's members in registers
  // across the loop's loads); with SSE2 x and y in one register: min_pd(v, lo) is v < lo ? v : lo and
  // max_pd(v, hi) is v > hi ? v : hi, lane for lane the std::min(lo, v) / std::max(hi, v) of the scalar loop
  AABB b;
#if defined(__SSE2__)
  static_assert(sizeof(Vec2) == 2 * sizeof(double), "Vec2 must be two packed doubles");
  __m128d lo = _mm_set_pd(b.min_y, b.min_x), hi = _mm_set_pd(b.max_y, b.max_x);
  for (std::size_t i = 0; i < n; ++i) {
    const __m128d p = _mm_loadu_pd(&v[i].x);
    lo = _mm_min_pd(p, lo);
    hi = _mm_max_pd(p, hi);
  }
  alignas(16) double l[2], h[2];
  _mm_store_pd(l, lo);
  _mm_store_pd(h, hi);
  b.min_x = l[0], b.min_y = l[1], b.max_x = h[0], b.max_y = h[1];
#else
  double x0 = b.min_x, y0 = b.min_y, x1 = b.max_x, y1 = b.max_y;
  for (std::size_t i = 0; i < n; ++i) {
    x0 = std::min(x0, v[i].x), y0 = std::min(y0, v[i].y);
    x1 = std::max(x1, v[i].x), y1 = std::max(y1, v[i].y);
  }
  b.min_x = x0, b.min_y = y0, b.max_x = x1, b.max_y = y1;
#endif
  return b;
}

/// numpy pairwise sum (as np.sum over a short contiguous slice).
double np_sum(const double* a, int n) {
  if (n < 8) {
    double r = 0.0;
    for (int i = 0; i < n; ++i) r += a[i];
    return r;
  }
  double r[8];
  for (int j = 0; j < 8; ++j) r[j] = a[j];
  int i = 8;
  for (; i < n - (n % 8); i += 8)
    for (int j = 0; j < 8; ++j) r[j] += a[i + j];
  double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
  for (; i < n; ++i) res += a[i];
  return res;
}

std::vector<double> unwrap_headings(const Trajectory& s) {
  // pdm_comfort_metrics._phase_unwrap: headings - 2π·cumsum(round(diff / 2π))
  const double two_pi = 2.0 * kPi;
  std::vector<double> out(s.size());
  double adj = 0.0;
  out[0] = s[0][HEADING];
  for (std::size_t i = 1; i < s.size(); ++i) {
    adj += std::nearbyint((s[i][HEADING] - s[i - 1][HEADING]) / two_pi);
    out[i] = s[i][HEADING] - two_pi * adj;
  }
  return out;
}

double mean_dt(int n) {
  // np.diff(arange(n) * 0.1).mean()
  std::vector<double> d(n - 1);
  for (int i = 0; i + 1 < n; ++i) d[i] = (i + 1) * 0.1 - i * 0.1;
  return np_sum(d.data(), n - 1) / (n - 1);
}

std::vector<double> filtered(const SavgolFilter& f, const std::vector<double>& x) {
  std::vector<double> y(x.size());
  f.apply(x.data(), y.data(), static_cast<int>(x.size()));
  for (double& v : y) v = round8(v);
  return y;
}

bool within(const std::vector<double>& v, double lo, double hi) {
  for (double x : v)
    if (!(x > lo && x < hi)) return false;
  return true;
}

}  // namespace

PolygonView PolygonSet::view(std::size_t p) const {
  PolygonView v;
  v.xy = xy.data();
  v.ring_start = ring_start.data();
  v.first_ring = poly_ring_start[p];
  v.end_ring = poly_ring_start[p + 1];
  const std::int64_t r = v.first_ring;
  v.box = box_of(xy.data() + ring_start[r], static_cast<std::size_t>(ring_start[r + 1] - ring_start[r]));
  return v;
}

// ------------------------------------------------------------------------------------------------------
// comfort
// ------------------------------------------------------------------------------------------------------

ComfortKernels::ComfortKernels(int n_, Version v)
    : n(n_),
      version(v),
      dx(mean_dt(n_)),
      whole(n_, 2, 0, 1.0),
      whole_deriv(n_, 2, 1, dx),
      acc8(std::min(8, n_), 2, 0, 1.0),
      jerk15(std::min(15, n_), 2, 1, dx),
      yaw_acc(std::min(5, n_), 3, 2, dx),
      yaw_acc2(std::min(5, n_), 2, 2, dx),
      yaw_rate(std::min(5, n_), 2, 1, dx) {}

std::shared_ptr<const ComfortKernels> comfort_kernels(int n, Version version) {
  auto make = [](int len, Version v) { return std::make_shared<const ComfortKernels>(len, v); };
  if (version == Version::V1 && n == kNumSteps) {
    static const auto v1_41 = make(kNumSteps, Version::V1);
    return v1_41;
  }
  if (version == Version::V2) {
    if (n == kNumSteps + 14) {
      static const auto v2_55 = make(kNumSteps + 14, Version::V2);
      return v2_55;
    }
    if (n == kNumSteps + 15) {
      static const auto v2_56 = make(kNumSteps + 15, Version::V2);
      return v2_56;
    }
    if (n == kNumSteps - 5) {
      static const auto ec_36 = make(kNumSteps - 5, Version::V2);
      return ec_36;
    }
  }
  return make(n, version);
}

std::array<bool, 6> comfort_checks(const Trajectory& s, Version version) {
  return comfort_checks(s, *comfort_kernels(static_cast<int>(s.size()), version));
}

std::array<bool, 6> comfort_checks(const Trajectory& s, const ComfortKernels& k) {
  const int n = static_cast<int>(s.size());
  if (n != k.n) throw std::invalid_argument("comfort kernels built for another series length");
  std::vector<double> ax(n), ay(n), mag(n);
  for (int i = 0; i < n; ++i) {
    ax[i] = s[i][AX];
    ay[i] = s[i][AY];
    mag[i] = std::hypot(s[i][AX], s[i][AY]);
  }
  const std::vector<double> heading = unwrap_headings(s);
  std::array<bool, 6> ok{};
  if (k.version == Version::V1) {
    // v1.1: accelerations smoothed over the whole series; jerk = window-8 accel, then window-n derivative
    ok[0] = within(filtered(k.whole, ax), kMinLonAccel, kMaxLonAccel);
    ok[1] = within(filtered(k.whole, ay), -kMaxAbsLatAccel, kMaxAbsLatAccel);
    ok[2] = within(filtered(k.whole_deriv, filtered(k.acc8, mag)), -kMaxAbsMagJerk, kMaxAbsMagJerk);
    ok[3] = within(filtered(k.whole_deriv, filtered(k.acc8, ax)), -kMaxAbsLonJerk, kMaxAbsLonJerk);
  } else {
    // centre accelerations (nuPlan shift: x gains d·ω² + d·α, y unchanged); jerk magnitude stays rear-axle
    const double d = Vehicle::rear_axle_to_center();
    std::vector<double> cax(n);
    for (int i = 0; i < n; ++i) {
      const double w = s[i][YAW_RATE];
      cax[i] = s[i][AX] + (d * (w * w) + d * s[i][YAW_ACCEL]);
    }
    ok[0] = within(filtered(k.acc8, cax), kMinLonAccel, kMaxLonAccel);
    ok[1] = within(filtered(k.acc8, ay), -kMaxAbsLatAccel, kMaxAbsLatAccel);
    ok[2] = within(filtered(k.jerk15, filtered(k.acc8, mag)), -kMaxAbsMagJerk, kMaxAbsMagJerk);
    ok[3] = within(filtered(k.jerk15, filtered(k.acc8, cax)), -kMaxAbsLonJerk, kMaxAbsLonJerk);
  }
  ok[4] = within(filtered(k.yaw_acc, heading), -kMaxAbsYawAccel, kMaxAbsYawAccel);
  ok[5] = within(filtered(k.yaw_rate, heading), -kMaxAbsYawRate, kMaxAbsYawRate);
  return ok;
}

double extended_comfort(const Trajectory& now, const Trajectory& prev, double dt_s) {
  if (!(dt_s > 0.0 && dt_s < 0.55))
    throw std::invalid_argument("extended comfort: the previous frame must be 0 < dt < 0.55 s earlier");
  const int shift = static_cast<int>(std::nearbyint(dt_s / 0.1));
  const int n = static_cast<int>(std::min(now.size(), prev.size()));
  const int m = n - shift;
  if (m < 8) throw std::invalid_argument("extended comfort: overlap too short");
  const auto kernels = comfort_kernels(m, Version::V2);
  const ComfortKernels& k = *kernels;
  auto features = [&](const Trajectory& s, int off) {
    Trajectory part(s.begin() + off, s.begin() + off + m);
    std::vector<double> mag(m);
    for (int i = 0; i < m; ++i) mag[i] = std::hypot(part[i][AX], part[i][AY]);
    const std::vector<double> h = unwrap_headings(part);
    std::array<std::vector<double>, 4> f;
    f[0] = filtered(k.acc8, mag);
    f[1] = filtered(k.jerk15, f[0]);
    f[2] = filtered(k.yaw_rate, h);
    f[3] = filtered(k.yaw_acc2, h);
    return f;
  };
  const auto a = features(now, 0);
  const auto b = features(prev, shift);
  const double thresholds[4] = {kEcAccel, kEcJerk, kEcYawRate, kEcYawAccel};
  for (int k = 0; k < 4; ++k) {
    std::vector<double> sq(m);
    for (int i = 0; i < m; ++i) {
      const double diff = a[k][i] - b[k][i];
      sq[i] = diff * diff;
    }
    const double rms = std::sqrt(np_sum(sq.data(), m) / m);
    if (!(rms <= thresholds[k])) return 0.0;
  }
  return 1.0;
}

// ------------------------------------------------------------------------------------------------------
// prepared scene
// ------------------------------------------------------------------------------------------------------

/// Per state of a proposal: the ego-area flags of §5.1 from its corners and centre.
struct PreparedScene::AreaFlags {
  const std::uint8_t *multiple, *nondrivable, *oncoming, *centre_in_inter;
};

struct PreparedScene::EgoAreas {
  std::vector<std::uint8_t> multiple, nondrivable, oncoming, centre_in_inter;
  void reset(std::size_t n) {
    multiple.assign(n, 0), nondrivable.assign(n, 0), oncoming.assign(n, 0), centre_in_inter.assign(n, 0);
  }
  /// The flags of the states from `first` on.
  AreaFlags part(std::size_t first) const {
    return {multiple.data() + first, nondrivable.data() + first, oncoming.data() + first, centre_in_inter.data() + first};
  }
};

PreparedScene::PreparedScene(Scene scene, Version version, int index_cells, IndexRegion region)
    : scene_(std::move(scene)), version_(version) {
  init(index_cells, region);
  evaluate_references(nullptr, nullptr);
}

PreparedScene::PreparedScene(Scene scene, Version version, int index_cells, IndexRegion region,
                             const std::vector<std::array<double, 3>>& poses, double dt, Result& first)
    : scene_(std::move(scene)), version_(version) {
  if (poses.empty()) throw std::invalid_argument("trajectory has no poses");
  init(index_cells, region);
  Trajectory states = simulate_poses(poses, dt);
  ProposalMetrics a;
  evaluate_references(&states, &a);
  first = finish(std::move(states), a);
}

void PreparedScene::evaluate_references(const Trajectory* proposal, ProposalMetrics* proposal_metrics) {
  // the states of the reference, the human (v2) and the proposal (if any) in one list: one map pass gives
  // all their ego-area flags (a state's flags depend on that state only)
  const std::size_t np = pdm_sim_.size(), nh = has_human_ ? human_sim_.size() : 0;
  const std::size_t na = proposal ? proposal->size() : 0;
  std::vector<std::array<Vec2, 5>> coords(np + nh + na);
  std::vector<AABB> boxes(np + nh + na);
  ego_geometry(pdm_sim_, coords.data(), boxes.data());
  if (nh > 0) ego_geometry(human_sim_, coords.data() + np, boxes.data() + np);
  if (na > 0) ego_geometry(*proposal, coords.data() + np + nh, boxes.data() + np + nh);
  EgoAreas all;
  areas(coords, all);
  // the reference needs NC, DAC, DDC, TLC and progress; the human of the v2 filter everything but comfort
  pdm_metrics_ = evaluate_rules(pdm_sim_, coords.data(), boxes.data(), all.part(0), false, kMultipliers);
  if (has_human_)
    human_metrics_ = evaluate_rules(human_sim_, coords.data() + np, boxes.data() + np, all.part(np), false,
                                    kMultipliers | kTtc | kLaneKeeping);
  if (proposal)
    *proposal_metrics = evaluate_rules(*proposal, coords.data() + np + nh, boxes.data() + np + nh,
                                       all.part(np + nh), true, kAll);
}

void PreparedScene::init(int index_cells, IndexRegion region) {
  const Scene& sc = scene_;
  if (sc.num_steps < kNumSteps) throw std::invalid_argument("scene needs at least 41 observation steps");
  if (static_cast<int>(sc.step_box_start.size()) != sc.num_steps + 1 ||
      static_cast<int>(sc.step_red_start.size()) != sc.num_steps + 1)
    throw std::invalid_argument("scene step offsets do not match num_steps");
  const std::size_t nb = sc.box_track.size();
  box_aabb_.resize(nb);
  for (std::size_t i = 0; i < nb; ++i) {
    box_aabb_[i] = box_of(sc.box_corners[i].data(), 4);
  }
  track_removed_.assign(sc.track_type.size(), 0);
  if (version_ == Version::V2) {
    // LogReplayTrafficAgents: drop every track whose t0 box intersects the initial ego footprint
    const auto ego = ego_coords(sc.ego);
    const AABB eb = box_of(ego.data(), 4);
    for (std::int64_t i = sc.step_box_start[0]; i < sc.step_box_start[1]; ++i)
      if (intersects(ego.data(), 4, eb, sc.box_corners[i].data(), 4, box_aabb_[i]))
        track_removed_[sc.box_track[i]] = 1;
  }
  // v1 only projects onto the centerline (progress); the distance grid serves v2's lane keeping
  centerline_ = Polyline(sc.centerline, version_ == Version::V2);

  // PDM-Closed reference, re-simulated from the initial state (pitfall 13)
  const auto query = query_times_us(sc.t0_us);
  pdm_sim_ = simulate(interpolate_states(sc.pdm_states, sc.pdm_times_us, query), sc.ego);
  // v2 human filter: the logged human future, simulated (scored below, without history)
  has_human_ = version_ == Version::V2 && sc.original && !sc.human_poses.empty();
  if (has_human_) {
    std::vector<State> knots;
    std::vector<std::int64_t> knot_us;
    reference_knots(sc.ego, sc.t0_us, sc.human_poses, sc.human_interval, knots, knot_us);
    human_sim_ = simulate(interpolate_states(knots, knot_us, query), sc.ego);
  }
  build_index(region == IndexRegion::kMap ? std::clamp(index_cells, 1, 1024) : 0);

  // v2 history for HC: arange(start, end, 0.1 s) without its last element (t-0.1 s missing, pitfall 7)
  if (version_ == Version::V2 && sc.past_states.size() >= 2) {
    const std::int64_t start = sc.past_times_us.front(), end = sc.past_times_us.back();
    std::vector<std::int64_t> times;
    for (std::int64_t t = start; t < end; t += 100000) times.push_back(t);
    if (!times.empty()) times.pop_back();
    if (!times.empty()) history_ = interpolate_states(sc.past_states, sc.past_times_us, times);
  }
  const int comfort_n = kNumSteps + (version_ == Version::V2 ? static_cast<int>(history_.size()) : 0);
  if (comfort_n >= 8) kernels_ = comfort_kernels(comfort_n, version_);
}

void PreparedScene::build_index(int index_cells) {
  const Scene& sc = scene_;
  const std::size_t np = sc.map.size();
  std::vector<PolygonView> views(np);
  AABB all;
  for (std::size_t p = 0; p < np; ++p) {
    views[p] = sc.map.view(p);
    all.expand({views[p].box.min_x, views[p].box.min_y});
    all.expand({views[p].box.max_x, views[p].box.max_y});
    if (sc.map_layer[p] == layer::INTERSECTION) intersection_polys_.push_back(static_cast<int>(p));
  }
  red_views_.resize(sc.red_lights.size());
  for (std::size_t p = 0; p < red_views_.size(); ++p) red_views_[p] = sc.red_lights.view(p);
  // Classified uniform grid over the whole map (none if index_cells = 0): for every polygon, the cells its
  // boundary may touch (edge boxes, padded) need the exact test; every other cell of its box is wholly
  // inside or wholly outside (a closed cell that no edge touches cannot contain boundary points), decided
  // once with the exact test at the cell centre. Most point queries then answer without visiting an edge.
  // Points outside the grid take the exact test against every polygon.
  map_index_.resize(np);
  const AABB& g = all;
  if (np == 0 || index_cells <= 0) {  // no grid: evaluate() walks the polygons' edges
    for (std::size_t p = 0; p < np; ++p) map_index_[p] = IndexedPolygon::unbanded(views[p]);
    return;
  }
  const double w = std::max(g.max_x - g.min_x, 1e-6), h = std::max(g.max_y - g.min_y, 1e-6);
  grid_cell_ = std::max(w, h) / index_cells;
  grid_cell_ = std::max(grid_cell_, 0.25);
  grid_nx_ = std::max(1, static_cast<int>(std::ceil(w / grid_cell_)));
  grid_ny_ = std::max(1, static_cast<int>(std::ceil(h / grid_cell_)));
  grid_x0_ = g.min_x;
  grid_y0_ = g.min_y;
  // pad edge boxes far beyond the rounding of the cell-index arithmetic (ulp of the coordinates)
  const double extent = std::max({1.0, std::fabs(all.min_x), std::fabs(all.max_x), std::fabs(all.min_y), std::fabs(all.max_y)});
  const double pad = 1e-9 * extent + 1e-9;
  // the grid's closed extent (its last cells may reach past the region), padded: a polygon or edge whose
  // box misses it touches no cell
  AABB ext;
  ext.expand({grid_x0_ - pad, grid_y0_ - pad});
  ext.expand({grid_x0_ + grid_nx_ * grid_cell_ + pad, grid_y0_ + grid_ny_ * grid_cell_ + pad});
  // clamp(floor(t)) as clamp(truncate(t)): they differ only for t < 0, where both clamp to 0 (and the
  // truncation is no libm call on x86-64 without SSE4.1)
  auto cx_of = [&](double x) { return std::clamp(static_cast<int>((x - grid_x0_) / grid_cell_), 0, grid_nx_ - 1); };
  auto cy_of = [&](double y) { return std::clamp(static_cast<int>((y - grid_y0_) / grid_cell_), 0, grid_ny_ - 1); };
  // one pass collecting (cell, entry) pairs, then a counting sort into one CSR array
  const std::size_t ncells = static_cast<std::size_t>(grid_nx_) * grid_ny_;
  std::vector<std::pair<std::uint32_t, std::int32_t>> entries;
  std::vector<std::uint8_t> state;  // per cell of the polygon's box: 0 unknown, 1 boundary
  for (std::size_t p = 0; p < np; ++p) {
    const AABB& b = views[p].box;
    if (!(b.max_x >= ext.min_x && b.min_x <= ext.max_x && b.max_y >= ext.min_y && b.min_y <= ext.max_y)) {
      map_index_[p] = IndexedPolygon::unbanded(views[p]);  // never in a cell: full scans only
      continue;
    }
    map_index_[p] = IndexedPolygon(views[p], ext.min_y, ext.max_y);  // bands where grid cells need them
    const int x0 = cx_of(b.min_x - pad), x1 = cx_of(b.max_x + pad), y0 = cy_of(b.min_y - pad), y1 = cy_of(b.max_y + pad);
    const int bw = x1 - x0 + 1, bh = y1 - y0 + 1;
    state.assign(static_cast<std::size_t>(bw) * bh, 0);
    const PolygonView& v = views[p];
    v.for_each_edge([&](const Vec2& a, const Vec2& c, int) {
      const double lx = std::min(a.x, c.x) - pad, hx = std::max(a.x, c.x) + pad;
      const double ly = std::min(a.y, c.y) - pad, hy = std::max(a.y, c.y) + pad;
      if (!(hx >= ext.min_x && lx <= ext.max_x && hy >= ext.min_y && ly <= ext.max_y)) return;
      const int ex0 = cx_of(lx), ex1 = cx_of(hx), ey0 = cy_of(ly), ey1 = cy_of(hy);
      for (int gy = ey0; gy <= ey1; ++gy)
        for (int gx = ex0; gx <= ex1; ++gx) state[static_cast<std::size_t>(gy - y0) * bw + (gx - x0)] = 1;
    });
    // classify the non-boundary cells; a run of them shares one state, taken from the cell below when that
    // one is a non-boundary cell too (their shared side touches no edge), else from one exact test
    constexpr std::uint8_t kBoundary = 1, kOutside = 2, kInside = 3;
    const std::int32_t id = static_cast<std::int32_t>(p);
    for (int gy = y0; gy <= y1; ++gy) {
      std::uint8_t run = 0;  // state of the current run of non-boundary cells (0: not yet known)
      std::uint8_t* row = state.data() + static_cast<std::size_t>(gy - y0) * bw;
      const std::uint8_t* below = gy > y0 ? row - bw : nullptr;
      for (int gx = x0; gx <= x1; ++gx) {
        const auto cell = static_cast<std::uint32_t>(static_cast<std::size_t>(gy) * grid_nx_ + gx);
        std::uint8_t& st = row[gx - x0];
        if (st == kBoundary) {
          entries.emplace_back(cell, id);  // boundary: exact test
          run = 0;
          continue;
        }
        if (run == 0) {
          const std::uint8_t b = below ? below[gx - x0] : 0;
          if (b == kOutside || b == kInside) {
            run = b;
          } else {
            const Vec2 centre{grid_x0_ + (gx + 0.5) * grid_cell_, grid_y0_ + (gy + 0.5) * grid_cell_};
            run = map_index_[p].locate(centre) > 0 ? kInside : kOutside;
          }
        }
        st = run;
        if (run == kInside) entries.emplace_back(cell, ~id);  // wholly inside
      }
    }
  }
  grid_start_.assign(ncells + 1, 0);
  for (const auto& e : entries) ++grid_start_[e.first + 1];
  for (std::size_t c = 0; c < ncells; ++c) grid_start_[c + 1] += grid_start_[c];
  grid_items_.resize(entries.size());
  std::vector<std::int64_t> fill(grid_start_.begin(), grid_start_.end() - 1);
  for (const auto& e : entries) grid_items_[static_cast<std::size_t>(fill[e.first]++)] = e.second;
}

/// hits = the map polygons strictly containing p (classified grid, exact test in boundary cells).
void PreparedScene::point_hits(const Vec2& p, std::vector<int>& hits) const {
  hits.clear();
  const double fx = (p.x - grid_x0_) / grid_cell_, fy = (p.y - grid_y0_) / grid_cell_;  // floor = truncation >= 0
  if (!(fx >= 0.0 && fy >= 0.0 && fx < grid_nx_ && fy < grid_ny_)) {
    // outside the grid (or no grid): the exact test against every polygon (its box test first)
    for (std::size_t poly = 0; poly < map_index_.size(); ++poly)
      if (map_index_[poly].contains_strict(p)) hits.push_back(static_cast<int>(poly));
    return;
  }
  const std::size_t c = static_cast<std::size_t>(fy) * grid_nx_ + static_cast<std::size_t>(fx);
  for (std::int64_t i = grid_start_[c]; i < grid_start_[c + 1]; ++i) {
    const int item = grid_items_[i];
    if (item < 0) hits.push_back(~item);
    else if (map_index_[item].contains_strict(p)) hits.push_back(item);
  }
}

bool PreparedScene::in_intersection(const Vec2& p) const {
  for (int poly : intersection_polys_)
    if (map_index_[poly].contains_strict(p)) return true;
  return false;
}

/// The ego-area flags of every state: by the map grid, or by one pass over the map polygons.
void PreparedScene::areas(const std::vector<std::array<Vec2, 5>>& coords, EgoAreas& out) const {
  if (grid_nx_ > 0) areas_by_grid(coords, out);
  else areas_by_polygon(coords, out);
}

void PreparedScene::areas_by_grid(const std::vector<std::array<Vec2, 5>>& coords, EgoAreas& out) const {
  const Scene& sc = scene_;
  const int n = static_cast<int>(coords.size());
  out.reset(coords.size());
  std::vector<int> hits, lanes;
  for (int k = 0; k < n; ++k) {
    lanes.clear();
    bool corner_drivable[4] = {false, false, false, false};
    for (int c = 0; c < 4; ++c) {
      point_hits(coords[k][c], hits);
      for (int p : hits) {
        const int l = sc.map_layer[p];
        if (l == layer::LANE || l == layer::LANE_CONNECTOR) lanes.push_back(p);
        if (l == layer::ROADBLOCK || l == layer::INTERSECTION || l == layer::DRIVABLE_AREA || l == layer::CARPARK_AREA)
          corner_drivable[c] = true;
      }
    }
    // lanes holds one entry per (corner, lane) containment: count distinct lanes and any lane with all 4
    std::sort(lanes.begin(), lanes.end());
    int distinct = 0;
    bool single_lane = false;
    for (std::size_t i = 0; i < lanes.size();) {
      std::size_t j = i;
      while (j < lanes.size() && lanes[j] == lanes[i]) ++j;
      ++distinct;
      if (j - i == 4) single_lane = true;
      i = j;
    }
    out.multiple[k] = distinct > 1 && !single_lane;
    out.nondrivable[k] = !(corner_drivable[0] && corner_drivable[1] && corner_drivable[2] && corner_drivable[3]);
    point_hits(coords[k][4], hits);
    bool on_route = false, inter = false;
    for (int p : hits) {
      on_route = on_route || sc.map_on_route[p];
      inter = inter || sc.map_layer[p] == layer::INTERSECTION;  // = in_intersection(centre)
    }
    out.oncoming[k] = !on_route;
    out.centre_in_inter[k] = inter;
  }
}

/// The same flags without an index: each map polygon that some rule reads is visited once, its edges walked
/// once for all the query points in its box that the flags still need. A point's strict containment is decided
/// from edge_crossing over the edges whose closed y-range holds the point (every other edge gives 0 for it: the
/// same ring crossing count and boundary test as PolygonView::locate), so the answers equal point_hits'.
///
/// Every flag only ever turns on, so a point stops being tested once its flags are settled: a corner once it
/// is known in a drivable polygon and its state has a lane holding all four corners (then `multiple` is false
/// whatever the other lanes), a centre once it is known on route (and, v2, in an intersection; v1 reads no
/// centre_in_inter). Settled points leave the sorted list in batches.
void PreparedScene::areas_by_polygon(const std::vector<std::array<Vec2, 5>>& coords, EgoAreas& out) const {
  const Scene& sc = scene_;
  const int n = static_cast<int>(coords.size());
  const int q = 5 * n;  // point id 5k + c: corner c < 4 or centre (c = 4) of state k
  out.reset(coords.size());
  struct Point {
    double y, x;
    int id, k;  // id 5k + c
  };
  std::vector<Point> order(static_cast<std::size_t>(q));  // by y (then id)
  for (int k = 0; k < n; ++k)
    for (int c = 0; c < 5; ++c) order[5 * k + c] = {coords[k][c].y, coords[k][c].x, 5 * k + c, k};
  std::sort(order.begin(), order.end(), [](const Point& a, const Point& b) { return a.y < b.y || (a.y == b.y && a.id < b.id); });
  // the closed box of all the points: a polygon whose box misses it holds none of them
  double all_x0 = std::numeric_limits<double>::infinity(), all_x1 = -all_x0;
  for (const Point& pt : order) all_x0 = std::min(all_x0, pt.x), all_x1 = std::max(all_x1, pt.x);
  const double all_y0 = q > 0 ? order.front().y : 0.0, all_y1 = q > 0 ? order.back().y : 0.0;
  const bool need_inter = version_ == Version::V2;  // centre_in_inter: v2's DDC and LK only
  std::vector<std::uint8_t> corner_drivable(static_cast<std::size_t>(q), 0), on_route(n, 0), distinct(n, 0), all4(n, 0);
  std::vector<std::uint8_t> lane_corners(n, 0);
  std::uint8_t* const centre_inter = out.centre_in_inter.data();
  const auto settled = [&](const Point& pt) {
    if (pt.id - 5 * pt.k < 4) return corner_drivable[pt.id] && all4[pt.k];
    return on_route[pt.k] && (!need_inter || centre_inter[pt.k]);
  };
  int newly_settled = 0;        // flags turned on since the list was last compacted
  std::vector<int> cand;        // candidate point ids of one polygon, by y
  std::vector<Vec2> pts;        // their coordinates
  std::vector<int> touched;     // states with a corner in the current lane
  std::vector<std::uint8_t> state;  // bit 0: ring parity, bit 1: on a boundary, bit 2: inside exterior, bit 3: in a hole
  cand.reserve(static_cast<std::size_t>(q)), pts.reserve(static_cast<std::size_t>(q)), state.reserve(static_cast<std::size_t>(q));
  const auto y_less = [](const Point& e, double y) { return e.y < y; };
  std::vector<std::size_t> bucket_start;  // first point of each y bucket (or of a later one)
  for (std::size_t p = 0; p < map_index_.size() && !order.empty(); ++p) {
    const int l = sc.map_layer[p];
    const bool lane = l == layer::LANE || l == layer::LANE_CONNECTOR;
    const bool drivable = l == layer::ROADBLOCK || l == layer::INTERSECTION || l == layer::DRIVABLE_AREA || l == layer::CARPARK_AREA;
    const bool route = sc.map_on_route[p] != 0, inter = need_inter && l == layer::INTERSECTION;
    if (!(lane || drivable || route || inter)) continue;
    const PolygonView& v = map_index_[p].view();
    const AABB& box = v.box;
    if (box.max_x < all_x0 || box.min_x > all_x1 || box.max_y < all_y0 || box.min_y > all_y1) continue;
    // the points in the closed box whose flags this polygon can still change, in y order
    cand.clear(), pts.clear();
    double min_x = std::numeric_limits<double>::infinity();
    for (auto it = std::lower_bound(order.begin(), order.end(), box.min_y, y_less); it != order.end() && it->y <= box.max_y; ++it) {
      if (!(it->x >= box.min_x && it->x <= box.max_x)) continue;
      const bool needed = it->id - 5 * it->k < 4
                              ? (lane ? !all4[it->k] : drivable && !corner_drivable[it->id])
                              : (route && !on_route[it->k]) || (inter && !centre_inter[it->k]);
      if (!needed) continue;
      cand.push_back(it->id), pts.push_back({it->x, it->y});
      min_x = std::min(min_x, it->x);
    }
    if (cand.empty()) continue;
    const std::size_t m = cand.size();
    const double min_y = pts.front().y, max_y = pts.back().y;
    state.assign(m, 0);
    // y buckets of the points, so that an edge finds its first point (y >= its low end) in O(1)
    const int nb = static_cast<int>(std::min<std::size_t>(m, 64));
    const double inv_h = max_y > min_y ? nb / (max_y - min_y) : 0.0;
    const auto bucket_of = [&](double y) {  // y >= min_y
      return std::min(static_cast<int>((y - min_y) * inv_h), nb - 1);
    };
    bucket_start.assign(static_cast<std::size_t>(nb) + 1, m);
    for (std::size_t j = m; j-- > 0;) bucket_start[bucket_of(pts[j].y)] = j;
    for (int b = nb - 1; b >= 0; --b) bucket_start[b] = std::min(bucket_start[b], bucket_start[b + 1]);
    for (std::int64_t r = v.first_ring; r < v.end_ring; ++r) {
      const Vec2* ring = v.ring(r);
      const std::size_t nr = v.ring_size(r);
      for (std::size_t i = 0; i < nr; ++i) {
        const Vec2& a = ring[i];
        const Vec2& b = ring[i + 1 == nr ? 0 : i + 1];
        const double ylo = std::min(a.y, b.y), yhi = std::max(a.y, b.y);
        if (yhi < min_y || ylo > max_y || std::max(a.x, b.x) < min_x) continue;  // 0 for every point
        std::size_t j = ylo <= min_y ? 0 : bucket_start[bucket_of(ylo)];
        while (j < m && pts[j].y < ylo) ++j;
        for (; j < m && pts[j].y <= yhi; ++j) {
          const int c = edge_crossing(a, b, pts[j]);
          if (c < 0) state[j] |= 2;
          else state[j] ^= static_cast<std::uint8_t>(c);
        }
      }
      // fold the ring's parity: the exterior's makes a point inside, a hole's outside
      const std::uint8_t bit = r == v.first_ring ? 4 : 8;
      for (std::uint8_t& st : state) {
        if (st & 1) st = static_cast<std::uint8_t>((st & ~1) | bit);
      }
    }
    touched.clear();
    for (std::size_t j = 0; j < m; ++j) {
      if ((state[j] & 0xE) != 4) continue;  // strictly inside: inside the exterior, on no boundary, in no hole
      const int id = cand[j], k = id / 5, c = id - 5 * k;
      if (c == 4) {
        if (route && !on_route[k]) on_route[k] = 1, ++newly_settled;
        if (inter && !centre_inter[k]) centre_inter[k] = 1, ++newly_settled;
      } else if (lane) {
        if (lane_corners[k]++ == 0) touched.push_back(k);
      } else if (!corner_drivable[id]) {
        corner_drivable[id] = 1, ++newly_settled;
      }
    }
    for (int k : touched) {
      distinct[k] = static_cast<std::uint8_t>(std::min(distinct[k] + 1, 2));
      if (lane_corners[k] == 4) all4[k] = 1, ++newly_settled;
      lane_corners[k] = 0;
    }
    if (newly_settled >= 16) {  // drop the settled points (the order of the others is kept)
      order.erase(std::remove_if(order.begin(), order.end(), settled), order.end());
      newly_settled = 0;
    }
  }
  for (int k = 0; k < n; ++k) {
    out.multiple[k] = distinct[k] > 1 && !all4[k];
    const std::uint8_t* d = corner_drivable.data() + 5 * k;
    out.nondrivable[k] = !(d[0] && d[1] && d[2] && d[3]);
    out.oncoming[k] = !on_route[k];
  }
}

void PreparedScene::ego_geometry(const Trajectory& states, std::array<Vec2, 5>* coords, AABB* boxes) {
  for (std::size_t k = 0; k < states.size(); ++k) {
    coords[k] = ego_coords(states[k]);
    boxes[k] = box_of(coords[k].data(), 4);
  }
}

ProposalMetrics PreparedScene::evaluate(const Trajectory& states, bool history, unsigned needs) const {
  const std::size_t n = states.size();
  std::vector<std::array<Vec2, 5>> coords(n);
  std::vector<AABB> ego_box(n);
  ego_geometry(states, coords.data(), ego_box.data());
  // --- ego areas (§5.1)
  EgoAreas flags;
  areas(coords, flags);
  return evaluate_rules(states, coords.data(), ego_box.data(), flags.part(0), history, needs);
}

ProposalMetrics PreparedScene::evaluate_rules(const Trajectory& states, const std::array<Vec2, 5>* coords,
                                              const AABB* ego_box, const AreaFlags& areas, bool history,
                                              unsigned needs) const {
  const Scene& sc = scene_;
  const int n = static_cast<int>(states.size());
  ProposalMetrics m;
  const std::uint8_t* multiple = areas.multiple;
  const std::uint8_t* nondrivable = areas.nondrivable;
  const std::uint8_t* oncoming = areas.oncoming;
  const std::uint8_t* centre_in_inter = areas.centre_in_inter;

  // --- NC (§5.2)
  {
    std::vector<std::uint8_t> ignored(sc.track_type.size(), 0);
    for (int k = 0; k < n && m.nc > 0.0; ++k) {
      const std::array<Vec2, 5>& e = coords[k];
      for (std::int64_t i = sc.step_box_start[k]; i < sc.step_box_start[k + 1]; ++i) {
        const int t = sc.box_track[i];
        if (track_removed_[t] || ignored[t]) continue;
        if (!intersects(e.data(), 4, ego_box[k], sc.box_corners[i].data(), 4, box_aabb_[i])) continue;
        const State& s = states[k];
        bool at_fault;
        if (std::hypot(s[VX], s[VY]) <= kCollisionStopped) {
          at_fault = false;  // STOPPED_EGO
        } else if (!sc.track_is_agent[t] ||
                   std::hypot(sc.track_velocity[t].x, sc.track_velocity[t].y) <= kCollisionStopped) {
          at_fault = true;  // STOPPED_TRACK
        } else if (is_behind(s, ring_centroid(sc.box_corners[i].data(), 4))) {
          at_fault = false;  // ACTIVE_REAR
        } else if (segment_intersects_polygon(e[0], e[3], sc.box_corners[i].data(), 4)) {
          at_fault = true;  // ACTIVE_FRONT
        } else {
          at_fault = multiple[k] || nondrivable[k];  // ACTIVE_LATERAL
        }
        if (at_fault) {
          const double v = is_agent_type(sc.track_type[t]) ? 0.0 : 0.5;
          if (v < m.nc) m.nc = v;
          if (m.first_collision < 0) m.first_collision = k;
        } else {
          ignored[t] = 1;
        }
      }
    }
  }

  // --- DAC (§5.3)
  for (int k = 0; k < n; ++k)
    if (nondrivable[k]) m.dac = 0.0;

  // --- DDC (§5.7 v1, §6.1 v2)
  {
    std::vector<double> prog(n, 0.0);
    for (int k = 1; k < n; ++k) {
      if (!oncoming[k]) continue;
      if (version_ == Version::V2 && centre_in_inter[k]) continue;
      prog[k] = dist(coords[k][4], coords[k - 1][4]);  // np.linalg.norm: sqrt of the sum of squares
    }
    double worst = -std::numeric_limits<double>::infinity();
    for (int k = 0; k < n; ++k) {
      const int lo = std::max(0, k - kDdcHorizon);
      worst = std::max(worst, np_sum(prog.data() + lo, k + 1 - lo));
    }
    m.ddc = worst < kDdcCompliance ? 1.0 : (worst < kDdcViolation ? 0.5 : 0.0);
  }

  // --- TLC (§6.2, v2)
  if (version_ == Version::V2) {
    for (int k = 0; k < n && m.tlc > 0.0; ++k)
      for (std::int64_t i = sc.step_red_start[k]; i < sc.step_red_start[k + 1]; ++i)
        if (intersects(coords[k].data(), 4, ego_box[k], red_views_[i])) {
          m.tlc = 0.0;
          break;
        }
  }

  // --- progress (§5.5)
  m.progress_raw = std::max(0.0, centerline_.project(coords[n - 1][4]) - centerline_.project(coords[0][4]));

  // --- TTC (§5.4, §6.3)
  if (needs & kTtc) {
    const int last_k = version_ == Version::V1 ? n - 1 : n - 1 - kTtcOffsets[3];
    std::vector<std::uint8_t> ignored(sc.track_type.size(), 0);
    for (int k = 0; k <= last_k && m.ttc > 0.0; ++k) {
      const State& s = states[k];
      const double speed = std::hypot(s[VX], s[VY]);
      if (speed < kStoppedSpeed) continue;
      const double dxs = std::cos(s[HEADING]) * speed, dys = std::sin(s[HEADING]) * speed;
      const bool lanes_or_off = multiple[k] || nondrivable[k];
      int in_inter = -1;  // lazily evaluated
      for (int off : kTtcOffsets) {
        const int step = k + off;
        if (step >= sc.num_steps) continue;
        const double delta_t = static_cast<double>(off) * 0.1;
        std::array<Vec2, 4> poly;
        for (int c = 0; c < 4; ++c) poly[c] = {coords[k][c].x + dxs * delta_t, coords[k][c].y + dys * delta_t};
        const AABB pb = box_of(poly.data(), 4);
        for (std::int64_t i = sc.step_box_start[step]; i < sc.step_box_start[step + 1] && m.ttc > 0.0; ++i) {
          const int t = sc.box_track[i];
          if (track_removed_[t] || ignored[t]) continue;
          if (!intersects(poly.data(), 4, pb, sc.box_corners[i].data(), 4, box_aabb_[i])) continue;
          // the box's centroid, only for the few boxes that meet the ego (not kept for every box)
          const Vec2 centroid = ring_centroid(sc.box_corners[i].data(), 4);
          bool violation = is_ahead(s, centroid);
          if (!violation) {
            if (in_inter < 0) in_inter = in_intersection({s[X], s[Y]}) ? 1 : 0;
            violation = (lanes_or_off || in_inter == 1) && !is_behind(s, centroid);
          }
          if (violation) {
            m.ttc = 0.0;
            m.first_ttc = k;
          } else {
            ignored[t] = 1;
          }
        }
        if (m.ttc == 0.0) break;
      }
    }
  }

  // --- LK (§6.5, v2)
  if (version_ == Version::V2 && (needs & kLaneKeeping)) {
    int run = 0;
    for (int k = 0; k < n; ++k) {
      const Vec2& c = coords[k][4];
      if (centre_in_inter[k]) continue;
      run = centerline_.distance(c) > kLaneDeviation ? run + 1 : 0;
      if (run >= kLaneSteps) {
        m.lk = 0.0;
        break;
      }
    }
  }

  // --- comfort (§5.6) / history comfort (§6.6)
  if (!(needs & kComfort)) {
    // not needed by the caller
  } else if (version_ == Version::V1) {
    const auto ok = kernels_ && kernels_->n == n ? comfort_checks(states, *kernels_) : comfort_checks(states, Version::V1);
    m.comfort = std::all_of(ok.begin(), ok.end(), [](bool b) { return b; }) ? 1.0 : 0.0;
  } else if (history && !history_.empty()) {
    Trajectory padded(history_);
    padded.insert(padded.end(), states.begin(), states.end());
    const int np2 = static_cast<int>(padded.size());
    const auto ok = kernels_ && kernels_->n == np2 ? comfort_checks(padded, *kernels_) : comfort_checks(padded, Version::V2);
    m.hc = std::all_of(ok.begin(), ok.end(), [](bool b) { return b; }) ? 1.0 : 0.0;
  }
  return m;
}

Trajectory PreparedScene::simulate_poses(const std::vector<std::array<double, 3>>& poses, double dt) const {
  const Scene& sc = scene_;
  std::vector<State> knots;
  std::vector<std::int64_t> knot_us;
  reference_knots(sc.ego, sc.t0_us, poses, dt, knots, knot_us);
  return simulate(interpolate_states(knots, knot_us, query_times_us(sc.t0_us)), sc.ego);
}

Result PreparedScene::score(const std::vector<std::array<double, 3>>& poses, double dt) const {
  if (poses.empty()) throw std::invalid_argument("trajectory has no poses");
  Trajectory states = simulate_poses(poses, dt);
  const ProposalMetrics a = evaluate(states, true);
  return finish(std::move(states), a);
}

Result PreparedScene::finish(Trajectory states, const ProposalMetrics& a) const {
  Result r;
  r.version = version_;
  r.states = std::move(states);
  r.raw = a;
  r.progress_raw = a.progress_raw;
  r.pdm_progress_raw = pdm_metrics_.progress_raw;
  r.first_collision = a.first_collision;
  r.first_ttc = a.first_ttc;

  // EP normalisation over the two proposals [PDM-Closed, agent]
  const double mult_a = a.multiplier(version_), mult_p = pdm_metrics_.multiplier(version_);
  const double masked_a = a.progress_raw * mult_a, masked_p = pdm_metrics_.progress_raw * mult_p;
  const double best = std::max(masked_p, masked_a);
  if (version_ == Version::V1) {
    r.ep = best > kProgressThreshold ? masked_a / best : (mult_a == 0.0 ? 0.0 : 1.0);
  } else {
    r.ep = best > kProgressThreshold ? std::clamp(a.progress_raw / best, 0.0, 1.0) : 1.0;
  }

  r.nc = a.nc, r.dac = a.dac, r.ddc = a.ddc, r.tlc = a.tlc, r.ttc = a.ttc, r.lk = a.lk, r.hc = a.hc;
  r.comfort = a.comfort;
  if (version_ == Version::V1) {
    r.multiplicative_prod = r.nc * r.dac;
    r.score = r.multiplicative_prod * ((r.ep * 5.0 + r.ttc * 5.0 + r.comfort * 2.0) / 12.0);
    r.pdm_score = r.score;
    return r;
  }
  auto s14 = [&](const Result& x) {
    return x.multiplicative_prod * ((x.ep * 5.0 + x.ttc * 5.0 + x.lk * 2.0 + x.hc * 2.0) / 14.0);
  };
  r.multiplicative_prod = r.nc * r.dac * r.ddc * r.tlc;
  r.pdm_score = s14(r);
  if (has_human_) {
    const ProposalMetrics& h = human_metrics_;
    r.human = h;
    auto filt = [&](double human, double& agent) {
      if (human == 0.0 && agent != 1.0) {
        agent = 1.0;
        r.human_filtered = true;
      }
    };
    filt(h.nc, r.nc);
    filt(h.dac, r.dac);
    filt(h.ddc, r.ddc);
    filt(h.tlc, r.tlc);
    filt(h.ttc, r.ttc);
    filt(h.lk, r.lk);
    r.multiplicative_prod = r.nc * r.dac * r.ddc * r.tlc;
  }
  r.score = s14(r);
  return r;
}

}  // namespace mojito::scoring
