//! The silence watch reports what iceoryx2's WaitSet deadline reports: a topic whose
//! notifier stops is reported silent after the deadline, and no longer once it
//! notifies again; a topic that keeps notifying is never reported. The deadline
//! (100 ms) is above this machine's 5-45 ms host stalls, and the waits are several
//! times it, so that the test judges the mechanism, not the host.

mod common;

use std::time::{Duration, Instant};

use bus::silence::SilenceWatch;
use bus::{Bus, Topic};
use frames::{ControlFrame, MeasurementFrame, RunCommand, NO_SEQUENCE};

const DEADLINE: Duration = Duration::from_millis(100);

#[test]
fn a_topic_that_stops_is_reported_silent_and_recovers_when_it_notifies_again() {
    let (while_notifying, stopped_after, going_on_reported, recovered, missed, failure, watching) =
        common::in_own_run("silence", |run| {
            let bus = Bus::join(run, "probe").expect("node");
            let _services = bus
                .create_services(Some(DEADLINE), false)
                .expect("services");
            // Two topics: one that will stop (measurements), one that never does (control).
            let stopping = bus
                .output::<MeasurementFrame>(Topic::Measurement)
                .expect("measurements");
            let going_on = bus.output::<ControlFrame>(Topic::Control).expect("control");
            let watch =
                SilenceWatch::start(run, &[Topic::Measurement, Topic::Control], DEADLINE, None)
                    .expect("watch");
            let mut stopping_frame = MeasurementFrame::new(0, 0, [0.0; 3], NO_SEQUENCE, 0);
            let mut going_on_frame = ControlFrame::new(0, RunCommand::Run, 0);

            // Both notify every 2 ms for 4 deadlines: neither is reported.
            let until = Instant::now() + 4 * DEADLINE;
            let mut reported_while_notifying = false;
            let mut last_published = Instant::now();
            while Instant::now() < until {
                stopping.publish(&mut stopping_frame).expect("publish");
                last_published = Instant::now();
                going_on.publish(&mut going_on_frame).expect("publish");
                std::thread::sleep(Duration::from_millis(2));
                reported_while_notifying |= watch.silent_since_report(Topic::Measurement).is_some()
                    || watch.silent_since_report(Topic::Control).is_some();
            }
            // Measurements stop, control goes on: only measurements are reported.
            let stopped = last_published;
            let mut stopped_reported_after = None;
            while stopped.elapsed() < 10 * DEADLINE {
                going_on.publish(&mut going_on_frame).expect("publish");
                std::thread::sleep(Duration::from_millis(2));
                if watch.silent_since_report(Topic::Measurement).is_some() {
                    stopped_reported_after = Some(stopped.elapsed());
                    break;
                }
            }
            let going_on_reported = watch.silent_since_report(Topic::Control).is_some();
            // It notifies again: no longer silent.
            stopping.publish(&mut stopping_frame).expect("publish");
            let resumed = Instant::now();
            let mut recovered = false;
            while resumed.elapsed() < DEADLINE / 2 && !recovered {
                std::thread::sleep(Duration::from_millis(1));
                recovered = watch.silent_since_report(Topic::Measurement).is_none();
            }
            let watching = watch.is_watching();
            let missed = watch.missed_deadlines();
            (
                reported_while_notifying,
                stopped_reported_after,
                going_on_reported,
                recovered,
                missed,
                watch.failure(),
                watching,
            )
        });
    assert_eq!(failure, None);
    assert!(watching);
    assert!(!while_notifying, "reported while notifying every 2 ms");
    let after = stopped_after.expect("a stopped topic is reported");
    assert!(
        after >= DEADLINE,
        "reported after {after:?}, before the deadline"
    );
    assert!(
        !going_on_reported,
        "a topic that kept notifying was reported"
    );
    assert!(recovered, "still reported after a new notification");
    let count = |t: Topic| missed.iter().find(|(m, _)| *m == t).map(|(_, n)| *n);
    assert!(count(Topic::Measurement) >= Some(1), "{missed:?}");
    assert_eq!(count(Topic::Control), Some(0), "{missed:?}");
}
