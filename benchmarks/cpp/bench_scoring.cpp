// Micro-benchmarks of the NAVSIM scorer core: simulation, geometry kernels and a whole scene.
//
// The scene is synthetic and sized like the official vectors' larger cases: a gently curved 3-lane road
// (lane polygons with ~200 vertices each, roadblocks, an oncoming lane), a centerline of 250 vertices,
// 30 vehicles over 51 observation steps, a constant-velocity plan with a lane drift.
#include <benchmark/benchmark.h>

#include <cmath>
#include <memory>
#include <vector>

#include "scoring/indexed_polygon.hpp"
#include "scoring/scorer.hpp"

namespace sc = mojito::scoring;

namespace {

constexpr std::int64_t kT0 = 1'650'000'000'000'000;

sc::Vec2 road(double s, double offset) {
  // arc of radius 400 m, starting at the origin heading +x
  const double R = 400.0, a = s / R;
  return {(R - offset) * std::sin(a), R - (R - offset) * std::cos(a)};
}

void add_strip(sc::PolygonSet& set, double lat0, double lat1, int samples) {
  for (int i = 0; i <= samples; ++i) set.xy.push_back(road(-60.0 + 260.0 * i / samples, lat0));
  for (int i = samples; i >= 0; --i) set.xy.push_back(road(-60.0 + 260.0 * i / samples, lat1));
  set.ring_start.push_back(static_cast<std::int64_t>(set.xy.size()));
  set.poly_ring_start.push_back(static_cast<std::int64_t>(set.ring_start.size() - 1));
}

sc::Scene make_scene(sc::Version version) {
  sc::Scene s;
  s.t0_us = kT0;
  s.ego = {0, 0, 0, 10, 0, 0, 0, 0, 0, 0, 0};
  for (int k = 0; k <= 50; ++k) {
    const sc::Vec2 p = road(8.0 * k * 0.1, 0.0);
    sc::State st{};
    st[sc::X] = p.x, st[sc::Y] = p.y, st[sc::HEADING] = 8.0 * k * 0.1 / 400.0, st[sc::VX] = 8.0;
    s.pdm_states.push_back(st);
    s.pdm_times_us.push_back(kT0 + k * 100000);
  }
  // map: roadblock + 3 lanes forward, roadblock + 1 lane oncoming
  const double w = 3.6;
  add_strip(s.map, -1.8, 1.8 + 2 * w, 100), s.map_layer.push_back(sc::layer::ROADBLOCK), s.map_on_route.push_back(0);
  for (int l = 0; l < 3; ++l) {
    add_strip(s.map, -1.8 + l * w, 1.8 + l * w, 100);
    s.map_layer.push_back(sc::layer::LANE);
    s.map_on_route.push_back(1);
  }
  add_strip(s.map, 1.8 + 2 * w, 1.8 + 3 * w, 100), s.map_layer.push_back(sc::layer::ROADBLOCK), s.map_on_route.push_back(0);
  add_strip(s.map, 1.8 + 2 * w, 1.8 + 3 * w, 100), s.map_layer.push_back(sc::layer::LANE), s.map_on_route.push_back(0);
  for (int i = 0; i < 250; ++i) s.centerline.push_back(road(-50.0 + i, 0.0));
  // 30 vehicles in the three lanes, 5-12 m/s, over 51 steps
  s.num_steps = 51;
  const int tracks = 30;
  for (int t = 0; t < tracks; ++t) {
    s.track_type.push_back(sc::object_type::VEHICLE);
    s.track_is_agent.push_back(1);
    s.track_velocity.push_back({5.0 + (t % 8), 0.0});
  }
  s.step_box_start.push_back(0);
  for (int k = 0; k < s.num_steps; ++k) {
    for (int t = 0; t < tracks; ++t) {
      const double speed = 5.0 + (t % 8), lane = (t % 3) * w;
      const double along = 15.0 + 7.0 * t + speed * 0.1 * k;
      const double h = along / 400.0, c = std::cos(h), sn = std::sin(h);
      const sc::Vec2 ctr = road(along, lane);
      std::array<sc::Vec2, 4> box;
      const double lo[4] = {2, -2, -2, 2}, la[4] = {1, 1, -1, -1};
      for (int i = 0; i < 4; ++i) box[i] = {ctr.x + lo[i] * c - la[i] * sn, ctr.y + lo[i] * sn + la[i] * c};
      s.box_track.push_back(t);
      s.box_corners.push_back(box);
    }
    s.step_box_start.push_back(static_cast<std::int64_t>(s.box_track.size()));
  }
  s.step_red_start.assign(s.num_steps + 1, 0);
  if (version == sc::Version::V2) {
    for (int i = 0; i < 4; ++i) {
      sc::State st{};
      st[sc::X] = -10.0 * (1.5 - 0.5 * i), st[sc::VX] = 10.0;
      s.past_states.push_back(st);
      s.past_times_us.push_back(kT0 - 1'500'000 + i * 500'000);
    }
    s.human_poses.resize(8, 3);
    for (int k = 1; k <= 8; ++k) s.human_poses.row(k - 1) << 5.0 * k, 0.0, 0.0;
  }
  return s;
}

sc::PoseMatrix plan() {
  sc::PoseMatrix p(8, 3);
  for (int k = 1; k <= 8; ++k) p.row(k - 1) << 5.0 * k, 0.15 * k * k, 0.02 * k;
  return p;
}

void BM_Simulate(benchmark::State& state) {
  const sc::Scene scene = make_scene(sc::Version::V1);
  std::vector<sc::State> knots;
  std::vector<std::int64_t> knot_us;
  sc::reference_knots(scene.ego, kT0, plan(), 0.5, knots, knot_us);
  const sc::Trajectory ref = sc::interpolate_states(knots, knot_us, sc::query_times_us(kT0));
  for (auto _ : state) benchmark::DoNotOptimize(sc::simulate(ref, scene.ego));
}
BENCHMARK(BM_Simulate)->Unit(benchmark::kMicrosecond);

void BM_InterpolateReference(benchmark::State& state) {
  const sc::Scene scene = make_scene(sc::Version::V1);
  const auto poses = plan();
  for (auto _ : state) {
    std::vector<sc::State> knots;
    std::vector<std::int64_t> knot_us;
    sc::reference_knots(scene.ego, kT0, poses, 0.5, knots, knot_us);
    benchmark::DoNotOptimize(sc::interpolate_states(knots, knot_us, sc::query_times_us(kT0)));
  }
}
BENCHMARK(BM_InterpolateReference)->Unit(benchmark::kMicrosecond);

void BM_BoxIntersects(benchmark::State& state) {
  const sc::Scene scene = make_scene(sc::Version::V1);
  std::array<sc::Vec2, 4> ego = scene.box_corners[0];
  for (auto& p : ego) p.x += 1.0;
  sc::AABB eb;
  for (auto& p : ego) eb.expand(p);
  std::size_t i = 0;
  for (auto _ : state) {
    const auto& b = scene.box_corners[i++ % scene.box_corners.size()];
    sc::AABB bb;
    for (auto& p : b) bb.expand(p);
    benchmark::DoNotOptimize(sc::intersects(ego.data(), 4, eb, b.data(), 4, bb));
  }
}
BENCHMARK(BM_BoxIntersects);

void BM_PointInLanePolygon(benchmark::State& state) {
  const sc::Scene scene = make_scene(sc::Version::V1);
  const sc::IndexedPolygon lane(scene.map.view(1));
  const sc::PolygonView plain = scene.map.view(1);
  const bool indexed = state.range(0) == 1;
  int i = 0;
  for (auto _ : state) {
    const sc::Vec2 p = road(0.37 * (i++ % 500), 0.5);
    benchmark::DoNotOptimize(indexed ? lane.locate(p) : plain.locate(p));
  }
  state.SetLabel(indexed ? "banded index" : "all edges");
}
BENCHMARK(BM_PointInLanePolygon)->Arg(0)->Arg(1);

void BM_CenterlineProjectDistance(benchmark::State& state) {
  const sc::Scene scene = make_scene(sc::Version::V1);
  const sc::Polyline line(scene.centerline);
  int i = 0;
  for (auto _ : state) {
    const sc::Vec2 p = road(0.5 * (i++ % 80), 0.7);
    benchmark::DoNotOptimize(line.project(p) + line.distance(p));
  }
}
BENCHMARK(BM_CenterlineProjectDistance);

void BM_ComfortV2(benchmark::State& state) {
  sc::Trajectory t(55);
  for (int i = 0; i < 55; ++i) t[i] = {i * 1.0, 0, 0.01 * i, 10, 0, 0.1 * std::sin(i * 0.3), 0, 0, 0, 0, 0};
  const sc::ComfortKernels k(55, sc::Version::V2);
  for (auto _ : state) benchmark::DoNotOptimize(sc::comfort_checks(t, k));
}
BENCHMARK(BM_ComfortV2)->Unit(benchmark::kMicrosecond);

void BM_PrepareScene(benchmark::State& state) {
  const sc::Version v = state.range(0) == 1 ? sc::Version::V1 : sc::Version::V2;
  const sc::Scene scene = make_scene(v);
  // the scene is copied into a fresh shared Scene each time, as the PreparedScene of before copied it
  for (auto _ : state) benchmark::DoNotOptimize(sc::PreparedScene(std::make_shared<const sc::Scene>(scene), v));
}
BENCHMARK(BM_PrepareScene)->Arg(1)->Arg(2)->Unit(benchmark::kMicrosecond);

void BM_ScoreProposal(benchmark::State& state) {
  const sc::Version v = state.range(0) == 1 ? sc::Version::V1 : sc::Version::V2;
  const sc::PreparedScene prepared(std::make_shared<const sc::Scene>(make_scene(v)), v);
  const auto poses = plan();
  for (auto _ : state) benchmark::DoNotOptimize(prepared.score(poses, 0.5));
  state.SetLabel(v == sc::Version::V1 ? "v1" : "v2 (log replay, human filter)");
}
BENCHMARK(BM_ScoreProposal)->Arg(1)->Arg(2)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
