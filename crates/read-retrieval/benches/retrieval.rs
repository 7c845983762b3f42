//! Build time and query latency of exact search and HNSW at 1k and 100k vectors of dimension
//! 256, and the distance kernel against hnsw_rs's scalar `DistL2`.
//!
//! `cargo bench -p read-retrieval --bench retrieval` runs everything (the 100k HNSW build is
//! ten full builds: several minutes on two cores); filter with e.g. `-- query/` or
//! `-- 'build/hnsw/1000$'`. The 1M-vector run, with recall, is `cargo xtask bench retrieval`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use hnsw_rs::prelude::{DistL2, Distance};
use read_retrieval::{ClusteredGaussian, ExactIndex, HnswConfig, HnswIndex, Metric, SquaredL2};

const DIM: usize = 256;
const SIZES: [usize; 2] = [1_000, 100_000];
const K: usize = 10;

/// The benchmark data: 1000 Gaussian clusters, spread 0.3, as in the xtask run.
fn mixture() -> ClusteredGaussian {
    ClusteredGaussian::new(DIM, 1000, 0.3, 2024)
}

fn distance_kernel(c: &mut Criterion) {
    let data = mixture().sample(2, 9);
    let (a, b) = data.split_at(DIM);
    let mut group = c.benchmark_group("distance");
    group.throughput(Throughput::Elements(DIM as u64));
    group.bench_function("squared_l2/256", |bench| {
        bench.iter(|| SquaredL2.eval(black_box(a), black_box(b)))
    });
    group.bench_function("hnsw_rs_dist_l2/256", |bench| {
        bench.iter(|| DistL2.eval(black_box(a), black_box(b)))
    });
    group.finish();
}

fn build(c: &mut Criterion) {
    let mut group = c.benchmark_group("build");
    group.sample_size(10);
    for n in SIZES {
        let db = mixture().sample(n, 0);
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::new("exact", n), &db, |bench, db| {
            bench.iter(|| ExactIndex::from_vectors(db, DIM, Metric::L2).unwrap())
        });
        if n > 10_000 {
            group.measurement_time(Duration::from_secs(60));
        }
        group.bench_with_input(BenchmarkId::new("hnsw", n), &db, |bench, db| {
            bench.iter(|| HnswIndex::build(db, DIM, Metric::L2, HnswConfig::default()).unwrap())
        });
    }
    group.finish();
}

fn query(c: &mut Criterion) {
    let mut group = c.benchmark_group("query");
    let queries = mixture().sample(64, 1);
    for n in SIZES {
        let db = mixture().sample(n, 0);
        let exact = ExactIndex::from_vectors(&db, DIM, Metric::L2).unwrap();
        let hnsw = HnswIndex::build(&db, DIM, Metric::L2, HnswConfig::default()).unwrap();
        let mut next = queries.chunks_exact(DIM).cycle();
        group.bench_function(BenchmarkId::new("exact", n), |bench| {
            bench.iter(|| exact.search(next.next().unwrap(), K).unwrap())
        });
        group.bench_function(BenchmarkId::new("hnsw", n), |bench| {
            bench.iter(|| hnsw.search(next.next().unwrap(), K).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, distance_kernel, build, query);
criterion_main!(benches);
