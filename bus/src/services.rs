//! The services of a run as the supervisor creates them, once, before any process
//! starts: each with its settings fixed at creation (buffers, history, the notifier
//! events, the event deadline), its handles kept for the whole run to show who is
//! connected.

use std::time::Duration;

use frames::{
    CommandFrame, ControlFrame, EstimateFrame, Frame, MeasurementFrame, TapBatch, Tappable,
    TruthFrame,
};
use iceoryx2::prelude::*;

use crate::{iox, Bus, BusError, Event, Topic, MAX_SUBSCRIBER_BUFFER};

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
            // One spare publisher slot: a replacement process (a bridge) can open the
            // service before the dead one it replaces has been cleaned up.
            .max_publishers(2)
            .max_subscribers(6)
            .max_nodes(8)
            .history_size(history)
            .subscriber_max_buffer_size(MAX_SUBSCRIBER_BUFFER)
            .subscriber_max_borrowed_samples(2)
            .enable_safe_overflow(true)
            .create()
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
            .max_publishers(2)
            // The supervisor alone: each subscriber slot costs the publisher a pool of
            // TAP_BUFFER batches (about 20 MB).
            .max_subscribers(1)
            .max_nodes(8)
            .history_size(0)
            .subscriber_max_buffer_size(TAP_BUFFER)
            .subscriber_max_borrowed_samples(2)
            .enable_safe_overflow(true)
            .create()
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
