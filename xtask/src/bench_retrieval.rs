//! `cargo xtask bench retrieval`: HNSW against exact search at scale (default 1M vectors of
//! dimension 256): build time, save/load time, per-query latency medians and recall@1/@10
//! at several `ef`, on a seeded Gaussian mixture (read_retrieval::ClusteredGaussian).
//!
//! `--intrinsic-dim D` draws each point's offset from its centre in a D-dimensional subspace
//! (`ClusteredGaussian::with_intrinsic_dim`); 0, the default, is full-rank noise. Two
//! diagnostics say why recall is lost: the exact search's distance margins (the second and
//! the k-th nearest distance over the nearest: near 1, near-ties), and for each query whose
//! nearest neighbour HNSW missed, the distance it found over the exact one (near 1, a
//! near-tie taken instead; several times it, a search that ended in another cluster).
//!
//! Exact ground truth comes from `ExactIndex::search_batch` (blocked, all threads). Query
//! latencies are single queries, one after another: HNSW on one thread per query, exact
//! search parallel over the database (as `ExactIndex::search` runs). Prints a markdown
//! table for docs/performance.md.

use std::time::{Duration, Instant};

use anyhow::{Context, Result, ensure};
use read_retrieval::{
    ClusteredGaussian, ExactIndex, HnswConfig, HnswIndex, Metric, Neighbour, recall_at_k,
};

/// Options of `cargo xtask bench retrieval`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Database vectors.
    #[arg(long, default_value_t = 1_000_000)]
    n: usize,
    /// Vector dimension.
    #[arg(long, default_value_t = 256)]
    dim: usize,
    /// Queries (drawn from the same mixture, not in the database).
    #[arg(long, default_value_t = 1000)]
    queries: usize,
    /// Queries timed for exact single-query latency (each scans the whole database).
    #[arg(long, default_value_t = 50)]
    exact_latency_queries: usize,
    /// Gaussian clusters in the data.
    #[arg(long, default_value_t = 1000)]
    clusters: usize,
    /// Per-component standard deviation around each cluster centre.
    #[arg(long, default_value_t = 0.3)]
    spread: f32,
    /// Dimension of the subspace in which points vary around their centre (0, the default:
    /// all of `--dim`, full-rank noise; 16 is nearer learned embeddings, which vary along
    /// few directions).
    #[arg(long, default_value_t = 0)]
    intrinsic_dim: usize,
    /// Stop after the exact search and its distance margins (no HNSW build).
    #[arg(long)]
    exact_only: bool,
    /// Seed of the data.
    #[arg(long, default_value_t = 2024)]
    seed: u64,
    /// Search candidate list sizes to measure (the default config's is 64).
    #[arg(long, value_delimiter = ',', default_value = "32,64,128,256")]
    ef: Vec<usize>,
    /// Links per node and layer of the HNSW graph (`M`) [default:
    /// `HnswConfig::for_size(n)`'s: 16 up to 100k vectors, 32 above].
    #[arg(long)]
    max_connections: Option<usize>,
    /// Candidate list size while inserting [default: `HnswConfig::for_size(n)`'s].
    #[arg(long)]
    ef_construction: Option<usize>,
    /// Neighbours per query.
    #[arg(long, default_value_t = 10)]
    k: usize,
    /// Skip timing save and load (needs about 1.2 KB of disk per vector of dimension 256).
    #[arg(long)]
    no_save: bool,
}

/// The `p` quantile of `values` by nearest rank under `order`; `None` when empty.
fn nearest_rank<T: Copy>(
    mut values: Vec<T>,
    p: f64,
    order: impl FnMut(&T, &T) -> std::cmp::Ordering,
) -> Option<T> {
    values.sort_by(order);
    let at = ((values.len() as f64 - 1.0) * p).round() as usize;
    values.get(at).copied()
}

/// The `p` quantile of latency samples (zero when empty); `p = 0.5` is the median.
fn percentile(samples: Vec<Duration>, p: f64) -> Duration {
    nearest_rank(samples, p, Ord::cmp).unwrap_or_default()
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// The `p` quantile (nearest rank) of `values`; NaN when empty.
fn quantile(values: Vec<f64>, p: f64) -> f64 {
    nearest_rank(values, p, f64::total_cmp).unwrap_or(f64::NAN)
}

/// How much nearer the exact nearest neighbour is than the next ones: per query the
/// distance of the second and of the last (k-th) neighbour over the nearest's, summarised
/// by their median and 10th percentile. Queries at distance 0 are skipped.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Margins {
    second_median: f64,
    second_p10: f64,
    last_median: f64,
    last_p10: f64,
}

/// For each query whose exact nearest neighbour the index missed, the distance of the
/// nearest it found over the exact one: near 1 for a near-tie taken for the nearest, far
/// above it for a search that ended in the wrong region (another cluster).
fn miss_ratios(found: &[Vec<Neighbour>], truth: &[Vec<Neighbour>]) -> Vec<f64> {
    found
        .iter()
        .zip(truth)
        .filter_map(|(f, t)| {
            let (f, t) = (f.first()?, t.first()?);
            (f.index != t.index && t.distance > 0.0).then(|| f64::from(f.distance / t.distance))
        })
        .collect()
}

fn margins(truth: &[Vec<Neighbour>]) -> Margins {
    let ratio = |at: fn(&[Neighbour]) -> Option<&Neighbour>| -> Vec<f64> {
        truth
            .iter()
            .filter_map(|t| {
                let (first, other) = (t.first()?, at(t)?);
                (first.distance > 0.0).then(|| f64::from(other.distance / first.distance))
            })
            .collect()
    };
    let second = ratio(|t| t.get(1));
    let last = ratio(|t| t.last().filter(|_| t.len() > 1));
    Margins {
        second_median: quantile(second.clone(), 0.5),
        second_p10: quantile(second, 0.1),
        last_median: quantile(last.clone(), 0.5),
        last_p10: quantile(last, 0.1),
    }
}

/// Runs the benchmark and prints the table.
pub fn run(args: Args) -> Result<()> {
    ensure!(
        args.n > 0 && args.dim > 0 && args.queries > 0,
        "--n, --dim and --queries must be positive"
    );
    let threads = rayon::current_num_threads();
    ensure!(args.k >= 2, "--k must be at least 2 (the margins compare the nearest with the next)");
    let intrinsic = match args.intrinsic_dim {
        0 => "full-rank".to_string(),
        d => format!("intrinsic dimension {d}"),
    };
    println!(
        "# retrieval benchmark: n = {}, dim = {}, {} queries, k = {}, {} clusters, spread {}, \
         {intrinsic} noise, seed {}, {} threads",
        args.n, args.dim, args.queries, args.k, args.clusters, args.spread, args.seed, threads
    );
    let mixture = match args.intrinsic_dim {
        0 => ClusteredGaussian::new(args.dim, args.clusters, args.spread, args.seed),
        d => ClusteredGaussian::with_intrinsic_dim(
            args.dim,
            args.clusters,
            args.spread,
            d,
            args.seed,
        ),
    };
    let started = Instant::now();
    let db = mixture.sample(args.n, 0);
    let queries = mixture.sample(args.queries, 1);
    println!("data generated in {:.1} s", started.elapsed().as_secs_f64());

    let started = Instant::now();
    let exact = ExactIndex::from_vectors(&db, args.dim, Metric::L2)?;
    let exact_build = started.elapsed();
    let started = Instant::now();
    let truth = exact.search_batch(&queries, args.k)?;
    let exact_batch = started.elapsed();
    let exact_latency = percentile(
        queries
            .chunks_exact(args.dim)
            .take(args.exact_latency_queries.max(1))
            .map(|q| {
                let t = Instant::now();
                let _ = std::hint::black_box(exact.search(q, args.k));
                t.elapsed()
            })
            .collect(),
        0.5,
    );
    println!(
        "exact: build {:.2} s, batch ground truth {:.1} s ({:.2} ms/query), single query median {:.2} ms",
        exact_build.as_secs_f64(),
        exact_batch.as_secs_f64(),
        ms(exact_batch) / args.queries as f64,
        ms(exact_latency)
    );
    drop(exact);
    let m = margins(&truth);
    let k = args.k;
    println!(
        "exact margins: 2nd/1st distance median {:.4} (10th percentile {:.4}), {k}th/1st median \
         {:.4} (10th percentile {:.4})",
        m.second_median, m.second_p10, m.last_median, m.last_p10
    );
    if args.exact_only {
        return Ok(());
    }

    let defaults = HnswConfig::for_size(args.n);
    let config = HnswConfig {
        max_connections: args.max_connections.unwrap_or(defaults.max_connections),
        ef_construction: args.ef_construction.unwrap_or(defaults.ef_construction),
        ..defaults
    };
    let started = Instant::now();
    let mut hnsw = HnswIndex::build(&db, args.dim, Metric::L2, config)?;
    let hnsw_build = started.elapsed();
    println!("hnsw ({config:?}): build {:.1} s", hnsw_build.as_secs_f64());
    drop(db);

    let mut rows = Vec::new();
    for &ef in &args.ef {
        hnsw.set_ef_search(ef)?;
        let mut times = Vec::with_capacity(args.queries);
        let mut answers: Vec<Vec<Neighbour>> = Vec::with_capacity(args.queries);
        for q in queries.chunks_exact(args.dim) {
            let t = Instant::now();
            let found = hnsw.search(q, args.k)?;
            times.push(t.elapsed());
            answers.push(found);
        }
        let r1 = recall_at_k(&answers, &truth, 1);
        let r10 = recall_at_k(&answers, &truth, 10);
        let (med, p99) = (percentile(times.clone(), 0.5), percentile(times, 0.99));
        let misses = miss_ratios(&answers, &truth);
        println!(
            "hnsw ef {ef}: median {:.3} ms, p99 {:.3} ms, recall@1 {r1:.4}, recall@10 {r10:.4}; \
             {} misses of the nearest, found/exact distance median {:.3}",
            ms(med),
            ms(p99),
            misses.len(),
            quantile(misses, 0.5)
        );
        rows.push((ef, med, p99, r1, r10));
    }
    hnsw.set_ef_search(config.ef_search)?;

    let mut save_load = None;
    if !args.no_save {
        let dir = std::env::temp_dir().join(format!("read-retrieval-bench-{}", std::process::id()));
        let reference = hnsw.search_batch(&queries, args.k)?;
        let started = Instant::now();
        hnsw.save(&dir)?;
        let save = started.elapsed();
        let bytes: u64 = std::fs::read_dir(&dir)
            .context("listing the saved index")?
            .filter_map(|e| e.ok()?.metadata().ok())
            .map(|m| m.len())
            .sum();
        drop(hnsw);
        let started = Instant::now();
        let loaded = HnswIndex::load_expecting(&dir, args.dim, Metric::L2)?;
        let load = started.elapsed();
        let same = loaded.search_batch(&queries, args.k)? == reference;
        std::fs::remove_dir_all(&dir).ok();
        ensure!(same, "the reloaded index answered differently");
        println!(
            "save {:.1} s, load {:.1} s, {:.2} GB on disk, reloaded answers identical",
            save.as_secs_f64(),
            load.as_secs_f64(),
            bytes as f64 / 1e9
        );
        save_load = Some((save, load, bytes));
    }

    println!();
    println!(
        "exact margins: 2nd/1st {:.4} (p10 {:.4}), {k}th/1st {:.4} (p10 {:.4})",
        m.second_median, m.second_p10, m.last_median, m.last_p10
    );
    println!("| n | dim | index | build | query median | p99 | recall@1 | recall@10 |");
    println!("|---|---|---|---|---|---|---|---|");
    println!(
        "| {} | {} | exact | {:.2} s | {:.2} ms | | 1 | 1 |",
        args.n,
        args.dim,
        exact_build.as_secs_f64(),
        ms(exact_latency)
    );
    for (ef, med, p99, r1, r10) in rows {
        println!(
            "| {} | {} | hnsw ef={ef} | {:.1} s | {:.3} ms | {:.3} ms | {r1:.4} | {r10:.4} |",
            args.n,
            args.dim,
            hnsw_build.as_secs_f64(),
            ms(med),
            ms(p99)
        );
    }
    if let Some((save, load, bytes)) = save_load {
        println!();
        println!(
            "save {:.1} s, load {:.1} s, {:.2} GB on disk",
            save.as_secs_f64(),
            load.as_secs_f64(),
            bytes as f64 / 1e9
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(distances: &[f32]) -> Vec<Neighbour> {
        distances
            .iter()
            .enumerate()
            .map(|(index, &distance)| Neighbour { index, distance })
            .collect()
    }

    #[test]
    fn margins_are_the_second_and_last_distances_over_the_first() {
        let truth = vec![at(&[1.0, 2.0, 4.0]), at(&[2.0, 2.0, 3.0]), at(&[0.0, 1.0, 1.0])];
        // The third query sits on a database point and is skipped.
        let m = margins(&truth);
        assert_eq!((m.second_median, m.second_p10), (2.0, 1.0));
        assert_eq!((m.last_median, m.last_p10), (4.0, 1.5));
        assert!(margins(&[at(&[1.0])]).second_median.is_nan());
    }

    #[test]
    fn miss_ratios_count_only_queries_whose_nearest_was_missed() {
        let truth = vec![at(&[1.0, 2.0]), at(&[2.0, 3.0])];
        let mut other = at(&[6.0]);
        other[0].index = 7;
        // The first query's nearest was found; the second's search returned entry 7 at 6.0.
        assert_eq!(miss_ratios(&[at(&[1.0]), other], &truth), vec![3.0]);
    }
}
