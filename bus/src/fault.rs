//! Fault injection, for tests and demonstrations. A process given `--fault SPEC`
//! applies it at its publish point; the supervisor applies `kill` and `freeze` itself.
//!
//! Specs (`<role>` is plant, estimator or controller):
//! - `delay:<role>:<ms>:every=<n>`: the role waits `<ms>` before publishing on cycles
//!   that are multiples of `n` (not cycle 0);
//! - `drop:<role>:every=<n>`: the role does not publish on those cycles;
//! - `corrupt:<role>:<nan|version|sequence>:at=<k>`: at cycle k the role first
//!   publishes a corrupt copy (a NaN field, a wrong layout version, or a stale
//!   sequence), then the good frame;
//! - `kill:<role>:t=<s>` / `freeze:<role>:t=<s>`: the role gets SIGKILL / SIGSTOP
//!   `<s>` seconds into the run, in the run's own time. In real time the supervisor
//!   sends it once the wall clock since the go has passed `<s>`. In lockstep the role
//!   raises it on itself at its publish point of the cycle sampled at `<s>` (the first
//!   cycle k with k periods >= `<s>`), however fast the machine runs the loop: a
//!   supervisor acting on the cycles it has seen comes too late there, since a lockstep
//!   loop can finish a whole short run before the supervisor's next look.
//! - `kick:estimator:t=<s>:m=<metres>`: at the cycle sampled at `<s>` (the first cycle k
//!   with k periods >= `<s>`, in both modes) the estimator adds a known error to its
//!   state, `<metres>` of position on every axis with the derivatives along the
//!   observer's slowest error mode, and the supervisor measures how fast it dies out
//!   (docs/stability.md, The observer's convergence on the real loop).

use std::time::Duration;

use frames::{Frame, LAYOUT_VERSION};

use crate::{now_ns, BusError, Mode, Output, Role, UnknownRole};

/// What a corrupt frame gets wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Corruption {
    Nan,
    Version,
    Sequence,
}

/// One fault.
#[derive(Debug, Clone, PartialEq)]
pub enum Fault {
    Delay {
        role: Role,
        delay: Duration,
        every: u64,
    },
    Drop {
        role: Role,
        every: u64,
    },
    Corrupt {
        role: Role,
        kind: Corruption,
        at: u64,
    },
    Kill {
        role: Role,
        at_s: f64,
    },
    Freeze {
        role: Role,
        at_s: f64,
    },
    /// The estimator's state is moved by a known error at the cycle sampled at `at_s`.
    Kick {
        at_s: f64,
        metres: f64,
    },
}

/// A spec that could not be read: names the spec, the part and what is accepted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("fault `{spec}`: {problem}; accepted: delay:<role>:<ms>:every=<n>, drop:<role>:every=<n>, corrupt:<role>:<nan|version|sequence>:at=<k>, kill:<role>:t=<s>, freeze:<role>:t=<s>, kick:estimator:t=<s>:m=<metres> with <role> plant, estimator or controller")]
pub struct FaultSpecError {
    pub spec: String,
    pub problem: String,
}

impl Fault {
    pub fn parse(spec: &str) -> Result<Self, FaultSpecError> {
        let err = |problem: String| FaultSpecError {
            spec: spec.to_owned(),
            problem,
        };
        let parts: Vec<&str> = spec.split(':').collect();
        let role: Role = parts
            .get(1)
            .copied()
            .unwrap_or_default()
            .parse()
            .map_err(|e: UnknownRole| err(e.to_string()))?;
        let keyed = |part: Option<&&str>, key: &str| -> Result<String, FaultSpecError> {
            part.and_then(|p| p.strip_prefix(&format!("{key}=")))
                .map(str::to_owned)
                .ok_or_else(|| err(format!("expected `{key}=...`")))
        };
        let count = |text: String, key: &str| -> Result<u64, FaultSpecError> {
            text.parse::<u64>()
                .ok()
                .filter(|&n| n > 0 || key == "at")
                .ok_or_else(|| {
                    err(format!(
                        "`{key}={text}` must be a whole number{}",
                        if key == "at" { "" } else { " > 0" }
                    ))
                })
        };
        let seconds = |text: String| -> Result<f64, FaultSpecError> {
            text.parse::<f64>()
                .ok()
                .filter(|t| t.is_finite() && *t >= 0.0)
                .ok_or_else(|| err(format!("`t={text}` must be a number of seconds >= 0")))
        };
        match (parts.first().copied(), parts.len()) {
            (Some("delay"), 4) => Ok(Fault::Delay {
                role,
                delay: delay(parts[2]).map_err(err)?,
                every: count(keyed(parts.get(3), "every")?, "every")?,
            }),
            (Some("drop"), 3) => Ok(Fault::Drop {
                role,
                every: count(keyed(parts.get(2), "every")?, "every")?,
            }),
            (Some("corrupt"), 4) => Ok(Fault::Corrupt {
                role,
                kind: corruption(parts[2]).map_err(err)?,
                at: count(keyed(parts.get(3), "at")?, "at")?,
            }),
            (Some("kill"), 3) => Ok(Fault::Kill {
                role,
                at_s: seconds(keyed(parts.get(2), "t")?)?,
            }),
            (Some("freeze"), 3) => Ok(Fault::Freeze {
                role,
                at_s: seconds(keyed(parts.get(2), "t")?)?,
            }),
            (Some("kick"), 4) if role != Role::Estimator => Err(err(format!(
                "a kick moves the estimator's state: its role must be estimator, not {role}"
            ))),
            (Some("kick"), 4) => Ok(Fault::Kick {
                at_s: seconds(keyed(parts.get(2), "t")?)?,
                metres: kick_metres(keyed(parts.get(3), "m")?).map_err(err)?,
            }),
            _ => Err(err("unknown kind or wrong number of parts".to_owned())),
        }
    }

    pub fn role(&self) -> Role {
        match self {
            Fault::Delay { role, .. }
            | Fault::Drop { role, .. }
            | Fault::Corrupt { role, .. }
            | Fault::Kill { role, .. }
            | Fault::Freeze { role, .. } => *role,
            Fault::Kick { .. } => Role::Estimator,
        }
    }

    /// Whether the role process applies it in a run of `mode` (the others the
    /// supervisor applies): every fault but kill and freeze, and those too in lockstep.
    pub fn applied_by_process(&self, mode: Mode) -> bool {
        match self {
            Fault::Delay { .. }
            | Fault::Drop { .. }
            | Fault::Corrupt { .. }
            | Fault::Kick { .. } => true,
            Fault::Kill { .. } | Fault::Freeze { .. } => mode == Mode::Lockstep,
        }
    }

    /// A kick's cycle (at `period_ns`) and size, m (`None` for the other faults).
    pub fn kick(&self, period_ns: u64) -> Option<(u64, f64)> {
        match self {
            Fault::Kick { at_s, metres } => Some((lockstep_cycle(*at_s, period_ns), *metres)),
            _ => None,
        }
    }

    /// Whether it is a kick.
    pub fn is_kick(&self) -> bool {
        matches!(self, Fault::Kick { .. })
    }

    /// A kill's or a freeze's time and signal (`None` for the other faults).
    pub fn signal(&self) -> Option<(f64, i32)> {
        match self {
            Fault::Kill { at_s, .. } => Some((*at_s, libc::SIGKILL)),
            Fault::Freeze { at_s, .. } => Some((*at_s, libc::SIGSTOP)),
            _ => None,
        }
    }
}

/// The cycle a lockstep kill or freeze, or a kick, at `at_s` falls on: the first one sampled at or
/// after it (cycle k at k periods of `period_ns`).
pub fn lockstep_cycle(at_s: f64, period_ns: u64) -> u64 {
    // at_s is finite and >= 0 (Fault::parse); the product saturates past u64::MAX.
    ((at_s * 1e9) / period_ns.max(1) as f64).ceil() as u64
}

/// The fault's spec in the form [`Fault::parse`] reads back to the same fault: what the
/// supervisor hands each process (`--fault SPEC`) and shows in its report.
impl std::fmt::Display for Fault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Fault::Delay { role, delay, every } => {
                // Whole nanoseconds as ms: the shortest text that parses back to them.
                let ms = delay.as_nanos() as f64 / 1e6;
                write!(f, "delay:{role}:{ms}:every={every}")
            }
            Fault::Drop { role, every } => write!(f, "drop:{role}:every={every}"),
            Fault::Corrupt { role, kind, at } => {
                let kind = match kind {
                    Corruption::Nan => "nan",
                    Corruption::Version => "version",
                    Corruption::Sequence => "sequence",
                };
                write!(f, "corrupt:{role}:{kind}:at={at}")
            }
            Fault::Kill { role, at_s } => write!(f, "kill:{role}:t={at_s}"),
            Fault::Freeze { role, at_s } => write!(f, "freeze:{role}:t={at_s}"),
            Fault::Kick { at_s, metres } => write!(f, "kick:estimator:t={at_s}:m={metres}"),
        }
    }
}

/// A delay spec's `<ms>`; the problem's text if it is not a number of ms > 0.
fn delay(ms: &str) -> Result<Duration, String> {
    ms.parse::<f64>()
        .ok()
        .filter(|m| m.is_finite() && *m > 0.0)
        .map(|m| Duration::from_secs_f64(m / 1e3))
        .ok_or_else(|| format!("delay `{ms}` must be a number of ms > 0"))
}

/// A kick's `<metres>`; the problem's text if it is not a finite number other than 0.
fn kick_metres(m: String) -> Result<f64, String> {
    m.parse::<f64>()
        .ok()
        .filter(|m| m.is_finite() && *m != 0.0)
        .ok_or_else(|| format!("`m={m}` must be a finite number of metres other than 0"))
}

/// A corrupt spec's kind; the problem's text if it is none of them.
fn corruption(kind: &str) -> Result<Corruption, String> {
    match kind {
        "nan" => Ok(Corruption::Nan),
        "version" => Ok(Corruption::Version),
        "sequence" => Ok(Corruption::Sequence),
        other => Err(format!(
            "corruption `{other}` is not nan, version or sequence"
        )),
    }
}

/// The faults one process applies, checked per cycle without allocating.
#[derive(Debug, Clone, Default)]
pub struct FaultPlan {
    faults: Vec<Fault>,
    /// How many times each fault acted.
    pub applied: Vec<u64>,
    /// The signal this process raises on itself at a cycle (lockstep kill or freeze),
    /// the earliest first.
    signals: Vec<(u64, i32)>,
}

impl FaultPlan {
    /// The faults among `specs` that `role`'s process applies in a run of `mode`
    /// whose period is `period_ns`.
    pub fn for_role(
        specs: &[String],
        role: Role,
        mode: Mode,
        period_ns: u64,
    ) -> Result<Self, FaultSpecError> {
        let mut faults = Vec::new();
        let mut signals = Vec::new();
        for spec in specs {
            let f = Fault::parse(spec)?;
            if f.role() != role || !f.applied_by_process(mode) {
                continue;
            }
            match f.signal() {
                Some((at_s, signal)) => signals.push((lockstep_cycle(at_s, period_ns), signal)),
                None => faults.push(f),
            }
        }
        signals.sort_unstable();
        let applied = vec![0; faults.len()];
        Ok(Self {
            faults,
            applied,
            signals,
        })
    }

    /// The signal to raise instead of publishing cycle `k`'s frame, if one is due
    /// (each is raised once: a frozen process that is let go runs on).
    fn take_signal(&mut self, k: u64) -> Option<i32> {
        let &(cycle, signal) = self.signals.first()?;
        (cycle <= k).then(|| {
            self.signals.remove(0);
            signal
        })
    }

    /// The delay to wait before publishing cycle `k`'s frame.
    pub fn delay(&mut self, k: u64) -> Option<Duration> {
        let mut total = None;
        for (f, n) in self.faults.iter().zip(self.applied.iter_mut()) {
            if let Fault::Delay { delay, every, .. } = f {
                if k > 0 && k.is_multiple_of(*every) {
                    *n += 1;
                    total = Some(total.unwrap_or(Duration::ZERO) + *delay);
                }
            }
        }
        total
    }

    /// Whether cycle `k`'s frame is dropped.
    pub fn drop(&mut self, k: u64) -> bool {
        let mut dropped = false;
        for (f, n) in self.faults.iter().zip(self.applied.iter_mut()) {
            if let Fault::Drop { every, .. } = f {
                if k > 0 && k.is_multiple_of(*every) {
                    *n += 1;
                    dropped = true;
                }
            }
        }
        dropped
    }

    /// The kick (metres) to add to the state at cycle `k`: each once, at the first cycle
    /// at or after its own (a realtime estimator may never see the very cycle).
    pub fn kick(&mut self, k: u64, period_ns: u64) -> Option<f64> {
        let mut metres = None;
        for (f, n) in self.faults.iter().zip(self.applied.iter_mut()) {
            if let Some((cycle, m)) = f.kick(period_ns) {
                if *n == 0 && k >= cycle {
                    *n += 1;
                    metres = Some(metres.unwrap_or(0.0) + m);
                }
            }
        }
        metres
    }

    /// The corruption to publish before cycle `k`'s good frame.
    pub fn corrupt(&mut self, k: u64) -> Option<Corruption> {
        for (f, n) in self.faults.iter().zip(self.applied.iter_mut()) {
            if let Fault::Corrupt { kind, at, .. } = f {
                if *at == k {
                    *n += 1;
                    return Some(*kind);
                }
            }
        }
        None
    }

    /// `(spec as debug text, times applied)` for the report.
    pub fn report(&self) -> Vec<(String, u64)> {
        self.faults
            .iter()
            .zip(&self.applied)
            .map(|(f, n)| (format!("{f:?}"), *n))
            .collect()
    }
}

impl FaultPlan {
    /// Publishes cycle `k`'s `frame` as this plan says: after its delay, not at all if
    /// dropped (returns false), preceded by a corrupt copy (made with `poison` for a
    /// NaN) if corrupted. The one place every process applies its faults.
    /// `computed_ns`: the clock reading that ended the frame's computation, its publish
    /// time; after a delay the clock is read again, so the delay is in the frame's time.
    pub fn publish<F: Frame>(
        &mut self,
        output: &Output<F>,
        frame: &mut F,
        k: u64,
        computed_ns: u64,
        poison: impl FnOnce(&mut F),
    ) -> Result<bool, BusError> {
        if let Some(signal) = self.take_signal(k) {
            // A kill ends the process here; a freeze stops it here until the supervisor
            // kills it at the run's end.
            // SAFETY: raise has no preconditions.
            unsafe { libc::raise(signal) };
        }
        let mut stamp = computed_ns;
        if let Some(delay) = self.delay(k) {
            std::thread::sleep(delay);
            stamp = now_ns();
        }
        if self.drop(k) {
            return Ok(false);
        }
        if let Some(kind) = self.corrupt(k) {
            output.publish_at(&mut corrupted(frame, kind, poison), stamp)?;
        }
        output.publish_at(frame, stamp)?;
        Ok(true)
    }
}

/// Makes a corrupt copy of `frame`.
pub fn corrupted<F: Frame>(frame: &F, kind: Corruption, poison: impl FnOnce(&mut F)) -> F {
    let mut bad = *frame;
    match kind {
        Corruption::Nan => poison(&mut bad),
        Corruption::Version => bad.header_mut().layout_version = LAYOUT_VERSION.wrapping_add(1),
        Corruption::Sequence => {
            let h = bad.header_mut();
            h.sequence = h.sequence.saturating_sub(1);
        }
    }
    bad
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fault_shown_as_its_spec_parses_back_to_itself() {
        for spec in [
            "delay:estimator:3:every=100",
            "delay:plant:0.25:every=7",
            "drop:controller:every=50",
            "corrupt:plant:nan:at=0",
            "corrupt:estimator:version:at=12",
            "corrupt:controller:sequence:at=3",
            "kill:plant:t=2.5",
            "freeze:estimator:t=0",
            "kick:estimator:t=1.5:m=0.0001",
            "kick:estimator:t=0:m=-2",
        ] {
            let fault = Fault::parse(spec).expect("a valid spec");
            assert_eq!(fault.to_string(), spec);
        }
        // Any delay in whole nanoseconds, any time: shown, then read, the same fault.
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        for _ in 0..10_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let role = Role::ALL[(x % 3) as usize];
            let delay = Duration::from_nanos(1 + x % 5_000_000_000);
            let at_s = (x >> 11) as f64 / (1u64 << 53) as f64 * 1e4;
            for fault in [
                Fault::Delay {
                    role,
                    delay,
                    every: 1 + x % 1000,
                },
                Fault::Kill { role, at_s },
                Fault::Freeze { role, at_s },
            ] {
                assert_eq!(
                    Fault::parse(&fault.to_string()),
                    Ok(fault.clone()),
                    "{fault}"
                );
            }
        }
    }

    #[test]
    fn specs_parse_and_bad_ones_name_the_problem() {
        assert_eq!(
            Fault::parse("delay:estimator:3:every=100"),
            Ok(Fault::Delay {
                role: Role::Estimator,
                delay: Duration::from_millis(3),
                every: 100
            })
        );
        assert!(
            matches!(Fault::parse("kill:plant:t=2.5"), Ok(Fault::Kill { at_s, .. }) if at_s == 2.5)
        );
        assert!(matches!(
            Fault::parse("corrupt:controller:nan:at=0"),
            Ok(Fault::Corrupt {
                kind: Corruption::Nan,
                at: 0,
                ..
            })
        ));
        for (bad, needle) in [
            ("delay:pilot:3:every=100", "role `pilot`"),
            ("delay:plant:-3:every=100", "delay `-3`"),
            ("drop:plant:every=0", "every=0"),
            ("corrupt:plant:garbage:at=3", "corruption `garbage`"),
            ("explode:plant:t=1", "unknown kind"),
            (
                "kick:plant:t=1:m=0.001",
                "role must be estimator, not plant",
            ),
            ("kick:estimator:t=1:m=0", "`m=0` must be a finite number"),
            ("kick:estimator:t=1:m=inf", "`m=inf` must be"),
            ("kick:estimator:t=-1:m=0.1", "`t=-1`"),
            (
                "kick:estimator:t=1",
                "unknown kind or wrong number of parts",
            ),
        ] {
            let e = Fault::parse(bad).expect_err(bad).to_string();
            assert!(e.contains(needle) && e.contains("accepted:"), "{bad}: {e}");
        }
    }

    #[test]
    fn a_plan_acts_on_the_right_cycles_only() {
        let specs = vec![
            "delay:estimator:3:every=100".to_owned(),
            "drop:controller:every=50".to_owned(),
            "kill:estimator:t=1".to_owned(),
        ];
        let mut p =
            FaultPlan::for_role(&specs, Role::Estimator, Mode::Realtime, 1_000_000).expect("valid");
        let delayed: Vec<u64> = (0..350).filter(|&k| p.delay(k).is_some()).collect();
        assert_eq!(delayed, vec![100, 200, 300]);
        assert!(!p.drop(50));
        assert_eq!(p.applied, vec![3]);
        let mut c = FaultPlan::for_role(&specs, Role::Controller, Mode::Realtime, 1_000_000)
            .expect("valid");
        assert!(c.drop(100) && !c.drop(101));
    }

    #[test]
    fn a_kick_acts_once_at_the_first_cycle_at_or_after_its_own() {
        let specs = vec!["kick:estimator:t=0.0015:m=0.25".to_owned()];
        let mut p =
            FaultPlan::for_role(&specs, Role::Estimator, Mode::Realtime, 1_000_000).expect("valid");
        assert_eq!(p.kick(1, 1_000_000), None);
        // Cycle 2 never arrived: the kick comes with the first one after it, once.
        assert_eq!(p.kick(3, 1_000_000), Some(0.25));
        assert_eq!(p.kick(4, 1_000_000), None);
        assert_eq!(p.applied, vec![1]);
        let others =
            FaultPlan::for_role(&specs, Role::Plant, Mode::Lockstep, 1_000_000).expect("valid");
        assert!(others.faults.is_empty());
    }

    #[test]
    fn kills_and_freezes_are_the_supervisors_in_real_time_and_the_roles_own_in_lockstep() {
        let specs = vec![
            "freeze:plant:t=0.5".to_owned(),
            "kill:plant:t=0.0015".to_owned(),
            "kill:estimator:t=0".to_owned(),
        ];
        let realtime =
            FaultPlan::for_role(&specs, Role::Plant, Mode::Realtime, 1_000_000).expect("valid");
        assert!(realtime.signals.is_empty());
        // 1 kHz: t = 0.0015 s falls on cycle 2 (the first sampled at or after it), t = 0.5
        // on cycle 500 exactly; each is raised once, the earliest first.
        let mut lockstep =
            FaultPlan::for_role(&specs, Role::Plant, Mode::Lockstep, 1_000_000).expect("valid");
        let raised: Vec<(u64, i32)> = (0..1000)
            .filter_map(|k| lockstep.take_signal(k).map(|s| (k, s)))
            .collect();
        assert_eq!(raised, vec![(2, libc::SIGKILL), (500, libc::SIGSTOP)]);
        assert_eq!(lockstep_cycle(0.0, 1_000_000), 0);
        assert_eq!(lockstep_cycle(1.0, 200_000), 5000);
        assert_eq!(lockstep_cycle(1e300, 1_000_000), u64::MAX);
    }

    #[test]
    fn a_faults_report_text_names_its_role_quoted() {
        // The reports show this text, and the supervisor finds the fault that ended a
        // process by its role's quoted name in it.
        let specs = vec!["drop:controller:every=50".to_owned()];
        let plan = FaultPlan::for_role(&specs, Role::Controller, Mode::Realtime, 1_000_000)
            .expect("valid");
        assert_eq!(
            plan.report(),
            vec![("Drop { role: \"controller\", every: 50 }".to_owned(), 0)]
        );
    }
}
