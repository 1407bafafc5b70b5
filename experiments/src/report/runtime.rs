//! Runtime measurements of a report: wall-clock and CPU time of each step, the machine's
//! logical CPUs and load average.
//!
//! Reads Linux `/proc` only; must not change what a report computes.

use std::time::Instant;

pub(crate) fn cpu_diff(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    Some(b? - a?)
}

pub(crate) fn cpus() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// CPU time (user + system, all threads) of this process so far \[s\], from Linux
/// `/proc/self/stat` (fields 14 and 15, in clock ticks of 1/100 s, the kernel's `USER_HZ` on
/// every mainstream architecture). On a shared machine it measures the work independently of
/// the other jobs: on an idle 2-core machine the wall time is about CPU time / 2.
pub fn process_cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The command name (field 2) is in parentheses and may contain spaces.
    let rest = &s[s.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let (utime, stime): (f64, f64) = (f.get(11)?.parse().ok()?, f.get(12)?.parse().ok()?);
    Some((utime + stime) / 100.0)
}

/// The 1-, 5- and 15-minute load averages (Linux `/proc/loadavg`), to judge measured times.
pub fn load_average() -> Option<String> {
    let s = std::fs::read_to_string("/proc/loadavg").ok()?;
    Some(s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
}

/// A step's start: wall clock and process CPU time.
pub(crate) struct Stopwatch {
    started: Instant,
    cpu_s: Option<f64>,
}

impl Stopwatch {
    pub(crate) fn start() -> Self {
        Stopwatch {
            started: Instant::now(),
            cpu_s: process_cpu_s(),
        }
    }

    /// Wall-clock seconds since the start.
    pub(crate) fn wall_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// CPU seconds since the start (`None` where `/proc` is unreadable).
    pub(crate) fn cpu_s(&self) -> Option<f64> {
        cpu_diff(self.cpu_s, process_cpu_s())
    }
}

/// The rows of the "Runtimes" table: one step each, `(name, wall s, CPU s)`.
#[derive(Debug, Default)]
pub(crate) struct StepTimes {
    pub(crate) steps: Vec<(String, f64, Option<f64>)>,
}

impl StepTimes {
    pub(crate) fn push(&mut self, step: impl Into<String>, wall_s: f64, cpu_s: Option<f64>) {
        self.steps.push((step.into(), wall_s, cpu_s));
    }
}
