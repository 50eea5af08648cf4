//! What every quadloop process does around its loop: pin itself to a core, ask for
//! real-time scheduling and locked memory (saying plainly when it is refused), sleep
//! on an absolute clock, and leave a report of what it saw.

use std::path::Path;
use std::time::Duration;

use frames::FrameCounters;
use serde::Serialize;

/// The scheduling a process asked for and what it actually got.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Scheduling {
    pub core_requested: Option<usize>,
    /// Cores the process may run on after pinning (from sched_getaffinity).
    pub cores_allowed: Vec<usize>,
    pub rt_priority_requested: Option<i32>,
    /// "SCHED_FIFO 80", "SCHED_OTHER", ...
    pub policy: String,
    pub memory_locked: bool,
    /// Every request that was refused, with the reason.
    pub fallbacks: Vec<String>,
}

fn errno_text() -> String {
    std::io::Error::last_os_error().to_string()
}

/// Pins the calling process to `core`, asks for SCHED_FIFO at `rt_priority` and
/// locks its memory. Each refusal is printed as a warning on stderr and recorded.
pub fn apply_scheduling(role: &str, core: Option<usize>, rt_priority: Option<i32>) -> Scheduling {
    let mut fallbacks = Vec::new();
    if let Some(core) = core {
        // Not filtered by get_core_ids(): that lists only the cores of the current
        // mask, which a child inherits from whoever started it.
        if !core_affinity::set_for_current(core_affinity::CoreId { id: core }) {
            fallbacks.push(format!(
                "pinning to core {core} refused ({}; this machine has {} cores)",
                errno_text(),
                std::thread::available_parallelism().map_or(1, |n| n.get())
            ));
        }
    }
    if let Some(priority) = rt_priority {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: sched_setscheduler on our own pid (0) with a valid param struct.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
            fallbacks.push(format!(
                "SCHED_FIFO {priority} refused ({}); running with the default scheduler",
                errno_text()
            ));
        }
        // Timer slack: wake-ups as close to the asked time as the kernel allows.
        // SAFETY: prctl(PR_SET_TIMERSLACK, ns) takes plain integers.
        unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1u64, 0u64, 0u64, 0u64) };
    }
    // SAFETY: mlockall takes flags only.
    let memory_locked = if rt_priority.is_some() {
        let ok = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0;
        if !ok {
            fallbacks.push(format!("mlockall refused ({})", errno_text()));
        }
        ok
    } else {
        false
    };
    for f in &fallbacks {
        eprintln!("warning: {role}: {f}");
    }
    Scheduling {
        core_requested: core,
        cores_allowed: allowed_cores(),
        rt_priority_requested: rt_priority,
        policy: current_policy(),
        memory_locked,
        fallbacks,
    }
}

fn allowed_cores() -> Vec<usize> {
    // SAFETY: cpu_set_t is plain data; sched_getaffinity fills it for our pid (0).
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Vec::new();
        }
        (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect()
    }
}

fn current_policy() -> String {
    // SAFETY: plain queries about our own pid.
    unsafe {
        let policy = libc::sched_getscheduler(0);
        let mut param = libc::sched_param { sched_priority: 0 };
        libc::sched_getparam(0, &mut param);
        match policy {
            libc::SCHED_FIFO => format!("SCHED_FIFO {}", param.sched_priority),
            libc::SCHED_RR => format!("SCHED_RR {}", param.sched_priority),
            libc::SCHED_OTHER => "SCHED_OTHER".to_owned(),
            other => format!("policy {other}"),
        }
    }
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (absolute, so a late wake-up
/// does not push every later tick back).
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: absolute sleep on CLOCK_MONOTONIC with a valid timespec.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            break;
        }
    }
}

/// One input's counts, as reports show them.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct InputReport {
    pub received: u64,
    pub accepted: u64,
    pub rejected: u64,
    pub rejected_by_reason: std::collections::BTreeMap<String, u64>,
    pub missing: u64,
    pub gaps: u64,
}

impl From<&FrameCounters> for InputReport {
    fn from(c: &FrameCounters) -> Self {
        Self {
            received: c.received,
            accepted: c.accepted,
            rejected: c.rejected_total(),
            rejected_by_reason: c
                .rejected_by_reason()
                .map(|(name, n)| (name.to_owned(), n))
                .collect(),
            missing: c.missing,
            gaps: c.gaps,
        }
    }
}

/// Writes a process's report as JSON (the supervisor merges them into summary.json).
pub fn write_report(path: &Path, report: &impl Serialize) -> std::io::Result<()> {
    let text = serde_json::to_string_pretty(report).map_err(std::io::Error::other)?;
    std::fs::write(path, text + "\n")
}

/// Writes a process's report to `path`, naming the file if it cannot be written.
pub fn write_process_report(path: &Path, report: &impl Serialize) -> Result<(), String> {
    write_report(path, report).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// A role process's entry point around its `run`: an error is printed as
/// `<role>: error: ...` (with its causes) and exits with code 1.
pub fn process_main<E: std::fmt::Display>(
    role: &str,
    run: impl FnOnce() -> Result<std::process::ExitCode, E>,
) -> std::process::ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("{role}: error: {e:#}");
            std::process::ExitCode::from(1)
        }
    }
}

/// How a process paces its loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// The plant ticks on an absolute clock; the others run when their input arrives.
    Realtime,
    /// The plant steps only once the command answering its measurement arrives.
    Lockstep,
}

impl Mode {
    /// A loop stage's output in this mode: in lockstep every frame is also copied into
    /// the topic's tap, which the supervisor reads instead of the topic itself
    /// (docs/architecture.md: reading every frame from the other core cost the lockstep
    /// loop about a tenth of its cycles); in real time the supervisor subscribes to the
    /// topic and the frame goes out alone.
    pub fn stage_output<F: frames::Tappable>(
        self,
        bus: &crate::Bus,
        topic: crate::Topic,
    ) -> Result<crate::Output<F>, crate::BusError> {
        match self {
            Mode::Lockstep => bus.tapped_output(topic),
            Mode::Realtime => bus.output(topic),
        }
    }

    /// The simulated plant's truth output in this mode: for the supervisor alone and
    /// never notified; in lockstep through the tap only, in real time on its topic
    /// (which the supervisor polls).
    pub fn truth_output(
        self,
        bus: &crate::Bus,
    ) -> Result<crate::Output<frames::TruthFrame>, crate::BusError> {
        match self {
            Mode::Lockstep => bus.tap_output(crate::Topic::Truth),
            Mode::Realtime => bus.polled_output(crate::Topic::Truth),
        }
    }

    /// The name on the command line and in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Realtime => "realtime",
            Mode::Lockstep => "lockstep",
        }
    }
}

/// The flags every quadloop process takes (the supervisor passes exactly these; a
/// process started by hand takes the same).
#[derive(Debug, Clone, clap::Args)]
pub struct NodeArgs {
    /// The run's id: its iceoryx2 namespace, prefix and root (`quadloop/<run-id>/...`).
    #[arg(long)]
    pub run_id: String,
    /// The scenario TOML (the supervisor writes the validated one into the run dir).
    #[arg(long)]
    pub scenario: std::path::PathBuf,
    #[arg(long, value_enum, default_value = "realtime")]
    pub mode: Mode,
    /// Pin this process to one core.
    #[arg(long)]
    pub core: Option<usize>,
    /// Ask for SCHED_FIFO at this priority (and mlockall); falls back with a warning.
    #[arg(long)]
    pub rt_priority: Option<i32>,
    /// Where to write this process's JSON report at exit.
    #[arg(long)]
    pub report: Option<std::path::PathBuf>,
    /// Inject a fault (repeatable); see `bus::fault` for the forms, e.g.
    /// `delay:estimator:3:every=100`. Faults for other roles are ignored.
    #[arg(long)]
    pub fault: Vec<String>,
}

/// A latency histogram in nanoseconds (1 ns to 60 s, 3 significant digits), allocated
/// once: recording never allocates.
#[derive(Debug, Clone)]
pub struct LatencyHistogram(hdrhistogram::Histogram<u64>);

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    pub fn new() -> Self {
        Self(
            hdrhistogram::Histogram::new_with_bounds(1, 60_000_000_000, 3)
                .expect("constant histogram bounds are valid"),
        )
    }

    pub fn record_ns(&mut self, ns: u64) {
        self.0.saturating_record(ns.max(1));
    }

    pub fn inner(&self) -> &hdrhistogram::Histogram<u64> {
        &self.0
    }

    /// Count and percentiles in microseconds.
    pub fn percentiles_us(&self) -> Percentiles {
        let h = &self.0;
        let us = |v: u64| v as f64 / 1e3;
        Percentiles {
            count: h.len(),
            min_us: if h.is_empty() { 0.0 } else { us(h.min()) },
            p50_us: us(h.value_at_quantile(0.5)),
            p90_us: us(h.value_at_quantile(0.9)),
            p99_us: us(h.value_at_quantile(0.99)),
            p999_us: us(h.value_at_quantile(0.999)),
            p9999_us: us(h.value_at_quantile(0.9999)),
            max_us: us(h.max()),
        }
    }
}

/// A histogram's summary.
#[derive(Debug, Clone, Copy, Serialize, PartialEq, serde::Deserialize)]
pub struct Percentiles {
    pub count: u64,
    pub min_us: f64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub p9999_us: f64,
    pub max_us: f64,
}

/// A cycle longer than this is a stall: the host or the kernel took the core away
/// (vCPU steal, the kernel's real-time throttling of 50 ms a second), not the loop's
/// own work, which takes 10-20 us a cycle here.
pub const STALL_NS: u64 = 1_000_000;

/// The cycles of a loop that never sleeps (lockstep, the bench's ring), from the time
/// each one starts, and which of them were stalls: so that a rate can also be given
/// over the time the core was really the loop's, which is what compares two loops
/// measured at different moments of a shared host.
#[derive(Debug, Default, Clone, Copy)]
pub struct StallCount {
    first_ns: Option<u64>,
    last_ns: u64,
    cycles: u64,
    stalls: u64,
    stalled_ns: u64,
}

impl StallCount {
    /// A cycle starts at `now_ns` (so the one before it ended).
    pub fn mark(&mut self, now_ns: u64) {
        if self.first_ns.is_some() {
            let took = now_ns.saturating_sub(self.last_ns);
            self.cycles += 1;
            if took > STALL_NS {
                self.stalls += 1;
                self.stalled_ns += took;
            }
        } else {
            self.first_ns = Some(now_ns);
        }
        self.last_ns = now_ns;
    }

    pub fn report(&self) -> StallReport {
        let window_ns = self
            .last_ns
            .saturating_sub(self.first_ns.unwrap_or(self.last_ns));
        let free_ns = window_ns.saturating_sub(self.stalled_ns);
        StallReport {
            cycles: self.cycles,
            window_s: window_ns as f64 / 1e9,
            stalls_over_1ms: self.stalls,
            stalled_s: self.stalled_ns as f64 / 1e9,
            unstalled_per_s: (free_ns > 0)
                .then(|| (self.cycles - self.stalls) as f64 / (free_ns as f64 / 1e9)),
        }
    }
}

/// What a [`StallCount`] saw.
#[derive(Debug, Clone, Copy, Serialize, serde::Deserialize, PartialEq)]
pub struct StallReport {
    /// Whole cycles between the first and the last mark.
    pub cycles: u64,
    pub window_s: f64,
    /// Cycles longer than [`STALL_NS`], and the time they took together.
    pub stalls_over_1ms: u64,
    pub stalled_s: f64,
    /// The other cycles per second of the time they took (`None` without any).
    pub unstalled_per_s: Option<f64>,
}

static ALLOCATIONS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// A global allocator that counts allocations (one relaxed atomic add each), so a
/// process can report whether its loop allocated. The executables install it.
pub struct CountingAllocator;

// SAFETY: forwards every call unchanged to the system allocator.
unsafe impl std::alloc::GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { std::alloc::System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: std::alloc::Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { std::alloc::System.realloc(ptr, layout, new_size) }
    }
}

/// Heap allocations so far, if [`CountingAllocator`] is installed.
pub fn allocations() -> Option<u64> {
    let before = ALLOCATIONS.load(std::sync::atomic::Ordering::Relaxed);
    std::hint::black_box(Box::new(0u8));
    let after = ALLOCATIONS.load(std::sync::atomic::Ordering::Relaxed);
    // The probe itself allocated once; count it out.
    (after > before).then(|| {
        ALLOCATIONS.fetch_sub(1, std::sync::atomic::Ordering::Relaxed);
        before
    })
}

/// Counts the allocations of a stretch of code (the loop).
pub struct AllocationWindow(Option<u64>);

impl AllocationWindow {
    pub fn open() -> Self {
        Self(allocations())
    }

    /// Allocations since [`AllocationWindow::open`]; `None` when not counted.
    pub fn close(&self) -> Option<u64> {
        Some(allocations()? - self.0?)
    }
}

/// HdrHistogram's percentile-distribution text format (the `.hgrm` files
/// HdrHistogram's `outputPercentileDistribution` writes and its plotter reads), which
/// the Rust crate does not produce. Values are divided by `unit_ratio` (1000: ns
/// recorded, us written); 5 percentile ticks per half distance, as HdrHistogram's
/// default.
pub fn hgrm_text(h: &hdrhistogram::Histogram<u64>, unit_ratio: f64) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = write!(
        out,
        "{:>12} {:>14} {:>10} {:>14}\n\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    );
    let mut total = 0u64;
    if !h.is_empty() {
        for v in h.iter_quantiles(5) {
            total += v.count_since_last_iteration();
            let value = v.value_iterated_to() as f64 / unit_ratio;
            let q = v.quantile_iterated_to();
            if q < 1.0 {
                let _ = writeln!(
                    out,
                    "{value:12.3} {q:2.12} {total:10} {:14.2}",
                    1.0 / (1.0 - q)
                );
            } else {
                let _ = writeln!(out, "{value:12.3} {q:2.12} {total:10}");
            }
        }
    }
    let sub_buckets = 2u64.pow((2.0 * 10f64.powi(i32::from(h.sigfig()))).log2().ceil() as u32);
    let (mean, stdev, max) = if h.is_empty() {
        (0.0, 0.0, 0.0)
    } else {
        (
            h.mean() / unit_ratio,
            h.stdev() / unit_ratio,
            h.max() as f64 / unit_ratio,
        )
    };
    let _ = writeln!(
        out,
        "#[Mean    = {mean:12.3}, StdDeviation   = {stdev:12.3}]"
    );
    let _ = writeln!(
        out,
        "#[Max     = {max:12.3}, Total count    = {:12}]",
        h.len()
    );
    let _ = writeln!(
        out,
        "#[Buckets = {:12}, SubBuckets     = {sub_buckets:12}]",
        h.buckets()
    );
    out
}

/// One interval of an interval log.
pub struct LogInterval<'a> {
    /// Start, seconds since the log's start time.
    pub start_s: f64,
    pub duration_s: f64,
    pub histogram: &'a hdrhistogram::Histogram<u64>,
}

/// Writes an HdrHistogram V2 interval log (`.hlog`, compressed histograms, one line per
/// interval) with HdrHistogram's own writer; values recorded in ns are shown in us
/// (max value divisor 1000) by tools that read it.
pub fn write_hlog(
    path: &Path,
    start: std::time::SystemTime,
    tag: &str,
    intervals: &[LogInterval<'_>],
) -> std::io::Result<()> {
    use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
    use hdrhistogram::serialization::V2DeflateSerializer;
    let mut out = Vec::new();
    let mut serializer = V2DeflateSerializer::new();
    {
        let mut writer = IntervalLogWriterBuilder::new()
            .add_comment("quadloop latency interval log: values recorded in ns")
            .with_start_time(start)
            .with_base_time(start)
            .with_max_value_divisor(1000.0)
            .begin_log_with(&mut out, &mut serializer)
            .map_err(std::io::Error::other)?;
        let tag = Tag::new(tag);
        for i in intervals {
            writer
                .write_histogram(
                    i.histogram,
                    Duration::from_secs_f64(i.start_s.max(0.0)),
                    Duration::from_secs_f64(i.duration_s.max(0.0)),
                    tag,
                )
                .map_err(|e| std::io::Error::other(format!("{e:?}")))?;
        }
    }
    std::fs::write(path, out)
}

/// How long an event-driven process sleeps on its input before it looks again (at
/// whether its producer is gone): short enough to stop promptly, long enough to cost
/// nothing.
pub const INPUT_WAIT: std::time::Duration = std::time::Duration::from_millis(20);

/// What one [`RunControl::wait_for_input`] turn brought.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Turn {
    /// Still waiting for the go.
    Waiting,
    /// Running: read the input (it may have nothing, on a timeout).
    Input(crate::Wake),
    /// The run control says stop: "stopped" or "failsafe".
    End(&'static str),
}

/// The supervisor's run control as an event-driven process (estimator, controller)
/// follows it: waits for `run`, stops on `stop` or `failsafe`, and counts the loop's
/// allocations from the go.
#[derive(Default)]
pub struct RunControl {
    pub running: bool,
    window: Option<AllocationWindow>,
}

impl RunControl {
    /// Reads the control frames received so far; `Some(end)` ("stopped" or "failsafe")
    /// when the process must stop.
    pub fn update(
        &mut self,
        control: &mut crate::Input<frames::ControlFrame>,
    ) -> Result<Option<&'static str>, crate::BusError> {
        match control.latest_command()? {
            Some(frames::RunCommand::Run) => {
                self.running = true;
                self.window.get_or_insert_with(AllocationWindow::open);
                Ok(None)
            }
            Some(frames::RunCommand::Stop) => Ok(Some("stopped")),
            Some(frames::RunCommand::Failsafe) => Ok(Some("failsafe")),
            _ => Ok(None),
        }
    }

    /// One turn of an event-driven process's loop: sleeps until `input` is notified
    /// (or [`INPUT_WAIT`] passes) and reads the run control (a polled input) when the
    /// wake-up says a run command came ([`crate::EVENT_CONTROL`]), or on every turn
    /// before the go.
    pub fn wait_for_input<F: frames::Frame>(
        &mut self,
        input: &mut crate::Input<F>,
        control: &mut crate::Input<frames::ControlFrame>,
    ) -> Result<Turn, crate::BusError> {
        if !self.running {
            // The go may have come before this process connected: the control keeps it.
            if let Some(end) = self.update(control)? {
                return Ok(Turn::End(end));
            }
            if !self.running {
                input.wait(INPUT_WAIT)?;
                return Ok(Turn::Waiting);
            }
        }
        let wake = input.wait(INPUT_WAIT)?;
        if wake.control {
            if let Some(end) = self.update(control)? {
                return Ok(Turn::End(end));
            }
        }
        Ok(Turn::Input(wake))
    }

    /// Allocations since the go (`None` before it, or when not counted).
    pub fn loop_allocations(&self) -> Option<u64> {
        self.window.as_ref().and_then(AllocationWindow::close)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stalls_are_the_cycles_over_1_ms_and_leave_the_rate_of_the_others() {
        let mut count = StallCount::default();
        let mut t = 5_000u64;
        count.mark(t);
        // 1000 cycles of 10 us, two of them taken away for 50 ms and 1.5 ms.
        for k in 0..1000u64 {
            t += match k {
                100 => 50_000_000,
                700 => 1_500_000,
                _ => 10_000,
            };
            count.mark(t);
        }
        let r = count.report();
        assert_eq!(r.cycles, 1000);
        assert_eq!(r.stalls_over_1ms, 2);
        assert!((r.stalled_s - 0.0515).abs() < 1e-12, "{r:?}");
        assert!(
            (r.window_s - (0.0515 + 998.0 * 1e-5)).abs() < 1e-12,
            "{r:?}"
        );
        let rate = r.unstalled_per_s.expect("rate");
        assert!((rate - 100_000.0).abs() < 1e-6, "{rate}");
        // Exactly 1 ms is still the loop's own (a stall is longer).
        let mut edge = StallCount::default();
        edge.mark(0);
        edge.mark(STALL_NS);
        assert_eq!(edge.report().stalls_over_1ms, 0);
        // Nothing marked, or one mark: no cycle, no rate, no panic.
        assert_eq!(StallCount::default().report().unstalled_per_s, None);
        let mut one = StallCount::default();
        one.mark(42);
        assert_eq!(one.report().cycles, 0);
    }

    #[test]
    fn hlog_reads_back_with_hdrhistograms_own_parser() {
        use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
        let (mut a, mut b) = (LatencyHistogram::new(), LatencyHistogram::new());
        for i in 0..1000u64 {
            a.record_ns(10_000 + i);
        }
        b.record_ns(2_000_000);
        let path = std::env::temp_dir().join(format!("quadloop-hlog-{}.hlog", std::process::id()));
        let intervals = [
            LogInterval {
                start_s: 0.0,
                duration_s: 1.0,
                histogram: a.inner(),
            },
            LogInterval {
                start_s: 1.0,
                duration_s: 1.0,
                histogram: b.inner(),
            },
        ];
        write_hlog(
            &path,
            std::time::SystemTime::now(),
            "end-to-end",
            &intervals,
        )
        .expect("written");
        let bytes = std::fs::read(&path).expect("read");
        let _ = std::fs::remove_file(&path);
        let text = String::from_utf8_lossy(&bytes);
        assert!(text.contains("#[StartTime: "), "{text}");
        let mut counts = Vec::new();
        for entry in IntervalLogIterator::new(&bytes) {
            if let Ok(LogEntry::Interval(h)) = entry {
                assert_eq!(h.tag().map(|t| t.as_str()), Some("end-to-end"));
                counts.push(h.start_timestamp().as_secs_f64());
            }
        }
        assert_eq!(counts, vec![0.0, 1.0]);
    }

    #[test]
    fn hgrm_follows_hdrhistograms_layout() {
        let mut h = LatencyHistogram::new();
        for i in 1..=10_000u64 {
            h.record_ns(i * 1000); // 1 us .. 10 ms
        }
        let text = hgrm_text(h.inner(), 1000.0);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(
            lines[0],
            "       Value     Percentile TotalCount 1/(1-Percentile)"
        );
        assert_eq!(lines[1], "");
        // Rows: value, percentile, cumulative count, 1/(1-p); percentiles rise to 1.
        let rows: Vec<Vec<&str>> = lines[2..]
            .iter()
            .take_while(|l| !l.starts_with('#'))
            .map(|l| l.split_whitespace().collect())
            .collect();
        assert!(rows.len() > 20);
        let first: f64 = rows[0][0].parse().expect("value");
        assert!((first - 1.0).abs() < 0.01, "first value {first}");
        let last = rows.last().expect("rows");
        assert_eq!(
            last.len(),
            3,
            "the 100% row has no 1/(1-p) column: {last:?}"
        );
        assert_eq!(last[1], "1.000000000000");
        assert_eq!(last[2], "10000");
        let mut previous = -1.0;
        for r in &rows {
            let q: f64 = r[1].parse().expect("percentile");
            assert!(q >= previous);
            previous = q;
        }
        let footer: Vec<&str> = lines
            .iter()
            .filter(|l| l.starts_with("#["))
            .copied()
            .collect();
        assert_eq!(footer.len(), 3);
        assert!(
            footer[1].contains("Total count    =        10000"),
            "{}",
            footer[1]
        );
        assert!(
            footer[2].ends_with("SubBuckets     =         2048]"),
            "{}",
            footer[2]
        );
    }
}
