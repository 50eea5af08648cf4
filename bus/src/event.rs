//! The event ids on every event service of a run (the table in docs/frames.md).

use iceoryx2::prelude::EventId;

/// What a notification on one of the run's event services says. The discriminants are
/// the ids on the wire: a replacement process (a bridge) sends and reads these numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// The service's publisher published a frame.
    Data = 1,
    /// iceoryx2: a notifier joined the service.
    NotifierCreated = 2,
    /// iceoryx2: a notifier was dropped (its process stopped).
    NotifierDropped = 3,
    /// iceoryx2: a notifier's process was found dead.
    NotifierDead = 4,
    /// Sent by the supervisor on the loop's data event services (measurement, estimate,
    /// command) when it publishes a run command: every loop process then sleeps on the
    /// one descriptor of its input's listener, as a bare ring does, and reads the run
    /// control only when this id arrives.
    Control = 5,
}

impl Event {
    /// The id iceoryx2 carries.
    #[inline]
    pub fn id(self) -> EventId {
        EventId::new(self as usize)
    }

    /// The event an id received names; `None` for an id no one of the run sends.
    /// Inline: every wake-up of a loop process reads its events through this, from
    /// the process's crate.
    #[inline]
    pub fn from_id(id: usize) -> Option<Self> {
        match id {
            1 => Some(Event::Data),
            2 => Some(Event::NotifierCreated),
            3 => Some(Event::NotifierDropped),
            4 => Some(Event::NotifierDead),
            5 => Some(Event::Control),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_read_back_as_the_event_that_sent_them() {
        for event in [
            Event::Data,
            Event::NotifierCreated,
            Event::NotifierDropped,
            Event::NotifierDead,
            Event::Control,
        ] {
            assert_eq!(Event::from_id(event.id().as_value()), Some(event));
        }
        // The wire ids of docs/frames.md.
        assert_eq!(Event::Data as usize, 1);
        assert_eq!(Event::Control as usize, 5);
        assert_eq!(Event::from_id(0), None);
        assert_eq!(Event::from_id(6), None);
    }
}
