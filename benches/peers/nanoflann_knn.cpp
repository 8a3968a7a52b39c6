// The nanoflann peer of `cargo bench --bench geometry`: the 16-NN of every
// point of a KITTI sweep (float32 x, y, z, intensity) with nanoflann's k-d
// tree (Debian's libnanoflann-dev), on 1 and 2 threads, each thread taking a
// contiguous share of the queries. Prints one JSON line of medians (ms).
//
//     nanoflann_knn SWEEP.bin K RUNS
#include <nanoflann.hpp>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <thread>
#include <vector>

struct Sweep {
    std::vector<float> xyz;
    size_t kdtree_get_point_count() const { return xyz.size() / 3; }
    float kdtree_get_pt(size_t i, size_t axis) const { return xyz[3 * i + axis]; }
    template <class Box>
    bool kdtree_get_bbox(Box&) const { return false; }
};

using Tree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<float, Sweep>, Sweep, 3, uint32_t>;

static double ms_since(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

static double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v[v.size() / 2];
}

int main(int argc, char** argv) {
    if (argc != 4) {
        std::fprintf(stderr, "usage: %s SWEEP.bin K RUNS\n", argv[0]);
        return 2;
    }
    std::ifstream in(argv[1], std::ios::binary);
    std::vector<char> bytes((std::istreambuf_iterator<char>(in)), {});
    if (bytes.empty()) {
        std::fprintf(stderr, "%s: cannot read or empty\n", argv[1]);
        return 1;
    }
    const size_t n = bytes.size() / 16;
    Sweep sweep;
    sweep.xyz.resize(3 * n);
    for (size_t i = 0; i < n; ++i) {
        const float* p = reinterpret_cast<const float*>(bytes.data() + 16 * i);
        sweep.xyz[3 * i] = p[0];
        sweep.xyz[3 * i + 1] = p[1];
        sweep.xyz[3 * i + 2] = p[2];
    }
    const size_t k = std::stoul(argv[2]);
    const int runs = std::stoi(argv[3]);
    std::vector<double> build;
    for (int r = 0; r < runs; ++r) {
        auto t0 = std::chrono::steady_clock::now();
        Tree tree(3, sweep, nanoflann::KDTreeSingleIndexAdaptorParams(10));
        build.push_back(ms_since(t0));
    }
    Tree tree(3, sweep, nanoflann::KDTreeSingleIndexAdaptorParams(10));
    std::vector<uint32_t> indices(n * k);
    std::vector<float> sq_dists(n * k);
    double knn[2];
    for (int threads = 1; threads <= 2; ++threads) {
        std::vector<double> times;
        for (int r = 0; r < runs; ++r) {
            auto t0 = std::chrono::steady_clock::now();
            std::vector<std::thread> pool;
            for (int t = 0; t < threads; ++t) {
                pool.emplace_back([&, t] {
                    const size_t lo = n * t / threads, hi = n * (t + 1) / threads;
                    for (size_t i = lo; i < hi; ++i) {
                        nanoflann::KNNResultSet<float, uint32_t> result(k);
                        result.init(&indices[i * k], &sq_dists[i * k]);
                        tree.findNeighbors(result, &sweep.xyz[3 * i], nanoflann::SearchParams());
                    }
                });
            }
            for (auto& th : pool) th.join();
            times.push_back(ms_since(t0));
        }
        knn[threads - 1] = median(times);
    }
    std::printf("{\"points\": %zu, \"build_ms\": %.3f, \"knn_ms\": [%.3f, %.3f]}\n", n, median(build), knn[0], knn[1]);
    return 0;
}
