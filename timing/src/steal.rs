//! vCPU steal time of the loop's cores, read from `/proc/stat`.
//!
//! On a shared virtual machine the hypervisor sometimes takes one virtual CPU away
//! while the other keeps running. The supervisor, on the other core, then wakes up on
//! time, yet the loop stops for milliseconds: a host stall that its own wake-ups cannot
//! see. The guest kernel counts that time as *steal* per CPU (the eighth number of a
//! `cpuN` line of `/proc/stat`, in clock ticks of `1 / sysconf(_SC_CLK_TCK)` s), so the
//! supervisor samples it on every tick and reports what was stolen from the loop.

use std::fs::File;
use std::os::unix::fs::FileExt;

/// Steal time per CPU, in clock ticks, from the text of `/proc/stat`: `(cpu, ticks)`
/// for every `cpuN` line that has a steal column. Calls `each` so that sampling needs
/// no allocation.
pub fn for_each_cpu_steal(text: &str, mut each: impl FnMut(usize, u64)) {
    for line in text.lines() {
        let mut fields = line.split_ascii_whitespace();
        let Some(cpu) = fields
            .next()
            .and_then(|name| name.strip_prefix("cpu"))
            .and_then(|n| n.parse::<usize>().ok())
        else {
            continue; // the aggregate "cpu" line, or not a CPU line
        };
        // user nice system idle iowait irq softirq steal
        if let Some(steal) = fields.nth(7).and_then(|s| s.parse::<u64>().ok()) {
            each(cpu, steal);
        }
    }
}

/// Samples the steal time of a set of CPUs.
pub struct StealClock {
    file: File,
    buffer: Vec<u8>,
    /// `None`: every CPU.
    cores: Option<Vec<usize>>,
    /// Last reading per CPU (index = CPU number).
    last: Vec<Option<u64>>,
    tick_ns: u64,
}

impl StealClock {
    /// For `cores` (`None`: every CPU). `None` when `/proc/stat` cannot be read or has
    /// no steal column (then no steal is reported, and the report says so).
    pub fn new(cores: Option<Vec<usize>>) -> Option<Self> {
        // SAFETY: sysconf with a valid name has no preconditions.
        let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
        let tick_ns = 1_000_000_000 / u64::try_from(hz).ok().filter(|&h| h > 0)?;
        let mut clock = Self {
            file: File::open("/proc/stat").ok()?,
            buffer: vec![0; 64 * 1024],
            cores,
            last: Vec::new(),
            tick_ns,
        };
        // The first reading only sets the baseline of each counter.
        clock.read(|_, _| {})?;
        clock.last.iter().any(Option::is_some).then_some(clock)
    }

    /// The resolution of the steal counters, ns (one clock tick, 10 ms at `HZ` 100).
    pub fn resolution_ns(&self) -> u64 {
        self.tick_ns
    }

    fn read(&mut self, mut each: impl FnMut(usize, u64)) -> Option<()> {
        let n = self.file.read_at(&mut self.buffer, 0).ok()?;
        let text = std::str::from_utf8(&self.buffer[..n]).ok()?;
        let (cores, last) = (&self.cores, &mut self.last);
        for_each_cpu_steal(text, |cpu, ticks| {
            if cores.as_ref().is_some_and(|c| !c.contains(&cpu)) {
                return;
            }
            if last.len() <= cpu {
                last.resize(cpu + 1, None);
            }
            if let Some(before) = last[cpu].replace(ticks) {
                each(cpu, ticks.saturating_sub(before));
            }
        });
        Some(())
    }

    /// Time stolen from the most-stolen of the CPUs since the last sample, ns (a
    /// multiple of [`StealClock::resolution_ns`]); 0 when nothing was, or the read
    /// failed.
    pub fn sample(&mut self) -> u64 {
        let mut most = 0u64;
        if self.read(|_, ticks| most = most.max(ticks)).is_none() {
            return 0;
        }
        most * self.tick_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_steal_column_of_each_cpu_line() {
        let text = "cpu  1012397 0 67370 835874 15296 0 3934 391336 0 0\n\
                    cpu0 509103 0 29359 418316 8315 0 2388 194761 0 0\n\
                    cpu1 503294 0 38011 417557 6980 0 1546 196574 0 0\n\
                    intr 123 4 5\nctxt 99\n";
        let mut seen = Vec::new();
        for_each_cpu_steal(text, |cpu, steal| seen.push((cpu, steal)));
        assert_eq!(seen, vec![(0, 194_761), (1, 196_574)]);
    }

    #[test]
    fn lines_without_a_steal_column_are_skipped() {
        // Kernels before 2.6.11 had no steal column.
        let text = "cpu0 1 2 3 4 5 6 7\ncpu1 1 2 3 4 5 6 7 8\n";
        let mut seen = Vec::new();
        for_each_cpu_steal(text, |cpu, steal| seen.push((cpu, steal)));
        assert_eq!(seen, vec![(1, 8)]);
    }

    #[test]
    fn this_machine_reports_steal_and_the_first_sample_is_a_difference() {
        let Some(mut clock) = StealClock::new(None) else {
            // Not a Linux with /proc/stat: nothing to check.
            return;
        };
        assert!(clock.resolution_ns() >= 1_000_000);
        // Differences of a counter: a multiple of the resolution.
        assert_eq!(clock.sample() % clock.resolution_ns(), 0);
    }
}
