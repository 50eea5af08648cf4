//! `supervisor bench --pool FILE...`: the goal judged over several bench runs.
//!
//! The rounds of one run share the host's moment (its speed that hour, its neighbours'
//! load), so they are not independent samples of the loop against the ring: on this
//! shared host one run's median moved from 0.881 to 0.921 within a morning while each
//! run's own interval was narrower than that. Pooling counts each run's median ratio
//! once and applies the bench's own distribution-free interval of the median
//! ([`median_interval`]) to those values, so the verdict rests on how many runs, at how
//! many moments, fall on either side of the goal.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::report::REPORT_KIND;
use super::stats::{median_index, median_interval, MedianInterval};
use super::table::{interval_line, met_text, ratio_text};
use super::{write_json_report, BenchError, GOAL_RATIO, MEDIAN_CONFIDENCE};
use scenario::exit;

/// The part of a bench report that pooling reads.
#[derive(Deserialize)]
struct ReportView {
    started: String,
    options: OptionsView,
    comparison: ComparisonView,
}

#[derive(Deserialize)]
struct OptionsView {
    rounds: u32,
}

#[derive(Deserialize)]
struct ComparisonView {
    lockstep_over_ring_unstalled: Option<f64>,
    lockstep_over_ring_unstalled_interval: Option<MedianInterval>,
}

/// One bench run, as pooling sees it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PooledRun {
    pub file: PathBuf,
    pub started: String,
    pub rounds: u32,
    /// The run's median unstalled ratio (null when none of its rounds had one).
    pub ratio: Option<f64>,
    /// The interval of that median over the run's own rounds.
    pub interval_of_its_rounds: Option<MedianInterval>,
}

/// The runs and what they say together.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Pool {
    pub goal: &'static str,
    pub runs: Vec<PooledRun>,
    /// Runs with a ratio: the values pooled.
    pub runs_judged: usize,
    pub runs_at_or_above_goal: usize,
    /// The median of the runs' ratios (the lower middle one of an even count).
    pub median_ratio: Option<f64>,
    pub goal_met: Option<bool>,
    /// Where the true median of a run's ratio lies (null under 6 runs).
    pub interval: Option<MedianInterval>,
    /// "met", "not met" or "undecided", by the interval.
    pub goal_verdict_of_interval: Option<&'static str>,
}

/// Reads one bench report; `text` is the content of `file`.
pub fn read_run(file: &Path, text: &str) -> Result<PooledRun, BenchError> {
    let refuse = |why: String| {
        BenchError::BadFlag(format!(
            "`--pool` {}: {why}; give the JSON files `supervisor bench` writes (runs/bench-*.json)",
            file.display()
        ))
    };
    let value: serde_json::Value =
        serde_json::from_str(text).map_err(|e| refuse(format!("not JSON ({e})")))?;
    match value.get("bench") {
        Some(serde_json::Value::String(kind)) if kind == REPORT_KIND => {}
        Some(other) => {
            return Err(refuse(format!(
                "its `bench` is {other}, where a bench report has {REPORT_KIND:?}"
            )))
        }
        None => return Err(refuse("it has no `bench` field".to_owned())),
    }
    // Present but null is a run whose rounds all failed; absent is an older report.
    if value
        .pointer("/comparison/lockstep_over_ring_unstalled")
        .is_none()
    {
        return Err(refuse(
            "a report of an older bench: it has no `comparison.lockstep_over_ring_unstalled`, the ratio the goal is judged on".to_owned(),
        ));
    }
    let report: ReportView = serde_json::from_value(value)
        .map_err(|e| refuse(format!("not a report of this bench ({e})")))?;
    if let Some(r) = report
        .comparison
        .lockstep_over_ring_unstalled
        .filter(|r| !(r.is_finite() && *r > 0.0))
    {
        return Err(refuse(format!(
            "`comparison.lockstep_over_ring_unstalled` = {r}, where a ratio of two rates is a positive number"
        )));
    }
    Ok(PooledRun {
        file: file.to_path_buf(),
        started: report.started,
        rounds: report.options.rounds,
        ratio: report.comparison.lockstep_over_ring_unstalled,
        interval_of_its_rounds: report.comparison.lockstep_over_ring_unstalled_interval,
    })
}

/// Pools `runs`: each run's ratio counted once.
pub fn pool(runs: Vec<PooledRun>) -> Pool {
    let judged: Vec<(usize, f64)> = runs
        .iter()
        .enumerate()
        .filter_map(|(i, r)| r.ratio.map(|v| (i, v)))
        .collect();
    let ratios: Vec<f64> = judged.iter().map(|v| v.1).collect();
    let median_ratio = median_index(&judged).and_then(|i| runs.get(i).and_then(|r| r.ratio));
    let interval = median_interval(&ratios, MEDIAN_CONFIDENCE);
    Pool {
        goal: "each run's median unstalled ratio (lockstep cycles/s over ring round trips/s) >= 0.9, judged on the median over the runs",
        runs_judged: ratios.len(),
        runs_at_or_above_goal: ratios.iter().filter(|r| **r >= GOAL_RATIO).count(),
        median_ratio,
        goal_met: median_ratio.map(|r| r >= GOAL_RATIO),
        interval,
        goal_verdict_of_interval: interval.map(|i| i.verdict(GOAL_RATIO)),
        runs,
    }
}

/// Reads `files`, prints the pooled verdict and writes it to `out` if given.
pub fn run(files: &[PathBuf], out: Option<&Path>) -> Result<u8, BenchError> {
    let mut runs = Vec::with_capacity(files.len());
    let mut seen: Vec<PathBuf> = Vec::with_capacity(files.len());
    for file in files {
        let text = std::fs::read_to_string(file).map_err(|e| {
            BenchError::BadFlag(format!(
                "`--pool` {}: cannot read it ({e}); give the JSON files `supervisor bench` writes",
                file.display()
            ))
        })?;
        // A run given twice would count twice.
        let canonical = std::fs::canonicalize(file).unwrap_or_else(|_| file.clone());
        if seen.contains(&canonical) {
            return Err(BenchError::BadFlag(format!(
                "`--pool` {}: given twice; each run counts once",
                file.display()
            )));
        }
        seen.push(canonical);
        runs.push(read_run(file, &text)?);
    }
    let pooled = pool(runs);
    print(&pooled);
    if let Some(out) = out {
        write_json_report(out, &pooled, "the pool")?;
    }
    Ok(exit::COMPLETED)
}

fn print(pooled: &Pool) {
    let interval_text = |i: Option<MedianInterval>| {
        i.map_or_else(|| "-".to_owned(), |i| format!("{:.3}-{:.3}", i.low, i.high))
    };
    stdout_line!("quadloop bench pool: {} runs", pooled.runs.len());
    stdout_line!(
        "  {:<22} {:>6} {:>7} {:>22}  file",
        "started",
        "rounds",
        "ratio",
        "interval of its rounds"
    );
    for run in &pooled.runs {
        stdout_line!(
            "  {:<22} {:>6} {:>7} {:>22}  {}",
            run.started,
            run.rounds,
            ratio_text(run.ratio),
            interval_text(run.interval_of_its_rounds),
            run.file.display()
        );
    }
    let without = pooled.runs.len() - pooled.runs_judged;
    if without > 0 {
        stdout_line!("  {without} run(s) without a ratio (every round failed): left out");
    }
    let Some(median) = pooled.median_ratio else {
        stdout_line!("  no run has a ratio: nothing to judge");
        return;
    };
    stdout_line!(
        "  median of the {} runs' ratios: {median:.3} (goal: within 10%, >= {GOAL_RATIO}): {}; {} of {} runs at or above it",
        pooled.runs_judged,
        met_text(median),
        pooled.runs_at_or_above_goal,
        pooled.runs_judged,
    );
    stdout_line!("{}", interval_line(pooled.interval, "runs", ""));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run_with(ratio: Option<f64>) -> PooledRun {
        PooledRun {
            file: PathBuf::from("r.json"),
            started: "2026-12-15T10:00:00Z".to_owned(),
            rounds: 21,
            ratio,
            interval_of_its_rounds: None,
        }
    }

    #[test]
    fn each_run_counts_once_and_the_interval_is_the_bench_s_own() {
        let ratios = [
            0.884, 0.881, 0.910, 0.910, 0.921, 0.908, 0.908, 0.940, 0.908,
        ];
        let pooled = pool(ratios.iter().map(|r| run_with(Some(*r))).collect());
        assert_eq!(pooled.runs_judged, 9);
        assert_eq!(pooled.runs_at_or_above_goal, 7);
        assert_eq!(pooled.median_ratio, Some(0.908));
        assert_eq!(pooled.goal_met, Some(true));
        let expected = median_interval(&ratios, MEDIAN_CONFIDENCE);
        assert!(expected.is_some());
        assert_eq!(pooled.interval, expected);
        // Nine values at 95%: the 2nd smallest to the 2nd largest (coverage 96.1%).
        let i = pooled.interval.unwrap_or(MedianInterval {
            low: f64::NAN,
            high: f64::NAN,
            coverage: f64::NAN,
        });
        assert_eq!((i.low, i.high), (0.884, 0.921));
        assert_eq!(pooled.goal_verdict_of_interval, Some("undecided"));
    }

    #[test]
    fn a_run_without_a_ratio_is_listed_but_not_judged() {
        let mut runs: Vec<PooledRun> = [0.95, 0.93, 0.91, 0.92, 0.94, 0.96]
            .iter()
            .map(|r| run_with(Some(*r)))
            .collect();
        runs.push(run_with(None));
        let pooled = pool(runs);
        assert_eq!(pooled.runs.len(), 7);
        assert_eq!(pooled.runs_judged, 6);
        assert_eq!(pooled.runs_at_or_above_goal, 6);
        assert_eq!(pooled.median_ratio, Some(0.93));
        assert_eq!(pooled.goal_verdict_of_interval, Some("met"));
    }

    #[test]
    fn under_six_runs_there_is_a_median_but_no_interval() {
        let pooled = pool(vec![run_with(Some(0.85)), run_with(Some(0.87))]);
        assert_eq!(pooled.median_ratio, Some(0.85));
        assert_eq!(pooled.goal_met, Some(false));
        assert_eq!(pooled.interval, None);
        assert_eq!(pooled.goal_verdict_of_interval, None);
        assert_eq!(pool(Vec::new()).median_ratio, None);
    }

    /// The report's fields as the bench writes them, read back: a rename on either
    /// side fails here.
    #[test]
    fn a_report_as_the_bench_writes_it_is_read() {
        let interval = MedianInterval {
            low: 0.894,
            high: 0.985,
            coverage: 0.973,
        };
        let text = super::super::report::tests::report_json(Some(0.908), Some(interval));
        let run = read_run(Path::new("runs/b.json"), &text);
        assert!(run.is_ok(), "{:?}", run.err());
        let run = run.unwrap_or_else(|_| run_with(None));
        assert_eq!(run.ratio, Some(0.908));
        assert_eq!(run.interval_of_its_rounds, Some(interval));
        assert_eq!(run.rounds, 21);
        assert_eq!(run.started, "2026-12-15T09:29:18Z");
    }

    #[test]
    fn other_files_are_refused_with_the_file_and_what_is_wrong() {
        let summary = r#"{"scenario": "paper", "loop": {}}"#;
        let e = read_run(Path::new("runs/x/summary.json"), summary)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("runs/x/summary.json"), "{e}");
        assert!(e.contains("it has no `bench` field"), "{e}");
        assert!(e.contains("runs/bench-*.json"), "{e}");

        // A report of the bench from before the unstalled ratio.
        let older = super::super::report::tests::report_json(Some(0.9), None)
            .replace("\"lockstep_over_ring_unstalled\"", "\"some_older_ratio\"");
        let e = read_run(Path::new("old.json"), &older)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("an older bench"), "{e}");
        assert!(
            e.contains("`comparison.lockstep_over_ring_unstalled`"),
            "{e}"
        );

        let other = super::super::report::tests::report_json(Some(0.9), None)
            .replace(REPORT_KIND, "something else");
        let e = read_run(Path::new("o.json"), &other)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("\"something else\""), "{e}");

        let e = read_run(
            Path::new("n.json"),
            &super::super::report::tests::report_json(Some(-1.0), None),
        )
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
        assert!(
            e.contains("`comparison.lockstep_over_ring_unstalled` = -1"),
            "{e}"
        );
    }

    #[test]
    fn a_file_given_twice_is_refused() {
        let dir = std::env::temp_dir().join(format!("quadloop-pool-test-{}", std::process::id()));
        let made = std::fs::create_dir_all(&dir);
        assert!(made.is_ok(), "{made:?}");
        let file = dir.join("bench.json");
        let written = std::fs::write(
            &file,
            super::super::report::tests::report_json(Some(0.91), None),
        );
        assert!(written.is_ok(), "{written:?}");
        let twice = run(&[file.clone(), dir.join(".").join("bench.json")], None);
        let _ = std::fs::remove_dir_all(&dir);
        let e = twice.err().map(|e| e.to_string()).unwrap_or_default();
        assert!(e.contains("given twice"), "{e}");
    }
}
