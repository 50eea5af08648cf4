//! Publishing: a stage's frames on its topic (notifying its consumer), copied into the
//! topic's tap for the supervisor in lockstep runs.

use frames::{Frame, TapBatch, Tappable};
use iceoryx2::port::notifier::{Notifier, NotifierNotifyError};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;

use crate::{iox, now_ns, Bus, BusError, Event, Topic};

/// The longest a frame waits in a stage's tap batch while the loop runs: a slow loop's
/// frames still reach the supervisor promptly. A stage that stops sends what it holds
/// when its wait for input times out ([`Output::flush_tap`]).
pub const TAP_MAX_AGE_NS: u64 = 2_000_000;

impl Bus {
    /// Opens `topic` for publishing frames of type `F`; every frame notifies the
    /// topic's listeners.
    pub fn output<F: Frame>(&self, topic: Topic) -> Result<Output<F>, BusError> {
        let what = format!("open {} for publishing", topic.short_name());
        Ok(Output {
            publisher: Some(self.publisher(&topic.service_name(&self.run)?, &what)?),
            notifier: Some(self.notifier(topic, Event::Data, &what)?),
            tap: None,
            sent: Default::default(),
        })
    }

    /// Like [`Bus::output`], and every frame is also copied into the topic's tap
    /// (lockstep runs: the supervisor reads the taps, not the data topics).
    pub fn tapped_output<F: Tappable>(&self, topic: Topic) -> Result<Output<F>, BusError> {
        Ok(Output {
            tap: Some(Box::new(self.tap(topic)?)),
            ..self.output(topic)?
        })
    }

    /// Frames for the supervisor alone, through the topic's tap only (the truth in
    /// lockstep runs).
    pub fn tap_output<F: Tappable>(&self, topic: Topic) -> Result<Output<F>, BusError> {
        Ok(Output {
            publisher: None,
            notifier: None,
            tap: Some(Box::new(self.tap(topic)?)),
            sent: Default::default(),
        })
    }

    fn tap<F: Tappable>(&self, topic: Topic) -> Result<Tap<F>, BusError> {
        let what = format!("open the {} tap for publishing", topic.short_name());
        Ok(Tap {
            publisher: self.publisher(&topic.tap_service_name(&self.run)?, &what)?,
            batch: std::cell::RefCell::new(Box::new(TapBatch::empty())),
        })
    }

    /// Like [`Bus::output`] but without notifications: for a topic nobody sleeps on
    /// (the truth, which the supervisor polls on its own clock). Saves the notify's
    /// work on every frame.
    pub fn polled_output<F: Frame>(&self, topic: Topic) -> Result<Output<F>, BusError> {
        let what = format!("open {} for publishing", topic.short_name());
        Ok(Output {
            publisher: Some(self.publisher(&topic.service_name(&self.run)?, &what)?),
            notifier: None,
            tap: None,
            sent: Default::default(),
        })
    }
}

/// Publishes frames of one type and wakes their consumers.
pub struct Output<F: Frame> {
    /// `None` for a frame that goes to the tap alone ([`Bus::tap_output`]).
    publisher: Option<Publisher<ipc::Service, F, ()>>,
    /// `None` for a polled topic ([`Bus::polled_output`]).
    notifier: Option<Notifier<ipc::Service>>,
    tap: Option<Box<dyn TapSink<F>>>,
    /// Samples handed to iceoryx2 on the topic itself.
    sent: std::cell::Cell<u64>,
}

impl<F: Frame> Output<F> {
    /// Stamps `publish_time_ns`, publishes and notifies. Returns the number of
    /// subscribers the frame reached.
    pub fn publish(&self, frame: &mut F) -> Result<usize, BusError> {
        self.publish_at(frame, now_ns())
    }

    /// Like [`Output::publish`], stamped `now_ns`: a clock reading the caller has just
    /// taken (the end of the computation that made the frame), so that a loop stage
    /// reads the clock once for its compute time and its publish time (each reading
    /// is about 40 ns here, several per cycle).
    pub fn publish_at(&self, frame: &mut F, now_ns: u64) -> Result<usize, BusError> {
        frame.header_mut().publish_time_ns = now_ns;
        self.publish_as_is(frame)
    }

    /// Publishes `frame` without touching it (fault injection: corrupt frames).
    pub fn publish_as_is(&self, frame: &F) -> Result<usize, BusError> {
        let mut reached = 0;
        if let Some(publisher) = &self.publisher {
            let sample = publisher.loan_uninit().map_err(iox("loan"))?;
            reached = sample.write_payload(*frame).send().map_err(iox("send"))?;
            self.sent.set(self.sent.get() + 1);
        }
        if let Some(notifier) = &self.notifier {
            notify(notifier)?;
        }
        if let Some(tap) = &self.tap {
            tap.push(frame)?;
        }
        Ok(reached)
    }

    /// Sends the frames waiting in the tap, if any: for a stage whose input has gone
    /// quiet, so that the supervisor sees its last frames (and no one else's later).
    pub fn flush_tap(&self) -> Result<(), BusError> {
        self.tap.as_ref().map_or(Ok(()), |t| t.flush())
    }

    /// Samples handed to iceoryx2 so far: frames on the topic plus tap batches (each
    /// costs iceoryx2 one small allocation: docs/architecture.md, Allocation).
    pub fn samples_sent(&self) -> u64 {
        self.sent.get() + self.tap.as_ref().map_or(0, |t| t.sent())
    }
}

/// Where an [`Output`] copies its frames for the supervisor.
trait TapSink<F> {
    fn push(&self, frame: &F) -> Result<(), BusError>;
    fn flush(&self) -> Result<(), BusError>;
    /// Batches sent.
    fn sent(&self) -> u64;
}

/// A topic's tap: frames gathered into a [`TapBatch`], sent as one sample when it is
/// full, holds the final frame, or is [`TAP_MAX_AGE_NS`] old. The batch lives on the
/// heap from the start (no allocation per frame).
struct Tap<F: Tappable> {
    publisher: Publisher<ipc::Service, TapBatch<F>, ()>,
    batch: std::cell::RefCell<Box<TapBatch<F>>>,
}

impl<F: Tappable> TapSink<F> for Tap<F> {
    fn push(&self, frame: &F) -> Result<(), BusError> {
        let due = self.batch.borrow_mut().push(frame, TAP_MAX_AGE_NS);
        if due {
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&self) -> Result<(), BusError> {
        let mut batch = self.batch.borrow_mut();
        if batch.count == 0 {
            return Ok(());
        }
        batch.header.publish_time_ns = now_ns();
        let sample = self.publisher.loan_uninit().map_err(iox("loan tap"))?;
        sample
            .write_payload(**batch)
            .send()
            .map_err(iox("send tap"))?;
        batch.restart();
        Ok(())
    }

    fn sent(&self) -> u64 {
        // The batch's number is the count of batches sent before it.
        self.batch.borrow().header.sequence
    }
}

impl<F: Tappable> Drop for Tap<F> {
    fn drop(&mut self) {
        // Whatever the end, what was published reaches the supervisor.
        let _ = self.flush();
    }
}

pub(crate) fn notify(notifier: &Notifier<ipc::Service>) -> Result<(), BusError> {
    match notifier.notify() {
        // Delivered; only the service's deadline between notifications was exceeded,
        // which the supervisor's own deadline accounting reports.
        Ok(_) | Err(NotifierNotifyError::MissedDeadline) => Ok(()),
        Err(e) => Err(iox::<NotifierNotifyError, _>("notify")(e)),
    }
}
