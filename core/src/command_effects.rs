//! When the plant's commands took effect: the plant role's own record of a run, so
//! that the in-process loop can replay that run bit for bit.
//!
//! A realtime plant applies each command from the moment it arrives, which no frame
//! stamp gives to the nanosecond the plant used. It keeps that moment (its run time,
//! ns) for the command answering each cycle's measurement, in a table allocated before
//! the run, and writes it at exit beside its report as `command_effects.csv`:
//! `cycle,effect_ns`, one row per command it applied. `supervisor sim --replay-timing`
//! reads it back (scenario::replay).

use std::fmt::Write as _;

/// The file's name, beside the plant's report in the run's folder.
pub const FILE_NAME: &str = "command_effects.csv";
/// Its header.
pub const HEADER: &str = "cycle,effect_ns";

/// For each cycle, when the command answering its measurement took effect (run time,
/// ns), if it did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CommandEffects {
    effect_ns: Vec<Option<u64>>,
}

/// Why a `command_effects.csv` cannot be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CommandEffectsError {
    #[error("the header is `{found}`, expected `{HEADER}`")]
    Header { found: String },
    #[error("line {line}: `{column}` = `{value}`: expected a whole number of nanoseconds")]
    Field {
        line: usize,
        column: &'static str,
        value: String,
    },
    #[error("line {line}: cycle {cycle} is listed twice; each cycle's command takes effect once")]
    Repeated { line: usize, cycle: u64 },
    #[error("line {line}: cycle {cycle} is past the run's {cycles} cycles")]
    PastTheRun {
        line: usize,
        cycle: u64,
        cycles: u64,
    },
}

impl CommandEffects {
    /// Room for `cycles` cycles, none applied yet: allocated once, before the run.
    pub fn new(cycles: u64) -> Self {
        Self {
            effect_ns: vec![None; usize::try_from(cycles).unwrap_or(0)],
        }
    }

    /// The command answering `cycle` took effect at `t_ns`; only its first effect
    /// counts, and a cycle outside the run's is not recorded (no allocation either way).
    pub fn record(&mut self, cycle: u64, t_ns: u64) {
        if let Some(slot) = usize::try_from(cycle)
            .ok()
            .and_then(|k| self.effect_ns.get_mut(k))
        {
            slot.get_or_insert(t_ns);
        }
    }

    /// When the command answering `cycle` took effect, if it did.
    pub fn effect_ns(&self, cycle: u64) -> Option<u64> {
        usize::try_from(cycle)
            .ok()
            .and_then(|k| self.effect_ns.get(k).copied().flatten())
    }

    pub fn to_csv(&self) -> String {
        let mut text = format!("{HEADER}\n");
        for (k, t) in self.effect_ns.iter().enumerate() {
            if let Some(t) = t {
                let _ = writeln!(text, "{k},{t}");
            }
        }
        text
    }

    /// Reads the file's text, of a run of `cycles` cycles (a cycle past them is
    /// refused, so that no file can make the table larger than its run).
    pub fn parse(text: &str, cycles: u64) -> Result<Self, CommandEffectsError> {
        let mut lines = text.lines();
        let header = lines.next().unwrap_or_default().trim();
        if header != HEADER {
            return Err(CommandEffectsError::Header {
                found: header.to_owned(),
            });
        }
        let mut effects = Self::new(cycles);
        for (i, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
            let line_no = i + 2;
            let mut fields = line.split(',');
            let mut next = |column: &'static str| {
                let value = fields.next().unwrap_or_default().trim();
                value
                    .parse::<u64>()
                    .map_err(|_| CommandEffectsError::Field {
                        line: line_no,
                        column,
                        value: value.to_owned(),
                    })
            };
            let cycle = next("cycle")?;
            let t_ns = next("effect_ns")?;
            let Some(slot) = usize::try_from(cycle)
                .ok()
                .and_then(|k| effects.effect_ns.get_mut(k))
            else {
                return Err(CommandEffectsError::PastTheRun {
                    line: line_no,
                    cycle,
                    cycles,
                });
            };
            if slot.replace(t_ns).is_some() {
                return Err(CommandEffectsError::Repeated {
                    line: line_no,
                    cycle,
                });
            }
        }
        Ok(effects)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_reads_back_as_written_and_keeps_each_first_effect() {
        let mut effects = CommandEffects::new(5);
        effects.record(0, 120);
        effects.record(2, 2_400);
        effects.record(2, 9_999);
        effects.record(7, 1);
        assert_eq!(effects.effect_ns(2), Some(2_400), "the first effect counts");
        assert_eq!(effects.effect_ns(1), None);
        assert_eq!(effects.effect_ns(7), None, "outside the run");
        let text = effects.to_csv();
        assert_eq!(text, "cycle,effect_ns\n0,120\n2,2400\n");
        let back = CommandEffects::parse(&text, 5).expect("parses");
        for k in 0..5 {
            assert_eq!(back.effect_ns(k), effects.effect_ns(k), "cycle {k}");
        }
    }

    #[test]
    fn a_bad_file_is_refused_naming_the_line_and_column() {
        for (text, says) in [
            (
                "cycle,t\n",
                "the header is `cycle,t`, expected `cycle,effect_ns`",
            ),
            (
                "cycle,effect_ns\n0,10\n1,-4\n",
                "line 3: `effect_ns` = `-4`: expected a whole number of nanoseconds",
            ),
            ("cycle,effect_ns\nx,10\n", "line 2: `cycle` = `x`"),
            (
                "cycle,effect_ns\n3,10\n3,12\n",
                "line 3: cycle 3 is listed twice",
            ),
            (
                "cycle,effect_ns\n18446744073709551615,10\n",
                "line 2: cycle 18446744073709551615 is past the run's 5 cycles",
            ),
        ] {
            let err = CommandEffects::parse(text, 5).expect_err(text).to_string();
            assert!(err.contains(says), "{text:?}: {err}");
        }
    }
}
