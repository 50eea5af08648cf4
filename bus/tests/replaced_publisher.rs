//! A publisher that goes away with frames still unread (a stage that stopped, a bridge
//! replaced by another) does not take them along: the subscriber reads them, then the
//! replacement's, in order. This is what iceoryx2's expired-connection buffer is for,
//! which the bus keeps small ([`bus::EXPIRED_CONNECTIONS`]).

mod common;

use bus::{Bus, Topic};
use frames::{MeasurementFrame, NO_SEQUENCE};

fn measurement(sequence: u64) -> MeasurementFrame {
    MeasurementFrame::new(sequence, sequence * 1_000, [0.0; 3], NO_SEQUENCE, 0)
}

#[test]
fn frames_of_gone_publishers_are_still_received_in_order() {
    common::in_own_run("replaced", |run| {
        let bus = Bus::join(run, "probe").expect("node");
        let _services = bus.create_services(None, false).expect("services");
        let mut input = bus
            .input::<MeasurementFrame>(Topic::Measurement, 64)
            .expect("input");
        // As many gone publishers with unread frames as the buffer has slots (a stage
        // drains its input every cycle: one replacement at a time is what happens).
        let generations = bus::EXPIRED_CONNECTIONS as u64;
        let mut expected = Vec::new();
        let mut received = Vec::new();
        for generation in 0..generations {
            let output = bus
                .output::<MeasurementFrame>(Topic::Measurement)
                .expect("output");
            for k in 0..3 {
                let sequence = generation * 10 + k;
                output.publish(&mut measurement(sequence)).expect("publish");
                expected.push(sequence);
            }
            // Read one of its three frames while it lives (a subscriber connects to a
            // publisher when it next receives), then let it go with two unread.
            if let Some(f) = input.receive().expect("receive") {
                received.push(f.header.sequence);
            }
            drop(output);
        }
        while let Some(f) = input.receive().expect("receive") {
            received.push(f.header.sequence);
        }
        assert_eq!(received, expected);
        assert_eq!(input.counters.rejected.iter().sum::<u64>(), 0);
    });
}
