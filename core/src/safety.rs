//! Faults (issue "Safety in the core"): each is named, latched, and brings both arms to a stop
//! within the acceleration limit. A fault never clears inside the controller: after a fault the
//! arms do not move again until a new `Controller` is built (a restart).

/// Which arm a per-arm fault refers to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Arm {
    Camera,
    Grasp,
}

impl Arm {
    pub fn as_str(&self) -> &'static str {
        match self {
            Arm::Camera => "camera",
            Arm::Grasp => "grasp",
        }
    }
}

/// Why the controller stopped both arms.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// A measurement (joint position or velocity, force, time) was NaN or infinite.
    NonFiniteMeasurement,
    /// ‖f‖ exceeded `safety.force_limit` (stem protection).
    ForceLimit,
    /// No camera frame newer than `safety.frame_timeout`.
    FrameTimeout,
    /// A joint within `safety.joint_margin` of its limit while being driven towards it.
    JointLimit { arm: Arm, joint: u8 },
    /// The measurement time went backwards (older than the previous cycle).
    TimeBackwards,
    /// Two capsules (arm–arm, within one arm, or arm–cell) closer than
    /// `clearance.clearance_stop` (see [`crate::clearance`]).
    Clearance,
    /// More than `plausibility.max_rejected` readings in a row broke a plausibility rule
    /// (see [`crate::plausible`]): a broken sensor or link, or a corrupted stream.
    ImplausibleMeasurement,
}

impl Fault {
    /// A stable machine-readable name (used in telemetry, traces and summaries).
    pub fn as_str(&self) -> &'static str {
        match self {
            Fault::NonFiniteMeasurement => "non_finite_measurement",
            Fault::ForceLimit => "force_limit",
            Fault::FrameTimeout => "frame_timeout",
            Fault::JointLimit {
                arm: Arm::Camera, ..
            } => "joint_limit_camera",
            Fault::JointLimit {
                arm: Arm::Grasp, ..
            } => "joint_limit_grasp",
            Fault::TimeBackwards => "time_backwards",
            Fault::Clearance => "clearance",
            Fault::ImplausibleMeasurement => "implausible_measurement",
        }
    }
}

impl core::fmt::Display for Fault {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Fault::NonFiniteMeasurement => f.write_str("fault: non-finite measurement"),
            Fault::ForceLimit => f.write_str("fault: measured force above safety.force_limit"),
            Fault::FrameTimeout => {
                f.write_str("fault: no camera frame newer than safety.frame_timeout")
            }
            Fault::JointLimit { arm, joint } => write!(
                f,
                "fault: {} arm joint {} within safety.joint_margin of its limit and driven towards it",
                arm.as_str(),
                joint + 1
            ),
            Fault::TimeBackwards => f.write_str("fault: measurement time went backwards"),
            Fault::Clearance => {
                f.write_str("fault: two capsules closer than clearance.clearance_stop")
            }
            Fault::ImplausibleMeasurement => f.write_str(
                "fault: more than plausibility.max_rejected implausible readings in a row",
            ),
        }
    }
}

/// Joint-limit guard: the first joint `i` with `q_i ≥ q_max_i − margin` and `qd_i > 0`, or
/// `q_i ≤ q_min_i + margin` and `qd_i < 0`. Bounded work: 6 comparisons.
pub fn joint_limit_violation(
    q: &[f64; 6],
    qd: &[f64; 6],
    q_min: &[f64; 6],
    q_max: &[f64; 6],
    margin: f64,
) -> Option<u8> {
    for i in 0..6 {
        let towards_max = q[i] >= q_max[i] - margin && qd[i] > 0.0;
        let towards_min = q[i] <= q_min[i] + margin && qd[i] < 0.0;
        if towards_max || towards_min {
            return Some(i as u8);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_guard_fires_only_when_driven_towards_the_limit() {
        let lo = [-1.0; 6];
        let hi = [1.0; 6];
        let mut q = [0.0; 6];
        let mut qd = [0.0; 6];
        assert_eq!(joint_limit_violation(&q, &qd, &lo, &hi, 0.05), None);
        q[2] = 0.96;
        qd[2] = -0.1; // moving away: allowed
        assert_eq!(joint_limit_violation(&q, &qd, &lo, &hi, 0.05), None);
        qd[2] = 0.1;
        assert_eq!(joint_limit_violation(&q, &qd, &lo, &hi, 0.05), Some(2));
        q[2] = 0.0;
        q[4] = -0.97;
        qd[4] = -1e-9;
        assert_eq!(joint_limit_violation(&q, &qd, &lo, &hi, 0.05), Some(4));
    }

    #[test]
    fn names_are_distinct() {
        let all = [
            Fault::NonFiniteMeasurement,
            Fault::ForceLimit,
            Fault::FrameTimeout,
            Fault::JointLimit {
                arm: Arm::Camera,
                joint: 0,
            },
            Fault::JointLimit {
                arm: Arm::Grasp,
                joint: 0,
            },
            Fault::TimeBackwards,
            Fault::Clearance,
            Fault::ImplausibleMeasurement,
        ];
        for (i, a) in all.iter().enumerate() {
            for b in &all[i + 1..] {
                assert_ne!(a.as_str(), b.as_str());
            }
        }
    }
}
