//! Implausible measurements (issue "Faults in the field"): a reading that no arm or crop can
//! produce is not used.
//!
//! RTDE has no checksum of its own and TCP's 16-bit sum misses some multi-bit errors, so a
//! corrupted package arrives as plausible-looking doubles. Each rule below compares a cycle's
//! reading with the last accepted one, `h` seconds earlier, with the configured limits
//! ([`Plausibility`], [`JointSpace`]); `H = h + dt` allows for the up to one period by which
//! the loop's clock and the arm's sampling differ. Per joint i, with margin k:
//! - position: `|q_i − q_prev_i| ≤ k·H·(|qd_prev_i| + qdd_max_i·H) + joint_step_floor` (the
//!   farthest a joint moving at qd_prev can get in H at qdd_max);
//! - speed: `|qd_i| ≤ k·qd_max_i + joint_speed_floor` (the arm does not outrun its limit);
//! - speed change: `|qd_i − qd_prev_i| ≤ k·qdd_max_i·H + joint_speed_floor`;
//! - force: `‖f − f_prev‖ ≤ force_step_max` (no crop steps the force by more).
//!
//! Bounded work: 4 × 12 comparisons and one 3-vector norm; no allocation, no panic.

// `!(x <= bound)` on purpose: a NaN breaks every rule.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::config::{JointSpace, Plausibility};
use crate::controller::Measurements;
use crate::safety::Arm;

/// Why a reading was rejected (the first rule it broke).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Implausible {
    /// A joint moved further than it can in the time since the last accepted reading.
    JointStep { arm: Arm, joint: u8 },
    /// A joint speed above what the arm can reach.
    JointSpeed { arm: Arm, joint: u8 },
    /// A joint speed changed faster than qdd_max allows.
    JointAccel { arm: Arm, joint: u8 },
    /// The force changed by more than `plausibility.force_step_max`.
    ForceStep,
}

impl Implausible {
    /// A stable machine-readable name.
    pub fn as_str(&self) -> &'static str {
        match self {
            Implausible::JointStep { .. } => "joint_step",
            Implausible::JointSpeed { .. } => "joint_speed",
            Implausible::JointAccel { .. } => "joint_accel",
            Implausible::ForceStep => "force_step",
        }
    }
}

/// Checks `m` against the last accepted reading `prev`, taken `h` [s] earlier (h ≥ 0).
/// `Ok` when every rule holds (module doc), else the first rule broken.
pub fn check(
    prev: &Measurements,
    m: &Measurements,
    h: f64,
    js: &JointSpace,
    pl: &Plausibility,
) -> Result<(), Implausible> {
    check_arm(
        Arm::Camera,
        (&prev.q_c, &prev.qd_c),
        (&m.q_c, &m.qd_c),
        h,
        js,
        pl,
    )?;
    check_arm(
        Arm::Grasp,
        (&prev.q_g, &prev.qd_g),
        (&m.q_g, &m.qd_g),
        h,
        js,
        pl,
    )?;
    check_force(&prev.f, &m.f, pl)
}

type Joints<'a> = (&'a [f64; 6], &'a [f64; 6]);

/// The joint rules for one arm: (q, qd) against the reference (q, qd) `h` [s] earlier.
pub fn check_arm(
    arm: Arm,
    (q0, qd0): Joints<'_>,
    (q, qd): Joints<'_>,
    h: f64,
    js: &JointSpace,
    pl: &Plausibility,
) -> Result<(), Implausible> {
    let big_h = h.max(0.0) + js.dt;
    let k = pl.joint_step_margin;
    for i in 0..6 {
        let joint = i as u8;
        let reach = k * big_h * (libm::fabs(qd0[i]) + js.qdd_max[i] * big_h);
        // `!(x <= bound)` so that a NaN (never here: the caller checks finiteness) fails.
        if !(libm::fabs(q[i] - q0[i]) <= reach + pl.joint_step_floor) {
            return Err(Implausible::JointStep { arm, joint });
        }
        if !(libm::fabs(qd[i]) <= k * js.qd_max[i] + pl.joint_speed_floor) {
            return Err(Implausible::JointSpeed { arm, joint });
        }
        let dv = k * js.qdd_max[i] * big_h + pl.joint_speed_floor;
        if !(libm::fabs(qd[i] - qd0[i]) <= dv) {
            return Err(Implausible::JointAccel { arm, joint });
        }
    }
    Ok(())
}

/// The force rule: `‖f − f0‖ ≤ force_step_max`.
pub fn check_force(f0: &[f64; 3], f: &[f64; 3], pl: &Plausibility) -> Result<(), Implausible> {
    let df = [f[0] - f0[0], f[1] - f0[1], f[2] - f0[2]];
    let step = libm::sqrt(df[0] * df[0] + df[1] * df[1] + df[2] * df[2]);
    if !(step <= pl.force_step_max) {
        return Err(Implausible::ForceStep);
    }
    Ok(())
}

/// Longest gap a reference may age by [s]. A part that stays bit-identical (no new package,
/// or an emulated arm at rest) keeps its reference time; without a cap a long rest would
/// widen the bound without limit. 0.1 s: longer than any link the host lets live without a
/// package (its stall bound, 20 ms by default), and at rest it still bounds a step to
/// 2 · 0.102 · (4 · 0.102) + 0.001 ≈ 0.084 rad.
pub const MAX_GAP_S: f64 = 0.1;

/// The screen in front of [`crate::controller::Controller::step`]: the last accepted reading,
/// the time each of its parts (camera arm, grasp arm, force: separate packages, separate
/// links) last changed, and the counts of rejected readings.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Screen {
    last: Option<Measurements>,
    /// t of the last change of the camera arm's and the grasp arm's joints [s].
    t_c: f64,
    t_g: f64,
    /// Rejected readings in a row (0 after an accepted one).
    pub streak: u32,
    /// Rejected readings in total.
    pub rejected: u32,
    /// The latest rejection.
    pub last_rejection: Option<Implausible>,
}

impl Screen {
    /// The reading to use at time `t` [s]: `m` when plausible (or the first), else the last
    /// accepted one (and the rejection is counted). A part equal to the reference's is a
    /// repeat (no new package from that arm this cycle): its time stays, so that the next new
    /// reading is judged over the whole gap. O(1): at most one [`check`].
    pub fn pass(
        &mut self,
        m: &Measurements,
        t: f64,
        js: &JointSpace,
        pl: &Plausibility,
    ) -> Measurements {
        let Some(prev) = self.last else {
            self.last = Some(*m);
            (self.t_c, self.t_g) = (t, t);
            return *m;
        };
        let new_c = m.q_c != prev.q_c || m.qd_c != prev.qd_c;
        let new_g = m.q_g != prev.q_g || m.qd_g != prev.qd_g;
        let mut verdict = Ok(());
        if new_c {
            verdict = check_arm(
                Arm::Camera,
                (&prev.q_c, &prev.qd_c),
                (&m.q_c, &m.qd_c),
                (t - self.t_c).min(MAX_GAP_S),
                js,
                pl,
            );
        }
        if new_g && verdict.is_ok() {
            verdict = check_arm(
                Arm::Grasp,
                (&prev.q_g, &prev.qd_g),
                (&m.q_g, &m.qd_g),
                (t - self.t_g).min(MAX_GAP_S),
                js,
                pl,
            );
        }
        if verdict.is_ok() {
            verdict = check_force(&prev.f, &m.f, pl);
        }
        match verdict {
            Ok(()) => {
                self.last = Some(*m);
                if new_c {
                    self.t_c = t;
                }
                if new_g {
                    self.t_g = t;
                }
                self.streak = 0;
                *m
            }
            Err(why) => {
                self.streak = self.streak.saturating_add(1);
                self.rejected = self.rejected.saturating_add(1);
                self.last_rejection = Some(why);
                prev
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Config, Plausibility};

    const PAPER: &[u8] = include_bytes!("../../fixtures/config/paper.json");

    fn cfg() -> Config {
        Config::from_json(PAPER).unwrap()
    }

    /// The arm at speed qd on every joint, integrated exactly over `h`: always plausible, at
    /// every speed up to qd_max and every sampling gap up to 5 periods.
    #[test]
    fn real_motion_passes_and_a_flipped_bit_does_not() {
        let c = cfg();
        let (js, pl) = (c.joint_space, c.plausibility);
        let base = Measurements {
            q_c: [0.1, -1.2, 1.3, -0.4, 1.5, 0.2],
            q_g: [-0.3, -1.9, 1.1, 0.5, -1.4, 0.0],
            f: [0.5, -1.0, 3.0],
            ..Default::default()
        };
        for s in [0.0, 0.3, 1.0] {
            for gap in 1..=5 {
                let h = gap as f64 * js.dt;
                let mut prev = base;
                let mut m = base;
                for i in 0..6 {
                    let v = s * js.qd_max[i];
                    prev.qd_c[i] = v;
                    prev.qd_g[i] = -v;
                    // Speeding up at qdd_max over the gap (capped at qd_max).
                    let v1 = (v + js.qdd_max[i] * h).min(js.qd_max[i]);
                    m.qd_c[i] = v1;
                    m.qd_g[i] = -v1;
                    m.q_c[i] += 0.5 * (v + v1) * h;
                    m.q_g[i] -= 0.5 * (v + v1) * h;
                }
                m.f[2] += 0.8;
                assert_eq!(check(&prev, &m, h, &js, &pl), Ok(()), "s {s} gap {gap}");
            }
        }
        // The example: bit 51 of actual_q[1] (−3.289 → −2.289 rad in 2 ms).
        let mut m = base;
        m.q_c[1] = f64::from_bits(m.q_c[1].to_bits() ^ (1 << 51));
        assert_eq!(
            check(&base, &m, js.dt, &js, &pl),
            Err(Implausible::JointStep {
                arm: Arm::Camera,
                joint: 1
            })
        );
        let mut m = base;
        m.qd_g[4] = f64::from_bits(0.01f64.to_bits() ^ (1 << 62));
        assert_eq!(
            check(&base, &m, js.dt, &js, &pl),
            Err(Implausible::JointSpeed {
                arm: Arm::Grasp,
                joint: 4
            })
        );
        let mut m = base;
        m.qd_c[0] = 0.5;
        assert_eq!(
            check(&base, &m, js.dt, &js, &pl),
            Err(Implausible::JointAccel {
                arm: Arm::Camera,
                joint: 0
            })
        );
        let mut m = base;
        m.f[0] = f64::from_bits(m.f[0].to_bits() ^ (1 << 62));
        assert_eq!(
            check(&base, &m, js.dt, &js, &pl),
            Err(Implausible::ForceStep)
        );
    }

    #[test]
    fn the_default_section_is_paper_json_s() {
        assert_eq!(Plausibility::default(), cfg().plausibility);
    }

    /// The screen holds the last accepted reading, counts, and resets the streak.
    #[test]
    fn the_screen_holds_the_last_plausible_reading() {
        let c = cfg();
        let (js, pl) = (c.joint_space, c.plausibility);
        let mut s = Screen::default();
        let a = Measurements::default();
        let mut bad = a;
        bad.q_g[2] = 1.0;
        assert_eq!(s.pass(&a, 0.0, &js, &pl), a);
        for k in 1..=3 {
            assert_eq!(s.pass(&bad, k as f64 * js.dt, &js, &pl), a);
            assert_eq!(s.streak, k);
        }
        let mut ok = a;
        ok.q_g[2] = 1e-4;
        assert_eq!(s.pass(&ok, 4.0 * js.dt, &js, &pl), ok);
        assert_eq!((s.streak, s.rejected), (0, 3));
        assert_eq!(
            s.last_rejection,
            Some(Implausible::JointStep {
                arm: Arm::Grasp,
                joint: 2
            })
        );
    }
}
