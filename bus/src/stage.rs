//! The loop of an event-driven stage (the estimator, the controller; any process that
//! answers each input frame with an output frame): sleep on the input, answer every
//! frame that came, follow the run control, end when told to or when the producer is
//! gone.

use frames::{ControlFrame, Frame, Tappable};

use crate::{
    Bus, BusError, Input, InputReport, LoopEnd, Mode, Output, ProcessReport, Role, RunControl,
    Scheduling, SupervisorWatch, Topic, Turn,
};

/// What a stage makes of its input frames (`I`) and publishes (`O`);
/// [`StageLoop::run`] does the rest. Generic over the frames rather than naming them,
/// so that one type can answer any pair (a forwarding node given its answer).
pub trait Stage<I: Frame, O: Frame> {
    type Error: From<BusError>;

    /// The input's producer, whose going ends the run ([`LoopEnd::ProducerGone`]).
    const PRODUCER: &'static str;

    /// Answers one accepted input frame, publishing on `output` (or not: a dropped
    /// frame, a stage that has stopped computing). `Some(end)`: the stage is done; the
    /// loop answers the rest of this turn's frames, then ends with `end`.
    fn step(&mut self, input: &I, output: &Output<O>) -> Result<Option<LoopEnd>, Self::Error>;

    /// A turn that brought no frame, before the go (`running` false) or after it:
    /// where a stage gives up on a silent run, with an error. By default it waits on.
    fn idle(&mut self, running: bool) -> Result<(), Self::Error> {
        let _ = running;
        Ok(())
    }
}

/// An event-driven stage's ports and its run control.
pub struct StageLoop<I: Frame, O: Frame> {
    /// What the stage sleeps on; a run command wakes it too ([`crate::Event::Control`]).
    pub input: Input<I>,
    pub output: Output<O>,
    /// The run control, polled: read when a wake-up says a run command came.
    pub control: Input<ControlFrame>,
    run_control: RunControl,
}

impl<I: Frame, O: Tappable> StageLoop<I, O> {
    /// Opens the ports of a loop stage that reads `from` and publishes on `to` as
    /// `mode` wants it ([`Mode::stage_output`]).
    pub fn open(bus: &Bus, mode: Mode, from: Topic, to: Topic) -> Result<Self, BusError> {
        let input = bus.input::<I>(from, 64)?;
        // Polled: a run command wakes this process through its input.
        let control = bus.polled_input::<ControlFrame>(Topic::Control, 8)?;
        let output = mode.stage_output::<O>(bus, to)?;
        Ok(Self::new(
            input,
            output,
            control,
            SupervisorWatch::of(bus.run()),
        ))
    }
}

impl<I: Frame, O: Frame> StageLoop<I, O> {
    /// A loop on ports opened elsewhere (`control`: a polled input of the control),
    /// ending when `supervisor` is gone.
    pub fn new(
        input: Input<I>,
        output: Output<O>,
        control: Input<ControlFrame>,
        supervisor: SupervisorWatch,
    ) -> Self {
        Self {
            input,
            output,
            control,
            run_control: RunControl::new(supervisor),
        }
    }

    /// Runs `stage` from the go to the end: stopped or failsafe (the run control), its
    /// supervisor or its producer gone, or what [`Stage::step`] ended with. A stage's
    /// tap sends what it holds whenever a wake-up brings no data.
    pub fn run<S: Stage<I, O>>(&mut self, stage: &mut S) -> Result<LoopEnd, S::Error> {
        loop {
            let wake = match self
                .run_control
                .wait_for_input(&mut self.input, &mut self.control)?
            {
                Turn::Input(wake) => wake,
                Turn::Waiting => {
                    stage.idle(false)?;
                    continue;
                }
                Turn::End(end) => return Ok(end),
            };
            let (mut answered, mut done) = (false, None);
            while let Some(frame) = self.input.receive()? {
                answered = true;
                done = stage.step(&frame, &self.output)?.or(done);
            }
            if let Some(end) = done {
                return Ok(end);
            }
            if !wake.data {
                // Quiet: what the tap holds goes to the supervisor now.
                self.output.flush_tap()?;
            }
            if wake.producer_gone && self.input.producer_gone() {
                // Gone because the supervisor is, when it is: its children all end.
                return Ok(if self.run_control.supervisor_gone_now() {
                    LoopEnd::SupervisorGone
                } else {
                    LoopEnd::ProducerGone(S::PRODUCER)
                });
            }
            if !answered {
                stage.idle(true)?;
            }
        }
    }

    /// Heap allocations since the go (`None` before it, or when not counted).
    pub fn loop_allocations(&self) -> Option<u64> {
        self.run_control.loop_allocations()
    }

    /// The stage process's report after its loop ended with `end`: what every role
    /// reports, from these ports, and the stage's own part.
    pub fn report<S>(
        &self,
        role: Role,
        mode: Mode,
        end: LoopEnd,
        faults_applied: Vec<(String, u64)>,
        scheduling: Scheduling,
        stage: S,
    ) -> ProcessReport<S> {
        ProcessReport {
            role,
            mode,
            end: end.to_string(),
            samples_sent: self.output.samples_sent(),
            loop_allocations: self.loop_allocations(),
            faults_applied,
            control_input: InputReport::from(&self.control.counters),
            scheduling,
            stage,
        }
    }
}
