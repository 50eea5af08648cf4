//! A lockstep stage's tap: every frame it publishes reaches the supervisor's observer,
//! in order and as published, in batches; a partial batch arrives when the stage
//! flushes it (its input went quiet) or when the tap is dropped; a tap-only output
//! (the truth in lockstep) leaves the data topic alone.

mod common;

use bus::{Bus, Observer, Topic};
use frames::{MeasurementFrame, TruthFrame, FLAG_FINAL, NO_SEQUENCE, TAP_BATCH_CAPACITY};

fn measurement(sequence: u64, flags: u32) -> MeasurementFrame {
    MeasurementFrame::new(
        sequence,
        sequence * 1_000,
        [sequence as f64; 3],
        NO_SEQUENCE,
        flags,
    )
}

fn drained(observer: &mut Observer<MeasurementFrame>) -> Vec<u64> {
    let mut seen = Vec::new();
    observer
        .drain(|f| seen.push(f.header.sequence))
        .expect("drain");
    seen
}

#[test]
fn tapped_frames_reach_the_observer_in_order_whatever_ends_the_batch() {
    common::in_own_run("taps", |run| {
        let bus = Bus::join(run, "probe").expect("node");
        let services = bus.create_services(None, true).expect("services");
        let mut observer = bus
            .observer::<MeasurementFrame>(Topic::Measurement, true)
            .expect("observer");
        let mut consumer = bus
            .input::<MeasurementFrame>(Topic::Measurement, 256)
            .expect("consumer");
        let output = bus
            .tapped_output::<MeasurementFrame>(Topic::Measurement)
            .expect("tapped output");
        let n = TAP_BATCH_CAPACITY as u64;

        // One frame short of a batch: the consumer has them all, the supervisor none.
        for k in 0..n - 1 {
            output.publish(&mut measurement(k, 0)).expect("publish");
        }
        assert!(drained(&mut observer).is_empty());
        let mut direct = 0;
        while consumer.receive().expect("receive").is_some() {
            direct += 1;
        }
        assert_eq!(direct, n - 1, "the data topic is not delayed by the tap");

        // The batch fills: all of it arrives.
        output.publish(&mut measurement(n - 1, 0)).expect("publish");
        assert_eq!(drained(&mut observer), (0..n).collect::<Vec<_>>());

        // A quiet stage flushes what it holds.
        for k in n..n + 3 {
            output.publish(&mut measurement(k, 0)).expect("publish");
        }
        assert!(drained(&mut observer).is_empty());
        output.flush_tap().expect("flush");
        assert_eq!(drained(&mut observer), (n..n + 3).collect::<Vec<_>>());

        // The final frame sends its batch at once.
        output
            .publish(&mut measurement(n + 3, FLAG_FINAL))
            .expect("publish");
        assert_eq!(drained(&mut observer), vec![n + 3]);

        // Dropping the output sends what is left.
        output.publish(&mut measurement(n + 4, 0)).expect("publish");
        assert_eq!(
            output.samples_sent(),
            n + 5 + 3,
            "frames plus three batches"
        );
        drop(output);
        assert_eq!(drained(&mut observer), vec![n + 4]);
        let counters = observer.counters();
        assert_eq!((counters.accepted, counters.missing), (n + 5, 0));

        // A tap-only output publishes nothing on the topic itself.
        let truth = bus
            .tap_output::<TruthFrame>(Topic::Truth)
            .expect("truth tap");
        let mut truth_frame = TruthFrame {
            header: frames::FrameHeader::new(frames::FrameKind::Truth, 0, 0, FLAG_FINAL),
            state: [0.0; 12],
            tau4: 0.0,
            tick_lateness_ns: 0,
            previous_command_received_ns: 0,
        };
        assert_eq!(truth.publish(&mut truth_frame).expect("publish"), 0);
        assert_eq!(services.connections(Topic::Truth).publishers, 0);
        assert_eq!(services.tap_connections(Topic::Truth).publishers, 1);
    });
}
