//! `peers-bench`: the same loop on quadloop (`supervisor run`) and on each peer
//! runtime, interleaved over rounds in one run, every figure as a ratio to quadloop's
//! with the interval of its median over the rounds (peers/README.md).

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};

use anyhow::{anyhow, bail, Context};
use clap::Parser;
use serde::Serialize;
use serde_json::Value;

use peer_loop::PeerReport;
use timing::histogram::{read_hlog, LatencyHistogram, Percentiles};
use timing::stats::{median_interval, MedianInterval};

#[derive(Parser)]
#[command(
    name = "peers-bench",
    about = "The quadloop loop on quadloop and on its peer runtimes, side by side in one run."
)]
struct Args {
    /// Realtime rates, Hz.
    #[arg(long, value_delimiter = ',', default_values_t = [1000.0, 2000.0, 5000.0, 10000.0])]
    rates: Vec<f64>,
    /// Seconds of each realtime run.
    #[arg(long, default_value_t = 2.0)]
    seconds: f64,
    /// Simulated seconds of each lockstep run (at 1 kHz).
    #[arg(long, default_value_t = 10.0)]
    lockstep_seconds: f64,
    /// Rounds: each runs every runtime at every rate once, in the same order.
    #[arg(long, default_value_t = 6)]
    rounds: usize,
    /// The product's supervisor (default: ../target/release/supervisor beside peers/).
    #[arg(long)]
    supervisor: Option<PathBuf>,
    /// The peer runtimes to fly beside quadloop.
    #[arg(long, value_delimiter = ',', default_values_t = [Peer::Zenoh, Peer::Dora])]
    peers: Vec<Peer>,
    /// The dora CLI (default: the one `peers/run` installs).
    #[arg(long, default_value = "target/dora-venv/bin/dora")]
    dora: PathBuf,
    /// Where the runs, bench.json, peers.md and the figures go.
    #[arg(long, default_value = "target/peers-bench")]
    out: PathBuf,
}

/// A peer runtime.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
enum Peer {
    Zenoh,
    Dora,
}

impl Peer {
    fn name(self) -> &'static str {
        match self {
            Peer::Zenoh => "zenoh",
            Peer::Dora => "dora",
        }
    }
}

impl std::fmt::Display for Peer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The two ways a loop runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
enum Mode {
    Realtime,
    Lockstep,
}

/// What one run measured, every runtime alike.
#[derive(Debug, Clone, Serialize)]
struct RunFigures {
    runtime: &'static str,
    mode: Mode,
    rate_hz: f64,
    round: usize,
    cycles: u64,
    wall_s: f64,
    cycles_checked: u64,
    missed: u64,
    latency: Percentiles,
    /// User plus system CPU time of every process of the run from start to exit
    /// (daemons too: all are the bench's descendants), s.
    cpu_s: f64,
    /// The loop's CPU per cycle, us: `cpu_s` beyond a 0.1 s run's of the same runtime,
    /// mode and round (its start-up and end), over the cycles beyond that run's.
    cpu_us_per_cycle: f64,
    /// The largest peak resident set of any process of the run, MiB.
    max_rss_mib: f64,
    tracking_rms_m: [f64; 3],
    #[serde(skip)]
    histogram: LatencyHistogram,
}

/// How a child of the bench ended, with what it and the descendants it waited for
/// used: CPU time (user plus system), s, and the largest peak resident set, MiB.
struct Usage {
    success: bool,
    cpu_s: f64,
    max_rss_mib: f64,
}

/// Waits for `child` (the kernel's rusage of it and its reaped descendants, as
/// `wait4` gives it); after `within`, if given, the child is killed and counted as
/// having ended well (the bench ends the stages of a loop whose plant is done).
fn wait_with_usage(child: &Child, within: Option<std::time::Duration>) -> anyhow::Result<Usage> {
    let pid = libc::pid_t::try_from(child.id())?;
    let mut status = 0;
    // SAFETY: wait4 fills the status and the rusage it is given; kill has no
    // preconditions.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    let mut reaped = false;
    let mut killed = false;
    if let Some(within) = within {
        let until = std::time::Instant::now() + within;
        while !reaped {
            reaped = unsafe { libc::wait4(pid, &mut status, libc::WNOHANG, &mut u) } == pid;
            if !reaped && std::time::Instant::now() >= until {
                unsafe { libc::kill(pid, libc::SIGKILL) };
                killed = true;
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
    }
    if !reaped && unsafe { libc::wait4(pid, &mut status, 0, &mut u) } != pid {
        bail!(
            "waiting for process {pid}: {}",
            std::io::Error::last_os_error()
        );
    }
    let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 / 1e6;
    Ok(Usage {
        success: killed || (libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0),
        cpu_s: s(u.ru_utime) + s(u.ru_stime),
        max_rss_mib: u.ru_maxrss as f64 / 1024.0,
    })
}

fn num(v: &Value, pointer: &str) -> anyhow::Result<f64> {
    v.pointer(pointer)
        .and_then(Value::as_f64)
        .ok_or_else(|| anyhow!("summary.json has no number at {pointer}"))
}

fn percentiles_of(v: &Value) -> anyhow::Result<Percentiles> {
    serde_json::from_value(v.clone()).map_err(|e| anyhow!("latency percentiles: {e}"))
}

struct Bench {
    args: Args,
    supervisor: PathBuf,
    zenoh_loop: PathBuf,
    dora_loop: PathBuf,
    runs: PathBuf,
}

impl Bench {
    fn quadloop(
        &self,
        mode: Mode,
        rate_hz: f64,
        seconds: f64,
        round: usize,
    ) -> anyhow::Result<RunFigures> {
        let out = self
            .runs
            .join(format!("quadloop-{mode:?}-{rate_hz}hz-{seconds}s-{round}"));
        let _ = std::fs::remove_dir_all(&out);
        let mode_flag = match mode {
            Mode::Realtime => "realtime",
            Mode::Lockstep => "lockstep",
        };
        let child = Command::new(&self.supervisor)
            .args(["run", "--no-plots", "--mode", mode_flag])
            .args([
                "--rate",
                &rate_hz.to_string(),
                "--duration",
                &seconds.to_string(),
            ])
            .arg("--out")
            .arg(&out)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .with_context(|| format!("starting {}", self.supervisor.display()))?;
        let usage = wait_with_usage(&child, None)?;
        let text = std::fs::read_to_string(out.join("summary.json"))
            .with_context(|| format!("the run in {} wrote no summary", out.display()))?;
        let s: Value = serde_json::from_str(&text)?;
        if !usage.success {
            bail!(
                "supervisor run ({mode_flag}, {rate_hz} Hz) failed: {}",
                s["verdict"]
            );
        }
        let cycles = num(&s, "/cycles")? as u64;
        let counts = &s["loop"]["deadlines"]["counts"];
        let checked = num(counts, "/cycles_checked").unwrap_or(0.0) as u64;
        let on_time = num(counts, "/on_time").unwrap_or(0.0) as u64;
        let rms = &s["tracking"]["rms_m"];
        Ok(RunFigures {
            runtime: "quadloop",
            mode,
            rate_hz,
            round,
            cycles,
            wall_s: num(&s, "/performance/wall_time_s")?,
            cycles_checked: checked,
            missed: checked - on_time.min(checked),
            latency: percentiles_of(&s["loop"]["timing"]["end_to_end"])?,
            cpu_s: usage.cpu_s,
            cpu_us_per_cycle: f64::NAN,
            max_rss_mib: usage.max_rss_mib,
            tracking_rms_m: [num(rms, "/0")?, num(rms, "/1")?, num(rms, "/2")?],
            histogram: read_hlog(&out.join("latency_end_to_end.hlog"))?,
        })
    }

    fn zenoh(
        &self,
        mode: Mode,
        rate_hz: f64,
        seconds: f64,
        round: usize,
    ) -> anyhow::Result<RunFigures> {
        let id = format!(
            "{}-{mode:?}-{}hz-{seconds}s-{round}",
            std::process::id(),
            rate_hz as u64
        );
        let report = self.runs.join(format!("zenoh-{id}.json"));
        let role = |role: &str| -> anyhow::Result<Child> {
            let log = std::fs::File::create(self.runs.join(format!("zenoh-{id}-{role}.log")))?;
            let mut c = Command::new(&self.zenoh_loop);
            c.arg(role)
                .args(["--id", &id, "--rate", &rate_hz.to_string()])
                .args(["--duration", &seconds.to_string()])
                .stdout(Stdio::null())
                .stderr(log);
            if mode == Mode::Lockstep {
                c.arg("--lockstep");
            }
            if role == "plant" {
                c.arg("--report").arg(&report);
            }
            c.spawn()
                .with_context(|| format!("starting {}", self.zenoh_loop.display()))
        };
        let [controller, estimator, plant] =
            [role("controller")?, role("estimator")?, role("plant")?];
        let mut failed = Vec::new();
        let (mut cpu_s, mut rss) = (0.0, 0.0f64);
        // The plant's report is the run: once it is done, the stages get a moment to
        // end on the final frame, then are ended (a final frame that zenoh did not
        // deliver before its sender closed would leave them waiting).
        for (name, child, within) in [
            ("plant", &plant, None),
            ("controller", &controller, Some(STAGE_GRACE)),
            ("estimator", &estimator, Some(STAGE_GRACE)),
        ] {
            let usage = wait_with_usage(child, within)?;
            cpu_s += usage.cpu_s;
            rss = rss.max(usage.max_rss_mib);
            if !usage.success {
                failed.push(format!("the {name} failed"));
            }
        }
        if !failed.is_empty() {
            bail!(
                "zenoh loop ({mode:?}, {rate_hz} Hz): {} (logs in {})",
                failed.join(", "),
                self.runs.display()
            );
        }
        peer_figures("zenoh", mode, round, &report, cpu_s, rss)
    }

    /// The dataflow of three `dora-loop` nodes for one run, started by `dora run`.
    fn dora(
        &self,
        mode: Mode,
        rate_hz: f64,
        seconds: f64,
        round: usize,
    ) -> anyhow::Result<RunFigures> {
        let name = format!("dora-{mode:?}-{rate_hz}hz-{seconds}s-{round}");
        let report = self.runs.join(format!("{name}.json"));
        let _ = std::fs::remove_file(&report);
        let lockstep = if mode == Mode::Lockstep {
            " --lockstep"
        } else {
            ""
        };
        let common = format!("--rate {rate_hz} --duration {seconds}{lockstep}");
        let path = self.dora_loop.display();
        let node = |id: &str, input: &str, source: &str, out: &str, extra: &str| {
            format!(
                "  - id: {id}\n    path: {path}\n    args: {id} {common}{extra}\n    inputs:\n      {input}: {source}\n    outputs: [{out}]\n"
            )
        };
        let plant_report = format!(" --report {}", report.display());
        let yaml = format!(
            "nodes:\n{}{}{}",
            node(
                "plant",
                "command",
                "controller/command",
                "measurement",
                &plant_report
            ),
            node(
                "estimator",
                "measurement",
                "plant/measurement",
                "estimate",
                ""
            ),
            node(
                "controller",
                "estimate",
                "estimator/estimate",
                "command",
                ""
            ),
        );
        let dataflow = self.runs.join(format!("{name}.yml"));
        std::fs::write(&dataflow, yaml)?;
        let log_path = self.runs.join(format!("{name}.log"));
        let log = std::fs::File::create(&log_path)?;
        let child = Command::new(&self.args.dora)
            .arg("run")
            .arg(&dataflow)
            .current_dir(&self.runs)
            .stdout(log.try_clone()?)
            .stderr(log)
            .spawn()
            .with_context(|| format!("starting {}", self.args.dora.display()))?;
        let usage = wait_with_usage(&child, None)?;
        if !usage.success || !report.is_file() {
            bail!(
                "dora run ({mode:?}, {rate_hz} Hz) failed (its log: {})",
                log_path.display()
            );
        }
        peer_figures("dora", mode, round, &report, usage.cpu_s, usage.max_rss_mib)
    }

    fn peer(
        &self,
        peer: Peer,
        mode: Mode,
        rate_hz: f64,
        seconds: f64,
        round: usize,
    ) -> anyhow::Result<RunFigures> {
        match peer {
            Peer::Zenoh => self.zenoh(mode, rate_hz, seconds, round),
            Peer::Dora => self.dora(mode, rate_hz, seconds, round),
        }
    }
}

/// A peer loop's figures from its plant's report.
fn peer_figures(
    runtime: &'static str,
    mode: Mode,
    round: usize,
    report: &std::path::Path,
    cpu_s: f64,
    max_rss_mib: f64,
) -> anyhow::Result<RunFigures> {
    let r: PeerReport = serde_json::from_str(&std::fs::read_to_string(report)?)?;
    let mut histogram = LatencyHistogram::new();
    for ns in &r.latency_ns {
        histogram.record_ns(*ns);
    }
    Ok(RunFigures {
        runtime,
        mode,
        rate_hz: r.rate_hz,
        round,
        cycles: r.cycles,
        wall_s: r.wall_s,
        cycles_checked: r.cycles_checked,
        missed: r.missed,
        latency: r.latency,
        cpu_s,
        cpu_us_per_cycle: f64::NAN,
        max_rss_mib,
        tracking_rms_m: r.tracking_rms_m,
        histogram,
    })
}

/// A figure of a runtime over the rounds, against quadloop's in the same rounds.
#[derive(Debug, Clone, Serialize)]
struct Ratio {
    figure: &'static str,
    runtime: &'static str,
    mode: Mode,
    rate_hz: f64,
    /// quadloop's and the runtime's medians over the rounds.
    quadloop: f64,
    peer: f64,
    /// The median of the per-round ratios peer / quadloop, and its 95% interval
    /// (`None`: fewer than 6 rounds, or a ratio not defined).
    ratio: Option<f64>,
    interval: Option<MedianInterval>,
}

fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(v.len().saturating_sub(1) / 2)
        .copied()
        .unwrap_or(f64::NAN)
}

type Figure = (&'static str, fn(&RunFigures) -> f64);

const FIGURES: [Figure; 9] = [
    ("latency p50 (us)", |r| r.latency.p50_us),
    ("latency p99 (us)", |r| r.latency.p99_us),
    ("latency p99.9 (us)", |r| r.latency.p999_us),
    ("latency max (us)", |r| r.latency.max_us),
    ("missed (% of judged)", |r| {
        100.0 * r.missed as f64 / r.cycles_checked.max(1) as f64
    }),
    ("cycles per second", |r| {
        r.cycles as f64 / r.wall_s.max(1e-9)
    }),
    ("CPU per cycle (us)", |r| r.cpu_us_per_cycle),
    ("largest peak RSS (MiB)", |r| r.max_rss_mib),
    ("tracking RMS x (m)", |r| r.tracking_rms_m[0]),
];

fn ratios(runs: &[RunFigures], runtime: &'static str, mode: Mode, rate_hz: f64) -> Vec<Ratio> {
    let of = |name: &str| -> Vec<&RunFigures> {
        runs.iter()
            .filter(|r| r.runtime == name && r.mode == mode && r.rate_hz == rate_hz)
            .collect()
    };
    let (q, p) = (of("quadloop"), of(runtime));
    FIGURES
        .iter()
        .map(|&(figure, value)| {
            let per_round: Vec<f64> = q
                .iter()
                .filter_map(|qr| {
                    p.iter()
                        .find(|pr| pr.round == qr.round)
                        .map(|pr| value(pr) / value(qr))
                })
                .filter(|r| r.is_finite())
                .collect();
            let qv: Vec<f64> = q.iter().map(|r| value(r)).collect();
            let pv: Vec<f64> = p.iter().map(|r| value(r)).collect();
            Ratio {
                figure,
                runtime,
                mode,
                rate_hz,
                quadloop: median(&qv),
                peer: median(&pv),
                ratio: (!per_round.is_empty()).then(|| median(&per_round)),
                interval: median_interval(&per_round, 0.95),
            }
        })
        .collect()
}

fn table(ratios: &[Ratio]) -> String {
    let mut out = String::from(
        "| mode | rate | figure | quadloop | peer | peer's | peer / quadloop (median of rounds, 95% interval) |\n|---|---|---|---|---|---|---|\n",
    );
    let short = |v: f64| {
        if v != 0.0 && (v.abs() < 1e-2 || v.abs() >= 1e5) {
            format!("{v:.2e}")
        } else {
            format!("{v:.2}")
        }
    };
    for r in ratios {
        let ratio = match (r.ratio, r.interval) {
            (Some(m), Some(i)) => format!("{m:.2} [{:.2}, {:.2}]", i.low, i.high),
            (Some(m), None) => format!("{m:.2}"),
            (None, _) => "-".to_owned(),
        };
        out.push_str(&format!(
            "| {:?} | {} Hz | {} | {} | {} | {} | {ratio} |\n",
            r.mode,
            r.rate_hz,
            r.figure,
            short(r.quadloop),
            r.runtime,
            short(r.peer)
        ));
    }
    out
}

fn pooled(runs: &[RunFigures], runtime: &str, mode: Mode, rate_hz: f64) -> LatencyHistogram {
    let mut total = LatencyHistogram::new();
    for r in runs
        .iter()
        .filter(|r| r.runtime == runtime && r.mode == mode && r.rate_hz == rate_hz)
    {
        total.add(&r.histogram);
    }
    total
}

/// How long the stages of a peer loop may take to end after its plant.
const STAGE_GRACE: std::time::Duration = std::time::Duration::from_secs(2);

/// The length of the run whose CPU is taken as start-up and end, s.
const SHORT_S: f64 = 0.1;

/// `run`'s CPU per cycle beyond its runtime's and mode's short run, us (NaN without
/// one, or without more cycles than it).
fn loop_cpu_per_cycle(run: &RunFigures, short: &[RunFigures]) -> f64 {
    short
        .iter()
        .find(|s| s.runtime == run.runtime && s.mode == run.mode)
        .filter(|s| run.cycles > s.cycles)
        .map_or(f64::NAN, |s| {
            (run.cpu_s - s.cpu_s).max(0.0) * 1e6 / (run.cycles - s.cycles) as f64
        })
}

fn run(args: Args) -> anyhow::Result<()> {
    let here = std::env::current_dir()?;
    let supervisor = match &args.supervisor {
        Some(s) => s.clone(),
        None => here.join("../target/release/supervisor"),
    };
    if !supervisor.is_file() {
        bail!("no supervisor at {} (build the product with `cargo build --release` at the repository's top, or give --supervisor)", supervisor.display());
    }
    let exe = std::env::current_exe()?;
    let zenoh_loop = exe.with_file_name("zenoh-loop");
    let dora_loop = exe.with_file_name("dora-loop");
    for (peer, node) in [(Peer::Zenoh, &zenoh_loop), (Peer::Dora, &dora_loop)] {
        if args.peers.contains(&peer) && !node.is_file() {
            bail!("no {} (cargo build --release in peers/)", node.display());
        }
    }
    if args.peers.contains(&Peer::Dora) && !args.dora.is_file() {
        bail!(
            "no dora CLI at {} (`peers/run` installs it: pip install dora-rs-cli==1.1.0 into target/dora-venv; or give --dora)",
            args.dora.display()
        );
    }
    if args.rounds == 0 || args.rates.iter().any(|r| !(r.is_finite() && *r > 0.0)) {
        bail!("`--rounds` must be 1 or more and every `--rates` value a positive number of Hz");
    }
    let runs_dir = args.out.join("runs");
    std::fs::create_dir_all(&runs_dir)?;
    let mut args = args;
    // Absolute: `dora run` starts in the runs' folder.
    if let Ok(dora) = std::fs::canonicalize(&args.dora) {
        args.dora = dora;
    }
    let bench = Bench {
        supervisor,
        zenoh_loop,
        dora_loop,
        runs: std::fs::canonicalize(&runs_dir)?,
        args,
    };
    let a = &bench.args;
    let mut runs = Vec::new();
    // A peer's run that fails is kept with its error and the bench goes on: how often
    // a runtime fails to fly the loop is a result too.
    let mut failures: Vec<String> = Vec::new();
    let mut kept = |result: anyhow::Result<RunFigures>, into: &mut Vec<RunFigures>| match result {
        Ok(r) => into.push(r),
        Err(e) => {
            eprintln!("peers-bench: {e:#}");
            failures.push(format!("{e:#}"));
        }
    };
    for round in 0..a.rounds {
        let mut this_round = Vec::new();
        // What starting and ending cost, once per runtime and mode: a 0.1 s run.
        let mut short = Vec::new();
        for mode in [Mode::Realtime, Mode::Lockstep] {
            short.push(bench.quadloop(mode, 1000.0, SHORT_S, round)?);
            for &peer in &a.peers {
                kept(bench.peer(peer, mode, 1000.0, SHORT_S, round), &mut short);
            }
        }
        for &rate in &a.rates {
            eprintln!("round {} of {}: {rate} Hz", round + 1, a.rounds);
            this_round.push(bench.quadloop(Mode::Realtime, rate, a.seconds, round)?);
            for &peer in &a.peers {
                kept(
                    bench.peer(peer, Mode::Realtime, rate, a.seconds, round),
                    &mut this_round,
                );
            }
        }
        eprintln!("round {} of {}: lockstep", round + 1, a.rounds);
        this_round.push(bench.quadloop(Mode::Lockstep, 1000.0, a.lockstep_seconds, round)?);
        for &peer in &a.peers {
            kept(
                bench.peer(peer, Mode::Lockstep, 1000.0, a.lockstep_seconds, round),
                &mut this_round,
            );
        }
        for r in &mut this_round {
            r.cpu_us_per_cycle = loop_cpu_per_cycle(r, &short);
        }
        runs.extend(this_round);
    }
    let mut all = Vec::new();
    for &peer in &a.peers {
        for &rate in &a.rates {
            all.extend(ratios(&runs, peer.name(), Mode::Realtime, rate));
        }
        all.extend(ratios(&runs, peer.name(), Mode::Lockstep, 1000.0));
    }
    let text = table(&all);
    print!("{text}");
    let text = if failures.is_empty() {
        text
    } else {
        let listed: Vec<String> = failures.iter().map(|f| format!("- {f}")).collect();
        format!(
            "{text}\n{} peer runs failed (not in the figures):\n{}\n",
            failures.len(),
            listed.join("\n")
        )
    };
    if !failures.is_empty() {
        eprintln!("{} peer runs failed; listed in peers.md", failures.len());
    }
    std::fs::write(a.out.join("peers.md"), &text)?;
    std::fs::write(
        a.out.join("bench.json"),
        serde_json::to_string_pretty(
            &serde_json::json!({ "runs": runs, "ratios": all, "failures": failures }),
        )?,
    )?;
    for &rate in &a.rates {
        let pooled_by: Vec<(&str, LatencyHistogram)> = std::iter::once("quadloop")
            .chain(a.peers.iter().map(|p| p.name()))
            .map(|name| (name, pooled(&runs, name, Mode::Realtime, rate)))
            .collect();
        let named: Vec<figures::NamedHistogram<'_>> = pooled_by
            .iter()
            .map(|(label, h)| figures::NamedHistogram {
                label,
                histogram: h.inner(),
            })
            .collect();
        let stem = format!("latency_{}hz", rate as u64);
        figures::write_percentile_figure(
            &a.out,
            &stem,
            &named,
            1e6 / rate,
            &format!("{rate} Hz, measurement to command, {} rounds", a.rounds),
        )
        .map_err(|e| anyhow!("{e}"))?;
    }
    eprintln!("wrote {}", a.out.display());
    Ok(())
}

fn main() -> std::process::ExitCode {
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("peers-bench: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn figures(runtime: &'static str, round: usize, p50: f64) -> RunFigures {
        let mut latency = LatencyHistogram::new().percentiles_us();
        latency.p50_us = p50;
        RunFigures {
            runtime,
            mode: Mode::Realtime,
            rate_hz: 1000.0,
            round,
            cycles: 1000,
            wall_s: 1.0,
            cycles_checked: 990,
            missed: 9,
            latency,
            cpu_s: 0.01,
            cpu_us_per_cycle: 10.0,
            max_rss_mib: 20.0,
            tracking_rms_m: [1e-5; 3],
            histogram: LatencyHistogram::new(),
        }
    }

    #[test]
    fn a_ratio_is_the_median_of_the_rounds_own_ratios_with_its_interval() {
        let mut runs = Vec::new();
        for round in 0..7 {
            runs.push(figures("quadloop", round, 100.0 + round as f64));
            runs.push(figures(
                "zenoh",
                round,
                2.0 * (100.0 + round as f64) + round as f64,
            ));
        }
        let r = ratios(&runs, "zenoh", Mode::Realtime, 1000.0);
        let p50 = &r[0];
        assert_eq!(p50.figure, "latency p50 (us)");
        assert_eq!(p50.quadloop, 103.0);
        // Rounds' ratios 2 + k / (100 + k), k = 0..6: the median is k = 3's.
        assert!((p50.ratio.expect("ratio") - (2.0 + 3.0 / 103.0)).abs() < 1e-12);
        let i = p50.interval.expect("7 rounds");
        assert!(i.low <= 2.03 && i.high >= 2.02);
        // Equal figures: ratio 1 everywhere.
        assert_eq!(r[4].ratio, Some(1.0));
        assert!(table(&r).contains("| Realtime | 1000 Hz | latency p50 (us) | 103.00 | zenoh |"));
    }
}
