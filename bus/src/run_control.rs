//! The supervisor's run control as an event-driven loop process follows it.

use std::time::Duration;

use frames::{ControlFrame, Frame, RunCommand};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;

use crate::output::notify;
use crate::{AllocationWindow, Bus, BusError, Event, Input, Output, Topic, Wake, CONTROL_WAKES};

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
    /// The run control says stop: "stopped" or "failsafe".
    End(&'static str),
}

/// The supervisor's run control as an event-driven process (estimator, controller)
/// follows it: waits for `run`, stops on `stop` or `failsafe`, and counts the loop's
/// allocations from the go.
#[derive(Default)]
pub struct RunControl {
    running: bool,
    window: Option<AllocationWindow>,
}

impl RunControl {
    /// Reads the control frames received so far; `Some(end)` ("stopped" or "failsafe")
    /// when the process must stop.
    pub fn update(
        &mut self,
        control: &mut Input<ControlFrame>,
    ) -> Result<Option<&'static str>, BusError> {
        match control.latest_command()? {
            Some(RunCommand::Run) => {
                self.running = true;
                self.window.get_or_insert_with(AllocationWindow::open);
                Ok(None)
            }
            Some(RunCommand::Stop) => Ok(Some("stopped")),
            Some(RunCommand::Failsafe) => Ok(Some("failsafe")),
            _ => Ok(None),
        }
    }

    /// One turn of an event-driven process's loop: sleeps until `input` is notified
    /// (or [`INPUT_WAIT`] passes) and reads the run control (a polled input) when the
    /// wake-up says a run command came ([`Event::Control`]), or on every turn
    /// before the go.
    pub fn wait_for_input<F: Frame>(
        &mut self,
        input: &mut Input<F>,
        control: &mut Input<ControlFrame>,
    ) -> Result<Turn, BusError> {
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
