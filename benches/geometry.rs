//! The geometric front end on real KITTI sweeps, 1 and 2 threads, with the
//! `kiddo` k-d tree measured in the same run on the same frame, and
//! nanoflann's 16-NN (`benches/peers/nanoflann_knn.cpp`, built with the
//! system's C++ compiler) where Debian's `libnanoflann-dev` is installed.
//!
//! `cargo bench --bench geometry -- ../shared/data/kitti/000000.bin [more.bin]`
//! (without arguments it uses ../shared/data/kitti/*.bin when present).

use std::num::NonZero;
use std::path::PathBuf;
use std::time::Instant;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use lidarflow::cluster::{expand, ExpandConfig};
use lidarflow::convert::kitti::read_velodyne;
use lidarflow::geometry::{surface, Octree};
use rayon::prelude::*;

const RUNS: usize = 5;

fn median_ms(mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..RUNS)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[RUNS / 2]
}

fn frames() -> Vec<PathBuf> {
    let args: Vec<PathBuf> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .map(PathBuf::from)
        .collect();
    if !args.is_empty() {
        return args;
    }
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/kitti");
    let mut found: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|d| {
            d.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "bin"))
                .collect()
        })
        .unwrap_or_default();
    found.sort();
    found
}

/// nanoflann's build and 16-NN of every point (1 and 2 threads), ms, or why it did not run.
fn nanoflann_peer(sweep: &std::path::Path) -> Result<(f64, [f64; 2]), String> {
    if !std::path::Path::new("/usr/include/nanoflann.hpp").exists() {
        return Err("no /usr/include/nanoflann.hpp (apt install libnanoflann-dev)".into());
    }
    let source = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("benches/peers/nanoflann_knn.cpp");
    let exe = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("nanoflann_knn");
    // -O3 without -march, as our own build targets plain x86-64.
    let built = std::process::Command::new("c++")
        .args(["-O3", "-std=c++17", "-pthread", "-o"])
        .arg(&exe)
        .arg(&source)
        .status()
        .map_err(|e| format!("cannot run c++: {e}"))?;
    if !built.success() {
        return Err(format!("c++ could not build {}", source.display()));
    }
    let out = std::process::Command::new(&exe)
        .arg(sweep)
        .args(["16", &RUNS.to_string()])
        .output()
        .map_err(|e| format!("cannot run {}: {e}", exe.display()))?;
    if !out.status.success() {
        return Err(String::from_utf8_lossy(&out.stderr).into_owned());
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).map_err(|e| format!("unreadable output: {e}"))?;
    match (v["build_ms"].as_f64(), v["knn_ms"][0].as_f64(), v["knn_ms"][1].as_f64()) {
        (Some(build), Some(one), Some(two)) => Ok((build, [one, two])),
        _ => Err(format!("unexpected output {v}")),
    }
}

fn main() {
    let frames = frames();
    if frames.is_empty() {
        eprintln!("SKIP: no KITTI frames given and ../shared/data/kitti is absent");
        return;
    }
    for path in frames {
        let cloud = read_velodyne(&path).expect("read the frame");
        let n = cloud.len();
        let pts: Vec<[f32; 3]> = (0..n).map(|i| [cloud.x[i], cloud.y[i], cloud.z[i]]).collect();
        println!("\n{} ({n} points), median of {RUNS} runs, ms", path.display());
        println!("{:<44} {:>10} {:>10}", "", "1 thread", "2 threads");
        let mut rows: Vec<(String, [f64; 2])> = Vec::new();
        let mut put = |name: &str, t: usize, v: f64| match rows.iter_mut().find(|r| r.0 == name) {
            Some(r) => r.1[t] = v,
            None => {
                let mut a = [f64::NAN; 2];
                a[t] = v;
                rows.push((name.to_string(), a));
            }
        };
        let mut octree_knn = [f64::NAN; 2];
        for (t, threads) in [1usize, 2].into_iter().enumerate() {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let build = median_ms(|| drop(std::hint::black_box(Octree::build(&cloud.x, &cloud.y, &cloud.z, 64))));
                let tree = Octree::build(&cloud.x, &cloud.y, &cloud.z, 64);
                let knn = median_ms(|| drop(std::hint::black_box(tree.knn_graph(16))));
                let graph = tree.knn_graph(16);
                let normals = median_ms(|| drop(std::hint::black_box(surface(&cloud, &graph, 16, [0.0; 3]))));
                let radius = median_ms(|| {
                    let total: usize = (0..n)
                        .into_par_iter()
                        .map_init(Vec::new, |out, i| {
                            tree.radius(pts[i], 0.5, out);
                            out.len()
                        })
                        .sum();
                    std::hint::black_box(total);
                });
                let kd_build = median_ms(|| {
                    drop(std::hint::black_box(
                        ImmutableKdTree::<f32, 3>::new_from_slice(&pts).unwrap(),
                    ))
                });
                let kd = ImmutableKdTree::<f32, 3>::new_from_slice(&pts).unwrap();
                let k16 = NonZero::new(16usize).unwrap();
                let kd_knn = median_ms(|| {
                    let mut idx = vec![0u32; n * 16];
                    let mut d2 = vec![0f32; n * 16];
                    idx.par_chunks_mut(16)
                        .zip(d2.par_chunks_mut(16))
                        .enumerate()
                        .for_each(|(i, (ri, rd))| {
                            for (j, r) in kd
                                .query(&pts[i])
                                .nearest_n::<SquaredEuclidean<f32>>(k16)
                                .execute()
                                .into_iter()
                                .enumerate()
                            {
                                ri[j] = r.item;
                                rd[j] = r.distance;
                            }
                        });
                    std::hint::black_box((idx, d2));
                });
                // Like for like with the octree: unsorted results, into a buffer each thread reuses.
                let kd_radius = median_ms(|| {
                    let total: usize = (0..n)
                        .into_par_iter()
                        .map_init(Vec::new, |out: &mut Vec<u32>, i| {
                            out.clear();
                            kd.query(&pts[i])
                                .within::<SquaredEuclidean<f32>>(0.25)
                                .unsorted()
                                .visit(|r| out.push(r.item));
                            out.len()
                        })
                        .sum();
                    std::hint::black_box(total);
                });
                put("octree build", t, build);
                put("kiddo build", t, kd_build);
                put("16-NN graph, octree", t, knn);
                octree_knn[t] = knn;
                put("16-NN graph, kiddo (peer)", t, kd_knn);
                put("  ratio octree / kiddo (goal <= 0.29, half nanoflann)", t, knn / kd_knn);
                put("radius 0.5 m of every point, octree", t, radius);
                put("radius 0.5 m of every point, kiddo", t, kd_radius);
                put("normals + curvature from the graph", t, normals);
                let s = surface(&cloud, &graph, 16, [0.0; 3]);
                let expansion = median_ms(|| {
                    std::hint::black_box(expand(
                        &graph,
                        &s.normals,
                        &s.curvature,
                        Some(&s.flags),
                        &[],
                        ExpandConfig::OUTDOOR,
                    ));
                });
                put("region expansion (outdoor, one thread)", t, expansion);
                let front = median_ms(|| {
                    let tree = Octree::build(&cloud.x, &cloud.y, &cloud.z, 64);
                    let graph = tree.knn_graph(16);
                    let s = surface(&cloud, &graph, 16, [0.0; 3]);
                    std::hint::black_box(expand(
                        &graph,
                        &s.normals,
                        &s.curvature,
                        Some(&s.flags),
                        &[],
                        ExpandConfig::OUTDOOR,
                    ));
                });
                put("tree + graph + normals + expansion (goal < 60 with merge)", t, front);
            });
        }
        match nanoflann_peer(&path) {
            Ok((build, knn)) => {
                for t in 0..2 {
                    put("nanoflann build (peer, one thread)", t, build);
                    put("16-NN graph, nanoflann 1.4 (peer)", t, knn[t]);
                    put("  ratio octree / nanoflann (goal <= 0.5)", t, octree_knn[t] / knn[t]);
                }
            }
            Err(why) => println!("nanoflann peer not run: {why}"),
        }
        for (name, v) in rows {
            println!("{:<44} {:>10.2} {:>10.2}", name, v[0], v[1]);
        }
    }
}
