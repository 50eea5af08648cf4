//! `Input::wait` returns by its timeout when nothing arrives (the real-time plant relies
//! on it to keep its tick when a command is late).

use std::time::{Duration, Instant};

use bus::{Bus, RunId, Topic};
use frames::MeasurementFrame;

#[test]
fn wait_returns_at_its_timeout_when_nothing_arrives() {
    let run = RunId::new(&format!("wait-{}", std::process::id())).expect("run id");
    let result = std::panic::catch_unwind(|| {
        let bus = Bus::join(&run, "probe").expect("node");
        let _services = bus
            .create_services(Duration::from_secs(1))
            .expect("services");
        let _output = bus
            .output::<MeasurementFrame>(Topic::Measurement)
            .expect("output");
        let mut input = bus
            .input::<MeasurementFrame>(Topic::Measurement, 16)
            .expect("input");
        let mut waited = Vec::new();
        for timeout_us in [200u64, 500, 900, 5_000] {
            let t = Instant::now();
            input.wait(Duration::from_micros(timeout_us)).expect("wait");
            waited.push((timeout_us, t.elapsed().as_micros() as u64));
        }
        waited
    });
    let _ = bus::remove_run_resources(&run);
    let waited = result.expect("no panic");
    eprintln!("{waited:?}");
    for (timeout, elapsed) in waited {
        // Never much shorter than asked; never stuck past it by more than a wake-up's
        // scheduling noise (iceoryx2's own timed_wait overshoots by 7-12 ms here).
        assert!(
            elapsed + 50 >= timeout,
            "returned after {elapsed} us for a {timeout} us timeout"
        );
        assert!(
            elapsed < timeout + 2_000,
            "stuck {elapsed} us for a {timeout} us timeout"
        );
    }
}
