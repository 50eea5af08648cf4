//! The services of a run as the supervisor creates them, once, before any process
//! starts: each with its settings fixed at creation (buffers, history, one publisher,
//! the notifier events, the event deadline) and its frame's layout as service
//! attributes, its handles kept for the whole run to show who is connected; and the
//! processes' side, which opens them only with the same layout and refuses, naming
//! the difference, a layout, a frame type or a second publisher the run does not
//! have room for.

use std::time::Duration;

use frames::layout::split_type_name;
use frames::{
    CommandFrame, ControlFrame, EstimateFrame, Frame, FrameLayout, MeasurementFrame, TapBatch,
    Tappable, TruthFrame,
};
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;

use crate::{iox, Bus, BusError, Event, RunId, Topic, MAX_SUBSCRIBER_BUFFER};

/// The service attribute that holds the fingerprint of the service's frame layout
/// (16 lowercase hex digits, as in its type name).
pub const FINGERPRINT_ATTRIBUTE: &str = "quadloop.fingerprint";
/// The service attributes `quadloop.layout.0`, `.1`, ... hold the lines of the frame's
/// canonical layout text in order, without their line ends (docs/frames.md).
pub const LAYOUT_ATTRIBUTE_PREFIX: &str = "quadloop.layout.";

/// Publishers a service admits: one, the role's own process. A second process that
/// claims the role is refused at its publisher instead of interleaving its frames
/// with the first one's.
pub const MAX_PUBLISHERS: usize = 1;

/// The folder, under the run's iceoryx2 root, where a process that was refused a
/// port leaves why ([`record_refusal`]), for the supervisor to read ([`refusals`]).
pub const REFUSALS_DIR: &str = "refused";

/// Batches a tap's subscriber (the supervisor) may fall behind by: 131,072 frames
/// (1,024 batches of 128), about 2 s of a lockstep loop at 60,000 cycles/s. The
/// supervisor's core stalls for a few hundred milliseconds now and then on this shared
/// host (a 300 s lockstep run lost frames with room for 16,384).
pub const TAP_BUFFER: usize = 1024;

/// How many ports of each kind a topic has connected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Connections {
    pub publishers: usize,
    pub subscribers: usize,
    pub notifiers: usize,
    pub listeners: usize,
}

type PubSubFactory<F> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, F, ()>;
type EventFactory = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// The supervisor's handles on every service of the run: they keep the services
/// alive for the whole run and show who is connected.
pub struct ServiceSet {
    measurement: (PubSubFactory<MeasurementFrame>, EventFactory),
    estimate: (PubSubFactory<EstimateFrame>, EventFactory),
    command: (PubSubFactory<CommandFrame>, EventFactory),
    truth: (PubSubFactory<TruthFrame>, EventFactory),
    control: (PubSubFactory<ControlFrame>, EventFactory),
    taps: Option<Taps>,
}

/// The tap services of a lockstep run.
struct Taps {
    measurement: PubSubFactory<TapBatch<MeasurementFrame>>,
    estimate: PubSubFactory<TapBatch<EstimateFrame>>,
    command: PubSubFactory<TapBatch<CommandFrame>>,
    truth: PubSubFactory<TapBatch<TruthFrame>>,
}

impl ServiceSet {
    pub fn connections(&self, topic: Topic) -> Connections {
        fn of<F: Frame>(f: &(PubSubFactory<F>, EventFactory)) -> Connections {
            Connections {
                publishers: f.0.dynamic_config().number_of_publishers(),
                subscribers: f.0.dynamic_config().number_of_subscribers(),
                notifiers: f.1.dynamic_config().number_of_notifiers(),
                listeners: f.1.dynamic_config().number_of_listeners(),
            }
        }
        match topic {
            Topic::Measurement => of(&self.measurement),
            Topic::Estimate => of(&self.estimate),
            Topic::Command => of(&self.command),
            Topic::Truth => of(&self.truth),
            Topic::Control => of(&self.control),
        }
    }

    /// Who is connected to `topic`'s tap service (all zero without taps).
    pub fn tap_connections(&self, topic: Topic) -> Connections {
        fn of<F: Tappable>(f: &PubSubFactory<TapBatch<F>>) -> Connections {
            Connections {
                publishers: f.dynamic_config().number_of_publishers(),
                subscribers: f.dynamic_config().number_of_subscribers(),
                notifiers: 0,
                listeners: 0,
            }
        }
        match (&self.taps, topic) {
            (Some(t), Topic::Measurement) => of(&t.measurement),
            (Some(t), Topic::Estimate) => of(&t.estimate),
            (Some(t), Topic::Command) => of(&t.command),
            (Some(t), Topic::Truth) => of(&t.truth),
            _ => Connections::default(),
        }
    }
}

/// `F`'s layout as service attributes: its fingerprint and the lines of its text.
fn layout_attributes<F: Frame>() -> Result<AttributeSpecifier, BusError> {
    let layout = FrameLayout::of::<F>();
    let attribute = |key: &str, value: &str| {
        let bad = |e| BusError::Iceoryx {
            what: format!("service attribute {key}"),
            detail: format!("{e:?}"),
        };
        Ok::<_, BusError>((
            AttributeKey::new(key.as_bytes()).map_err(bad)?,
            AttributeValue::new(value.as_bytes()).map_err(bad)?,
        ))
    };
    let (key, value) = attribute(
        FINGERPRINT_ATTRIBUTE,
        &format!("{:016x}", layout.fingerprint()),
    )?;
    let mut spec = AttributeSpecifier::new()
        .define(&key, &value)
        .map_err(iox(FINGERPRINT_ATTRIBUTE))?;
    for (i, line) in layout.lines().enumerate() {
        let key_text = format!("{LAYOUT_ATTRIBUTE_PREFIX}{i}");
        let (key, value) = attribute(&key_text, &line)?;
        spec = spec.define(&key, &value).map_err(iox(key_text))?;
    }
    Ok(spec)
}

/// The layout a service's attributes give, if they give one that reads.
fn layout_in(attributes: &AttributeSet) -> Option<FrameLayout> {
    let mut lines = Vec::new();
    for i in 0.. {
        let key = AttributeKey::new(format!("{LAYOUT_ATTRIBUTE_PREFIX}{i}").as_bytes()).ok()?;
        match attributes.key_value(&key, 0) {
            Some(value) => lines.push(value.to_string()),
            None => break,
        }
    }
    FrameLayout::parse(lines.iter().map(String::as_str)).ok()
}

/// The role that publishes on the service `name` (a topic's or its tap's), for a
/// message: the topic's short name is the name's last part.
fn publishing_role(name: &ServiceName) -> &'static str {
    match name.as_str().rsplit('/').next() {
        Some("measurement" | "truth") => "the plant",
        Some("estimate") => "the estimator",
        Some("command") => "the controller",
        Some("control") => "the supervisor",
        _ => "its role",
    }
}

/// The iceoryx2 type name of `P`.
fn type_name_of<P: ZeroCopySend>() -> &'static str {
    // SAFETY: `type_name` only returns a static string.
    unsafe { <P as ZeroCopySend>::type_name() }
}

impl Bus {
    /// Opens the existing publish-subscribe service `name` for frames of type `P`
    /// (`what`: for the error). iceoryx2 refuses a service whose type name, which ends
    /// in the layout's fingerprint, size or alignment differ; the refusal then says
    /// which side has which layout ([`Bus::layout_refusal`]).
    pub(crate) fn open_frames<P: Frame>(
        &self,
        name: &ServiceName,
        what: &str,
    ) -> Result<PubSubFactory<P>, BusError> {
        match self
            .node
            .service_builder(name)
            .publish_subscribe::<P>()
            .open()
        {
            Ok(service) => Ok(service),
            Err(PublishSubscribeOpenError::IncompatibleTypes) => {
                let error = BusError::Iceoryx {
                    what: what.to_owned(),
                    detail: self.layout_refusal::<P>(name),
                };
                self.record_refusal(&error);
                Err(error)
            }
            Err(e) => Err(iox(what)(e)),
        }
    }

    /// A publisher on the service `name` (a topic's or its tap's), refused with the
    /// cause if the service has another layout or already has its publisher.
    pub(crate) fn checked_publisher<P: Frame>(
        &self,
        name: &ServiceName,
        what: &str,
    ) -> Result<Publisher<ipc::Service, P, ()>, BusError> {
        let service = self.open_frames::<P>(name, what)?;
        service.publisher_builder().create().map_err(|e| {
            let detail = match e {
                PublisherCreateError::ExceedsMaxSupportedPublishers => format!(
                    "refused: service {name} already has its publisher (it admits {}): another process plays {} in this run",
                    service.static_config().max_publishers(),
                    publishing_role(name),
                ),
                e => format!("{e:?}"),
            };
            let error = BusError::Iceoryx {
                what: what.to_owned(),
                detail,
            };
            self.record_refusal(&error);
            error
        })
    }

    /// A subscriber on the service `name` (a topic's or its tap's), buffering `buffer`
    /// frames; refused with the cause if the service has another layout.
    pub(crate) fn checked_subscriber<P: Frame>(
        &self,
        name: &ServiceName,
        buffer: usize,
        what: &str,
    ) -> Result<Subscriber<ipc::Service, P, ()>, BusError> {
        self.open_frames::<P>(name, what)?
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(iox(what))
    }

    /// Why the service `name` refused frames of type `P`: another frame type (both
    /// named), or another layout of the same frame (the fields that differ, from the
    /// layout the supervisor stored with the service).
    fn layout_refusal<P: Frame>(&self, name: &ServiceName) -> String {
        let ours = FrameLayout::of::<P>();
        let our_name = type_name_of::<P>();
        let our_shape = format!(
            "{} bytes, aligned to {}",
            core::mem::size_of::<P>(),
            core::mem::align_of::<P>()
        );
        match <ipc::Service as Service>::details(
            name,
            self.node.config(),
            MessagingPattern::PublishSubscribe,
        ) {
            Ok(Some(details)) => {
                let config = &details.static_details;
                let payload = &config.publish_subscribe().message_type_details().payload;
                let their_name = payload.type_name().to_string();
                let their_shape =
                    format!("{} bytes, aligned to {}", payload.size(), payload.alignment());
                let theirs = layout_in(config.attributes());
                if split_type_name(&their_name).0 != split_type_name(our_name).0 {
                    format!(
                        "refused: service {name} carries {their_name} ({their_shape}), this process offers {our_name} ({our_shape}): another frame type"
                    )
                } else {
                    let frame = ours.frame().map_or("frame", |s| s.name.as_str());
                    let differences = theirs
                        .map(|theirs| ours.differences(&theirs, "this process's", "the run's"))
                        .filter(|d| !d.is_empty())
                        .map_or_else(
                            || format!("the service gives no layout to compare ({their_shape})"),
                            |d| d.join("; "),
                        );
                    format!(
                        "refused: this process's {frame} has another layout than the run's on service {name}: {differences} (this process: {our_name}, the run: {their_name})"
                    )
                }
            }
            Ok(None) => format!(
                "refused: service {name} does not take {our_name} ({our_shape}), and it is gone"
            ),
            Err(e) => format!(
                "refused: service {name} does not take {our_name} ({our_shape}); its details cannot be read ({e:?})"
            ),
        }
    }

    /// Leaves `error` in the run's refusals folder under this process's node name, so
    /// that the supervisor can say who was refused and why. Best effort: the error
    /// itself goes to the caller whatever happens here.
    fn record_refusal(&self, error: &BusError) {
        record_refusal(&self.run, self.node.name().as_str(), &error.to_string());
    }
}

/// Writes `why` as the refusal of the process `who` (its node name or role) in `run`:
/// one file per process and refusal, `<root>/refused/<who>-<pid>-<n>.txt`. A bridge in
/// another language may leave its own refusals there the same way. Best effort.
pub fn record_refusal(run: &RunId, who: &str, why: &str) {
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let dir = run.root_dir().join(REFUSALS_DIR);
    let who: String = who
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    let file = dir.join(format!("{who}-{}-{n}.txt", std::process::id()));
    if std::fs::create_dir_all(&dir).is_ok() {
        let _ = std::fs::write(file, format!("{who}: {why}\n"));
    }
}

/// The refusals processes of `run` recorded ([`record_refusal`]), each as
/// `<who>: <why>`, in the order of their files' names.
pub fn refusals(run: &RunId) -> Vec<String> {
    let Ok(entries) = std::fs::read_dir(run.root_dir().join(REFUSALS_DIR)) else {
        return Vec::new();
    };
    let mut files: Vec<std::path::PathBuf> = entries.flatten().map(|e| e.path()).collect();
    files.sort();
    files
        .iter()
        .filter_map(|f| std::fs::read_to_string(f).ok())
        .map(|t| t.trim_end().to_owned())
        .collect()
}

impl Bus {
    fn create_pair<F: Frame>(
        &self,
        topic: Topic,
        history: usize,
        deadline: Option<Duration>,
    ) -> Result<(PubSubFactory<F>, EventFactory), BusError> {
        let name = topic.service_name(&self.run)?;
        let what = format!("create service {}", topic.short_name());
        let pubsub = self
            .node
            .service_builder(&name)
            .publish_subscribe::<F>()
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(6)
            .max_nodes(8)
            .history_size(history)
            .subscriber_max_buffer_size(MAX_SUBSCRIBER_BUFFER)
            .subscriber_max_borrowed_samples(2)
            .enable_safe_overflow(true)
            .create_with_attributes(&layout_attributes::<F>()?)
            .map_err(iox(what.clone()))?;
        let event = self
            .node
            .service_builder(&name)
            .event()
            .max_notifiers(4)
            .max_listeners(6)
            .max_nodes(8)
            .event_id_max_value(8)
            .notifier_created_event(Event::NotifierCreated.id())
            .notifier_dropped_event(Event::NotifierDropped.id())
            .notifier_dead_event(Event::NotifierDead.id());
        let event = match deadline {
            Some(deadline) => event.deadline(deadline),
            None => event,
        }
        .create()
        .map_err(iox(what))?;
        Ok((pubsub, event))
    }

    fn create_tap<F: Tappable>(
        &self,
        topic: Topic,
    ) -> Result<PubSubFactory<TapBatch<F>>, BusError> {
        self.node
            .service_builder(&topic.tap_service_name(&self.run)?)
            .publish_subscribe::<TapBatch<F>>()
            .max_publishers(MAX_PUBLISHERS)
            // The supervisor alone: each subscriber slot costs the publisher a pool of
            // TAP_BUFFER batches (about 20 MB).
            .max_subscribers(1)
            .max_nodes(8)
            .history_size(0)
            .subscriber_max_buffer_size(TAP_BUFFER)
            .subscriber_max_borrowed_samples(2)
            .enable_safe_overflow(true)
            .create_with_attributes(&layout_attributes::<TapBatch<F>>()?)
            .map_err(iox(format!("create tap service {}", topic.short_name())))
    }

    /// Creates every service of the run (the supervisor does this, once, before any
    /// process starts). `deadline`: the longest silence a data event service expects,
    /// for a [`crate::silence::SilenceWatch`]; `None` sets none, and then a notify does not
    /// read the clock (iceoryx2 times every notification of a service with a deadline).
    /// `taps`: also the tap services (lockstep runs).
    pub fn create_services(
        &self,
        deadline: Option<Duration>,
        taps: bool,
    ) -> Result<ServiceSet, BusError> {
        let taps = if taps {
            Some(Taps {
                measurement: self.create_tap(Topic::Measurement)?,
                estimate: self.create_tap(Topic::Estimate)?,
                command: self.create_tap(Topic::Command)?,
                truth: self.create_tap(Topic::Truth)?,
            })
        } else {
            None
        };
        Ok(ServiceSet {
            measurement: self.create_pair(Topic::Measurement, 0, deadline)?,
            estimate: self.create_pair(Topic::Estimate, 0, deadline)?,
            command: self.create_pair(Topic::Command, 0, deadline)?,
            truth: self.create_pair(Topic::Truth, 0, None)?,
            // The last run command stays readable for a process that connects late.
            control: self.create_pair(Topic::Control, 1, None)?,
            taps,
        })
    }
}

#[cfg(test)]
mod tests {
    use frames::{FrameHeader, FrameKind, FrameLayout, NO_SEQUENCE};

    use super::*;

    /// The command with `tau1` and `tau1_dot` swapped: the same size and alignment,
    /// the same frame name, another layout.
    #[derive(Debug, Clone, Copy, PartialEq)]
    #[repr(C)]
    struct SwappedCommand {
        header: FrameHeader,
        tau1_dot: f64,
        tau1: f64,
        tau1_ddot: f64,
        tau2: f64,
        tau3: f64,
        snap_command: [f64; 3],
        attitude_estimate: [f64; 4],
        estimate_sequence: u64,
        saturation: u32,
        status: u32,
    }

    frames::layout!(
        SwappedCommand as "CommandFrame",
        SwappedCommand {
            header,
            tau1_dot,
            tau1,
            tau1_ddot,
            tau2,
            tau3,
            snap_command,
            attitude_estimate,
            estimate_sequence,
            saturation,
            status,
        }
    );
    frames::fingerprinted_type_name!(SwappedCommand, "quadloop::CommandFrame");

    impl Frame for SwappedCommand {
        const KIND: FrameKind = FrameKind::Command;
        fn header(&self) -> &FrameHeader {
            &self.header
        }
        fn header_mut(&mut self) -> &mut FrameHeader {
            &mut self.header
        }
        fn is_finite(&self) -> bool {
            true
        }
    }

    /// Runs `test` on a bus of its own with the run's services, then removes the run.
    fn in_own_run(label: &str, test: impl FnOnce(&Bus) + std::panic::UnwindSafe) {
        let run = RunId::new(&format!("{label}-{}", std::process::id())).expect("run id");
        let _ = crate::remove_run_resources(&run);
        crate::claim_run(&run).expect("claim the test's run");
        let result = std::panic::catch_unwind(|| {
            let bus = Bus::join(&run, "probe").expect("node");
            let _services = bus.create_services(None, false).expect("services");
            test(&bus);
        });
        let _ = crate::remove_run_resources(&run);
        result.unwrap_or_else(|panic| std::panic::resume_unwind(panic));
    }

    fn refusal<T>(result: Result<T, BusError>) -> String {
        match result {
            Ok(_) => panic!("not refused"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn the_service_keeps_its_frames_layout_as_attributes() {
        in_own_run("layout-attrs", |bus| {
            let name = Topic::Command.service_name(bus.run()).expect("name");
            let service = bus
                .open_frames::<CommandFrame>(&name, "open")
                .expect("open");
            let layout = layout_in(service.attributes()).expect("a layout");
            assert_eq!(
                layout,
                FrameLayout::parse(FrameLayout::of::<CommandFrame>().text().lines())
                    .expect("parses")
            );
            let key = AttributeKey::new(FINGERPRINT_ATTRIBUTE.as_bytes()).expect("key");
            assert_eq!(
                service
                    .attributes()
                    .key_value(&key, 0)
                    .map(|v| v.to_string()),
                Some(format!(
                    "{:016x}",
                    FrameLayout::of::<CommandFrame>().fingerprint()
                ))
            );
        });
    }

    #[test]
    fn a_reordered_frame_of_the_same_size_is_refused_naming_the_fields() {
        in_own_run("layout-swapped", |bus| {
            assert_eq!(
                core::mem::size_of::<SwappedCommand>(),
                core::mem::size_of::<CommandFrame>()
            );
            let name = Topic::Command.service_name(bus.run()).expect("name");
            for error in [
                refusal(
                    bus.checked_publisher::<SwappedCommand>(&name, "open command for publishing"),
                ),
                refusal(bus.checked_subscriber::<SwappedCommand>(
                    &name,
                    8,
                    "open command for receiving",
                )),
            ] {
                for says in [
                    "this process's CommandFrame has tau1_dot at offset 40 (f64), the run's has it at 48 (f64)",
                    "this process's CommandFrame has tau1 at offset 48 (f64), the run's has it at 40 (f64)",
                    name.as_str(),
                ] {
                    assert!(error.contains(says), "`{says}` not in: {error}");
                }
                // Only the two fields that differ.
                assert_eq!(error.matches("has it at").count(), 2, "{error}");
            }
            // The refusals are left for the supervisor, under the node's name.
            let recorded = refusals(bus.run());
            assert_eq!(recorded.len(), 2, "{recorded:?}");
            assert!(
                recorded
                    .iter()
                    .all(|r| r.starts_with("probe: ") && r.contains("tau1_dot")),
                "{recorded:?}"
            );
            // The right type still connects.
            bus.checked_subscriber::<CommandFrame>(&name, 8, "open")
                .expect("the run's layout");
        });
    }

    #[test]
    fn a_foreign_frame_type_is_refused_naming_both() {
        in_own_run("layout-foreign", |bus| {
            let name = Topic::Command.service_name(bus.run()).expect("name");
            // An estimate is as large as a command: only its name tells them apart.
            assert_eq!(
                core::mem::size_of::<EstimateFrame>(),
                core::mem::size_of::<CommandFrame>()
            );
            let error = refusal(
                bus.checked_publisher::<EstimateFrame>(&name, "open command for publishing"),
            );
            for says in [
                "open command for publishing",
                name.as_str(),
                type_name_of::<CommandFrame>(),
                type_name_of::<EstimateFrame>(),
                "another frame type",
            ] {
                assert!(error.contains(says), "`{says}` not in: {error}");
            }
        });
    }

    #[test]
    fn a_second_publisher_of_a_topic_is_refused_and_the_first_goes_on() {
        in_own_run("second-pub", |bus| {
            let name = Topic::Measurement.service_name(bus.run()).expect("name");
            let mut input = bus
                .input::<MeasurementFrame>(Topic::Measurement, 8)
                .expect("input");
            let first = bus
                .checked_publisher::<MeasurementFrame>(&name, "open")
                .expect("first");
            let error = refusal(
                bus.checked_publisher::<MeasurementFrame>(&name, "open measurement for publishing"),
            );
            for says in [
                "already has its publisher",
                "admits 1",
                "another process plays the plant",
                name.as_str(),
            ] {
                assert!(error.contains(says), "`{says}` not in: {error}");
            }
            let frame = MeasurementFrame::new(0, 0, [1.0, 2.0, 3.0], NO_SEQUENCE, 0);
            first.send_copy(frame).expect("send");
            assert_eq!(input.receive().expect("receive"), Some(frame));
            assert_eq!(input.counters.rejected_total(), 0);
            // Its slot is free again once it is gone.
            drop(first);
            bus.checked_publisher::<MeasurementFrame>(&name, "open")
                .expect("a replacement");
        });
    }

    #[test]
    fn frames_of_a_wrong_layout_version_on_the_right_type_are_rejected_with_the_reason() {
        in_own_run("wrong-version", |bus| {
            let mut input = bus
                .input::<MeasurementFrame>(Topic::Measurement, 8)
                .expect("input");
            let output = bus
                .output::<MeasurementFrame>(Topic::Measurement)
                .expect("output");
            for k in 0..3 {
                let mut frame = MeasurementFrame::new(k, k * 1_000, [0.0; 3], NO_SEQUENCE, 0);
                frame.header.layout_version = 2;
                output.publish_as_is(&frame).expect("publish");
            }
            assert_eq!(input.receive().expect("receive"), None);
            assert_eq!(
                input
                    .counters
                    .rejected_by_reason()
                    .find(|r| r.0 == "bad_version"),
                Some(("bad_version", 3))
            );
            let streak = input.counters.rejection_streak().expect("the rejections");
            assert_eq!(
                streak.to_string(),
                format!(
                    "layout version 2, expected {} (3 frames in a row)",
                    frames::LAYOUT_VERSION
                )
            );
        });
    }
}
