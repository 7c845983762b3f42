//! A small job runner: external commands with dependencies, run on a fixed number of
//! workers, with progress, logs, and reuse of outputs an identical earlier command made.
//!
//! A job's command line is recorded beside its output (`<output>.job`) once it succeeds;
//! a later run skips the job when the output exists and the recorded command line is the
//! same. Jobs write their output themselves, atomically (read-cli does), so an interrupted
//! job leaves no output and is run again.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

/// One external command.
#[derive(Debug, Clone)]
pub struct Job {
    /// Shown in the progress display and errors.
    pub name: String,
    pub program: PathBuf,
    pub args: Vec<String>,
    /// Environment variables set for the command.
    pub env: Vec<(String, String)>,
    /// The file or directory the command makes; its existence plus a matching record means done.
    pub output: PathBuf,
    /// stdout and stderr go here.
    pub log: PathBuf,
    /// Indices of jobs that must finish first.
    pub deps: Vec<usize>,
    /// What the output depends on beyond the command line (a named recipe's content, which
    /// can change under the same name): part of the record, so a change runs the job again.
    pub context: Vec<String>,
    /// Estimated one-thread seconds, for the time printed before a run.
    pub estimate_s: f64,
}

impl Job {
    fn record_path(&self) -> PathBuf {
        let mut p = self.output.as_os_str().to_owned();
        p.push(".job");
        PathBuf::from(p)
    }

    /// The record that identifies this job's output.
    fn record(&self) -> String {
        let mut words = vec![self.program.file_name().map_or_else(
            || self.program.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        )];
        words.extend(self.args.iter().cloned());
        words.extend(self.env.iter().map(|(k, v)| format!("{k}={v}")));
        words.extend(self.context.iter().cloned());
        serde_json::to_string_pretty(&words).unwrap_or_default() + "\n"
    }

    /// Whether an earlier run of the same command made the output.
    fn is_done(&self) -> bool {
        self.output.exists()
            && std::fs::read_to_string(self.record_path()).is_ok_and(|r| r == self.record())
    }
}

/// Which of `jobs` an earlier run finished and can be reused: its own record matches and so
/// does every dependency's, recursively (an evaluation of a model that trains again is
/// stale, whatever its record says). Dependencies come before their dependants.
pub fn reusable(jobs: &[Job]) -> Vec<bool> {
    let mut done = Vec::with_capacity(jobs.len());
    for job in jobs {
        let deps_done = job.deps.iter().all(|&d| done.get(d).copied().unwrap_or(false));
        done.push(deps_done && job.is_done());
    }
    done
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    Pending,
    Running,
    Done,
    Failed,
}

/// What a run did.
#[derive(Debug, Default)]
pub struct Summary {
    pub ran: usize,
    pub reused: usize,
    /// Wall time of each job that ran, by index.
    pub seconds: Vec<(usize, f64)>,
}

struct Shared {
    states: Vec<State>,
    failure: Option<String>,
    summary: Summary,
}

/// Runs `jobs` on `workers` threads, in list order as far as dependencies allow. Stops
/// starting jobs after the first failure and returns its error (with the log's tail).
pub fn run(jobs: &[Job], workers: usize, progress: &MultiProgress) -> anyhow::Result<Summary> {
    for (i, job) in jobs.iter().enumerate() {
        if let Some(&d) = job.deps.iter().find(|&&d| d >= i) {
            bail!("job {} ({}) depends on a later job {d}", i, job.name);
        }
    }
    let mut states = vec![State::Pending; jobs.len()];
    let mut summary = Summary::default();
    for (i, done) in reusable(jobs).into_iter().enumerate() {
        if done {
            states[i] = State::Done;
            summary.reused += 1;
        }
    }
    let total = progress.add(ProgressBar::new(jobs.len() as u64));
    total.set_style(
        ProgressStyle::with_template(
            "ablate [{elapsed_precise}] {wide_bar} {pos}/{len} jobs {msg}",
        )
        .context("progress template")?,
    );
    total.set_position(summary.reused as u64);
    total.set_message(format!("({} reused)", summary.reused));
    let shared = Mutex::new(Shared { states, failure: None, summary });
    let wake = Condvar::new();
    std::thread::scope(|scope| {
        for _ in 0..workers.max(1) {
            let line = progress.add(ProgressBar::new_spinner());
            line.set_style(
                ProgressStyle::with_template("  {spinner} [{elapsed}] {msg}")
                    .unwrap_or_else(|_| ProgressStyle::default_spinner()),
            );
            line.enable_steady_tick(Duration::from_millis(250));
            let (shared, wake, total) = (&shared, &wake, &total);
            scope.spawn(move || {
                worker(jobs, shared, wake, &line, total);
                line.finish_and_clear();
            });
        }
    });
    total.finish();
    let shared = shared.into_inner().map_err(|_| anyhow::anyhow!("a worker panicked"))?;
    if let Some(failure) = shared.failure {
        bail!(failure);
    }
    Ok(shared.summary)
}

fn worker(
    jobs: &[Job],
    shared: &Mutex<Shared>,
    wake: &Condvar,
    line: &ProgressBar,
    total: &ProgressBar,
) {
    loop {
        let next = {
            let Ok(mut s) = shared.lock() else { return };
            loop {
                if s.failure.is_some() {
                    break None;
                }
                let ready = (0..jobs.len()).find(|&i| {
                    s.states[i] == State::Pending
                        && jobs[i].deps.iter().all(|&d| s.states[d] == State::Done)
                });
                if let Some(i) = ready {
                    s.states[i] = State::Running;
                    break Some(i);
                }
                if !s.states.contains(&State::Pending) {
                    break None;
                }
                let Ok(guard) = wake.wait(s) else { return };
                s = guard;
            }
        };
        let Some(i) = next else {
            wake.notify_all();
            return;
        };
        line.reset_elapsed();
        line.set_message(jobs[i].name.clone());
        let started = Instant::now();
        let result = execute(&jobs[i]);
        let Ok(mut s) = shared.lock() else { return };
        match result {
            Ok(()) => {
                s.states[i] = State::Done;
                s.summary.ran += 1;
                s.summary.seconds.push((i, started.elapsed().as_secs_f64()));
                total.inc(1);
            }
            Err(e) => {
                s.states[i] = State::Failed;
                s.failure.get_or_insert(format!("{:#}", e));
            }
        }
        drop(s);
        line.set_message("idle");
        wake.notify_all();
    }
}

/// Runs one job to completion, recording it when it succeeds.
fn execute(job: &Job) -> anyhow::Result<()> {
    for dir in [job.log.parent(), job.output.parent()].into_iter().flatten() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let log = std::fs::File::create(&job.log)
        .with_context(|| format!("cannot create {}", job.log.display()))?;
    let status = Command::new(&job.program)
        .args(&job.args)
        .envs(job.env.iter().map(|(k, v)| (k, v)))
        .stdin(Stdio::null())
        .stdout(log.try_clone().context("log file")?)
        .stderr(log)
        .status()
        .with_context(|| format!("{}: cannot start {}", job.name, job.program.display()))?;
    if !status.success() {
        bail!(
            "{} failed ({status}); the end of its log {}:\n{}",
            job.name,
            job.log.display(),
            tail(&job.log, 20)
        );
    }
    if !job.output.exists() {
        bail!("{} succeeded but did not write {}", job.name, job.output.display());
    }
    write_atomic(&job.record_path(), job.record().as_bytes())
}

/// The last `lines` lines of a text file (empty when unreadable).
fn tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}

/// Writes `bytes` atomically ([`read_fs::write_atomic`]), creating the parent directory.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    read_fs::write_atomic(path, bytes).with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shell(name: &str, script: &str, output: &Path, dir: &Path, deps: Vec<usize>) -> Job {
        Job {
            name: name.into(),
            program: "sh".into(),
            args: vec!["-c".into(), script.into()],
            env: vec![("ABLATE_TEST".into(), "1".into())],
            output: output.to_path_buf(),
            log: dir.join(format!("{name}.log")),
            deps,
            context: Vec::new(),
            estimate_s: 1.0,
        }
    }

    #[test]
    fn dependencies_run_first_and_finished_jobs_are_reused() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        // b copies a, so it fails unless a ran before it.
        let jobs = vec![
            shell("a", &format!("echo $ABLATE_TEST > {}", a.display()), &a, dir.path(), vec![]),
            shell("b", &format!("cp {} {}", a.display(), b.display()), &b, dir.path(), vec![0]),
        ];
        let hidden = MultiProgress::with_draw_target(indicatif::ProgressDrawTarget::hidden());
        // One second each on two workers is a minute's sixtieth; done jobs cost nothing.
        let minutes =
            |jobs: &[Job], workers| super::super::estimate::remaining(jobs, workers).minutes;
        assert!((minutes(&jobs, 2) - 1.0 / 60.0).abs() < 1e-12);
        let first = run(&jobs, 2, &hidden).unwrap();
        assert_eq!((first.ran, first.reused), (2, 0));
        assert!(minutes(&jobs, 2).is_sign_positive() && minutes(&jobs, 2) == 0.0);
        assert_eq!(std::fs::read_to_string(&b).unwrap(), "1\n");
        let again = run(&jobs, 2, &hidden).unwrap();
        assert_eq!((again.ran, again.reused), (0, 2));
        // A changed command line is not the same job: it runs again.
        let mut changed = jobs.clone();
        changed[1].args[1].push_str(" && true");
        let third = run(&changed, 1, &hidden).unwrap();
        assert_eq!((third.ran, third.reused), (1, 1));
        // So is a changed context, and a job whose dependency runs again runs after it.
        let mut recontexted = changed.clone();
        recontexted[0].context.push("recipe quick: something else".into());
        assert_eq!(reusable(&recontexted), [false, false]);
        let fourth = run(&recontexted, 1, &hidden).unwrap();
        assert_eq!((fourth.ran, fourth.reused), (2, 0));
        assert_eq!(reusable(&recontexted), [true, true]);
    }

    #[test]
    fn a_failure_stops_dependants_and_names_the_job_and_its_log() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        let jobs = vec![
            shell("bad", "echo something broke >&2; exit 3", &a, dir.path(), vec![]),
            shell("after", &format!("touch {}", b.display()), &b, dir.path(), vec![0]),
        ];
        let hidden = MultiProgress::with_draw_target(indicatif::ProgressDrawTarget::hidden());
        let e = run(&jobs, 2, &hidden).unwrap_err().to_string();
        assert!(e.contains("bad failed") && e.contains("something broke"), "{e}");
        assert!(!b.exists(), "a job whose dependency failed must not run");
        // A job that exits 0 without its output is a failure too.
        let silent = vec![shell("silent", "true", &a, dir.path(), vec![])];
        let e = run(&silent, 1, &hidden).unwrap_err().to_string();
        assert!(e.contains("did not write"), "{e}");
        let backwards = vec![shell("x", "true", &a, dir.path(), vec![0])];
        assert!(run(&backwards, 1, &hidden).is_err());
    }
}
