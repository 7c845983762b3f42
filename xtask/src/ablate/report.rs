//! The tables: evaluation reports read back, assembled like the paper's Tables 1-3, and
//! written as Markdown and CSV with the provenance (command, commit, seeds, settings).

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use read_planner::{Method, ReferenceKind, ReverseSolver};
use read_sim::{SuccessRate, Task};
use serde::Deserialize;

use super::experiments::{
    EvalSpec, Start, Sweep, TRUTH_RANKS, Table, Training, Variant, cheat_spec, reference_slug,
    sweep_specs,
};

/// The part of `read-cli eval --json` the tables use.
#[derive(Debug, Clone, Deserialize)]
pub struct EvalReport {
    pub episodes: usize,
    pub successes: usize,
    pub failures: BTreeMap<String, usize>,
    pub plan_time_ms: Median,
    /// Absent in reports of read-cli versions before the motion distances.
    pub plan_distance: Option<Median>,
    pub retrieved_distance: Option<Median>,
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

/// Every evaluation's report, by task and spec slug.
#[derive(Debug, Default)]
pub struct Results {
    pub tasks: Vec<Task>,
    pub reports: BTreeMap<(Task, String), EvalReport>,
}

impl Results {
    fn get(&self, task: Task, spec: EvalSpec) -> Option<&EvalReport> {
        self.reports.get(&(task, spec.slug()))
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
    rows: Vec<(Vec<String>, Vec<Option<SuccessRate>>)>,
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
        let cells = results
            .tasks
            .iter()
            .map(|&t| results.reports.get(&(t, slug.to_string())).map(EvalReport::rate));
        self.rows.push((labels, cells.collect()));
    }

    /// The pooled average over tasks, when every task has a result.
    fn average(cells: &[Option<SuccessRate>]) -> Option<SuccessRate> {
        let all: Option<Vec<SuccessRate>> = cells.iter().copied().collect();
        all.filter(|v| !v.is_empty()).map(|v| SuccessRate::pooled(&v))
    }

    fn markdown(&self, tasks: &[Task]) -> String {
        let mut out = format!("## Table {}: {}\n\n{}\n\n", self.id, self.title, self.note);
        let mut header: Vec<String> = self.labels.iter().map(|s| s.to_string()).collect();
        header.extend(tasks.iter().map(|t| t.code().to_string()));
        header.push(format!("Avg{}", tasks.len()));
        let _ = writeln!(out, "| {} |", header.join(" | "));
        let _ = writeln!(out, "|{}", "---|".repeat(header.len()));
        for (labels, cells) in &self.rows {
            let mut line: Vec<String> = labels.clone();
            let show = |c: &Option<SuccessRate>| match c {
                Some(r) => {
                    let [lo, hi] = r.wilson95();
                    format!("{} ({}-{})", percent(r.rate()), percent(lo), percent(hi))
                }
                None => "-".into(),
            };
            line.extend(cells.iter().map(show));
            line.push(match Grid::average(cells) {
                Some(r) => format!("**{}**", show(&Some(r))),
                None => "-".into(),
            });
            let _ = writeln!(out, "| {} |", line.join(" | "));
        }
        out.push('\n');
        out
    }

    fn csv(&self, tasks: &[Task], provenance: &Provenance) -> String {
        let mut out = provenance_comment(provenance);
        let mut header: Vec<&str> = self.labels.clone();
        header.extend(["task", "successes", "episodes", "success_rate", "ci95_low", "ci95_high"]);
        let _ = writeln!(out, "{}", header.join(","));
        for (labels, cells) in &self.rows {
            let named = tasks.iter().map(|t| t.code().to_string()).zip(cells.iter().copied());
            let avg = (format!("Avg{}", tasks.len()), Grid::average(cells));
            for (task, cell) in named.chain(std::iter::once(avg)) {
                let Some(r) = cell else { continue };
                let [lo, hi] = r.wilson95();
                let _ = writeln!(
                    out,
                    "{},{task},{},{},{:.4},{:.4},{:.4}",
                    labels.iter().map(|l| l.replace(',', ";")).collect::<Vec<_>>().join(","),
                    r.successes,
                    r.trials,
                    r.rate(),
                    lo,
                    hi
                );
            }
        }
        out
    }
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
              average pools the episodes of every task.";
    let mut out = Vec::new();
    for &table in tables {
        match table {
            Table::T1 => {
                let mut g = Grid::new(
                    "1",
                    "success per task",
                    &format!(
                        "Each method with its own image retrieval and default N (10 for READ, \
                         100 Euler-Maruyama steps for READ-O and READ-L). {ci}"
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
                for &m in methods {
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
                for &m in methods {
                    g.row(results, vec![method_label(m)], EvalSpec::standard(m).with_steps(0));
                }
                g.row(results, vec!["Cheat".into()], cheat_spec(methods));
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
                         N is inference only, K, lambda, theta_max and the clean-start fraction \
                         (training samples at t = 1 with the retrieved motion as input, a \
                         departure from Alg. 2) retrain. {ci}"
                    ),
                    &["setting", "N", "K", "lambda", "theta_max", "clean starts"],
                );
                for (i, spec) in sweep_specs(sweeps).into_iter().enumerate() {
                    let (k, lambda, theta, clean) = spec.training.variant.hyper_parameters();
                    let setting = char::from(b'A' + (i as u8 % 26)).to_string();
                    let labels = vec![
                        setting,
                        spec.steps.to_string(),
                        k.to_string(),
                        lambda.to_string(),
                        theta.to_string(),
                        clean.to_string(),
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
         the test episodes: refinement helps where the second is smaller.\n\n| task | method | \
         success | median plan time | distance retrieved | distance plan | failures |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for &task in &results.tasks {
        for &m in methods {
            let Some(r) = results.get(task, EvalSpec::standard(m)) else { continue };
            let failures: Vec<String> =
                r.failures.iter().map(|(kind, n)| format!("{n} {kind}")).collect();
            let _ = writeln!(
                out,
                "| {} | {} | {}/{} | {:.1} ms | {} | {} | {} |",
                task.code(),
                method_label(m),
                r.successes,
                r.episodes,
                r.plan_time_ms.median,
                distance(&r.retrieved_distance),
                distance(&r.plan_distance),
                if failures.is_empty() { "none".into() } else { failures.join(", ") }
            );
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

/// Success against N for READ (N = 0 from Table 2b, the rest from Table 3), per task:
/// `(N, rate)` points for each series, task series first, then the average.
pub fn success_against_n(results: &Results) -> Vec<(String, Vec<(usize, f64)>)> {
    let read = |steps| {
        EvalSpec::of(Training { method: Method::Read, variant: Variant::Default }).with_steps(steps)
    };
    let ns: Vec<usize> = std::iter::once(0).chain(super::experiments::SWEEP_N).collect();
    let mut series = Vec::new();
    let mut pooled: Vec<Vec<SuccessRate>> = vec![Vec::new(); ns.len()];
    for &task in &results.tasks {
        let mut points = Vec::new();
        for (i, &n) in ns.iter().enumerate() {
            if let Some(r) = results.get(task, read(n)) {
                points.push((n, r.rate().rate()));
                pooled[i].push(r.rate());
            }
        }
        if !points.is_empty() {
            series.push((task.code().to_string(), points));
        }
    }
    let complete = results.tasks.len();
    let average: Vec<(usize, f64)> = ns
        .iter()
        .zip(&pooled)
        .filter(|(_, v)| v.len() == complete && complete > 0)
        .map(|(&n, v)| (n, SuccessRate::pooled(v).rate()))
        .collect();
    if !average.is_empty() {
        series.push((format!("AVG{complete}"), average));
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
    fn table_one_shows_rates_intervals_and_the_pooled_average() {
        let mut results = Results { tasks: vec![Task::RT, Task::PB], ..Results::default() };
        let read = EvalSpec::standard(Method::Read);
        results.reports.insert((Task::RT, read.slug()), report(8, 10));
        results.reports.insert((Task::PB, read.slug()), report(2, 10));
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
            md.contains("| RT | READ | 8/10 | 12.5 ms | 0.500 | 0.250 | 2 condition not met |"),
            "{md}"
        );
        let (name, csv) = &csvs[0];
        assert_eq!(name, "table1.csv");
        assert!(csv.starts_with("# command: cargo xtask ablate --quick\n# commit: abc1234\n"));
        assert!(csv.contains("READ,10,RT,8,10,0.8000,0.4902,0.9433"), "{csv}");
        assert!(csv.contains("READ,10,Avg2,10,20,0.5000,"), "{csv}");
    }

    #[test]
    fn table_two_b_has_the_reference_rows_beside_the_cheat() {
        let mut results = Results { tasks: vec![Task::RT, Task::PB], ..Results::default() };
        let pixel = reference_slug(ReferenceKind::Pixel);
        results.reports.insert((Task::RT, pixel.clone()), report(3, 10));
        results.reports.insert((Task::PB, pixel), report(6, 10));
        results.reports.insert((Task::RT, reference_slug(ReferenceKind::Mean)), report(1, 10));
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
        assert!(csvs[0].1.contains("Pixel NN,Avg2,9,20,0.4500,"), "{}", csvs[0].1);
    }

    #[test]
    fn success_against_n_joins_retrieval_alone_and_the_sweep() {
        let mut results = Results { tasks: vec![Task::RT], ..Results::default() };
        let read = EvalSpec::standard(Method::Read);
        for (n, k) in [(0, 5), (1, 6), (10, 7), (100, 8)] {
            results.reports.insert((Task::RT, read.with_steps(n).slug()), report(k, 10));
        }
        let series = success_against_n(&results);
        assert_eq!(series.len(), 2);
        assert_eq!(series[0].0, "RT");
        assert_eq!(series[0].1, vec![(0, 0.5), (1, 0.6), (10, 0.7), (100, 0.8)]);
        assert_eq!(series[1].0, "AVG1");
    }
}
