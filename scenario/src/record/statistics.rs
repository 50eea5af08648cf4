//! The run's statistics, accumulated cycle by cycle as the record grows.

use super::CycleRecord;

/// Running statistics of a run, updated once per cycle without allocating.
#[derive(Debug, Clone, PartialEq)]
pub struct RunStatistics {
    settle_s: f64,
    cycles: u64,
    sum_sq_tracking: [f64; 3],
    max_tracking: [f64; 3],
    max_estimation: [[f64; 4]; 3],
    cycles_after_settle: u64,
    max_inputs: [f64; 4],
    saturated_cycles: u64,
}

impl RunStatistics {
    pub fn new(settle_s: f64) -> Self {
        Self {
            settle_s,
            cycles: 0,
            sum_sq_tracking: [0.0; 3],
            max_tracking: [0.0; 3],
            max_estimation: [[0.0; 4]; 3],
            cycles_after_settle: 0,
            max_inputs: [0.0; 4],
            saturated_cycles: 0,
        }
    }

    pub fn add(&mut self, record: &CycleRecord) {
        let row = &record.row;
        self.cycles += 1;
        for i in 0..3 {
            let e = row.position[i] - row.position_ref[i];
            self.sum_sq_tracking[i] += e * e;
            self.max_tracking[i] = self.max_tracking[i].max(e.abs());
        }
        if row.t >= self.settle_s {
            self.cycles_after_settle += 1;
            for i in 0..3 {
                for k in 0..4 {
                    let e = (record.estimate.axes[i][k] - record.truth_chain.axes[i][k]).abs();
                    self.max_estimation[i][k] = self.max_estimation[i][k].max(e);
                }
            }
        }
        for (m, u) in self.max_inputs.iter_mut().zip(row.inputs) {
            *m = m.max(u.abs());
        }
        self.saturated_cycles += u64::from(record.saturated);
    }

    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    pub fn rms_tracking(&self) -> [f64; 3] {
        let n = self.cycles.max(1) as f64;
        self.sum_sq_tracking.map(|s| (s / n).sqrt())
    }

    /// Largest absolute position error per axis, m.
    pub fn max_tracking(&self) -> [f64; 3] {
        self.max_tracking
    }

    /// From when on the estimation error counts, s.
    pub fn settle_s(&self) -> f64 {
        self.settle_s
    }

    /// Per axis, the largest absolute error of each chain component from `settle_s` on.
    pub fn max_estimation(&self) -> [[f64; 4]; 3] {
        self.max_estimation
    }

    /// Cycles from `settle_s` on, over which the estimation error is taken.
    pub fn cycles_after_settle(&self) -> u64 {
        self.cycles_after_settle
    }

    /// Largest `|tau1|, |tau2|, |tau3|, |tau4|` applied.
    pub fn max_inputs(&self) -> [f64; 4] {
        self.max_inputs
    }

    /// Cycles in which the peaking guard clamped anything.
    pub fn saturated_cycles(&self) -> u64 {
        self.saturated_cycles
    }
}
