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

/// What a rejected frame said, enough to name why it was rejected ("layout version 2,
/// expected 3").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RejectedFrame {
    pub reason: Rejection,
    pub sequence: u64,
    pub magic: u32,
    pub layout_version: u16,
    pub kind: u16,
    /// The kind the input expects.
    pub expected_kind: u16,
    /// The last sequence accepted before it, if any (what a stale one was not after).
    pub last_accepted: Option<u64>,
}

impl core::fmt::Display for RejectedFrame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.reason {
            Rejection::BadMagic => write!(
                f,
                "magic 0x{:08X}, expected 0x{MAGIC:08X} (\"QLPF\")",
                self.magic
            ),
            Rejection::BadVersion => write!(
                f,
                "layout version {}, expected {LAYOUT_VERSION}",
                self.layout_version
            ),
            Rejection::WrongKind => write!(
                f,
                "frame kind {}, expected {}",
                self.kind, self.expected_kind
            ),
            Rejection::NonFinite => write!(f, "a non-finite value in frame {}", self.sequence),
            Rejection::StaleSequence => match self.last_accepted {
                Some(last) => write!(f, "sequence {} not after {last}", self.sequence),
                None => write!(f, "sequence {} not after the previous one", self.sequence),
            },
            Rejection::BadShape => write!(
                f,
                "count or kind inside frame {} inconsistent",
                self.sequence
            ),
        }
    }
}

/// Frames rejected one after another since the last accepted one (or since the
/// start): how many, and the first of them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RejectionStreak {
    pub count: u64,
    pub first: RejectedFrame,
}

impl core::fmt::Display for RejectionStreak {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let s = if self.count == 1 { "" } else { "s" };
        write!(f, "{} ({} frame{s} in a row)", self.first, self.count)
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
    /// The first frame rejected, whenever it came.
    first_rejection: Option<RejectedFrame>,
    /// The frames rejected since the last accepted one.
    streak: Option<RejectionStreak>,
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
                // After u64::MAX nothing is next: a sequence that wrapped is stale.
                Some(last) if last.checked_add(1) == Some(seq) => Ok(SequenceCheck::Next),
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
                self.streak = None;
                if let SequenceCheck::Gap { missing } = check {
                    self.missing = self.missing.saturating_add(missing);
                    self.gaps += 1;
                }
            }
            Err(r) => self.count_rejection(frame, r),
        }
        verdict
    }

    /// Counts a rejection by reason and keeps what the frame said (cold: the loop's
    /// frames are accepted).
    #[cold]
    fn count_rejection<F: Frame>(&mut self, frame: &F, reason: Rejection) {
        self.rejected[reason.index()] += 1;
        let h = frame.header();
        let rejected = RejectedFrame {
            reason,
            sequence: h.sequence,
            magic: h.magic,
            layout_version: h.layout_version,
            kind: h.kind,
            expected_kind: F::KIND as u16,
            last_accepted: self.last_sequence,
        };
        self.first_rejection.get_or_insert(rejected);
        match &mut self.streak {
            Some(streak) => streak.count += 1,
            None => {
                self.streak = Some(RejectionStreak {
                    count: 1,
                    first: rejected,
                })
            }
        }
    }

    /// The first frame rejected, if any.
    pub fn first_rejection(&self) -> Option<&RejectedFrame> {
        self.first_rejection.as_ref()
    }

    /// The frames rejected since the last accepted one, if the latest frame was
    /// rejected: why a producer that publishes looks silent.
    pub fn rejection_streak(&self) -> Option<&RejectionStreak> {
        self.streak.as_ref()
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
    fn rejections_keep_the_first_frame_and_the_streak_since_the_last_accepted() {
        let mut c = FrameCounters::default();
        assert!(c.first_rejection().is_none() && c.rejection_streak().is_none());
        let wrong_version = |seq| {
            let mut f = measurement(seq);
            f.header.layout_version = 2;
            f
        };
        for seq in 0..3 {
            assert_eq!(c.check(&wrong_version(seq)), Err(Rejection::BadVersion));
        }
        let streak = *c.rejection_streak().expect("a streak");
        assert_eq!(streak.count, 3);
        assert_eq!(
            streak.to_string(),
            format!(
                "layout version 2, expected {} (3 frames in a row)",
                crate::LAYOUT_VERSION
            )
        );
        assert_eq!(
            c.rejected_by_reason().find(|(r, _)| *r == "bad_version"),
            Some(("bad_version", 3))
        );
        // An accepted frame ends the streak; the first rejection stays.
        assert_eq!(
            c.check(&measurement(3)),
            Ok(SequenceCheck::Gap { missing: 3 })
        );
        assert!(c.rejection_streak().is_none());
        assert_eq!(c.first_rejection().map(|r| r.sequence), Some(0));
        let mut f = measurement(4);
        f.header.magic = 7;
        assert_eq!(c.check(&f), Err(Rejection::BadMagic));
        assert_eq!(
            c.rejection_streak().map(|s| s.to_string()),
            Some("magic 0x00000007, expected 0x46504C51 (\"QLPF\") (1 frame in a row)".to_owned())
        );
        assert_eq!(
            c.check(&measurement(2))
                .map_err(|_| c.rejection_streak().map(|s| s.first.to_string())),
            Err(Some(
                "magic 0x00000007, expected 0x46504C51 (\"QLPF\")".to_owned()
            ))
        );
        let mut f = measurement(5);
        f.header.kind = FrameKind::Command as u16;
        let mut fresh = FrameCounters::default();
        assert_eq!(fresh.check(&f), Err(Rejection::WrongKind));
        assert_eq!(
            fresh.first_rejection().map(|r| r.to_string()),
            Some("frame kind 3, expected 1".to_owned())
        );
        assert_eq!(
            fresh.check(&measurement(9)),
            Ok(SequenceCheck::Gap { missing: 9 })
        );
        assert_eq!(fresh.check(&measurement(8)), Err(Rejection::StaleSequence));
        assert_eq!(
            fresh.rejection_streak().map(|s| s.first.to_string()),
            Some("sequence 8 not after 9".to_owned())
        );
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
