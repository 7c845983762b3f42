//! The tables: evaluation reports read back, assembled like the paper's Tables 1-3, and
//! written as Markdown and CSV with the provenance (command, commit, seeds, settings).
//!
//! A cell holds one evaluation per training seed. With one seed it shows the rate and its
//! 95 % Wilson interval; with several, the per-seed rates, their mean, sample standard
//! deviation and range, and the Wilson interval of all seeds' episodes pooled. Rows that
//! depend on no seed (the deterministic reference planners) hold one evaluation.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use read_planner::{Method, ReferenceKind, ReverseSolver};
use read_sim::{SuccessRate, Task};
use serde::Deserialize;

use super::experiments::{
    EvalSpec, Start, Sweep, TRUTH_RANKS, Table, Training, Variant, cheat_spec, reference_slug,
    retrieval_refiners, sweep_specs,
};

/// The part of `read-cli eval --json` the tables use.
#[derive(Debug, Clone, Deserialize)]
pub struct EvalReport {
    pub episodes: usize,
    pub successes: usize,
    pub failures: BTreeMap<String, usize>,
    pub plan_time_ms: Median,
    /// Network calls per plan; absent in reports of read-cli versions before it.
    #[serde(default)]
    pub network_calls: Option<Mean>,
    /// Absent in reports of read-cli versions before the motion distances.
    pub plan_distance: Option<Median>,
    pub retrieved_distance: Option<Median>,
}

/// The mean of a summary in the report.
#[derive(Debug, Clone, Deserialize)]
pub struct Mean {
    pub mean: f64,
}

/// The median of a summary in the report.
#[derive(Debug, Clone, Deserialize)]
pub struct Median {
    pub median: f64,
}

impl EvalReport {
    pub fn load(path: &Path) -> anyhow::Result<EvalReport> {
        let text =
            std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
        serde_json::from_slice(&text)
            .with_context(|| format!("{} is not a read-cli eval report", path.display()))
    }

    pub fn rate(&self) -> SuccessRate {
        SuccessRate { successes: self.successes, trials: self.episodes }
    }
}

/// The evaluations of one cell: `(training seed, rate)` in seed order; the seed is `None`
/// for a row that depends on no seed.
pub type Runs = Vec<(Option<u64>, SuccessRate)>;

/// One cell's reports: `(training seed, report)` in the order they were added.
pub type SeedReports = Vec<(Option<u64>, EvalReport)>;

/// Every evaluation's report, by task and slug (an [`EvalSpec`]'s or a reference
/// planner's), one per training seed.
#[derive(Debug, Default)]
pub struct Results {
    pub tasks: Vec<Task>,
    pub reports: BTreeMap<(Task, String), SeedReports>,
}

impl Results {
    /// Adds the report of `slug` on `task` for `seed`.
    pub fn insert(&mut self, task: Task, slug: String, seed: Option<u64>, report: EvalReport) {
        let runs = self.reports.entry((task, slug)).or_default();
        runs.push((seed, report));
        runs.sort_by_key(|(seed, _)| *seed);
    }

    fn get(&self, task: Task, spec: EvalSpec) -> &[(Option<u64>, EvalReport)] {
        self.reports.get(&(task, spec.slug())).map_or(&[][..], Vec::as_slice)
    }

    fn runs(&self, task: Task, slug: &str) -> Runs {
        let reports = self.reports.get(&(task, slug.to_string())).map_or(&[][..], Vec::as_slice);
        reports.iter().map(|(seed, r)| (*seed, r.rate())).collect()
    }
}

/// A rate's spread over training seeds.
#[derive(Debug, Clone, PartialEq)]
pub struct SeedStats {
    /// The mean of the per-seed rates.
    pub mean: f64,
    /// Their sample standard deviation (n - 1 in the denominator); 0 for one seed.
    pub sd: f64,
    pub min: f64,
    pub max: f64,
    /// Every seed's episodes together (its Wilson interval is the pooled 95 % interval).
    pub pooled: SuccessRate,
}

impl SeedStats {
    /// The statistics of `rates`; `None` for none.
    pub fn of(rates: &[SuccessRate]) -> Option<SeedStats> {
        if rates.is_empty() {
            return None;
        }
        let values: Vec<f64> = rates.iter().map(SuccessRate::rate).collect();
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let sd = if values.len() < 2 {
            0.0
        } else {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        };
        Some(SeedStats {
            mean,
            sd,
            min: values.iter().copied().fold(f64::INFINITY, f64::min),
            max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            pooled: SuccessRate::pooled(rates),
        })
    }
}

/// Where the numbers came from, printed above every table.
#[derive(Debug, Clone)]
pub struct Provenance {
    pub command: String,
    pub commit: String,
    pub lines: Vec<String>,
}

/// One table: label columns, then one column per task and the average.
struct Grid {
    id: &'static str,
    title: String,
    note: String,
    labels: Vec<&'static str>,
    rows: Vec<(Vec<String>, Vec<Runs>)>,
}

fn percent(x: f64) -> String {
    format!("{:.1}", 100.0 * x)
}

impl Grid {
    fn new(id: &'static str, title: &str, note: &str, labels: &[&'static str]) -> Grid {
        Grid {
            id,
            title: title.into(),
            note: note.into(),
            labels: labels.to_vec(),
            rows: Vec::new(),
        }
    }

    fn row(&mut self, results: &Results, labels: Vec<String>, spec: EvalSpec) {
        self.row_of_slug(results, labels, &spec.slug());
    }

    /// A row of the evaluations named `slug` (an [`EvalSpec`]'s or a reference planner's).
    fn row_of_slug(&mut self, results: &Results, labels: Vec<String>, slug: &str) {
        let cells = results.tasks.iter().map(|&t| results.runs(t, slug));
        self.rows.push((labels, cells.collect()));
    }

    fn markdown(&self, tasks: &[Task]) -> String {
        let mut out = format!("## Table {}: {}\n\n{}\n\n", self.id, self.title, self.note);
        let mut header: Vec<String> = self.labels.iter().map(|s| s.to_string()).collect();
        header.extend(tasks.iter().map(|t| t.code().to_string()));
        header.extend(averages(tasks).into_iter().map(|(name, _)| name));
        let _ = writeln!(out, "| {} |", header.join(" | "));
        let _ = writeln!(out, "|{}", "---|".repeat(header.len()));
        for (labels, cells) in &self.rows {
            let mut line: Vec<String> = labels.clone();
            line.extend(cells.iter().map(show));
            for (_, members) in averages(tasks) {
                let average = average(&pick(cells, &members));
                line.push(if average.is_empty() {
                    "-".into()
                } else {
                    format!("**{}**", show(&average))
                });
            }
            let _ = writeln!(out, "| {} |", line.join(" | "));
        }
        out.push('\n');
        out
    }

    fn csv(&self, tasks: &[Task], provenance: &Provenance) -> String {
        let mut out = provenance_comment(provenance);
        let mut header: Vec<&str> = self.labels.clone();
        header.extend([
            "task",
            "seed",
            "successes",
            "episodes",
            "success_rate",
            "ci95_low",
            "ci95_high",
            "seed_mean",
            "seed_sd",
            "seed_min",
            "seed_max",
        ]);
        let _ = writeln!(out, "{}", header.join(","));
        for (labels, cells) in &self.rows {
            let labels = labels.iter().map(|l| l.replace(',', ";")).collect::<Vec<_>>().join(",");
            let named = tasks.iter().map(|t| t.code().to_string()).zip(cells.iter().cloned());
            let avgs = averages(tasks)
                .into_iter()
                .map(|(name, members)| (name, average(&pick(cells, &members))));
            for (task, runs) in named.chain(avgs) {
                let line = |seed: &str, r: &SuccessRate, spread: &str| {
                    let [lo, hi] = r.wilson95();
                    let (k, n, rate) = (r.successes, r.trials, r.rate());
                    format!("{labels},{task},{seed},{k},{n},{rate:.4},{lo:.4},{hi:.4},{spread}\n")
                };
                for (seed, r) in &runs {
                    let seed = seed.map_or_else(|| "none".to_string(), |s| s.to_string());
                    out.push_str(&line(&seed, r, ",,,"));
                }
                if runs.len() >= 2 {
                    let rates: Vec<SuccessRate> = runs.iter().map(|(_, r)| *r).collect();
                    let Some(s) = SeedStats::of(&rates) else { continue };
                    let spread = format!("{:.4},{:.4},{:.4},{:.4}", s.mean, s.sd, s.min, s.max);
                    out.push_str(&line("all", &s.pooled, &spread));
                }
            }
        }
        out
    }
}

/// The averages a table reports, by name, with the positions of the tasks each pools:
/// `Avg<n>` over every task, and Avg6 over the benchmark's first six as well when the run
/// has them and more (the paper's Avg12 beside our part-1 average).
fn averages(tasks: &[Task]) -> Vec<(String, Vec<usize>)> {
    let all = (format!("Avg{}", tasks.len()), (0..tasks.len()).collect());
    let first: Vec<usize> = tasks
        .iter()
        .enumerate()
        .filter(|(_, t)| Task::FIRST_SIX.contains(t))
        .map(|(i, _)| i)
        .collect();
    if first.len() == Task::FIRST_SIX.len() && tasks.len() > first.len() {
        vec![(format!("Avg{}", first.len()), first), all]
    } else {
        vec![all]
    }
}

/// The cells at `positions`.
fn pick(cells: &[Runs], positions: &[usize]) -> Vec<Runs> {
    positions.iter().map(|&i| cells[i].clone()).collect()
}

/// The pooled average over tasks of each seed that every task has (none when a task has
/// no result).
fn average(cells: &[Runs]) -> Runs {
    let Some(first) = cells.first() else { return Vec::new() };
    first
        .iter()
        .filter_map(|&(seed, _)| {
            let per_task: Option<Vec<SuccessRate>> = cells
                .iter()
                .map(|runs| runs.iter().find(|(s, _)| *s == seed).map(|&(_, r)| r))
                .collect();
            per_task.map(|rates| (seed, SuccessRate::pooled(&rates)))
        })
        .collect()
}

/// A cell: `rate (Wilson 95 %)` for one evaluation; for several seeds
/// `mean ± sd [min-max] (pooled Wilson 95 %) per-seed/rates`.
fn show(runs: &Runs) -> String {
    let rates: Vec<SuccessRate> = runs.iter().map(|&(_, r)| r).collect();
    let Some(s) = SeedStats::of(&rates) else { return "-".into() };
    let [lo, hi] = s.pooled.wilson95();
    if rates.len() == 1 {
        return format!("{} ({}-{})", percent(s.mean), percent(lo), percent(hi));
    }
    let per_seed: Vec<String> = rates.iter().map(|r| percent(r.rate())).collect();
    format!(
        "{} ± {} [{}-{}] ({}-{}) {}",
        percent(s.mean),
        percent(s.sd),
        percent(s.min),
        percent(s.max),
        percent(lo),
        percent(hi),
        per_seed.join("/")
    )
}

fn provenance_comment(p: &Provenance) -> String {
    let mut out = format!("# command: {}\n# commit: {}\n", p.command, p.commit);
    for line in &p.lines {
        let _ = writeln!(out, "# {line}");
    }
    out
}

fn method_label(m: Method) -> String {
    match m {
        Method::Read => "READ",
        Method::ReadO => "READ-O",
        Method::ReadL => "READ-L",
        Method::R2Diff => "R2-Diff",
        Method::Deterministic => "Deterministic",
        Method::Ddpm => "DDPM",
        Method::Vpsde => "VPSDE",
        Method::VpsdeCg => "VPSDE+CG",
        Method::Vinn => "VINN",
        Method::DmoEbm => "DMO-EBM",
    }
    .into()
}

fn reference_label(kind: ReferenceKind) -> String {
    match kind {
        ReferenceKind::Mean => "Mean motion",
        ReferenceKind::Random => "Random demo",
        ReferenceKind::Pixel => "Pixel NN",
    }
    .into()
}

/// The grids of the selected tables.
fn grids(
    results: &Results,
    tables: &BTreeSet<Table>,
    methods: &[Method],
    sweeps: &BTreeSet<Sweep>,
) -> Vec<Grid> {
    let ci = "Success rate in % over the test episodes, with the 95 % Wilson interval; the \
              average pools the episodes of every task. With several training seeds a cell \
              reads `mean ± sd [min-max] (pooled 95 %) per-seed rates`: the mean of the \
              per-seed rates, their sample standard deviation and range, the Wilson interval \
              of all seeds' episodes pooled, and each seed's rate in seed order.";
    let mut out = Vec::new();
    for &table in tables {
        match table {
            Table::T1 => {
                let mut g = Grid::new(
                    "1",
                    "success per task",
                    &format!(
                        "Each method with its own image retrieval and default N (10 for READ, \
                         100 Euler-Maruyama steps for READ-O and READ-L). For the baselines N \
                         is their sampler's network calls: 1 for Deterministic, 1000 ancestral \
                         steps for DDPM and R2-Diff (R2-Diff from the retrieved motion, DDPM \
                         from noise), and 0 for VPSDE and VPSDE+CG, whose adaptive ODE solver \
                         chooses its own (the plan-time table below shows the cost). {ci}"
                    ),
                    &["method", "N"],
                );
                for &m in methods {
                    let spec = EvalSpec::standard(m);
                    g.row(results, vec![method_label(m), spec.steps.to_string()], spec);
                }
                out.push(g);
            }
            Table::T2a => {
                let mut g = Grid::new(
                    "2a",
                    "refinement from the i-th nearest motion to the truth",
                    &format!(
                        "Retrieval replaced by the i-th nearest database motion to the test \
                         episode's expert motion (motion distance), then refined with the \
                         method's default N. {ci}"
                    ),
                    &["method", "i"],
                );
                for &m in &retrieval_refiners(methods) {
                    for rank in TRUTH_RANKS {
                        let spec = EvalSpec::standard(m).with_start(Start::TruthNeighbour(rank));
                        g.row(results, vec![method_label(m), rank.to_string()], spec);
                    }
                }
                out.push(g);
            }
            Table::T2b => {
                let mut g = Grid::new(
                    "2b",
                    "retrieval alone (N = 0)",
                    &format!(
                        "The retrieved motion executed without refinement, with each method's \
                         trained image encoder; Cheat is the database motion nearest to the \
                         expert motion. The last three rows learn nothing: the mean training \
                         motion, a random training demonstration (seeded per image), and the \
                         demonstration of the nearest training image by L2 distance over the \
                         network input. {ci}"
                    ),
                    &["retrieval"],
                );
                for &m in &retrieval_refiners(methods) {
                    g.row(results, vec![method_label(m)], EvalSpec::standard(m).with_steps(0));
                }
                if let Some(cheat) = cheat_spec(methods) {
                    g.row(results, vec!["Cheat".into()], cheat);
                }
                for kind in ReferenceKind::ALL {
                    g.row_of_slug(results, vec![reference_label(kind)], &reference_slug(kind));
                }
                out.push(g);
            }
            Table::T2c if methods.contains(&Method::ReadO) => {
                let mut g = Grid::new(
                    "2c",
                    "READ-O with Euler-Maruyama (EM) and with cold diffusion (CD)",
                    &format!(
                        "The same READ-O model and N (100); only the reverse loop differs. {ci}"
                    ),
                    &["READ-O", "N"],
                );
                let em = EvalSpec::standard(Method::ReadO);
                g.row(results, vec!["w/ EM".into(), em.steps.to_string()], em);
                let cd = em.with_solver(ReverseSolver::ColdDiffusion);
                g.row(results, vec!["w/ CD".into(), cd.steps.to_string()], cd);
                out.push(g);
            }
            Table::T3 if methods.contains(&Method::Read) => {
                let mut g = Grid::new(
                    "3",
                    "READ with different hyper-parameters",
                    &format!(
                        "One hyper-parameter changed at a time from the defaults (first row); \
                         N is inference only (N = 0: the retrieved motion itself), K, lambda, \
                         theta_max, the clean-start fraction (training samples at t = 1 with \
                         the retrieved motion as input, a departure from Alg. 2) and the \
                         retrieval objective's weight (InfoNCE on the retrieval score, a \
                         departure from the paper) retrain; the first input is inference \
                         only: MR, the retrieved motion (Alg. 1), or its motion-VAE decoding \
                         Dec(Enc(MR)), a departure from Alg. 1. {ci}"
                    ),
                    &[
                        "setting",
                        "N",
                        "K",
                        "lambda",
                        "theta_max",
                        "clean starts",
                        "retrieval loss",
                        "first input",
                    ],
                );
                for (i, spec) in sweep_specs(sweeps).into_iter().enumerate() {
                    let h = spec.training.variant.hyper_parameters();
                    let setting = char::from(b'A' + (i as u8 % 26)).to_string();
                    let labels = vec![
                        setting,
                        spec.steps.to_string(),
                        h.k.to_string(),
                        h.lambda.to_string(),
                        h.theta_max.to_string(),
                        h.clean_start.to_string(),
                        h.retrieval_loss.to_string(),
                        match spec.start {
                            Start::Decoded => "Dec(Enc(MR))".to_string(),
                            _ => "MR".to_string(),
                        },
                    ];
                    g.row(results, labels, spec);
                }
                out.push(g);
            }
            Table::T2c | Table::T3 => {}
        }
    }
    out
}

fn distance(d: &Option<Median>) -> String {
    d.as_ref().map_or_else(|| "-".into(), |d| format!("{:.3}", d.median))
}

/// Per task and method: median plan time and the failure reasons of the Table 1 runs.
fn details(results: &Results, methods: &[Method]) -> String {
    let mut out = String::from(
        "## Plan times, motion errors and failures (Table 1 runs)\n\nMotion distance \
         (read_motion::distance: camera-frame positions in metres and 0.1 x the 6D rotations) \
         from the retrieved motion and from the refined plan to the expert motion, medians over \
         the test episodes: refinement helps where the second is smaller. One row per training \
         seed. Network calls are the mean per plan after encoding the image (N, or the \
         adaptive solver's count for VPSDE).\n\n| task | method | seed | success | median plan \
         time | network calls | distance retrieved | distance plan | failures \
         |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for &task in &results.tasks {
        for &m in methods {
            for (seed, r) in results.get(task, EvalSpec::standard(m)) {
                let failures: Vec<String> =
                    r.failures.iter().map(|(kind, n)| format!("{n} {kind}")).collect();
                let seed = seed.map_or_else(|| "-".to_string(), |s| s.to_string());
                let _ = writeln!(
                    out,
                    "| {} | {} | {seed} | {}/{} | {:.1} ms | {} | {} | {} | {} |",
                    task.code(),
                    method_label(m),
                    r.successes,
                    r.episodes,
                    r.plan_time_ms.median,
                    r.network_calls
                        .as_ref()
                        .map_or_else(|| "-".into(), |c| format!("{:.1}", c.mean)),
                    distance(&r.retrieved_distance),
                    distance(&r.plan_distance),
                    if failures.is_empty() { "none".into() } else { failures.join(", ") }
                );
            }
        }
    }
    out.push('\n');
    out
}

/// The Markdown report and one CSV per table (`table<id>.csv`).
pub fn render(
    results: &Results,
    tables: &BTreeSet<Table>,
    methods: &[Method],
    sweeps: &BTreeSet<Sweep>,
    provenance: &Provenance,
) -> (String, Vec<(String, String)>) {
    let grids = grids(results, tables, methods, sweeps);
    let mut md = String::from(
        "# Ablation results\n\nWritten by `cargo xtask ablate`; do not edit by hand.\n\n",
    );
    let _ = writeln!(md, "- command: `{}`", provenance.command);
    let _ = writeln!(md, "- commit: `{}`", provenance.commit);
    for line in &provenance.lines {
        let _ = writeln!(md, "- {line}");
    }
    md.push('\n');
    let mut csvs = Vec::new();
    for g in &grids {
        md.push_str(&g.markdown(&results.tasks));
        csvs.push((format!("table{}.csv", g.id), g.csv(&results.tasks, provenance)));
    }
    if tables.contains(&Table::T1) {
        md.push_str(&details(results, methods));
    }
    (md, csvs)
}

/// One point of the plot of success against N: the mean of the per-seed rates and their range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    pub n: usize,
    pub mean: f64,
    pub min: f64,
    pub max: f64,
}

impl Point {
    fn of(n: usize, runs: &Runs) -> Option<Point> {
        let rates: Vec<SuccessRate> = runs.iter().map(|&(_, r)| r).collect();
        SeedStats::of(&rates).map(|s| Point { n, mean: s.mean, min: s.min, max: s.max })
    }
}

/// Success against N for READ (N = 0 from Table 2b, the rest from Table 3), per task: one
/// [`Point`] per N for each series, task series first, then the average (per seed pooled
/// over tasks, then the mean and range over seeds).
pub fn success_against_n(results: &Results) -> Vec<(String, Vec<Point>)> {
    let read = |steps: usize| {
        EvalSpec::of(Training { method: Method::Read, variant: Variant::Default })
            .with_steps(steps)
            .slug()
    };
    let ns: Vec<usize> = std::iter::once(0).chain(super::experiments::SWEEP_N).collect();
    let mut series = Vec::new();
    for &task in &results.tasks {
        let points: Vec<Point> =
            ns.iter().filter_map(|&n| Point::of(n, &results.runs(task, &read(n)))).collect();
        if !points.is_empty() {
            series.push((task.code().to_string(), points));
        }
    }
    let average: Vec<Point> = ns
        .iter()
        .filter_map(|&n| {
            let cells: Vec<Runs> =
                results.tasks.iter().map(|&t| results.runs(t, &read(n))).collect();
            Point::of(n, &average(&cells))
        })
        .collect();
    if !average.is_empty() {
        series.push((format!("AVG{}", results.tasks.len()), average));
    }
    series
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(successes: usize, episodes: usize) -> EvalReport {
        EvalReport {
            episodes,
            successes,
            failures: BTreeMap::from([("condition not met".to_string(), episodes - successes)]),
            plan_time_ms: Median { median: 12.5 },
            network_calls: Some(Mean { mean: 10.0 }),
            plan_distance: Some(Median { median: 0.25 }),
            retrieved_distance: Some(Median { median: 0.5 }),
        }
    }

    fn provenance() -> Provenance {
        Provenance {
            command: "cargo xtask ablate --quick".into(),
            commit: "abc1234".into(),
            lines: vec!["seeds: training 0".into()],
        }
    }

    #[test]
    fn with_more_than_the_first_six_tasks_the_tables_add_avg6_beside_the_whole_average() {
        let mut tasks = Task::FIRST_SIX.to_vec();
        tasks.push(Task::SB);
        let mut results = Results { tasks: tasks.clone(), ..Results::default() };
        let read = EvalSpec::standard(Method::Read);
        // Each of the first six 6/10, SB 0/10: Avg6 pools 36/60 = 60 %, Avg7 36/70 = 51.4 %.
        for &t in &tasks {
            let k = if t == Task::SB { 0 } else { 6 };
            results.insert(t, read.slug(), Some(0), report(k, 10));
        }
        let tables = BTreeSet::from([Table::T1]);
        let (md, csvs) =
            render(&results, &tables, &[Method::Read], &BTreeSet::new(), &provenance());
        assert!(md.contains("| SB | Avg6 | Avg7 |"), "{md}");
        assert!(md.contains("| 0.0 (0.0-27.8) | **60.0 ("), "{md}");
        assert!(md.contains("| **51.4 ("), "{md}");
        assert!(csvs[0].1.contains("READ,10,Avg6,0,36,60,0.6000,"), "{}", csvs[0].1);
        assert!(csvs[0].1.contains("READ,10,Avg7,0,36,70,"), "{}", csvs[0].1);
        // The first six alone: one average.
        assert_eq!(averages(&Task::FIRST_SIX).len(), 1);
    }

    #[test]
    fn table_one_shows_rates_intervals_and_the_pooled_average() {
        let mut results = Results { tasks: vec![Task::RT, Task::PB], ..Results::default() };
        let read = EvalSpec::standard(Method::Read);
        results.insert(Task::RT, read.slug(), Some(0), report(8, 10));
        results.insert(Task::PB, read.slug(), Some(0), report(2, 10));
        let tables = BTreeSet::from([Table::T1]);
        let (md, csvs) = render(
            &results,
            &tables,
            &[Method::Read, Method::ReadO],
            &BTreeSet::new(),
            &provenance(),
        );
        // 8/10 = 80.0 with Wilson (49.0, 94.3); the average pools 10/20 = 50.0.
        assert!(md.contains("| READ | 10 | 80.0 (49.0-94.3) | 20.0 (5.7-51.0) | **50.0 ("), "{md}");
        // READ-O was not evaluated: dashes, and no average.
        assert!(md.contains("| READ-O | 100 | - | - | - |"), "{md}");
        assert!(md.contains("cargo xtask ablate --quick") && md.contains("abc1234"));
        assert!(
            md.contains(
                "| RT | READ | 0 | 8/10 | 12.5 ms | 10.0 | 0.500 | 0.250 | 2 condition not met |"
            ),
            "{md}"
        );
        let (name, csv) = &csvs[0];
        assert_eq!(name, "table1.csv");
        assert!(csv.starts_with("# command: cargo xtask ablate --quick\n# commit: abc1234\n"));
        assert!(csv.contains("READ,10,RT,0,8,10,0.8000,0.4902,0.9433,,,,\n"), "{csv}");
        assert!(csv.contains("READ,10,Avg2,0,10,20,0.5000,"), "{csv}");
        // One seed: no pooled-over-seeds rows.
        assert!(!csv.contains(",all,"), "{csv}");
    }

    #[test]
    fn table_two_b_has_the_reference_rows_beside_the_cheat() {
        let mut results = Results { tasks: vec![Task::RT, Task::PB], ..Results::default() };
        let pixel = reference_slug(ReferenceKind::Pixel);
        results.insert(Task::RT, pixel.clone(), None, report(3, 10));
        results.insert(Task::PB, pixel, None, report(6, 10));
        results.insert(Task::RT, reference_slug(ReferenceKind::Mean), None, report(1, 10));
        let tables = BTreeSet::from([Table::T2b]);
        let (md, csvs) =
            render(&results, &tables, &[Method::Read], &BTreeSet::new(), &provenance());
        // 3/10 = 30.0 (10.8-60.3), 6/10 = 60.0 (31.3-83.2), pooled 9/20 = 45.0 (25.8-65.8).
        assert!(
            md.contains(
                "| Pixel NN | 30.0 (10.8-60.3) | 60.0 (31.3-83.2) | **45.0 (25.8-65.8)** |"
            ),
            "{md}"
        );
        // The mean has no PB result: no average.
        assert!(md.contains("| Mean motion | 10.0 (1.8-40.4) | - | - |"), "{md}");
        assert!(md.contains("| Random demo | - | - | - |"), "{md}");
        let cheat = md.find("| Cheat |").unwrap();
        assert!(cheat < md.find("| Mean motion |").unwrap());
        assert!(csvs[0].1.contains("Pixel NN,Avg2,none,9,20,0.4500,"), "{}", csvs[0].1);
    }

    #[test]
    fn table_three_names_the_first_input_of_each_row() {
        let mut results = Results { tasks: vec![Task::RT], ..Results::default() };
        let read = EvalSpec::standard(Method::Read);
        let decoded = read.with_start(Start::Decoded).with_steps(1);
        results.insert(Task::RT, read.slug(), Some(0), report(4, 10));
        results.insert(Task::RT, decoded.slug(), Some(0), report(7, 10));
        let tables = BTreeSet::from([Table::T3]);
        let sweeps = BTreeSet::from([Sweep::DecodedStart]);
        let (md, _) = render(&results, &tables, &[Method::Read], &sweeps, &provenance());
        // The default row, the decoded start at N = 10 (no result) and at N = 1.
        assert!(md.contains("| A | 10 | 3 | 0.5 | 2 | 0 | 0 | MR | 40.0 "), "{md}");
        assert!(md.contains("| B | 10 | 3 | 0.5 | 2 | 0 | 0 | Dec(Enc(MR)) | - "), "{md}");
        assert!(md.contains("| C | 1 | 3 | 0.5 | 2 | 0 | 0 | Dec(Enc(MR)) | 70.0 "), "{md}");
    }

    #[test]
    fn success_against_n_joins_retrieval_alone_and_the_sweep() {
        let mut results = Results { tasks: vec![Task::RT], ..Results::default() };
        let read = EvalSpec::standard(Method::Read);
        for (n, k) in [(0, 5), (1, 6), (10, 7), (100, 8)] {
            results.insert(Task::RT, read.with_steps(n).slug(), Some(0), report(k, 10));
        }
        let series = success_against_n(&results);
        assert_eq!(series.len(), 2);
        assert_eq!(series[0].0, "RT");
        let point = |n, r| Point { n, mean: r, min: r, max: r };
        assert_eq!(
            series[0].1,
            vec![point(0, 0.5), point(1, 0.6), point(10, 0.7), point(100, 0.8)]
        );
        assert_eq!(series[1].0, "AVG1");
    }

    /// Three seeds: RT 8, 6, 7 of 10 and PB 2, 5, 3 of 10.
    fn three_seeds() -> Results {
        let mut results = Results { tasks: vec![Task::RT, Task::PB], ..Results::default() };
        let read = EvalSpec::standard(Method::Read);
        for (seed, rt, pb) in [(0, 8, 2), (1, 6, 5), (2, 7, 3)] {
            // Inserted out of order: the cells list seeds in order all the same.
            results.insert(Task::PB, read.slug(), Some(seed), report(pb, 10));
            results.insert(Task::RT, read.slug(), Some(seed), report(rt, 10));
        }
        results
    }

    #[test]
    fn seed_statistics_golden_values() {
        let rates: Vec<SuccessRate> =
            [8, 6, 7].map(|k| SuccessRate { successes: k, trials: 10 }).to_vec();
        let s = SeedStats::of(&rates).unwrap();
        // Mean 0.7; deviations 0.1, -0.1, 0: sample variance 0.02 / 2 = 0.01.
        assert!((s.mean - 0.7).abs() < 1e-12 && (s.sd - 0.1).abs() < 1e-12, "{s:?}");
        assert_eq!((s.min, s.max), (0.6, 0.8));
        assert_eq!(s.pooled, SuccessRate { successes: 21, trials: 30 });
        let one = SeedStats::of(&rates[..1]).unwrap();
        assert_eq!((one.mean, one.sd, one.min, one.max), (0.8, 0.0, 0.8, 0.8));
        assert!(SeedStats::of(&[]).is_none());
    }

    #[test]
    fn tables_over_seeds_show_per_seed_rates_mean_spread_and_the_pooled_interval() {
        let results = three_seeds();
        let tables = BTreeSet::from([Table::T1]);
        let (md, csvs) =
            render(&results, &tables, &[Method::Read], &BTreeSet::new(), &provenance());
        // RT: mean 70.0, sd 10.0, range 60-80, pooled 21/30 has Wilson (52.1, 83.3).
        // PB: 2, 5, 3 of 10: mean 33.3, sd 15.3, pooled 10/30 (19.2, 51.2).
        // Avg2 per seed: 10/20, 11/20, 10/20: mean 51.7, sd 2.9; pooled 31/60 (39.3, 63.8).
        assert!(
            md.contains(
                "| READ | 10 | 70.0 ± 10.0 [60.0-80.0] (52.1-83.3) 80.0/60.0/70.0 | \
                 33.3 ± 15.3 [20.0-50.0] (19.2-51.2) 20.0/50.0/30.0 | \
                 **51.7 ± 2.9 [50.0-55.0] (39.3-63.8) 50.0/55.0/50.0** |"
            ),
            "{md}"
        );
        let csv = &csvs[0].1;
        assert!(csv.contains("READ,10,RT,1,6,10,0.6000,"), "{csv}");
        assert!(
            csv.contains("READ,10,RT,all,21,30,0.7000,0.5212,0.8334,0.7000,0.1000,0.6000,0.8000\n"),
            "{csv}"
        );
        assert!(
            csv.contains(
                "READ,10,Avg2,all,31,60,0.5167,0.3931,0.6382,0.5167,0.0289,0.5000,0.5500\n"
            ),
            "{csv}"
        );
        // The details list each seed's run.
        assert!(md.contains("| PB | READ | 2 | 3/10 |"), "{md}");
    }

    #[test]
    fn a_task_missing_a_seed_leaves_that_seed_out_of_the_average() {
        let mut results = three_seeds();
        let read = EvalSpec::standard(Method::Read);
        results.reports.get_mut(&(Task::PB, read.slug())).unwrap().retain(|(s, _)| *s != Some(1));
        let cells: Vec<Runs> =
            results.tasks.iter().map(|&t| results.runs(t, &read.slug())).collect();
        let avg = average(&cells);
        let seeds: Vec<Option<u64>> = avg.iter().map(|(s, _)| *s).collect();
        assert_eq!(seeds, [Some(0), Some(2)]);
        assert_eq!(avg[1].1, SuccessRate { successes: 10, trials: 20 });
    }

    #[test]
    fn success_against_n_over_seeds_gives_the_mean_and_the_range() {
        let mut results = Results { tasks: vec![Task::RT], ..Results::default() };
        let read = EvalSpec::standard(Method::Read);
        for (seed, k0, k10) in [(0, 5, 9), (1, 3, 6), (2, 4, 6)] {
            results.insert(Task::RT, read.with_steps(0).slug(), Some(seed), report(k0, 10));
            results.insert(Task::RT, read.slug(), Some(seed), report(k10, 10));
        }
        let series = success_against_n(&results);
        let rt = &series[0].1;
        assert_eq!(rt.len(), 2);
        assert_eq!((rt[0].n, rt[0].min, rt[0].max), (0, 0.3, 0.5));
        assert!((rt[0].mean - 0.4).abs() < 1e-12);
        assert_eq!((rt[1].n, rt[1].min, rt[1].max), (10, 0.6, 0.9));
        assert!((rt[1].mean - 0.7).abs() < 1e-12);
        // One task: the average is the task.
        assert_eq!(series[1].1, *rt);
    }
}
