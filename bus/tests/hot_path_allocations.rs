//! What the bus operations a loop performs every cycle allocate: waiting and
//! receiving nothing; publishing exactly one small block, inside iceoryx2 0.10's
//! `loan_uninit` (the per-sample `ChunkMutSharedState`, an `Arc`), which no API of that
//! version avoids.

mod common;

use std::time::Duration;

use bus::{AllocationWindow, Bus, CountingAllocator, Topic};
use frames::{MeasurementFrame, NO_SEQUENCE};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn waiting_and_receiving_allocate_nothing_publishing_only_iceoryx2s_loan() {
    let counts = common::in_own_run("alloc", |run| {
        let bus = Bus::join(run, "probe").expect("node");
        let _services = bus
            .create_services(Some(Duration::from_secs(1)), false)
            .expect("services");
        let output = bus
            .output::<MeasurementFrame>(Topic::Measurement)
            .expect("output");
        let mut input = bus
            .input::<MeasurementFrame>(Topic::Measurement, 16)
            .expect("input");
        // Warm up: the first publication connects the ports.
        let mut frame = MeasurementFrame::new(0, 0, [0.0; 3], NO_SEQUENCE, 0);
        output.publish(&mut frame).expect("publish");
        input.wait(Duration::from_millis(10)).expect("wait");
        while input.receive().expect("receive").is_some() {}
        let mut counts = Vec::with_capacity(8);
        for seq in 1..200u64 {
            let mut frame = MeasurementFrame::new(seq, seq, [1.0; 3], NO_SEQUENCE, 0);
            let w = AllocationWindow::open();
            output.publish(&mut frame).expect("publish");
            let after_publish = w.close();
            let w = AllocationWindow::open();
            input.wait(Duration::from_millis(10)).expect("wait");
            let after_wait = w.close();
            let w = AllocationWindow::open();
            while input.receive().expect("receive").is_some() {}
            input.poll().expect("poll");
            let after_receive = w.close();
            if seq == 199 {
                counts.push((after_publish, after_wait, after_receive));
            }
        }
        counts
    });
    assert_eq!(
        counts,
        vec![(Some(1), Some(0), Some(0))],
        "(publish, wait, receive) allocations"
    );
}
