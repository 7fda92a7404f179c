//! What the machine gave a run: this process's CPU time, and the share of
//! the machine's CPU time its hypervisor took (steal), read from Linux's
//! `/proc`. On a shared virtual machine a wall-clock timing means little
//! without them: the process's CPU time (user and system, the unit LAMMPS
//! reports) leaves out the time the host took. Elsewhere every reading is
//! `None`. The command line and the benches read it; the library does not.

/// One reading of the process's CPU time and the machine's CPU ticks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CpuMark {
    /// User and system CPU seconds of this process, all threads.
    process: Option<f64>,
    /// Ticks the hypervisor took from all CPUs, and all ticks of all CPUs.
    machine: Option<(u64, u64)>,
}

impl CpuMark {
    /// The reading now.
    pub fn now() -> CpuMark {
        CpuMark {
            process: process_seconds(),
            machine: machine_ticks(),
        }
    }

    /// CPU seconds this process used from `earlier` to this reading.
    pub fn cpu_seconds_since(&self, earlier: &CpuMark) -> Option<f64> {
        Some(self.process? - earlier.process?)
    }

    /// The share (0 to 1) of all CPUs' time the hypervisor took from
    /// `earlier` to this reading; `None` without `/proc/stat` or with no
    /// tick between the two.
    pub fn steal_since(&self, earlier: &CpuMark) -> Option<f64> {
        let ((s1, t1), (s0, t0)) = (self.machine?, earlier.machine?);
        let total = t1.checked_sub(t0).filter(|&t| t > 0)?;
        Some(s1.saturating_sub(s0) as f64 / total as f64)
    }
}

/// Clock ticks per second of `/proc`'s counters.
#[cfg(target_os = "linux")]
fn ticks_per_second() -> Option<f64> {
    // SAFETY: sysconf only reads a system constant.
    let ticks = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    (ticks > 0).then_some(ticks as f64)
}

/// No `/proc` to read.
#[cfg(not(target_os = "linux"))]
fn process_seconds() -> Option<f64> {
    None
}

/// utime + stime of `/proc/self/stat` (fields 14 and 15), in seconds.
#[cfg(target_os = "linux")]
fn process_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The command name, field 2, is in parentheses and may hold spaces.
    let rest = &stat[stat.rfind(')')? + 1..];
    let mut fields = rest.split_whitespace().skip(11);
    let user: u64 = fields.next()?.parse().ok()?;
    let system: u64 = fields.next()?.parse().ok()?;
    Some((user + system) as f64 / ticks_per_second()?)
}

/// Steal and total ticks of the `cpu` line of `/proc/stat`.
fn machine_ticks() -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let line = stat.lines().find(|l| l.starts_with("cpu "))?;
    let ticks: Vec<u64> = line
        .split_whitespace()
        .skip(1)
        .map(|t| t.parse().ok())
        .collect::<Option<_>>()?;
    // user nice system idle iowait irq softirq steal [guest guest_nice],
    // where guest time is already counted in user time.
    let steal = *ticks.get(7)?;
    Some((steal, ticks.iter().take(8).sum()))
}
