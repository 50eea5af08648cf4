//! `Input::wait` honours sub-millisecond timeouts when nothing arrives (the real-time
//! plant relies on it to keep its tick when a command is late). iceoryx2's own
//! `Listener::timed_wait` rounds them up to the kernel tick (7-12 ms measured here).
//!
//! Judged by a ratio within one run, not by absolute times: the shortest of several
//! 0.2 ms waits must be far shorter than the shortest 5 ms wait, which a timer rounded
//! to the kernel tick cannot give.

mod common;

use std::time::{Duration, Instant};

use bus::{Bus, Topic};
use frames::MeasurementFrame;

#[test]
fn short_waits_are_shorter_than_long_ones() {
    let (short, long) = common::in_own_run("wait", |run| {
        let bus = Bus::join(run, "probe").expect("node");
        let _services = bus
            .create_services(Some(Duration::from_secs(1)), false)
            .expect("services");
        let _output = bus
            .output::<MeasurementFrame>(Topic::Measurement)
            .expect("output");
        let mut input = bus
            .input::<MeasurementFrame>(Topic::Measurement, 16)
            .expect("input");
        let mut shortest = |timeout_us: u64| {
            (0..20)
                .map(|_| {
                    let t = Instant::now();
                    input.wait(Duration::from_micros(timeout_us)).expect("wait");
                    t.elapsed().as_micros() as u64
                })
                .min()
                .unwrap_or(u64::MAX)
        };
        (shortest(200), shortest(5_000))
    });
    eprintln!("shortest wait: {short} us for 0.2 ms, {long} us for 5 ms");
    assert!(long >= 5_000, "a 5 ms wait returned after {long} us");
    assert!(
        (short as f64) < 0.5 * long as f64,
        "0.2 ms waits took {short} us against {long} us for 5 ms"
    );
}
