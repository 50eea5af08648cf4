//! What a consumer checks on every frame it receives, and the counts it keeps.

use crate::{Frame, FrameHeader, LAYOUT_VERSION, MAGIC};

/// Why a frame was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Rejection {
    #[error("bad magic")]
    BadMagic,
    #[error("layout version differs")]
    BadVersion,
    #[error("wrong frame kind")]
    WrongKind,
    #[error("non-finite value")]
    NonFinite,
    #[error("sequence not after the previous one")]
    StaleSequence,
    #[error("count or kind inside the frame inconsistent")]
    BadShape,
}

impl Rejection {
    pub const ALL: [Rejection; 6] = [
        Rejection::BadMagic,
        Rejection::BadVersion,
        Rejection::WrongKind,
        Rejection::NonFinite,
        Rejection::StaleSequence,
        Rejection::BadShape,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Rejection::BadMagic => "bad_magic",
            Rejection::BadVersion => "bad_version",
            Rejection::WrongKind => "wrong_kind",
            Rejection::NonFinite => "non_finite",
            Rejection::StaleSequence => "stale_sequence",
            Rejection::BadShape => "bad_shape",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// How an accepted frame's sequence relates to the one before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SequenceCheck {
    First,
    Next,
    /// `missing` frames were skipped.
    Gap {
        missing: u64,
    },
}

/// Per-input counts: received, accepted, rejected by reason, sequence gaps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FrameCounters {
    pub received: u64,
    pub accepted: u64,
    pub rejected: [u64; 6],
    /// Frames missing between accepted ones.
    pub missing: u64,
    /// Gaps (each of one or more missing frames).
    pub gaps: u64,
    last_sequence: Option<u64>,
}

impl FrameCounters {
    /// Checks `frame` and counts the verdict. Duplicates and reordered frames are
    /// rejected as stale: a consumer never uses an older frame after a newer one.
    pub fn check<F: Frame>(&mut self, frame: &F) -> Result<SequenceCheck, Rejection> {
        self.received += 1;
        let verdict = Self::verdict(frame).and_then(|()| {
            let seq = frame.header().sequence;
            match self.last_sequence {
                // Every publisher starts at 0: a later first frame means frames were lost.
                None if seq == 0 => Ok(SequenceCheck::First),
                None => Ok(SequenceCheck::Gap { missing: seq }),
                Some(last) if seq == last.wrapping_add(1) => Ok(SequenceCheck::Next),
                Some(last) if seq > last => Ok(SequenceCheck::Gap {
                    missing: seq - last - 1,
                }),
                Some(_) => Err(Rejection::StaleSequence),
            }
        });
        match verdict {
            Ok(check) => {
                self.accepted += 1;
                self.last_sequence = Some(frame.header().sequence);
                if let SequenceCheck::Gap { missing } = check {
                    self.missing += missing;
                    self.gaps += 1;
                }
            }
            Err(r) => self.rejected[r.index()] += 1,
        }
        verdict
    }

    fn verdict<F: Frame>(frame: &F) -> Result<(), Rejection> {
        let h: &FrameHeader = frame.header();
        if h.magic != MAGIC {
            return Err(Rejection::BadMagic);
        }
        if h.layout_version != LAYOUT_VERSION {
            return Err(Rejection::BadVersion);
        }
        if h.kind != F::KIND as u16 {
            return Err(Rejection::WrongKind);
        }
        if !frame.shape_ok() {
            return Err(Rejection::BadShape);
        }
        if !frame.is_finite() {
            return Err(Rejection::NonFinite);
        }
        Ok(())
    }

    pub fn rejected_total(&self) -> u64 {
        self.rejected.iter().sum()
    }

    /// `(reason name, count)` for every reason.
    pub fn rejected_by_reason(&self) -> impl Iterator<Item = (&'static str, u64)> + '_ {
        Rejection::ALL
            .iter()
            .map(|r| (r.name(), self.rejected[r.index()]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CommandFrame, EstimateFrame, FrameKind, MeasurementFrame, NO_SEQUENCE};

    fn measurement(seq: u64) -> MeasurementFrame {
        MeasurementFrame::new(seq, seq * 1_000_000, [1.0, 2.0, 3.0], NO_SEQUENCE, 0)
    }

    #[test]
    fn good_frames_in_order_are_accepted() {
        let mut c = FrameCounters::default();
        assert_eq!(c.check(&measurement(0)), Ok(SequenceCheck::First));
        assert_eq!(c.check(&measurement(1)), Ok(SequenceCheck::Next));
        assert_eq!(
            c.check(&measurement(4)),
            Ok(SequenceCheck::Gap { missing: 2 })
        );
        assert_eq!((c.received, c.accepted, c.missing, c.gaps), (3, 3, 2, 1));
    }

    #[test]
    fn every_corruption_is_rejected_and_counted() {
        let mut c = FrameCounters::default();
        assert_eq!(
            c.check(&measurement(5)),
            Ok(SequenceCheck::Gap { missing: 5 })
        );
        let mut f = measurement(6);
        f.position[1] = f64::NAN;
        assert_eq!(c.check(&f), Err(Rejection::NonFinite));
        let mut f = measurement(6);
        f.header.layout_version = crate::LAYOUT_VERSION + 1;
        assert_eq!(c.check(&f), Err(Rejection::BadVersion));
        let mut f = measurement(6);
        f.header.magic = 0;
        assert_eq!(c.check(&f), Err(Rejection::BadMagic));
        let mut f = measurement(6);
        f.header.kind = FrameKind::Estimate as u16;
        assert_eq!(c.check(&f), Err(Rejection::WrongKind));
        assert_eq!(c.check(&measurement(5)), Err(Rejection::StaleSequence));
        assert_eq!(c.check(&measurement(3)), Err(Rejection::StaleSequence));
        assert_eq!(c.rejected_total(), 6);
        // The rejected frames did not move the sequence: 6 is still next.
        assert_eq!(c.check(&measurement(6)), Ok(SequenceCheck::Next));
    }

    #[test]
    fn fields_not_marked_valid_may_be_anything() {
        let mut f = measurement(0);
        f.attitude = [f64::NAN; 3];
        assert!(crate::Frame::is_finite(&f));
        f.valid |= crate::VALID_ATTITUDE;
        assert!(!crate::Frame::is_finite(&f));
        // The applied command's snap is always a number: the observer integrates it.
        let mut f = measurement(0);
        f.applied_snap_command[2] = f64::NAN;
        assert!(!crate::Frame::is_finite(&f));
    }

    #[test]
    fn command_and_estimate_finiteness_covers_every_float() {
        let mut e = EstimateFrame {
            header: crate::FrameHeader::new(FrameKind::Estimate, 0, 0, 0),
            chains: [[0.0; 4]; 3],
            measurement_sequence: 0,
            interval_s: 0.0,
        };
        assert!(crate::Frame::is_finite(&e));
        e.chains[2][3] = f64::INFINITY;
        assert!(!crate::Frame::is_finite(&e));
        let c = CommandFrame {
            header: crate::FrameHeader::new(FrameKind::Command, 0, 0, 0),
            tau1: 1.0,
            tau1_dot: 0.0,
            tau1_ddot: 0.0,
            tau2: 0.0,
            tau3: f64::NAN,
            snap_command: [0.0; 3],
            attitude_estimate: [0.0; 4],
            estimate_sequence: 0,
            saturation: 0,
            status: 0,
        };
        assert!(!crate::Frame::is_finite(&c));
    }
}
