//! The loop's three roles for the peer runtimes, without a transport: the same
//! mathematics as `supervisor run` (the project's own plant, `estimator::process::Estimator`
//! and `controller::process::Commander` on the `paper` scenario), the plant on an
//! absolute-clock tick as the realtime plant is, and every cycle judged by the loop's
//! deadline rule from the same stamps ([`timing::periodic::PeriodicAccount`]). A runtime
//! gives the plant a [`PlantLink`] and moves the estimator's and the controller's frames;
//! everything measured is here, so that only the runtime differs.

use std::time::Instant;

use anyhow::{anyhow, Context};
use serde::{Deserialize, Serialize};

use controller::process::Commander;
use estimator::process::Estimator;
use estimator::HighGainObserver;
use frames::{
    CommandFrame, EstimateFrame, Frame, MeasurementFrame, FLAG_FINAL, FLAG_LOCKSTEP, NO_SEQUENCE,
};
use plant::vehicle::{SimulatedVehicle, Vehicle};
use plant::Plant;
use quadloop_core::clock::ns_to_s;
use quadloop_core::RigidBodyState;
use scenario::config;
use scenario::validate::{self, Scenario};
use timing::histogram::Percentiles;
use timing::periodic::{Answer, PeriodicAccount};

pub mod wire;

/// The `paper` preset at `rate_hz` for `duration_s`, validated as `supervisor run`
/// validates it.
pub fn paper(rate_hz: f64, duration_s: f64) -> anyhow::Result<Scenario> {
    let mut c = config::preset("paper").ok_or_else(|| anyhow!("the `paper` preset is missing"))?;
    c.run.rate_hz = rate_hz;
    c.run.duration_s = Some(duration_s);
    validate::validate(c, false).map_err(|e| anyhow!("the paper scenario at {rate_hz} Hz: {e}"))
}

/// The estimator role of `scenario`.
pub fn estimator(scenario: &Scenario) -> anyhow::Result<Estimator> {
    let observer = HighGainObserver::new(&scenario.config.observer, scenario.period_s)
        .map_err(|e| anyhow!("{e}"))?;
    Ok(Estimator::new(observer))
}

/// The controller role of `scenario`.
pub fn commander(scenario: &Scenario) -> anyhow::Result<Commander> {
    let c = &scenario.config;
    Commander::new(
        &c.controller,
        &c.vehicle,
        scenario.trajectory.clone(),
        scenario.initial_thrust_n,
    )
    .map_err(|e| anyhow!("{e}"))
}

/// How the estimator and the controller talk: the next frame in, one frame out.
pub trait StageLink {
    /// The next frame, waiting at most `wait` (`None`: none came).
    fn receive<F: Frame>(&mut self, wait: std::time::Duration) -> anyhow::Result<Option<F>>;
    /// Sends `frame`, whose `header.publish_time_ns` the role has stamped.
    fn send<F: Frame>(&mut self, frame: &F) -> anyhow::Result<()>;
}

/// How long a role waits for an input before it gives up (also the lockstep plant
/// for its command).
pub const PATIENCE: std::time::Duration = std::time::Duration::from_secs(10);

/// A stage whose input has flowed and then stops for this long takes the run as over:
/// the plant sends every period, and a final frame a runtime did not deliver before
/// its sender closed must not leave the stage waiting for [`PATIENCE`].
pub const QUIET_END: std::time::Duration = std::time::Duration::from_secs(1);

/// The stage's next input: `None` when the run is over (its final frame was missed,
/// and the input has been quiet for [`QUIET_END`]); an error when nothing ever came.
fn next_input<F: Frame>(link: &mut impl StageLink, flowed: bool) -> anyhow::Result<Option<F>> {
    let wait = if flowed { QUIET_END } else { PATIENCE };
    match link.receive(wait)? {
        Some(f) => Ok(Some(f)),
        None if flowed => Ok(None),
        None => Err(anyhow!("nothing received within {PATIENCE:?}")),
    }
}

/// The estimator role over `link`: an estimate for each measurement, until the final
/// one.
pub fn estimate(scenario: &Scenario, link: &mut impl StageLink) -> anyhow::Result<()> {
    let mut estimator = estimator(scenario)?;
    let mut flowed = false;
    loop {
        let Some(m) = next_input::<MeasurementFrame>(link, flowed)? else {
            return Ok(());
        };
        flowed = true;
        if let Some(mut e) = estimator.answer(&m) {
            e.header.publish_time_ns = bus::now_ns();
            link.send(&e)?;
        }
        if m.header.flags & FLAG_FINAL != 0 {
            return Ok(());
        }
    }
}

/// The controller role over `link`: a command for each estimate, until the final one.
pub fn control(scenario: &Scenario, link: &mut impl StageLink) -> anyhow::Result<()> {
    let mut commander = commander(scenario)?;
    let mut flowed = false;
    loop {
        let Some(e) = next_input::<EstimateFrame>(link, flowed)? else {
            return Ok(());
        };
        flowed = true;
        let mut c = commander.command(&e);
        c.header.publish_time_ns = bus::now_ns();
        link.send(&c)?;
        if e.header.flags & FLAG_FINAL != 0 {
            return Ok(());
        }
    }
}

/// How the plant talks to the estimator and hears the controller.
pub trait PlantLink {
    /// Sends measurement `m`, whose `header.publish_time_ns` the plant has stamped.
    fn publish(&mut self, m: &MeasurementFrame) -> anyhow::Result<()>;
    /// The next command, waiting until `deadline_ns` on the monotonic clock (`None`:
    /// as long as it takes); `None` when none came by then.
    fn receive(&mut self, deadline_ns: Option<u64>) -> anyhow::Result<Option<CommandFrame>>;
}

/// What a peer loop's plant measured, for the bench.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PeerReport {
    pub runtime: String,
    pub mode: String,
    pub rate_hz: f64,
    pub cycles: u64,
    /// Wall time from the first tick to the last command, s.
    pub wall_s: f64,
    /// Every judged cycle's verdict by the loop's rule.
    pub cycles_checked: u64,
    pub on_time: u64,
    pub missed: u64,
    pub lost: u64,
    pub host_stall: u64,
    pub tick_late: u64,
    /// Measurement published -> command received at the plant, judged cycles.
    pub latency: Percentiles,
    /// Every judged cycle's round trip, ns, for the bench's distribution.
    pub latency_ns: Vec<u64>,
    pub tick_jitter: Percentiles,
    /// Position minus reference, RMS per axis, m, over every cycle.
    pub tracking_rms_m: [f64; 3],
}

/// The plant flies `scenario` against the other two roles over `link`: in real time on
/// an absolute-clock tick (each command applied when it arrives, the next measurement
/// sent at the next tick whether it came or not), or in lockstep (each measurement
/// waits for the command answering the one before; nothing sleeps).
pub fn fly(
    runtime: &str,
    scenario: &Scenario,
    lockstep: bool,
    link: &mut impl PlantLink,
) -> anyhow::Result<PeerReport> {
    let c = &scenario.config;
    let start_position = scenario.trajectory.sample(0.0).derivative(0);
    let plant = Plant::new(
        &c.plant,
        &c.vehicle,
        RigidBodyState::at_rest(start_position),
    )
    .map_err(|e| anyhow!("{e}"))?;
    let mut vehicle = SimulatedVehicle::new(plant, scenario.period_ns);
    let period = scenario.period_ns;
    let warmup = c.deadlines.first_judged_cycle(period);
    let mut account =
        PeriodicAccount::new(period, warmup).keeping_round_trips(scenario.cycles as usize);
    let mut sum_sq = [0.0; 3];
    let (mut applied, mut applied_snap) = (NO_SEQUENCE, [0.0; 3]);
    let flags = if lockstep { FLAG_LOCKSTEP } else { 0 };
    let wall = Instant::now();
    let start = bus::now_ns();
    for k in 0..scenario.cycles {
        let tick = start + k * period;
        let woke = if lockstep {
            bus::now_ns()
        } else if k == 0 {
            start
        } else {
            bus::sleep_until_ns(tick);
            bus::now_ns()
        };
        // In lockstep the run's time is the sample's, k periods; in real time the
        // wall clock's since the first tick.
        let t_run = if lockstep { k * period } else { woke - start };
        if !lockstep {
            account.ticked(k, tick, woke);
        }
        let sample = vehicle.sample(t_run)?;
        let reference = scenario.trajectory.sample(ns_to_s(t_run)).derivative(0);
        for axis in 0..3 {
            let e = sample.state[axis] - reference[axis];
            sum_sq[axis] += e * e;
        }
        let last = if k + 1 == scenario.cycles {
            FLAG_FINAL
        } else {
            0
        };
        let mut m = MeasurementFrame::new(k, t_run, sample.position, applied, flags | last);
        m.applied_snap_command = applied_snap;
        m.header.publish_time_ns = bus::now_ns();
        link.publish(&m)?;
        if lockstep {
            account.ticked(k, m.header.publish_time_ns, m.header.publish_time_ns);
        }
        account.published(k, m.header.publish_time_ns, woke.saturating_sub(tick));
        let deadline = (!lockstep).then_some(tick + period);
        loop {
            let Some(command) = link
                .receive(deadline)
                .with_context(|| format!("waiting for the command answering measurement {k}"))?
            else {
                break;
            };
            let received = bus::now_ns();
            let at = if lockstep { t_run } else { received - start };
            vehicle.command(
                at,
                &plant::process::actuator(&command),
                command.header.sample_time_ns,
            )?;
            applied = command.header.sequence;
            applied_snap = command.snap_command;
            let answer = Answer {
                cycle: command.estimate_sequence,
                estimate_published: None,
                command_published: command.header.publish_time_ns,
            };
            if account.answer(answer, received, Some(k)) {
                break;
            }
        }
    }
    let wall_s = wall.elapsed().as_secs_f64();
    let result = account.finish();
    let m = result.misses;
    let n = scenario.cycles.max(1) as f64;
    Ok(PeerReport {
        runtime: runtime.to_owned(),
        mode: if lockstep { "lockstep" } else { "realtime" }.to_owned(),
        rate_hz: scenario.rate_hz,
        cycles: scenario.cycles,
        wall_s,
        cycles_checked: m.cycles_checked,
        on_time: m.on_time,
        missed: m.misses(),
        lost: m.lost,
        host_stall: m.host_stall,
        tick_late: m.tick_late,
        latency: result.latency.percentiles_us(),
        latency_ns: result.round_trips_ns,
        tick_jitter: result.tick_jitter.percentiles_us(),
        tracking_rms_m: sum_sq.map(|s| (s / n).sqrt()),
    })
}

/// Writes the plant's report to `path`, or prints it without one.
pub fn write_report(report: &PeerReport, path: Option<&std::path::Path>) -> anyhow::Result<()> {
    let text = serde_json::to_string(report)?;
    match path {
        Some(path) => {
            std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
        }
        None => {
            println!("{text}");
            Ok(())
        }
    }
}

/// The scenario a peer role was started for: `--rate` and `--duration`.
#[derive(Debug, Clone, clap::Args)]
pub struct LoopArgs {
    /// Control rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    pub rate: f64,
    /// Run length, s.
    #[arg(long, default_value_t = 2.0)]
    pub duration: f64,
    /// Each measurement waits for the command answering the one before; nothing sleeps.
    #[arg(long)]
    pub lockstep: bool,
    /// The core to pin to (default: 1, as `supervisor run` places its loop).
    #[arg(long, default_value_t = 1)]
    pub core: usize,
    /// SCHED_FIFO priority (0: none).
    #[arg(long, default_value_t = 80)]
    pub rt_priority: i32,
    /// Where the plant writes its report (JSON; default: printed).
    #[arg(long)]
    pub report: Option<std::path::PathBuf>,
}

impl LoopArgs {
    /// Pins and prioritises this process as `supervisor run` does its loop's, warning
    /// where refused.
    pub fn place(&self, role: &str) {
        let priority = (self.rt_priority > 0).then_some(self.rt_priority);
        let scheduling = bus::apply_scheduling(role, Some(self.core), priority);
        for f in &scheduling.fallbacks {
            eprintln!("{role}: warning: {f}");
        }
    }

    pub fn scenario(&self) -> anyhow::Result<Scenario> {
        paper(self.rate, self.duration)
    }
}
