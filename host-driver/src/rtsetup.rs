//! Real-time setup of the control thread (Linux, through `libc`): lock memory, pre-fault the
//! stack, pin to a CPU, take `SCHED_FIFO`, and sleep to absolute deadlines on
//! `CLOCK_MONOTONIC`. Every step that needs a privilege the process lacks is reported (once,
//! by the caller) and skipped: the loop then runs, just without real-time guarantees.
//!
//! May import: std and `libc` only (a leaf: `rt`, `camera` and `faultnet` use its clock and
//! thread set-up).

use std::fmt::Write as _;

/// What to ask for.
#[derive(Clone, Copy, Debug, Default)]
pub struct RtRequest {
    /// CPU to pin the control thread to (`--cpu`).
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority 1..=99 (`--priority`).
    pub priority: i32,
}

/// What took effect.
#[derive(Clone, Debug, Default)]
pub struct RtReport {
    pub mlockall: bool,
    pub affinity: Option<bool>,
    pub fifo: bool,
    /// One line per step that failed, naming the missing privilege.
    pub problems: Vec<String>,
}

impl RtReport {
    /// SCHED_FIFO and mlockall both took effect.
    pub fn realtime(&self) -> bool {
        self.mlockall && self.fifo
    }

    /// The once-only warning, if anything failed.
    pub fn warning(&self) -> Option<String> {
        if self.problems.is_empty() {
            return None;
        }
        let mut s = String::from(
            "precut run: no real-time guarantees (running anyway; see docs/deployment.md):",
        );
        for p in &self.problems {
            let _ = write!(s, "\n  - {p}");
        }
        Some(s)
    }
}

/// Stack the control thread pre-faults [bytes]: more than the loop's deepest call chain.
pub const STACK_PREFAULT: usize = 512 * 1024;

/// Valid SCHED_FIFO priorities on Linux.
pub const PRIORITY_RANGE: std::ops::RangeInclusive<i32> = 1..=99;

fn errno() -> String {
    std::io::Error::last_os_error().to_string()
}

/// Touches `STACK_PREFAULT` bytes of stack so that the pages are resident (and, after
/// `mlockall(MCL_FUTURE)`, locked) before the first cycle.
#[inline(never)]
fn prefault_stack() {
    let mut buf = [0u8; STACK_PREFAULT];
    for i in (0..STACK_PREFAULT).step_by(4096) {
        buf[i] = 1;
    }
    std::hint::black_box(&mut buf);
}

/// Applies `req` to the calling thread (mlockall is process-wide).
pub fn setup_current_thread(req: &RtRequest) -> RtReport {
    let mut r = RtReport::default();
    // SAFETY: plain syscalls with valid arguments; no memory is handed to the kernel except
    // the stack-local structs below, valid for the duration of each call.
    unsafe {
        if libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) == 0 {
            r.mlockall = true;
        } else {
            r.problems.push(format!(
                "mlockall failed ({}): raise `ulimit -l` (memlock) or grant CAP_IPC_LOCK",
                errno()
            ));
        }
        prefault_stack();
        if let Some(cpu) = req.cpu {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_ZERO(&mut set);
            if cpu >= libc::CPU_SETSIZE as usize {
                r.affinity = Some(false);
                r.problems.push(format!("--cpu {cpu} is out of range"));
            } else {
                libc::CPU_SET(cpu, &mut set);
                let ok =
                    libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0;
                r.affinity = Some(ok);
                if !ok {
                    r.problems.push(format!(
                        "sched_setaffinity to CPU {cpu} failed ({}): is the CPU online and allowed (cpuset)?",
                        errno()
                    ));
                }
            }
        }
        let param = libc::sched_param {
            sched_priority: req.priority,
        };
        if libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 {
            r.fifo = true;
        } else {
            r.problems.push(format!(
                "SCHED_FIFO priority {} refused ({}): set an rtprio limit (`ulimit -r`, /etc/security/limits.conf) or grant CAP_SYS_NICE",
                req.priority,
                errno()
            ));
        }
    }
    r
}

/// SCHED_FIFO at `priority` for the calling thread only (no mlockall, no pinning); whether
/// the kernel accepted it.
pub fn fifo_current_thread(priority: i32) -> bool {
    let param = libc::sched_param {
        sched_priority: priority.clamp(*PRIORITY_RANGE.start(), *PRIORITY_RANGE.end()),
    };
    // SAFETY: plain syscall on the calling thread with a valid struct.
    unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 }
}

/// Back to SCHED_OTHER for the calling thread (after the loop, before the slow shutdown).
pub fn drop_realtime() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain syscall on the calling thread with a valid struct.
    unsafe {
        libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
    }
}

/// A `CLOCK_MONOTONIC` instant [ns].
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct MonoNs(pub i64);

impl MonoNs {
    pub fn now() -> MonoNs {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: valid out-pointer; CLOCK_MONOTONIC always exists on Linux.
        unsafe {
            libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
        }
        // `time_t` and `c_long` are 32-bit on some targets: widen explicitly.
        #[allow(clippy::unnecessary_cast)]
        let ns = ts.tv_sec as i64 * 1_000_000_000 + ts.tv_nsec as i64;
        MonoNs(ns)
    }

    pub fn plus_ns(self, ns: i64) -> MonoNs {
        MonoNs(self.0.saturating_add(ns))
    }

    /// `self − earlier` [µs].
    pub fn us_since(self, earlier: MonoNs) -> f64 {
        (self.0 - earlier.0) as f64 / 1e3
    }

    /// `self − earlier` [s].
    pub fn secs_since(self, earlier: MonoNs) -> f64 {
        (self.0 - earlier.0) as f64 / 1e9
    }
}

/// Sleeps until the absolute `CLOCK_MONOTONIC` time `t` (`clock_nanosleep` with
/// `TIMER_ABSTIME`; restarted after a signal so a wake-up is never early).
pub fn sleep_until(t: MonoNs) {
    let ts = libc::timespec {
        tv_sec: (t.0 / 1_000_000_000) as libc::time_t,
        tv_nsec: (t.0 % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: valid timespec pointer; the remain pointer may be null with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleep_until_never_wakes_early() {
        for _ in 0..20 {
            let target = MonoNs::now().plus_ns(300_000);
            sleep_until(target);
            assert!(MonoNs::now() >= target);
        }
        // A deadline in the past returns at once.
        sleep_until(MonoNs(0));
    }

    #[test]
    fn warning_lists_each_problem() {
        let r = RtReport {
            problems: vec!["a".into(), "b".into()],
            ..RtReport::default()
        };
        let w = r.warning().unwrap();
        assert!(w.contains("- a") && w.contains("- b"));
        assert!(RtReport::default().warning().is_none());
        assert!(!RtReport::default().realtime());
    }
}
