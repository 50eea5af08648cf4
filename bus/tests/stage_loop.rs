//! The stage loop: it waits for the go, answers every frame that came in one turn,
//! ends when the stage says so, when the producer is gone, or gives up when the stage
//! does on a silent turn.

mod common;

use bus::{Bus, BusError, LoopEnd, Mode, Output, Stage, StageLoop, Topic};
use frames::{
    EstimateFrame, Frame, FrameHeader, FrameKind, MeasurementFrame, RunCommand, FLAG_FINAL,
    NO_SEQUENCE,
};

/// How a test stage ends its run.
#[derive(Debug)]
enum Ended {
    /// Read only by `Debug`, in a failed test's message.
    Bus(#[allow(dead_code)] BusError),
    GaveUp,
}

impl From<BusError> for Ended {
    fn from(e: BusError) -> Self {
        Ended::Bus(e)
    }
}

/// A forwarding stage: publishes `answer(frame)` for every frame, done on the final
/// one; gives up after `patience` turns without a frame.
struct Forward<A> {
    answer: A,
    answered: Vec<u64>,
    /// `running` of each idle turn.
    idle: Vec<bool>,
    patience: usize,
}

impl<I: Frame, O: Frame, A: Fn(&I) -> O> Stage<I, O> for Forward<A> {
    type Error = Ended;
    const PRODUCER: &'static str = "upstream";

    fn step(&mut self, input: &I, output: &Output<O>) -> Result<Option<LoopEnd>, Ended> {
        output.publish(&mut (self.answer)(input))?;
        self.answered.push(input.header().sequence);
        Ok((input.header().flags & FLAG_FINAL != 0).then_some(LoopEnd::Completed))
    }

    fn idle(&mut self, running: bool) -> Result<(), Ended> {
        self.idle.push(running);
        if self.idle.len() >= self.patience {
            return Err(Ended::GaveUp);
        }
        Ok(())
    }
}

fn forward(patience: usize) -> Forward<impl Fn(&MeasurementFrame) -> EstimateFrame> {
    Forward {
        answer: |m: &MeasurementFrame| EstimateFrame {
            header: FrameHeader::new(FrameKind::Estimate, m.header.sequence, 0, m.header.flags),
            chains: [[0.0; 4]; 3],
            measurement_sequence: m.header.sequence,
            interval_s: 0.0,
        },
        answered: Vec::new(),
        idle: Vec::new(),
        patience,
    }
}

fn measurement(sequence: u64, flags: u32) -> MeasurementFrame {
    MeasurementFrame::new(sequence, 0, [0.0; 3], NO_SEQUENCE, flags)
}

#[test]
fn a_stage_answers_every_frame_and_ends_on_its_final_one() {
    common::in_own_run("stage-final", |run| {
        let bus = Bus::join(run, "probe").expect("node");
        let _services = bus.create_services(None, false).expect("services");
        let mut stage_loop = StageLoop::<MeasurementFrame, EstimateFrame>::open(
            &bus,
            Mode::Realtime,
            Topic::Measurement,
            Topic::Estimate,
        )
        .expect("stage ports");
        let mut estimates = bus
            .input::<EstimateFrame>(Topic::Estimate, 16)
            .expect("estimates");
        let measurements = bus
            .output::<MeasurementFrame>(Topic::Measurement)
            .expect("measurements");
        let control = bus.run_control_output().expect("run control");
        control.send(RunCommand::Run).expect("go");
        for k in 0..3 {
            let flags = if k == 2 { FLAG_FINAL } else { 0 };
            measurements
                .publish(&mut measurement(k, flags))
                .expect("publish");
        }
        let mut stage = forward(100);
        assert_eq!(
            stage_loop.run(&mut stage).expect("run").to_string(),
            "completed"
        );
        assert_eq!(stage.answered, vec![0, 1, 2]);
        let mut answers = Vec::new();
        while let Some(e) = estimates.receive().expect("receive") {
            answers.push(e.measurement_sequence);
        }
        assert_eq!(answers, vec![0, 1, 2]);
    });
}

#[test]
fn a_stage_answers_what_came_then_ends_when_its_producer_is_gone() {
    common::in_own_run("stage-gone", |run| {
        let bus = Bus::join(run, "probe").expect("node");
        let _services = bus.create_services(None, false).expect("services");
        let mut stage_loop = StageLoop::<MeasurementFrame, EstimateFrame>::open(
            &bus,
            Mode::Realtime,
            Topic::Measurement,
            Topic::Estimate,
        )
        .expect("stage ports");
        let control = bus.run_control_output().expect("run control");
        control.send(RunCommand::Run).expect("go");
        {
            let measurements = bus
                .output::<MeasurementFrame>(Topic::Measurement)
                .expect("measurements");
            // A subscriber connects to a publisher when it next receives: as a running
            // stage has, long before its producer goes.
            assert!(stage_loop.input.receive().expect("connect").is_none());
            for k in 0..2 {
                measurements
                    .publish(&mut measurement(k, 0))
                    .expect("publish");
            }
        }
        let mut stage = forward(100);
        assert_eq!(
            stage_loop.run(&mut stage).expect("run").to_string(),
            "upstream-gone"
        );
        assert_eq!(stage.answered, vec![0, 1]);
    });
}

#[test]
fn silent_turns_before_and_after_the_go_reach_the_stage() {
    common::in_own_run("stage-idle", |run| {
        let bus = Bus::join(run, "probe").expect("node");
        let _services = bus.create_services(None, false).expect("services");
        let mut stage_loop = StageLoop::<MeasurementFrame, EstimateFrame>::open(
            &bus,
            Mode::Realtime,
            Topic::Measurement,
            Topic::Estimate,
        )
        .expect("stage ports");
        // Before the go: every turn is idle, and the stage may give up.
        let mut waiting = forward(2);
        assert!(matches!(stage_loop.run(&mut waiting), Err(Ended::GaveUp)));
        assert_eq!(waiting.idle, vec![false, false]);
        // After it: a turn without a frame is idle too; one with frames is not.
        let control = bus.run_control_output().expect("run control");
        control.send(RunCommand::Run).expect("go");
        let mut running = forward(2);
        assert!(matches!(stage_loop.run(&mut running), Err(Ended::GaveUp)));
        assert!(running.answered.is_empty());
        assert_eq!(running.idle.last(), Some(&true));
        // The run control ends the loop: stop.
        control.send(RunCommand::Stop).expect("stop");
        assert_eq!(
            stage_loop.run(&mut forward(100)).expect("run").to_string(),
            "stopped"
        );
    });
}
