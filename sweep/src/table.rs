//! The grid's files: `sweep.csv`, `sweep.json` and the heat maps.

use std::path::Path;

use super::evaluate::serde_name;
use super::{CellResult, SweepError, Theory};
use figures::{write_sweep_maps, MapCell};
use quadloop_console::files::WriteError;

/// Writes `sweep.csv`, `sweep.json` and the maps of `results` into `out`. A map that
/// cannot be drawn is a warning: the tables are the record.
pub fn write(out: &Path, results: &[CellResult]) -> Result<(), SweepError> {
    write_text(&out.join("sweep.csv"), &csv(results))?;
    let json = serde_json::to_string_pretty(results).unwrap_or_default();
    write_text(&out.join("sweep.json"), &(json + "\n"))?;
    // An adaptive cell's eps is no point on the maps' eps axis: the tables have it.
    let cells: Vec<MapCell> = results
        .iter()
        .filter(|r| r.cell.adaptive_eps.is_none())
        .map(map_cell)
        .collect();
    if let Err(e) = write_sweep_maps(&cells, out) {
        stderr_line!("warning: the sweep's maps were not drawn: {e}");
    }
    Ok(())
}

/// Writes `text` to `path`, the error naming the path.
pub(super) fn write_text(path: &Path, text: &str) -> Result<(), SweepError> {
    std::fs::write(path, text).map_err(|e| SweepError::Write(WriteError::at(path)(e)))
}

fn map_cell(r: &CellResult) -> MapCell {
    MapCell {
        rate_hz: r.cell.rate_hz,
        eps: r.cell.eps,
        discretization: r.cell.discretization,
        interval: r.cell.interval,
        noise_std_m: r.cell.noise_std_m,
        mass_scale: r.cell.mass_scale,
        outcome: r.outcome,
        theory_stable: r.theory.map(|t| t == Theory::Stable),
        max_position_error_m: r.max_estimation_error.map(|e| e[0]),
        observer_growth_rate_per_s: r.observer_growth_rate_per_s,
    }
}

/// `sweep.csv`: one row per cell; an empty field is a value the cell does not have.
pub fn csv(results: &[CellResult]) -> String {
    let mut out = String::from(
        "index,rate_hz,eps,discretization,interval,noise_std_m,mass_scale,spectral_radius,\
         theory,outcome,end_t_s,rms_tracking_m,max_err_position_m,max_err_velocity_mps,\
         max_err_acceleration_mps2,max_err_jerk_mps3,misses_stage_late,misses_host_stall,\
         misses_tick_late,misses_lost,tick_jitter_p99_us,end_to_end_p99_us,growth_rate_per_s,\
         eps_policy,eps_final,observer_growth_rate_per_s\n",
    );
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:e}"));
    for r in results {
        let e = r
            .max_estimation_error
            .map(|e| e.map(Some))
            .unwrap_or([None; 4]);
        let m = r
            .misses
            .map(|m| m.map(|n| n.to_string()))
            .unwrap_or_default();
        let fields = [
            r.index.to_string(),
            r.cell.rate_hz.to_string(),
            r.cell.eps.to_string(),
            serde_name(&r.cell.discretization),
            serde_name(&r.cell.interval),
            r.cell.noise_std_m.to_string(),
            r.cell.mass_scale.to_string(),
            opt(r.spectral_radius),
            r.theory.map(|t| serde_name(&t)).unwrap_or_default(),
            r.outcome.to_string(),
            opt(r.end_t_s),
            opt(r.rms_tracking_m),
            opt(e[0]),
            opt(e[1]),
            opt(e[2]),
            opt(e[3]),
            m[0].clone(),
            m[1].clone(),
            m[2].clone(),
            m[3].clone(),
            opt(r.tick_jitter_p99_us),
            opt(r.end_to_end_p99_us),
            opt(r.growth_rate_per_s),
            if r.cell.adaptive_eps.is_some() {
                "adaptive"
            } else {
                "fixed"
            }
            .to_owned(),
            opt(r.eps_final),
            opt(r.observer_growth_rate_per_s),
        ];
        out.push_str(&fields.join(","));
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tests::args;
    use crate::{cells, evaluate, Plan, SweepMode};

    #[test]
    fn the_csv_has_a_row_per_cell_and_a_field_per_column() {
        let base = scenario::config::preset("paper").expect("preset");
        let a = args(&["--rates", "250,1000"]);
        let plan = Plan {
            mode: SweepMode::Theory,
            duration_s: 1.0,
            timing_source: None,
            cells: cells(&a, &base),
            base,
        };
        let results: Vec<CellResult> = plan
            .cells
            .iter()
            .enumerate()
            .map(|(i, &c)| evaluate(i, c, &plan, None, Path::new("unused")))
            .collect();
        let text = csv(&results);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 1 + 6);
        let columns = lines[0].split(',').count();
        assert!(lines.iter().all(|l| l.split(',').count() == columns));
        assert!(lines[2].contains(",euler,measured,") && lines[2].contains(",unstable,not-run,"));
    }
}
