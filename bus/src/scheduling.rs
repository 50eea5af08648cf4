//! Where and how a quadloop process runs: pinned to a core, under SCHED_FIFO with its
//! memory locked (saying plainly when that is refused), waking on an absolute clock.

use serde::{Deserialize, Serialize};

/// The scheduling a process asked for and what it actually got.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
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
        if let Err(e) = core_exists(core) {
            fallbacks.push(format!("pinning to core {core} refused: {e}"));
        } else if !core_affinity::set_for_current(core_affinity::CoreId { id: core }) {
            fallbacks.push(format!(
                "pinning to core {core} refused ({}; this machine has cores {})",
                errno_text(),
                cores_text()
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

/// How many cores this machine has (cores `0..n`): those the kernel was configured
/// with, never more than a `cpu_set_t` holds (`CPU_SET` aborts beyond it).
fn core_count() -> usize {
    // SAFETY: sysconf takes a constant and returns a number (-1 when unknown).
    let configured = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_CONF) };
    let configured = usize::try_from(configured).unwrap_or(1).max(1);
    configured.min(libc::CPU_SETSIZE as usize)
}

fn cores_text() -> String {
    format!("0..={}", core_count() - 1)
}

/// `core` must be one this machine has (what `--cores` and `--core` are checked with):
/// the error says which exist.
pub fn core_exists(core: usize) -> Result<(), String> {
    if core < core_count() {
        Ok(())
    } else {
        Err(format!(
            "core {core} does not exist: this machine has cores {}",
            cores_text()
        ))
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_core_the_machine_lacks_is_a_fallback_not_an_abort() {
        assert!(core_exists(0).is_ok());
        let err = core_exists(libc::CPU_SETSIZE as usize).expect_err("beyond any machine");
        assert!(
            err.contains("core 1024 does not exist") && err.contains("cores 0..="),
            "{err}"
        );
        // CPU_SET itself aborts the process on this core.
        let s = apply_scheduling("test", Some(libc::CPU_SETSIZE as usize), None);
        assert_eq!(s.fallbacks.len(), 1, "{:?}", s.fallbacks);
        assert!(
            s.fallbacks[0].contains("does not exist"),
            "{:?}",
            s.fallbacks
        );
    }
}
