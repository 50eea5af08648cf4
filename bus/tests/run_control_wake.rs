//! A run command wakes every loop process through the listener of the input it sleeps
//! on (`Event::Control`), so a process has one descriptor to sleep on; data wake-ups
//! stay data wake-ups, and the control frame itself is read from a polled input.

mod common;

use std::time::Duration;

use bus::{Bus, Topic, CONTROL_WAKES};
use frames::{CommandFrame, ControlFrame, EstimateFrame, MeasurementFrame, RunCommand};

const LONG: Duration = Duration::from_secs(2);

fn measurement(sequence: u64) -> MeasurementFrame {
    MeasurementFrame::new(sequence, 0, [0.0; 3], frames::NO_SEQUENCE, 0)
}

#[test]
fn a_run_command_wakes_each_loop_input_and_data_does_not_look_like_one() {
    common::in_own_run("ctlwake", |run| {
        let bus = Bus::join(run, "probe").expect("node");
        let _services = bus.create_services(None, false).expect("services");
        let mut measurements = bus
            .input::<MeasurementFrame>(Topic::Measurement, 16)
            .expect("measurement input");
        let mut estimates = bus
            .input::<EstimateFrame>(Topic::Estimate, 16)
            .expect("estimate input");
        let mut commands = bus
            .input::<CommandFrame>(Topic::Command, 16)
            .expect("command input");
        let mut control = bus
            .polled_input::<ControlFrame>(Topic::Control, 8)
            .expect("control input");
        let measurement_out = bus
            .output::<MeasurementFrame>(Topic::Measurement)
            .expect("measurement output");
        let run_control = bus.run_control_output().expect("run control");
        assert_eq!(CONTROL_WAKES.len(), 3);

        // Data alone: a data wake-up, no control.
        measurement_out
            .publish(&mut measurement(0))
            .expect("publish");
        let wake = measurements.wait(LONG).expect("wait");
        assert!(wake.data && !wake.control, "{wake:?}");
        assert!(measurements.receive().expect("receive").is_some());
        assert_eq!(control.latest_command().expect("control"), None);

        // A run command: each input wakes with the control flag, and the frame is there.
        run_control.send(RunCommand::Run).expect("send");
        for wake in [
            measurements.wait(LONG).expect("wait"),
            estimates.wait(LONG).expect("wait"),
            commands.wait(LONG).expect("wait"),
        ] {
            assert!(wake.control && !wake.data, "{wake:?}");
        }
        assert_eq!(
            control.latest_command().expect("control"),
            Some(RunCommand::Run)
        );

        // Both at once: one wake-up reports both.
        measurement_out
            .publish(&mut measurement(1))
            .expect("publish");
        run_control.send(RunCommand::Stop).expect("send");
        let wake = measurements.wait(LONG).expect("wait");
        assert!(wake.data && wake.control, "{wake:?}");
        assert_eq!(
            control.latest_command().expect("control"),
            Some(RunCommand::Stop)
        );
    });
}
