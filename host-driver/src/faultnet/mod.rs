//! A fault-injecting network between `precut run` and the arms: a TCP proxy on loopback
//! ([`proxy`]) that forwards an arm's RTDE, script and dashboard connections and applies one
//! fault ([`FaultPlan`]) by schedule and seed. This kernel has no `netem`, so the faults are
//! made in user space:
//! - `delay=X` every package (both directions) X late during the window;
//! - `jitter=J` each read chunk 0–J late (uniform, seeded; the byte order is kept, as TCP does);
//! - `stall` nothing forwarded during the window, then everything queued, then normal;
//! - `half-open` from the start on nothing forwarded ever, the sockets kept open (a cable
//!   that half-closed without a FIN);
//! - `rst` at the start both sockets reset (SO_LINGER 0, then close);
//! - `segment` 1-byte writes (TCP_NODELAY: one segment each) during the window;
//! - `flip=FIELD/N` in RTDE data packages from the arm, during the window, one random bit of
//!   one random element of FIELD (`actual_q`, `actual_qd`, `actual_TCP_force`, `robot_mode`)
//!   in a package with probability 1/N. The proxy follows the RTDE handshake (the client's
//!   output setup names and the arm's reply types, [`rtde::Tap`]) to know where FIELD is.
//!
//! Layer: may import `ur`, `rtsetup` and the bottom rooms (`error`, `paper`, `progress`); nothing
//! above (`rt` and `cli` call it).
//!
//! Spec syntax: `KIND[=PARAM]@START[+DURATION]`, times in seconds from the loop's first speedj
//! through the proxy (its first control cycle; before it no fault acts) (a
//! number with an optional `ms`/`s` suffix for PARAM), e.g. `delay=30ms@4+1`, `stall=@4+0.05`
//! (or `stall@4+0.05`), `half-open@4`, `flip=actual_q/1000@4+60`.

pub mod monitor;
pub mod proxy;
pub mod rtde;

use std::fmt;

/// Which RTDE output field a flip hits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FlipField {
    ActualQ,
    ActualQd,
    ActualTcpForce,
    RobotMode,
}

impl FlipField {
    /// The RTDE variable name.
    pub fn name(self) -> &'static str {
        match self {
            FlipField::ActualQ => "actual_q",
            FlipField::ActualQd => "actual_qd",
            FlipField::ActualTcpForce => "actual_TCP_force",
            FlipField::RobotMode => "robot_mode",
        }
    }

    fn parse(s: &str) -> Option<FlipField> {
        [
            FlipField::ActualQ,
            FlipField::ActualQd,
            FlipField::ActualTcpForce,
            FlipField::RobotMode,
        ]
        .into_iter()
        .find(|f| {
            f.name().eq_ignore_ascii_case(s) || (s == "force" && *f == FlipField::ActualTcpForce)
        })
    }
}

/// One fault.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FaultKind {
    /// Every package late by this [s].
    Delay(f64),
    /// Each chunk late by 0..this [s].
    Jitter(f64),
    Stall,
    HalfOpen,
    Rst,
    Segment,
    /// One bit of the field in a package with probability 1/`per`.
    Flip {
        field: FlipField,
        per: u32,
    },
}

/// A fault with its schedule and seed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultPlan {
    pub kind: FaultKind,
    /// Start, from the proxy's start [s].
    pub start_s: f64,
    /// Length of the window [s] (`f64::INFINITY` for half-open, 0 for rst).
    pub duration_s: f64,
    pub seed: u64,
}

impl FaultPlan {
    /// Parses `KIND[=PARAM]@START[+DURATION]` (module doc).
    pub fn parse(spec: &str, seed: u64) -> Result<FaultPlan, String> {
        let err = |m: &str| {
            format!("--fault {spec:?}: {m} (expected KIND[=PARAM]@START[+DURATION], e.g. delay=30ms@4+1)")
        };
        let (head, when) = spec.split_once('@').ok_or_else(|| err("no @START"))?;
        let (start, dur) = match when.split_once('+') {
            Some((a, b)) => (a, Some(b)),
            None => (when, None),
        };
        let secs = |s: &str, what: &str| -> Result<f64, String> {
            let v = parse_time(s).ok_or_else(|| err(&format!("{what} {s:?} is not a time")))?;
            if v.is_finite() && v >= 0.0 {
                Ok(v)
            } else {
                Err(err(&format!("{what} must be a finite time >= 0")))
            }
        };
        let start_s = secs(start, "START")?;
        let dur_s = dur.map(|d| secs(d, "DURATION")).transpose()?;
        let (name, param) = match head.split_once('=') {
            Some((n, p)) => (n, Some(p).filter(|p| !p.is_empty())),
            None => (head, None),
        };
        let need = |p: Option<&'_ str>| -> Result<String, String> {
            p.map(str::to_owned)
                .ok_or_else(|| err(&format!("{name} needs =PARAM")))
        };
        let window = |d: Option<f64>| d.ok_or_else(|| err(&format!("{name} needs +DURATION")));
        let (kind, duration_s) = match name {
            "delay" => (
                FaultKind::Delay(secs(&need(param)?, "delay")?),
                window(dur_s)?,
            ),
            "jitter" => (
                FaultKind::Jitter(secs(&need(param)?, "jitter")?),
                window(dur_s)?,
            ),
            "stall" => (FaultKind::Stall, window(dur_s)?),
            "half-open" => (FaultKind::HalfOpen, f64::INFINITY),
            "rst" => (FaultKind::Rst, 0.0),
            "segment" => (FaultKind::Segment, window(dur_s)?),
            "flip" => {
                let p = need(param)?;
                let (f, n) = p.split_once('/').ok_or_else(|| err("flip=FIELD/N"))?;
                let field = FlipField::parse(f).ok_or_else(|| {
                    err("FIELD must be actual_q, actual_qd, actual_TCP_force or robot_mode")
                })?;
                let per: u32 = n
                    .parse()
                    .ok()
                    .filter(|n| *n >= 1)
                    .ok_or_else(|| err("N must be an integer >= 1"))?;
                (FaultKind::Flip { field, per }, window(dur_s)?)
            }
            _ => return Err(err(&format!("unknown fault {name:?}"))),
        };
        Ok(FaultPlan {
            kind,
            start_s,
            duration_s,
            seed,
        })
    }

    /// Whether the fault acts at `s` seconds after the proxy's start.
    pub fn active(&self, s: f64) -> bool {
        s >= self.start_s && s < self.start_s + self.duration_s
    }
}

impl fmt::Display for FaultPlan {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.kind {
            FaultKind::Delay(d) => write!(f, "delay {:.0} ms", d * 1e3)?,
            FaultKind::Jitter(j) => write!(f, "jitter 0–{:.0} ms", j * 1e3)?,
            FaultKind::Stall => write!(f, "stall")?,
            FaultKind::HalfOpen => write!(f, "half-open")?,
            FaultKind::Rst => write!(f, "RST")?,
            FaultKind::Segment => write!(f, "1-byte segments")?,
            FaultKind::Flip { field, per } => {
                write!(f, "bit flips in {} (1/{per} packages)", field.name())?
            }
        }
        if self.duration_s.is_finite() && self.duration_s > 0.0 {
            write!(f, " for {:.0} ms", self.duration_s * 1e3)?;
        }
        Ok(())
    }
}

/// `30ms`, `0.03s`, `0.03` → seconds.
fn parse_time(s: &str) -> Option<f64> {
    let s = s.trim();
    if let Some(ms) = s.strip_suffix("ms") {
        return ms.trim().parse::<f64>().ok().map(|v| v * 1e-3);
    }
    s.strip_suffix('s').unwrap_or(s).trim().parse::<f64>().ok()
}

/// The proxy's seeded generator (xorshift64*; deterministic, no global state).
#[derive(Clone, Copy, Debug)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed ^ 0x9e37_79b9_7f4a_7c15 | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    /// Uniform in 0..n (n ≥ 1).
    pub fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n.max(1)
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_and_bad_ones_are_named() {
        let p = FaultPlan::parse("delay=30ms@4+1", 7).unwrap();
        assert_eq!(p.kind, FaultKind::Delay(0.03));
        assert_eq!((p.start_s, p.duration_s, p.seed), (4.0, 1.0, 7));
        assert!(p.active(4.5) && !p.active(5.0) && !p.active(3.9));
        let p = FaultPlan::parse("flip=actual_q/1000@2+60", 1).unwrap();
        assert_eq!(
            p.kind,
            FaultKind::Flip {
                field: FlipField::ActualQ,
                per: 1000
            }
        );
        assert_eq!(
            FaultPlan::parse("half-open@4", 1).unwrap().duration_s,
            f64::INFINITY
        );
        assert_eq!(
            FaultPlan::parse("stall@4+0.05", 1).unwrap().kind,
            FaultKind::Stall
        );
        for bad in [
            "delay@4+1",
            "delay=30ms@4",
            "nope@1",
            "flip=x/3@1+1",
            "rst",
            "stall@-1+1",
        ] {
            let e = FaultPlan::parse(bad, 1).unwrap_err();
            assert!(e.contains(bad), "{e}");
        }
    }
}
