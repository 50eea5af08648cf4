//! Deterministic synthetic inputs for the figures: a smooth flight record, and
//! latency histograms and series with misses. The tests draw them, and so does
//! the `render_figures` example, which writes figures for a visual check.

use hdrhistogram::{CreationError, Histogram};

use quadloop_core::outcome::MissClass;
use quadloop_core::record::TrajectoryRow;

/// A smooth synthetic flight of `n` rows `dt` s apart: a circle in x-y, a climb
/// in z, an estimate that peaks at the start and converges, and a reference
/// slightly ahead.
pub fn flight(n: usize, dt: f64) -> Vec<TrajectoryRow> {
    (0..n)
        .map(|k| {
            let t = k as f64 * dt;
            let w = 0.5;
            let (s, c) = (w * t).sin_cos();
            let err = 0.3 * (-5.0 * t).exp();
            TrajectoryRow {
                t,
                position: [c, s, 1.0 - (-t).exp()],
                velocity: [-w * s, w * c, (-t).exp()],
                attitude: [0.1 * s, -0.1 * c, 0.0],
                attitude_rate: [0.1 * w * c, 0.1 * w * s, 0.0],
                position_ref: [c, s, 1.0],
                velocity_ref: [-w * s, w * c, 0.0],
                attitude_ref: [0.1 * s, -0.1 * c],
                attitude_rate_ref: [0.1 * w * c, 0.1 * w * s],
                position_hat: [c + err, s - err, 1.0 - (-t).exp() + err],
                velocity_hat: [-w * s + 3.0 * err, w * c, (-t).exp() - err],
                attitude_hat: [0.1 * s + err, -0.1 * c - err],
                attitude_rate_hat: [0.1 * w * c + 2.0 * err, 0.1 * w * s],
                inputs: [0.0; 4],
            }
        })
        .collect()
}

/// A 64-bit LCG (Knuth's MMIX constants) giving uniforms in (0, 1).
struct Lcg(u64);

impl Lcg {
    fn uniform(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// A standard normal (Box-Muller).
    fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// An empty latency histogram, ns, from 1 ns to 60 s at three significant digits.
///
/// # Errors
///
/// Only if hdrhistogram rejects these bounds, which it accepts.
pub fn latency_histogram() -> Result<Histogram<u64>, CreationError> {
    Histogram::new_with_bounds(1, 60_000_000_000, 3)
}

/// `n` lognormal latencies around `median_us` with log-deviation `sigma`, recorded
/// in ns into a [`latency_histogram`], with a rare 10x tail; the same `seed` gives
/// the same histogram. Latencies beyond the histogram's range count as its highest value.
///
/// # Errors
///
/// As [`latency_histogram`].
pub fn lognormal_histogram(
    seed: u64,
    n: usize,
    median_us: f64,
    sigma: f64,
) -> Result<Histogram<u64>, CreationError> {
    let mut rng = Lcg(seed);
    let mut h = latency_histogram()?;
    for _ in 0..n {
        let tail = if rng.uniform() < 0.002 { 10.0 } else { 1.0 };
        let ns = median_us * 1000.0 * tail * (sigma * rng.normal()).exp();
        h.saturating_record(ns.max(1.0) as u64);
    }
    Ok(h)
}

/// A missed cycle: (time s, class).
pub type Miss = (f64, MissClass);

/// `n` cycles at 1 kHz: (time s, end-to-end latency us) around `base_us` with
/// noise and a spike every 4999 cycles, and the misses (time s, class) of the
/// classes "stage-late" (at the spikes), "host-stall" and "lost".
pub fn latency_series(n: usize, base_us: f64) -> (Vec<(f64, f64)>, Vec<Miss>) {
    let mut rng = Lcg(7);
    let mut misses = Vec::new();
    let end_to_end = (0..n)
        .map(|k| {
            let t = k as f64 * 1e-3;
            let mut us = base_us * (0.15 * rng.normal()).exp();
            if k % 4999 == 2500 {
                us *= 6.0;
                misses.push((t, MissClass::StageLate));
            }
            if k % 7919 == 100 {
                misses.push((t, MissClass::HostStall));
            }
            if k % 6007 == 3000 {
                misses.push((t, MissClass::Lost));
            }
            (t, us)
        })
        .collect();
    (end_to_end, misses)
}
