// Google Benchmark programs for the LiDAR front end (make bench-cpp).
//
// Clouds: "uniform" = x, y ~ U[-40, 40], z ~ U[-3, 5] (the bar cloud; ~16 % falls in the default
// crop); "lidar" = radius log-uniform in [1, 50] m, z ~ N(0, 1.5) (dense near the sensor).
#include <benchmark/benchmark.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "lidar/fps_knn.hpp"
#include "lidar/kdtree.hpp"
#include "lidar/pcd_io.hpp"
#include "lidar/pillar_group.hpp"

using namespace mojito::lidar;

namespace {

std::vector<float> uniform_cloud(std::size_t n, unsigned seed = 1) {
  std::mt19937 g(seed);
  std::uniform_real_distribution<float> xy(-40.f, 40.f), z(-3.f, 5.f);
  std::vector<float> p(n * 3);
  for (std::size_t i = 0; i < n; ++i) {
    p[3 * i] = xy(g);
    p[3 * i + 1] = xy(g);
    p[3 * i + 2] = z(g);
  }
  return p;
}

std::vector<float> lidar_cloud(std::size_t n, unsigned seed = 2) {
  std::mt19937 g(seed);
  std::uniform_real_distribution<float> lr(0.f, std::log(50.f)), a(-3.14159f, 3.14159f);
  std::normal_distribution<float> z(0.f, 1.5f);
  std::vector<float> p(n * 3);
  for (std::size_t i = 0; i < n; ++i) {
    const float r = std::exp(lr(g)), t = a(g);
    p[3 * i] = r * std::cos(t);
    p[3 * i + 1] = r * std::sin(t);
    p[3 * i + 2] = z(g);
  }
  return p;
}

void BM_PillarGroup(benchmark::State& st, bool lidar) {
  const auto n = std::size_t(st.range(0));
  const std::vector<float> p = lidar ? lidar_cloud(n) : uniform_cloud(n);
  const PillarOptions o;  // the authors' defaults
  Tokens t(o.num_pillars, o.points_per_pillar, o.num_features());
  std::uint64_t seed = 0;
  for (auto _ : st) {
    pillar_group(CloudView::contiguous(p.data(), Index(n), 3), o, seed++, t.view());
    benchmark::DoNotOptimize(t.points.data());
  }
  st.SetItemsProcessed(std::int64_t(st.iterations()) * std::int64_t(n));
}
BENCHMARK_CAPTURE(BM_PillarGroup, uniform, false)
    ->Arg(30'000)
    ->Arg(120'000)
    ->Arg(300'000)
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_PillarGroup, lidar, true)->Arg(120'000)->Unit(benchmark::kMicrosecond);

void BM_PillarGroupBatch16(benchmark::State& st) {
  std::vector<std::vector<float>> clouds;
  std::vector<CloudView> views;
  for (unsigned i = 0; i < 16; ++i) clouds.push_back(uniform_cloud(120'000, i + 10));
  for (auto& c : clouds) views.push_back(CloudView::contiguous(c.data(), 120'000, 3));
  const PillarOptions o;
  Tokens t(16 * o.num_pillars, o.points_per_pillar, o.num_features());
  std::vector<std::uint64_t> seeds(16, 7);
  for (auto _ : st) pillar_group_batch(views, o, seeds, int(st.range(0)), t.view());
  st.SetItemsProcessed(std::int64_t(st.iterations()) * 16);
}
BENCHMARK(BM_PillarGroupBatch16)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_FpsKnnGroup(benchmark::State& st) {
  const std::vector<float> p = lidar_cloud(std::size_t(st.range(0)));
  FpsKnnOptions o;  // 512 groups x 64
  Tokens t(o.num_groups, o.group_size, 3);
  for (auto _ : st) fps_knn_group(CloudView::contiguous(p.data(), st.range(0), 3), o, std::nullopt, t.view());
}
BENCHMARK(BM_FpsKnnGroup)->Arg(120'000)->Unit(benchmark::kMillisecond);

struct Soa {
  std::vector<float> x, y, z;
  explicit Soa(const std::vector<float>& p) {
    for (std::size_t i = 0; i < p.size() / 3; ++i) {
      x.push_back(p[3 * i]);
      y.push_back(p[3 * i + 1]);
      z.push_back(p[3 * i + 2]);
    }
  }
};

void BM_Fps512(benchmark::State& st) {
  const Soa s(lidar_cloud(120'000));
  for (auto _ : st)
    benchmark::DoNotOptimize(farthest_point_sample(s.x.data(), s.y.data(), s.z.data(), 120'000, 512, 0));
}
BENCHMARK(BM_Fps512)->Unit(benchmark::kMillisecond);

// KNN: 512 queries x 64 neighbours over 120k points, build included: our kd-tree vs PCL's KdTreeFLANN.
void BM_Knn_KdTree3(benchmark::State& st) {
  const std::vector<float> p = lidar_cloud(120'000);
  const Soa s(p);
  std::vector<std::uint32_t> idx(64);
  std::vector<float> d2(64);
  for (auto _ : st) {
    const KdTree3 tree(s.x.data(), s.y.data(), s.z.data(), 120'000);
    for (int q = 0; q < 512; ++q) tree.knn(&p[3 * std::size_t(q) * 200], 64, idx.data(), d2.data());
    benchmark::DoNotOptimize(d2.data());
  }
}
BENCHMARK(BM_Knn_KdTree3)->Unit(benchmark::kMillisecond);

void BM_Knn_PclFlann(benchmark::State& st) {
  const std::vector<float> p = lidar_cloud(120'000);
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  for (std::size_t i = 0; i < 120'000; ++i) cloud->push_back({p[3 * i], p[3 * i + 1], p[3 * i + 2]});
  pcl::Indices idx(64);
  std::vector<float> d2(64);
  for (auto _ : st) {
    pcl::KdTreeFLANN<pcl::PointXYZ> tree;
    tree.setInputCloud(cloud);
    for (int q = 0; q < 512; ++q) tree.nearestKSearch((*cloud)[std::size_t(q) * 200], 64, idx, d2);
    benchmark::DoNotOptimize(d2.data());
  }
}
BENCHMARK(BM_Knn_PclFlann)->Unit(benchmark::kMillisecond);

void BM_ReadPcd(benchmark::State& st, const std::string& encoding) {
  const std::vector<float> p = lidar_cloud(120'000);
  std::vector<float> v(120'000 * 4);
  for (std::size_t i = 0; i < 120'000; ++i) {
    std::copy_n(&p[3 * i], 3, &v[4 * i]);
    v[4 * i + 3] = float(i % 256);
  }
  const std::string path = "/tmp/mojito_bench_" + encoding + ".pcd";
  write_pcd(path, CloudView{v.data(), Scalar::f32, 120'000, 4, 4, 1}, {"x", "y", "z", "intensity"},
            std::vector<PcdType>(4), parse_pcd_encoding(encoding));
  for (auto _ : st) benchmark::DoNotOptimize(read_pcd<float>(path).values.data());
  std::remove(path.c_str());
}
BENCHMARK_CAPTURE(BM_ReadPcd, binary, std::string("binary"))->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_ReadPcd, binary_compressed, std::string("binary_compressed"))->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_ReadPcd, ascii, std::string("ascii"))->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
