//! A sweep's plan, its cells' files and their merge: what lets one grid run as many
//! independent tasks (`sweep plan`, `sweep cell --index N`, `sweep merge`).
//!
//! The plan folder holds everything a task needs, so that it can sit on a cluster's
//! shared disk: `plan.json` (the base scenario, the mode, the run length, every cell)
//! and, for replay, `timing.csv` (a copy of the recorded timing). A cell's result goes
//! to `cells/<index>/cell.json`, beside a real cell's run files.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::table::{self, write_text};
use super::{cells, check_args, evaluate, Cell, CellResult, SweepArgs, SweepError, SweepMode};
use quadloop_console::files::WriteError;
use scenario::config::ScenarioConfig;
use scenario::replay::RecordedTiming;

/// The plan's file name in its folder.
pub const PLAN_FILE: &str = "plan.json";
/// The copy of the replayed timing beside the plan.
const TIMING_FILE: &str = "timing.csv";

/// Everything a cell's task needs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Plan {
    pub mode: SweepMode,
    /// Length of each run, s.
    pub duration_s: f64,
    /// Where the replayed timing was read from (replay mode).
    pub timing_source: Option<String>,
    pub base: ScenarioConfig,
    pub cells: Vec<Cell>,
}

impl Plan {
    /// The timing the replay cells run on (`None` in the other modes), from the copy
    /// beside the plan in `dir`.
    pub fn timing(&self, dir: &Path) -> Result<Option<RecordedTiming>, SweepError> {
        match self.mode {
            SweepMode::Replay => Ok(Some(RecordedTiming::load(&dir.join(TIMING_FILE))?)),
            SweepMode::Theory | SweepMode::Real => Ok(None),
        }
    }
}

/// Checks the axes, writes the plan (and the timing it replays) into `out`.
pub fn write_plan(base: &ScenarioConfig, args: &SweepArgs, out: &Path) -> Result<Plan, SweepError> {
    check_args(args)?;
    let timing = args
        .timing
        .as_deref()
        .map(RecordedTiming::load)
        .transpose()?;
    std::fs::create_dir_all(out).map_err(WriteError::at(out))?;
    if let Some(timing) = &timing {
        write_text(&out.join(TIMING_FILE), &timing.to_csv())?;
    }
    let plan = Plan {
        mode: args.mode,
        duration_s: args.duration,
        timing_source: args.timing.as_ref().map(|p| p.display().to_string()),
        base: base.clone(),
        cells: cells(args, base),
    };
    write_text(&out.join(PLAN_FILE), &to_json(&plan))?;
    Ok(plan)
}

/// Runs cell `index` of the plan at `plan_path`; writes its `cell.json`.
pub fn run_one_cell(plan_path: &Path, index: usize) -> Result<CellResult, SweepError> {
    let plan: Plan = read_json(plan_path)?;
    let dir = plan_path.parent().unwrap_or(Path::new("."));
    let Some(&cell) = plan.cells.get(index) else {
        return Err(SweepError::BadFlag(format!(
            "`--index` = {index}: the plan {} has cells 0 to {}",
            plan_path.display(),
            plan.cells.len().saturating_sub(1)
        )));
    };
    let timing = plan.timing(dir)?;
    let result = evaluate(index, cell, &plan, timing.as_ref(), dir);
    let cell_dir = cell_dir(dir, index);
    std::fs::create_dir_all(&cell_dir).map_err(WriteError::at(&cell_dir))?;
    write_text(&cell_dir.join("cell.json"), &to_json(&result))?;
    Ok(result)
}

/// Gathers the cells of the plan in `dir` into `sweep.csv`, `sweep.json` and the
/// maps; with cells missing, writes those there are and says which are not.
pub fn merge(dir: &Path) -> Result<Vec<CellResult>, SweepError> {
    let plan_path = dir.join(PLAN_FILE);
    let plan: Plan = read_json(&plan_path)?;
    let mut results = Vec::with_capacity(plan.cells.len());
    let mut missing = Vec::new();
    for index in 0..plan.cells.len() {
        let path = cell_dir(dir, index).join("cell.json");
        if path.exists() {
            results.push(read_json::<CellResult>(&path)?);
        } else {
            missing.push(index);
        }
    }
    table::write(dir, &results)?;
    match missing.first() {
        None => Ok(results),
        Some(&first) => Err(SweepError::Incomplete {
            missing: missing.len(),
            total: plan.cells.len(),
            first,
            plan: plan_path.display().to_string(),
        }),
    }
}

fn cell_dir(dir: &Path, index: usize) -> PathBuf {
    dir.join("cells").join(index.to_string())
}

fn to_json(value: &impl Serialize) -> String {
    serde_json::to_string_pretty(value).unwrap_or_default() + "\n"
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, SweepError> {
    let read_error = |reason: String| SweepError::Read {
        path: path.to_path_buf(),
        reason,
    };
    let text = std::fs::read_to_string(path).map_err(|e| read_error(e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| read_error(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tests::args;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("quadloop-plan-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn a_grid_run_cell_by_cell_and_merged_is_the_grid_run_at_once() {
        let base = scenario::config::preset("paper").expect("preset");
        let grid = args(&["--rates", "250,1000", "--discretizations", "discrete,euler"]);
        let whole = scratch("whole");
        let at_once = crate::run(&base, &grid, &whole).expect("sweep");
        let apart = scratch("apart");
        let plan = write_plan(&base, &grid, &apart).expect("plan");
        assert_eq!(plan.cells.len(), 4);
        for index in [3, 0, 2] {
            run_one_cell(&apart.join(PLAN_FILE), index).expect("cell");
        }
        let err = merge(&apart).expect_err("one cell missing");
        assert!(
            err.to_string()
                .contains("1 of 4 cells have no result yet (first: 1)"),
            "{err}"
        );
        run_one_cell(&apart.join(PLAN_FILE), 1).expect("cell");
        let merged = merge(&apart).expect("complete");
        let read = |d: &Path| std::fs::read_to_string(d.join("sweep.csv")).expect("csv");
        assert_eq!(read(&apart), read(&whole));
        assert_eq!(merged.len(), at_once.len());
        let err = run_one_cell(&apart.join(PLAN_FILE), 4).expect_err("out of the plan");
        assert!(err.to_string().contains("`--index` = 4: the plan"), "{err}");
        for d in [whole, apart] {
            let _ = std::fs::remove_dir_all(d);
        }
    }
}
