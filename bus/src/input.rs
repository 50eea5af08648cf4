//! Receiving: a consumer's validated frames, the wake-ups it sleeps on, and the
//! supervisor's view of a topic (direct or through its tap).

use std::time::Duration;

use frames::{ControlFrame, Frame, FrameCounters, RejectionStreak, RunCommand, TapBatch, Tappable};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::{iox, Bus, BusError, Event, Topic, MAX_SUBSCRIBER_BUFFER, TAP_BUFFER};

impl Bus {
    /// Opens `topic` for receiving frames of type `F`, buffering up to `buffer` frames,
    /// with a listener so that [`Input::wait`] sleeps until a frame arrives.
    pub fn input<F: Frame>(&self, topic: Topic, buffer: usize) -> Result<Input<F>, BusError> {
        self.open_input(topic, buffer, true)
    }

    /// Like [`Bus::input`] but without a listener: for an observer that polls on its own
    /// clock (the supervisor). Publishers then notify one listener fewer, a system
    /// call per frame saved on the loop's path.
    pub fn polled_input<F: Frame>(
        &self,
        topic: Topic,
        buffer: usize,
    ) -> Result<Input<F>, BusError> {
        self.open_input(topic, buffer, false)
    }

    fn open_input<F: Frame>(
        &self,
        topic: Topic,
        buffer: usize,
        listen: bool,
    ) -> Result<Input<F>, BusError> {
        let name = topic.service_name(&self.run)?;
        let what = format!("open {} for receiving", topic.short_name());
        let subscriber = self.subscriber(&name, buffer.clamp(1, MAX_SUBSCRIBER_BUFFER), &what)?;
        let listener = if listen {
            Some(self.listener(topic, &what)?)
        } else {
            None
        };
        Ok(Input::new(subscriber, listener))
    }

    /// How the supervisor watches `topic`: through its tap (`tapped`, lockstep runs)
    /// or by subscribing to the topic itself, without a listener either way.
    pub fn observer<F: Tappable>(
        &self,
        topic: Topic,
        tapped: bool,
    ) -> Result<Observer<F>, BusError> {
        if !tapped {
            return Ok(Observer::Direct(
                self.polled_input(topic, MAX_SUBSCRIBER_BUFFER)?,
            ));
        }
        let what = format!("open the {} tap for receiving", topic.short_name());
        let name = topic.tap_service_name(&self.run)?;
        Ok(Observer::Tapped {
            batches: Input::new(self.subscriber(&name, TAP_BUFFER, &what)?, None),
            frames: FrameCounters::default(),
        })
    }
}

/// What woke a consumer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Wake {
    /// Data notifications arrived.
    pub data: bool,
    /// The producer's notifier was dropped (it stopped) or found dead.
    pub producer_gone: bool,
    /// The supervisor published a run command ([`Event::Control`]): read the control.
    pub control: bool,
}

/// Receives and validates frames of one type.
pub struct Input<F: Frame> {
    subscriber: Subscriber<ipc::Service, F, ()>,
    listener: Option<Listener<ipc::Service>>,
    pub counters: FrameCounters,
    /// The producer's notifier was reported dropped or dead.
    producer_gone: bool,
}

impl<F: Frame> Input<F> {
    fn new(
        subscriber: Subscriber<ipc::Service, F, ()>,
        listener: Option<Listener<ipc::Service>>,
    ) -> Self {
        Self {
            subscriber,
            listener,
            counters: FrameCounters::default(),
            producer_gone: false,
        }
    }

    /// Sleeps until a notification arrives or `timeout` passes, then drains the
    /// notifications (frames are then read with [`Input::receive`]).
    ///
    /// Sleeps in `ppoll` on the listener's descriptor rather than in iceoryx2's
    /// `Listener::timed_wait`, whose socket timeout is rounded to the kernel's tick
    /// (measured here: 7-12 ms for a 0.2-5 ms timeout), far too coarse for a 1 kHz loop.
    /// Without a listener ([`Bus::polled_input`]) it simply sleeps for `timeout`.
    pub fn wait(&mut self, timeout: Duration) -> Result<Wake, BusError> {
        let mut fds = [self.pollfd()];
        ppoll(&mut fds, timeout);
        self.poll()
    }

    /// The listener's descriptor to poll for input; -1 (ignored by `ppoll`) without one.
    fn pollfd(&self) -> libc::pollfd {
        use iceoryx2::prelude::FileDescriptorBased;
        let fd = match &self.listener {
            // SAFETY: the descriptor belongs to our listener, which outlives every
            // poll of it (the caller holds `&self`); we only poll it.
            Some(listener) => unsafe { listener.file_descriptor().native_handle() },
            None => -1,
        };
        libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        }
    }

    /// Drains notifications without sleeping.
    pub fn poll(&mut self) -> Result<Wake, BusError> {
        let Some(listener) = &self.listener else {
            return Ok(Wake::default());
        };
        let mut wake = Wake::default();
        listener
            .try_wait(|e| match Event::from_id(e.id.as_value()) {
                Some(Event::Data) => wake.data = true,
                Some(Event::Control) => wake.control = true,
                Some(Event::NotifierDead | Event::NotifierDropped) => wake.producer_gone = true,
                Some(Event::NotifierCreated) | None => {}
            })
            .map_err(iox("wait"))?;
        self.producer_gone |= wake.producer_gone;
        Ok(wake)
    }

    /// The next accepted frame, if any; rejected frames are counted and skipped.
    pub fn receive(&mut self) -> Result<Option<F>, BusError> {
        loop {
            let Some(sample) = self.subscriber.receive().map_err(iox("receive"))? else {
                return Ok(None);
            };
            let frame = *sample;
            drop(sample);
            if self.counters.check(&frame).is_ok() {
                return Ok(Some(frame));
            }
        }
    }

    /// Whether the producer was reported dead or gone.
    pub fn producer_gone(&self) -> bool {
        self.producer_gone
    }
}

impl Input<ControlFrame> {
    /// The last run command received since the previous call, if any.
    pub fn latest_command(&mut self) -> Result<Option<RunCommand>, BusError> {
        self.poll()?;
        let mut last = None;
        while let Some(f) = self.receive()? {
            last = RunCommand::from_u32(f.command).or(last);
        }
        Ok(last)
    }
}

/// Sleeps until one of `fds` is readable or `timeout` passes. Descriptors of -1 are
/// ignored, so a set of only those is a plain sleep. An interrupted or failed poll
/// just returns early: every caller looks at what arrived and waits again.
fn ppoll(fds: &mut [libc::pollfd], timeout: Duration) {
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: `fds` is a valid, exclusively borrowed array of its length; `ts` is a
    // valid timespec; no signal mask is passed.
    unsafe {
        libc::ppoll(
            fds.as_mut_ptr(),
            fds.len() as libc::nfds_t,
            &ts,
            std::ptr::null(),
        )
    };
}

/// How the supervisor reads one topic: subscribed to it, or through its tap.
pub enum Observer<F: Tappable> {
    Direct(Input<F>),
    Tapped {
        batches: Input<TapBatch<F>>,
        /// The frames inside the batches, checked as a direct subscriber checks them.
        frames: FrameCounters,
    },
}

impl<F: Tappable> Observer<F> {
    /// Hands every accepted frame received since the last call to `each`, in order.
    pub fn drain(&mut self, mut each: impl FnMut(F)) -> Result<(), BusError> {
        match self {
            Observer::Direct(input) => {
                while let Some(f) = input.receive()? {
                    each(f);
                }
            }
            Observer::Tapped { batches, frames } => {
                while let Some(batch) = batches.receive()? {
                    for f in batch.frames().unwrap_or(&[]) {
                        if frames.check(f).is_ok() {
                            each(*f);
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// The frames of the topic rejected since its last accepted one, if its latest
    /// was rejected (through a tap: whole batches refused, or else frames inside
    /// them): why a producer that publishes looks silent, and what it sent.
    pub fn rejection_streak(&self) -> Option<&RejectionStreak> {
        match self {
            Observer::Direct(input) => input.counters.rejection_streak(),
            Observer::Tapped { batches, frames } => batches
                .counters
                .rejection_streak()
                .or(frames.rejection_streak()),
        }
    }

    /// The topic's frame counts (for a tap: of the frames inside its batches).
    pub fn counters(&self) -> &FrameCounters {
        match self {
            Observer::Direct(input) => &input.counters,
            Observer::Tapped { frames, .. } => frames,
        }
    }
}
