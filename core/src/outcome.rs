//! The closed sets of words a run's files speak in: how a run ended, what became of
//! a sweep's cell, which kind of deadline miss a cycle was. Each is one enum whose
//! serde name is the word the JSON and CSV files have always carried, so that code
//! matches on the variant and only the files hold the text.

use std::fmt;

use serde::{Deserialize, Serialize};

/// How a run ended: `summary.json`'s `status`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RunStatus {
    /// Every planned cycle ran.
    Completed,
    /// The state left its bounds (the failing cycle says when).
    Diverged,
    /// The supervisor stopped the loop (misses, silence, a dead process).
    Failsafe,
    /// A signal asked the supervisor to stop.
    Interrupted,
    /// The loop broke in a way the failsafe does not cover.
    Failed,
}

impl RunStatus {
    pub const ALL: [RunStatus; 5] = [
        RunStatus::Completed,
        RunStatus::Diverged,
        RunStatus::Failsafe,
        RunStatus::Interrupted,
        RunStatus::Failed,
    ];

    /// The word the files carry.
    pub const fn as_str(self) -> &'static str {
        match self {
            RunStatus::Completed => "completed",
            RunStatus::Diverged => "diverged",
            RunStatus::Failsafe => "failsafe",
            RunStatus::Interrupted => "interrupted",
            RunStatus::Failed => "failed",
        }
    }
}

impl fmt::Display for RunStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What became of one cell of a sweep: `sweep.csv`'s `outcome`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CellOutcome {
    /// The cell was flown (replayed or run) and ended so; `failed` is also a cell
    /// whose run could not be started.
    Run(RunStatus),
    /// Validation refused the cell's configuration.
    Refused,
    /// Theory mode: nothing was flown.
    NotRun,
}

impl CellOutcome {
    /// The word the files carry: a flown cell's run status, else `refused` or
    /// `not-run`.
    pub const fn as_str(self) -> &'static str {
        match self {
            CellOutcome::Run(status) => status.as_str(),
            CellOutcome::Refused => "refused",
            CellOutcome::NotRun => "not-run",
        }
    }

    /// Reads the word [`Self::as_str`] writes.
    pub fn parse(word: &str) -> Option<Self> {
        let ran = RunStatus::ALL
            .into_iter()
            .find(|s| s.as_str() == word)
            .map(CellOutcome::Run);
        ran.or(match word {
            "refused" => Some(CellOutcome::Refused),
            "not-run" => Some(CellOutcome::NotRun),
            _ => None,
        })
    }
}

impl fmt::Display for CellOutcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

// Written and read as the bare word, not as serde's tagged enum, so that a flown
// cell's outcome reads as its run's status (`"completed"`), as it always has.
impl Serialize for CellOutcome {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl<'de> Deserialize<'de> for CellOutcome {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let word = String::deserialize(d)?;
        CellOutcome::parse(&word).ok_or_else(|| {
            serde::de::Error::custom(format!(
                "`outcome` = {word:?} is no cell outcome: expected completed, diverged, \
                 failsafe, interrupted, failed, refused or not-run"
            ))
        })
    }
}

/// Which kind of deadline miss a cycle was (docs/deadlines.md has the rule).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MissClass {
    /// A stage answered past its share of the deadline.
    StageLate,
    /// The host took the core away: every stage was late together.
    HostStall,
    /// The plant's tick itself woke late.
    TickLate,
    /// The cycle's frames never arrived.
    Lost,
}

impl MissClass {
    pub const ALL: [MissClass; 4] = [
        MissClass::StageLate,
        MissClass::HostStall,
        MissClass::TickLate,
        MissClass::Lost,
    ];

    /// The word the files carry.
    pub const fn as_str(self) -> &'static str {
        match self {
            MissClass::StageLate => "stage-late",
            MissClass::HostStall => "host-stall",
            MissClass::TickLate => "tick-late",
            MissClass::Lost => "lost",
        }
    }
}

impl fmt::Display for MissClass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The serde names are the words `as_str` gives, which the files carry.
    #[test]
    fn each_set_serializes_as_the_word_it_displays() {
        for status in RunStatus::ALL {
            let json = serde_json::to_string(&status).expect("json");
            assert_eq!(json, format!("\"{status}\""));
            let back: RunStatus = serde_json::from_str(&json).expect("read back");
            assert_eq!(back, status);
        }
        for class in MissClass::ALL {
            let json = serde_json::to_string(&class).expect("json");
            assert_eq!(json, format!("\"{class}\""));
        }
        let outcomes = RunStatus::ALL
            .map(CellOutcome::Run)
            .into_iter()
            .chain([CellOutcome::Refused, CellOutcome::NotRun]);
        for outcome in outcomes {
            let json = serde_json::to_string(&outcome).expect("json");
            assert_eq!(json, format!("\"{outcome}\""));
            let back: CellOutcome = serde_json::from_str(&json).expect("read back");
            assert_eq!(back, outcome);
        }
        let err = serde_json::from_str::<CellOutcome>("\"exploded\"").expect_err("no outcome");
        assert!(
            err.to_string().contains("`outcome` = \"exploded\""),
            "{err}"
        );
    }
}
