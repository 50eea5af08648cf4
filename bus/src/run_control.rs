//! The supervisor's run control as an event-driven loop process follows it.

use std::time::Duration;

use frames::{ControlFrame, Frame, RunCommand};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;

use crate::output::notify;
use crate::{
    now_ns, AllocationWindow, Bus, BusError, Event, Input, Output, RunId, Topic, Wake,
    CONTROL_WAKES,
};

/// How long an event-driven process sleeps on its input before it looks again (at
/// whether its producer is gone): short enough to stop promptly, long enough to cost
/// nothing.
pub const INPUT_WAIT: Duration = Duration::from_millis(20);

/// What one [`RunControl::wait_for_input`] turn brought.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Turn {
    /// Still waiting for the go.
    Waiting,
    /// Running: read the input (it may have nothing, on a timeout).
    Input(Wake),
    /// The run control says stop or failsafe, or the supervisor is gone.
    End(LoopEnd),
}

/// How a loop process's run ends when its supervisor is gone: it has no one to stop
/// it, so it stops itself (the plant with its failsafe). The word its report gives.
pub const SUPERVISOR_GONE: &str = "supervisor-gone";

/// How a loop process's loop ended: its report's `end`, in the words the reports
/// have always carried (`Display`, and so serialized).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopEnd {
    /// Its last frame (the final flag) answered.
    Completed,
    /// The run control said stop.
    Stopped,
    /// The run control said failsafe.
    Failsafe,
    /// Its supervisor is gone, and no one is left to stop it ([`SUPERVISOR_GONE`]).
    SupervisorGone,
    /// The producer of its input is gone: `<producer>-gone`.
    ProducerGone(&'static str),
}

impl std::fmt::Display for LoopEnd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LoopEnd::Completed => f.write_str("completed"),
            LoopEnd::Stopped => f.write_str("stopped"),
            LoopEnd::Failsafe => f.write_str("failsafe"),
            LoopEnd::SupervisorGone => f.write_str(SUPERVISOR_GONE),
            LoopEnd::ProducerGone(producer) => write!(f, "{producer}-gone"),
        }
    }
}

impl serde::Serialize for LoopEnd {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// How often a loop process looks whether its supervisor is still there: the bound,
/// beyond one turn of its loop, on how long it runs on without one.
pub const SUPERVISOR_CHECK_NS: u64 = 10_000_000;

/// Whether the run's supervisor is still alive, looked at no more often than every
/// [`SUPERVISOR_CHECK_NS`] (each look is one system call).
///
/// A supervisor that is killed outright (SIGKILL, or a crash) cannot stop its loop,
/// and a loop process must not fly on unsupervised. The supervisor's pid is in the
/// run's owner file. A child of the supervisor looks at its own parent: the kernel
/// hands an orphan to another parent the moment its parent dies, before anyone reaps
/// it. A process started by hand (an external role) asks whether the pid still
/// exists, which a dead supervisor's parent answers only once it has reaped it (a
/// shell does so at once).
#[derive(Debug, Clone)]
pub struct SupervisorWatch {
    /// `None`: no owner file (a run without a supervisor); never gone.
    supervisor: Option<libc::pid_t>,
    /// The supervisor is this process's parent.
    is_parent: bool,
    next_look_ns: u64,
    /// Once gone, gone.
    found_gone: bool,
}

impl SupervisorWatch {
    /// The watch of `run`'s supervisor, as its owner file names it.
    pub fn of(run: &RunId) -> Self {
        Self::of_pid(crate::resources::owner_pid(&run.root_dir()))
    }

    /// The watch of the supervisor `pid` (`None`, or not a pid: no watch).
    pub fn of_pid(pid: Option<libc::pid_t>) -> Self {
        let supervisor = pid.filter(|&pid| pid > 0);
        // SAFETY: getppid has no preconditions.
        let parent = unsafe { libc::getppid() };
        Self {
            supervisor,
            is_parent: supervisor == Some(parent),
            next_look_ns: 0,
            found_gone: false,
        }
    }

    /// The pid watched, if any.
    pub fn supervisor_pid(&self) -> Option<libc::pid_t> {
        self.supervisor
    }

    /// Whether the supervisor is gone, as of a look made at most
    /// [`SUPERVISOR_CHECK_NS`] before `now_ns`.
    pub fn gone(&mut self, now_ns: u64) -> bool {
        if !self.found_gone && now_ns >= self.next_look_ns {
            self.next_look_ns = now_ns.saturating_add(SUPERVISOR_CHECK_NS);
            self.found_gone = self.gone_now();
        }
        self.found_gone
    }

    /// Whether the supervisor is gone, looked at now (to tell which of two ends came
    /// first: a producer gone because its supervisor is).
    pub fn gone_now(&self) -> bool {
        let Some(pid) = self.supervisor else {
            return false;
        };
        if self.is_parent {
            // SAFETY: getppid has no preconditions.
            return unsafe { libc::getppid() } != pid;
        }
        !crate::resources::process_exists(pid)
    }
}

/// The supervisor's run control as an event-driven process (estimator, controller)
/// follows it: waits for `run`, stops on `stop` or `failsafe` or when the supervisor
/// is gone, and counts the loop's allocations from the go.
pub struct RunControl {
    running: bool,
    window: Option<AllocationWindow>,
    supervisor: SupervisorWatch,
}

impl RunControl {
    pub fn new(supervisor: SupervisorWatch) -> Self {
        Self {
            running: false,
            window: None,
            supervisor,
        }
    }

    /// Reads the control frames received so far; `Some(end)` (stopped or failsafe)
    /// when the process must stop.
    pub fn update(
        &mut self,
        control: &mut Input<ControlFrame>,
    ) -> Result<Option<LoopEnd>, BusError> {
        match control.latest_command()? {
            Some(RunCommand::Run) => {
                self.running = true;
                self.window.get_or_insert_with(AllocationWindow::open);
                Ok(None)
            }
            Some(RunCommand::Stop) => Ok(Some(LoopEnd::Stopped)),
            Some(RunCommand::Failsafe) => Ok(Some(LoopEnd::Failsafe)),
            _ => Ok(None),
        }
    }

    /// One turn of an event-driven process's loop: sleeps until `input` is notified
    /// (or [`INPUT_WAIT`] passes) and reads the run control (a polled input) when the
    /// wake-up says a run command came ([`Event::Control`]), or on every turn
    /// before the go; ends the run when the supervisor is gone.
    pub fn wait_for_input<F: Frame>(
        &mut self,
        input: &mut Input<F>,
        control: &mut Input<ControlFrame>,
    ) -> Result<Turn, BusError> {
        if self.supervisor.gone(now_ns()) {
            return Ok(Turn::End(LoopEnd::SupervisorGone));
        }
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

    /// Whether the supervisor is gone, looked at now.
    pub fn supervisor_gone_now(&self) -> bool {
        self.supervisor.gone_now()
    }
}

/// The run control as the supervisor sends it: each command is a control frame (the
/// last one stays readable for a late reader) and an [`Event::Control`] wake-up on the
/// input every loop process sleeps on, so a process has one descriptor to sleep on
/// and reads the control only when told to.
pub struct RunControlOutput {
    frames: Output<ControlFrame>,
    wakes: Vec<Notifier<ipc::Service>>,
    sequence: std::cell::Cell<u64>,
}

impl RunControlOutput {
    pub fn send(&self, command: RunCommand) -> Result<(), BusError> {
        let sequence = self.sequence.get();
        self.sequence.set(sequence + 1);
        self.frames
            .publish(&mut ControlFrame::new(sequence, command, 0))?;
        for wake in &self.wakes {
            notify(wake)?;
        }
        Ok(())
    }
}

impl Bus {
    /// The run control's publisher (the supervisor's, or the bench's): the control
    /// frames, and a wake-up ([`Event::Control`]) on each of [`CONTROL_WAKES`].
    pub fn run_control_output(&self) -> Result<RunControlOutput, BusError> {
        let what = "open the run control's wake-ups";
        Ok(RunControlOutput {
            frames: self.output(Topic::Control)?,
            wakes: CONTROL_WAKES
                .iter()
                .map(|&t| self.notifier(t, Event::Control, what))
                .collect::<Result<_, _>>()?,
            sequence: std::cell::Cell::new(0),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pid of a process that has ended and been reaped.
    fn dead_pid() -> libc::pid_t {
        let mut child = std::process::Command::new("true")
            .spawn()
            .expect("`true` starts");
        let pid = child.id() as libc::pid_t;
        child.wait().expect("reaped");
        pid
    }

    #[test]
    fn a_run_without_a_supervisor_pid_is_never_gone() {
        for pid in [None, Some(0), Some(-5)] {
            let mut watch = SupervisorWatch::of_pid(pid);
            assert!(!watch.gone(0) && !watch.gone(u64::MAX) && !watch.gone_now());
        }
    }

    #[test]
    fn a_live_supervisor_is_not_gone_and_a_dead_one_is() {
        let mut alive = SupervisorWatch::of_pid(Some(std::process::id() as libc::pid_t));
        assert!(!alive.gone(0) && !alive.gone_now());
        // SAFETY: getppid has no preconditions.
        let mut parent = SupervisorWatch::of_pid(Some(unsafe { libc::getppid() }));
        assert!(parent.is_parent && !parent.gone(0));
        let mut dead = SupervisorWatch::of_pid(Some(dead_pid()));
        assert!(!dead.is_parent && dead.gone_now() && dead.gone(0));
    }

    #[test]
    fn the_supervisor_is_looked_at_once_a_period_and_once_gone_stays_gone() {
        let mut watch = SupervisorWatch::of_pid(Some(std::process::id() as libc::pid_t));
        assert!(!watch.gone(1_000));
        assert_eq!(watch.next_look_ns, 1_000 + SUPERVISOR_CHECK_NS);
        // Within the period no look is made: a pid that has died is not seen yet.
        watch.supervisor = Some(dead_pid());
        assert!(!watch.gone(1_000 + SUPERVISOR_CHECK_NS - 1));
        assert!(watch.gone(1_000 + SUPERVISOR_CHECK_NS));
        watch.supervisor = Some(std::process::id() as libc::pid_t);
        assert!(watch.gone(u64::MAX), "once gone, gone");
    }
}
