//! Implausible RTDE packages: fields that no controller sends (a corrupted package: RTDE has no
//! checksum). The joints and the force are screened by the core ([`precut_core::plausible`]);
//! here the fields the core never sees:
//! - `robot_mode` outside the RTDE guide's enum, −1 (no controller) ..= 8 (updating firmware);
//! - `safety_mode` outside 1 (normal) ..= 13 (three-position enabling stop, the largest value
//!   of PolyScope 5's enum);
//! - a `timestamp` that does not advance (≤ the previous package's) or jumps ahead by more than
//!   [`MAX_TIMESTAMP_STEP`]: the controller's clock advances by 2 ms per package.
//!
//! A rejected package is treated as not received: the loop keeps the previous state and the
//! link's stall bound (`--stall-cycles`) ends a run whose packages all fail. Bounded work:
//! four comparisons per package.

// `!(x <= bound)` on purpose: a NaN breaks every rule.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use super::client::State;
use super::robot_mode;

/// Largest safety mode value of the RTDE guide (SYSTEM_THREE_POSITION_ENABLING_STOP).
pub const SAFETY_MODE_MAX: i32 = 13;

/// Largest forward step of the controller's timestamp between two packages the loop accepts
/// [s]. 1 s: 500 packages; a link silent that long has stalled long before (20 ms).
pub const MAX_TIMESTAMP_STEP: f64 = 1.0;

/// Why a package was rejected.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BadPackage {
    RobotMode(i32),
    SafetyMode(i32),
    TimestampNotAdvancing { prev: f64, now: f64 },
    TimestampJump { prev: f64, now: f64 },
}

impl BadPackage {
    pub fn as_str(&self) -> &'static str {
        match self {
            BadPackage::RobotMode(_) => "robot_mode",
            BadPackage::SafetyMode(_) => "safety_mode",
            BadPackage::TimestampNotAdvancing { .. } => "timestamp_not_advancing",
            BadPackage::TimestampJump { .. } => "timestamp_jump",
        }
    }
}

/// Screens one arm's packages; counts the rejected ones.
#[derive(Clone, Copy, Debug, Default)]
pub struct PackageScreen {
    prev_timestamp: Option<f64>,
    /// Packages rejected in a row (0 after an accepted one).
    pub streak: u32,
    /// Packages rejected, per reason (robot mode, safety mode, timestamp).
    pub rejected_robot_mode: u64,
    pub rejected_safety_mode: u64,
    pub rejected_timestamp: u64,
}

impl PackageScreen {
    /// `Ok` when the package may be used (and its timestamp becomes the reference).
    pub fn check(&mut self, s: &State) -> Result<(), BadPackage> {
        let r = self.rule(s);
        self.streak = if r.is_ok() { 0 } else { self.streak + 1 };
        match r {
            Ok(()) => self.prev_timestamp = Some(s.timestamp),
            Err(BadPackage::RobotMode(_)) => self.rejected_robot_mode += 1,
            Err(BadPackage::SafetyMode(_)) => self.rejected_safety_mode += 1,
            Err(_) => self.rejected_timestamp += 1,
        }
        r
    }

    fn rule(&self, s: &State) -> Result<(), BadPackage> {
        if !(robot_mode::NO_CONTROLLER..=robot_mode::UPDATING_FIRMWARE).contains(&s.robot_mode) {
            return Err(BadPackage::RobotMode(s.robot_mode));
        }
        if !(1..=SAFETY_MODE_MAX).contains(&s.safety_mode) {
            return Err(BadPackage::SafetyMode(s.safety_mode));
        }
        let now = s.timestamp;
        if let Some(prev) = self.prev_timestamp {
            // `!(now > prev)`: a NaN timestamp does not advance either.
            if !(now > prev) {
                return Err(BadPackage::TimestampNotAdvancing { prev, now });
            }
            if now - prev > MAX_TIMESTAMP_STEP {
                return Err(BadPackage::TimestampJump { prev, now });
            }
        }
        Ok(())
    }

    /// Packages rejected in total.
    pub fn rejected(&self) -> u64 {
        self.rejected_robot_mode + self.rejected_safety_mode + self.rejected_timestamp
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn good(t: f64) -> State {
        State {
            timestamp: t,
            robot_mode: robot_mode::RUNNING,
            safety_mode: 1,
            ..State::default()
        }
    }

    #[test]
    fn each_rule_rejects_and_counts() {
        let mut s = PackageScreen::default();
        assert_eq!(s.check(&good(1.0)), Ok(()));
        assert_eq!(s.check(&good(1.002)), Ok(()));
        // A flipped bit 4 of RUNNING (7 → 23) and of NORMAL (1 → 17).
        let mut b = good(1.004);
        b.robot_mode = 7 ^ 16;
        assert_eq!(s.check(&b), Err(BadPackage::RobotMode(23)));
        let mut b = good(1.004);
        b.safety_mode = 1 ^ 16;
        assert_eq!(s.check(&b), Err(BadPackage::SafetyMode(17)));
        assert!(matches!(
            s.check(&good(1.002)),
            Err(BadPackage::TimestampNotAdvancing { .. })
        ));
        assert!(matches!(
            s.check(&good(f64::NAN)),
            Err(BadPackage::TimestampNotAdvancing { .. })
        ));
        assert!(matches!(
            s.check(&good(1.0e9)),
            Err(BadPackage::TimestampJump { .. })
        ));
        // Rejected packages do not move the reference.
        assert_eq!(s.check(&good(1.004)), Ok(()));
        assert_eq!(
            (
                s.rejected_robot_mode,
                s.rejected_safety_mode,
                s.rejected_timestamp
            ),
            (1, 1, 3)
        );
        assert_eq!(s.rejected(), 5);
    }
}
