//! Synthetic inputs for the benchmark and the verification tests: the frames of the four
//! benchmark cases and a kinematic closed loop (both arms integrate the commanded joint
//! velocities, frames arrive at 30 Hz).
//!
//! No law of the paper is here: the geometry is built from the core's forward kinematics (the
//! camera pose at the chosen joints) and seeded random points. Everything is deterministic for a
//! given seed (the core's SplitMix64 generator, no `std` randomness).

use precut_core::cloud::{Frame, FRAME_CAP, STEM_CAP};
use precut_core::config::Config;
use precut_core::kinematics::ArmKinematics;
use precut_core::splitmix::SplitMix64;
use precut_core::Vec3;

/// The paper's configuration (`fixtures/config/paper.json`), compiled in.
pub use crate::paper::CONFIG as PAPER_CONFIG;

/// The paper's configuration, parsed and validated.
pub fn paper_config() -> Config {
    match Config::from_json(PAPER_CONFIG.as_bytes()) {
        Ok(c) => c,
        // The fixture is part of the build and checked by the config tests.
        Err(e) => panic!("fixtures/config/paper.json does not load: {e}"),
    }
}

/// The lab mock-up capture (`fixtures/clouds/lab-mockup.ply`, made by
/// `host-driver/src/camera/mockup.rs`): 14,872 points, 232 of them stem, seen from
/// [`MOCKUP_P_C`] with the gripper at [`MOCKUP_P_G`].
pub const MOCKUP_PLY: &[u8] = include_bytes!("../../../fixtures/clouds/lab-mockup.ply");
/// Camera position of the mock-up capture [m] (fixtures/clouds/README.md).
pub const MOCKUP_P_C: [f64; 3] = [0.5, 0.16, 0.55];
/// Gripper position of the mock-up capture [m].
pub const MOCKUP_P_G: [f64; 3] = [0.56, 0.44, 0.36];

/// Camera frame rate of the D415 in the lab set-up [Hz].
pub const FPS: f64 = 30.0;

/// A small seeded generator ([`SplitMix64`]) with the draws of the synthetic inputs.
#[derive(Clone, Debug)]
pub struct Rng(SplitMix64);

impl Rng {
    /// A generator for `seed`.
    pub fn new(seed: u64) -> Self {
        Rng(SplitMix64(seed ^ 0x9E37_79B9_7F4A_7C15))
    }
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        self.0.uniform()
    }
    /// Uniform in [a, b).
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.unit()
    }
    /// Uniform in 0..n (n > 0).
    pub fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n.max(1)
    }
    /// A uniform direction on the unit sphere.
    pub fn direction(&mut self) -> Vec3 {
        let z = self.range(-1.0, 1.0);
        let phi = self.range(0.0, 2.0 * std::f64::consts::PI);
        let s = (1.0 - z * z).max(0.0).sqrt();
        Vec3::new(s * phi.cos(), s * phi.sin(), z)
    }
}

/// The benchmark cases.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Case {
    /// A frame with no point.
    Empty,
    /// The lab mock-up capture (fixtures/clouds/lab-mockup.ply), see [`Scene::mockup_capture`].
    Mockup,
    /// A full frame: FRAME_CAP points (a lab-like frame padded with background).
    Full,
    /// The adversarial frame: STEM_CAP stem points, every other point near a camera→stem ray
    /// and inside the obstacle sphere, see [`Scene::fill_adversarial`].
    Adversarial,
}

impl Case {
    /// Every case, in report order.
    pub const ALL: [Case; 4] = [Case::Empty, Case::Mockup, Case::Full, Case::Adversarial];
    /// The JSON name.
    pub fn as_str(&self) -> &'static str {
        match self {
            Case::Empty => "empty",
            Case::Mockup => "mockup",
            Case::Full => "full",
            Case::Adversarial => "adversarial",
        }
    }
}

/// The lab geometry the synthetic frames are built around: both arms' joints, the camera pose
/// they give, and a vertical stem `STEM_DISTANCE` in front of the camera.
#[derive(Clone, Debug)]
pub struct Scene {
    pub cfg: Config,
    pub kin_c: ArmKinematics,
    pub kin_g: ArmKinematics,
    /// Camera arm joints: the camera looks along +y at the stem [rad].
    pub q_c: [f64; 6],
    /// Grasping arm joints [rad].
    pub q_g: [f64; 6],
    /// Camera position and optical axis z_c at `q_c` [m].
    pub p_c: Vec3,
    pub z_c: Vec3,
    /// Gripper position the synthetic frames carry (1 cm below the stem) [m]; not FK(q_g).
    pub p_g: Vec3,
    /// Stem: bottom end (at the bunch, next to the gripper) and top end (at the branch: the
    /// stem base p_sb of eq. (2) is there) [m].
    pub stem_bottom: Vec3,
    pub stem_top: Vec3,
    /// Centre and radius of the bunch below the stem [m].
    pub bunch_c: Vec3,
    pub bunch_r: f64,
    /// The mock-up capture moved rigidly so that its camera sits at `p_c` (both cameras look
    /// along +y), and its gripper position moved alike.
    pub mockup: Vec<(Vec3, bool)>,
    pub mockup_p_g: Vec3,
}

/// Distance of the stem from the camera [m]: the ROI radius r of the paper (0.35 m), so that the
/// reaching phase ends at once and `step` runs the bimanual branch (the most work).
pub const STEM_DISTANCE: f64 = 0.35;
/// Stem length [m] (a 7 cm peduncle, clarifications' "Stem model").
pub const STEM_LENGTH: f64 = 0.07;
/// Obstacles of the adversarial frame lie within this of p_sb [m]: inside the obstacle sphere
/// r_o = l ≈ STEM_LENGTH with room for the estimate's noise.
pub const ADVERSARIAL_R_O: f64 = 0.06;

impl Scene {
    /// The scene of the paper's configuration.
    pub fn lab() -> Self {
        Self::new(paper_config())
    }

    /// The scene for `cfg`'s arm mounts.
    pub fn new(cfg: Config) -> Self {
        let kin_c = ArmKinematics::new(&cfg.arms.camera);
        let kin_g = ArmKinematics::new(&cfg.arms.grasp);
        let q_c = [-1.57, -1.9, 2.3, -0.4, 1.57, 0.0];
        // The grasping arm turned aside (gripper 0.35 m from the camera tool, every capsule of
        // the clearance monitor ≥ 0.1 m from every other): its pose changes no cost of a step.
        let q_g = [2.2, -1.9, 2.3, -0.4, 1.57, 0.0];
        let t_c = kin_c.fk(&q_c);
        let p_c = t_c.translation.vector;
        let z_c = t_c.rotation * Vec3::z();
        let centre = p_c + z_c * STEM_DISTANCE;
        let half = Vec3::new(0.0, 0.0, 0.5 * STEM_LENGTH);
        let stem_bottom = centre - half;
        let stem_top = centre + half;
        let bunch_r = 0.05;
        let bunch_c = stem_bottom - Vec3::new(0.0, 0.0, bunch_r + 0.005);
        // The gripper position the synthetic frames carry: holding the bunch, 1 cm below the
        // stem (the stem model tells top from bottom by it).
        let p_g = stem_bottom - Vec3::new(0.0, 0.0, 0.01);
        let cloud = match crate::camera::ply::parse(MOCKUP_PLY) {
            Ok(c) => c,
            Err(e) => panic!("fixtures/clouds/lab-mockup.ply does not parse: {e}"),
        };
        let shift = p_c - Vec3::from(MOCKUP_P_C);
        let mockup = cloud
            .points
            .iter()
            .map(|q| (Vec3::new(q.p[0], q.p[1], q.p[2]) + shift, q.is_stem))
            .collect();
        Scene {
            cfg,
            kin_c,
            kin_g,
            q_c,
            q_g,
            p_c,
            z_c,
            p_g,
            stem_bottom,
            stem_top,
            bunch_c,
            bunch_r,
            mockup,
            mockup_p_g: Vec3::from(MOCKUP_P_G) + shift,
        }
    }

    /// The initial ROI centre handed to `Controller::new`: the stem's top (base) end.
    pub fn p_r0(&self) -> Vec3 {
        self.stem_top
    }

    /// Starts a frame at `t_capture` [s] with the camera at `p_c` and the gripper at `p_g`.
    fn begin(&self, frame: &mut Frame, t_capture: f64, p_c: Vec3, p_g: Vec3) {
        if let Err(e) = frame.begin(t_capture, p_c, p_g, self.cfg.perception.stem_range) {
            panic!("synthetic frame header rejected: {e}");
        }
    }

    /// Fills `frame` for `case` at `t_capture`, camera at `p_c`, gripper at `p_g`. Points are
    /// fixed in the world {0} and do not depend on the poses (only the header does). The
    /// mock-up and full frames carry the mock-up capture's gripper position (moved with its
    /// points) instead of `p_g`: the stem model tells its top from its bottom by it.
    pub fn fill(&self, case: Case, frame: &mut Frame, t_capture: f64, p_c: Vec3, p_g: Vec3) {
        let p_g = match case {
            Case::Mockup | Case::Full => self.mockup_p_g + (p_c - self.p_c),
            _ => p_g,
        };
        self.begin(frame, t_capture, p_c, p_g);
        match case {
            Case::Empty => {}
            Case::Mockup => self.mockup_capture(frame),
            Case::Full => {
                self.mockup_capture(frame);
                let mut rng = Rng::new(7);
                while frame.len() < FRAME_CAP {
                    push(frame, self.background(&mut rng), false);
                }
            }
            Case::Adversarial => self.adversarial_points(frame, p_c),
        }
    }

    /// The frame of `case` at the scene's own poses.
    pub fn frame(&self, case: Case, t_capture: f64) -> Box<Frame> {
        let mut f = Box::new(Frame::new());
        self.fill(case, &mut f, t_capture, self.p_c, self.p_g);
        f
    }

    /// A point of the background: the vine row 0.6–0.9 m behind the stem, ±0.6 m wide.
    fn background(&self, rng: &mut Rng) -> Vec3 {
        let c = self.stem_bottom;
        Vec3::new(
            c.x + rng.range(-0.6, 0.6),
            c.y + rng.range(0.6, 0.9),
            c.z + rng.range(-0.4, 0.4),
        )
    }

    /// The mock-up capture (fixtures/clouds/lab-mockup.ply), moved to this scene's camera.
    pub fn mockup_capture(&self, frame: &mut Frame) {
        for &(p, is_stem) in &self.mockup {
            push(frame, p, is_stem);
        }
    }

    /// A synthetic lab-like frame (≈ 14,000 points): a slightly bent stem of ≈ 220 points with noise,
    /// the bunch (≈ 3,000 points on its camera side), two leaves near the stem (one partly
    /// in front of it), and ≈ 9,000 background points. `salt` varies the noise.
    pub fn mockup_points(&self, frame: &mut Frame, salt: u64) {
        let mut rng = Rng::new(1 + salt);
        // Stem: two segments meeting at a 10° bend, 5 mm diameter.
        let n_stem = 220;
        let mid = 0.5 * (self.stem_bottom + self.stem_top) + Vec3::new(0.004, 0.0, 0.0);
        for i in 0..n_stem {
            let s = i as f64 / (n_stem - 1) as f64;
            let axis = if s < 0.5 {
                self.stem_bottom + (mid - self.stem_bottom) * (2.0 * s)
            } else {
                mid + (self.stem_top - mid) * (2.0 * s - 1.0)
            };
            let noise = Vec3::new(
                rng.range(-0.0025, 0.0025),
                rng.range(-0.0025, 0.0),
                rng.range(-0.001, 0.001),
            );
            push(frame, axis + noise, true);
        }
        // Bunch: the camera-facing half of a ball of berries.
        for _ in 0..3000 {
            let mut d = rng.direction();
            if d.dot(&self.z_c) > 0.0 {
                d = -d;
            }
            let r = self.bunch_r * rng.range(0.85, 1.0);
            push(frame, self.bunch_c + d * r, false);
        }
        // Leaves: discs of 4 cm radius, one 2 cm in front of the stem, off to the side.
        let leaves = [
            (self.stem_top + Vec3::new(0.035, -0.02, 0.0), 0.04),
            (self.stem_bottom + Vec3::new(-0.05, 0.03, 0.01), 0.04),
        ];
        for (c, r) in leaves {
            for _ in 0..1000 {
                let a = rng.range(0.0, 2.0 * std::f64::consts::PI);
                let rho = r * rng.unit().sqrt();
                push(
                    frame,
                    c + Vec3::new(rho * a.cos(), rng.range(-0.001, 0.001), rho * a.sin()),
                    false,
                );
            }
        }
        for _ in 0..9000 {
            push(frame, self.background(&mut rng), false);
        }
    }

    /// The adversarial frame for a camera at `p_c`: STEM_CAP stem points along the stem, and
    /// FRAME_CAP − STEM_CAP obstacles, each within d_a of the segment from the camera to a
    /// random stem point (so it can pair with many pivots in the unveiling index) and within
    /// `ADVERSARIAL_R_O` of the stem's top end p_sb (inside the obstacle sphere r_o = l, so the
    /// free-space search maps every one of them to a Fibonacci sample).
    pub fn adversarial_points(&self, frame: &mut Frame, p_c: Vec3) {
        let mut rng = Rng::new(3);
        let mut stem = Vec::with_capacity(STEM_CAP);
        for i in 0..STEM_CAP {
            let s = i as f64 / (STEM_CAP - 1) as f64;
            let p = self.stem_bottom
                + (self.stem_top - self.stem_bottom) * s
                + Vec3::new(rng.range(-0.002, 0.002), 0.0, 0.0);
            push(frame, p, true);
            stem.push(p);
        }
        let d_a = self.cfg.camera_arm.d_a;
        let r_o = ADVERSARIAL_R_O;
        let mut n = 0usize;
        while frame.len() < FRAME_CAP && n < 50 * FRAME_CAP {
            n += 1;
            let p_s = stem[rng.below(stem.len() as u64) as usize];
            // Along the ray, in the last r_o before the stem point (inside the obstacle sphere).
            let ray = p_s - p_c;
            let len = ray.norm();
            let lambda = 1.0 - rng.range(0.05, 0.95) * r_o / len;
            let off = rng.direction() * (d_a * rng.unit());
            let p = p_c + ray * lambda + off;
            if (p - self.stem_top).norm() <= r_o {
                push(frame, p, false);
            }
        }
    }
}

/// Pushes a point the generator made; the synthetic scenes are built to fit.
fn push(frame: &mut Frame, p: Vec3, is_stem: bool) {
    // A refusal (capacity, range) is acceptable here: the frame simply holds fewer points;
    // the benchmark reports the counts it used.
    let _ = frame.push(p, is_stem);
}

/// Both arms integrated kinematically: `q += q̇·dt` with the commanded q̇ (speedj without
/// tracking error), the measured q̇ the commanded one.
#[derive(Clone, Debug)]
pub struct KinematicArms {
    pub q_c: [f64; 6],
    pub qd_c: [f64; 6],
    pub q_g: [f64; 6],
    pub qd_g: [f64; 6],
}

impl KinematicArms {
    /// At rest at the scene's joints.
    pub fn at(scene: &Scene) -> Self {
        KinematicArms {
            q_c: scene.q_c,
            qd_c: [0.0; 6],
            q_g: scene.q_g,
            qd_g: [0.0; 6],
        }
    }
    /// Applies one command for `dt` [s].
    pub fn apply(&mut self, qd_c: &[f64; 6], qd_g: &[f64; 6], dt: f64) {
        for i in 0..6 {
            self.q_c[i] += qd_c[i] * dt;
            self.q_g[i] += qd_g[i] * dt;
        }
        self.qd_c = *qd_c;
        self.qd_g = *qd_g;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rng_is_deterministic_and_uniformish() {
        let mut a = Rng::new(5);
        let mut b = Rng::new(5);
        let mut sum = 0.0;
        for _ in 0..10_000 {
            let x = a.unit();
            assert_eq!(x.to_bits(), b.unit().to_bits());
            assert!((0.0..1.0).contains(&x));
            sum += x;
        }
        assert!((sum / 10_000.0 - 0.5).abs() < 0.02);
    }

    #[test]
    fn case_frames_have_the_promised_sizes() {
        let s = Scene::lab();
        // The camera looks at the stem.
        let to_stem = (s.stem_bottom - s.p_c).normalize();
        assert!(to_stem.dot(&s.z_c) > 0.99);
        assert_eq!(s.frame(Case::Empty, 0.0).len(), 0);
        let m = s.frame(Case::Mockup, 0.0);
        assert_eq!((m.len(), m.stem().len()), (14_872, 232));
        let f = s.frame(Case::Full, 0.0);
        assert_eq!(f.len(), FRAME_CAP);
        let a = s.frame(Case::Adversarial, 0.0);
        assert_eq!(a.stem().len(), STEM_CAP);
        assert_eq!(a.len(), FRAME_CAP);
        // Every obstacle is within d_a of some camera→stem segment and inside r_o of the base.
        let d_a = s.cfg.camera_arm.d_a;
        for p in a.rest().iter().step_by(97) {
            assert!((p - s.stem_top).norm() <= ADVERSARIAL_R_O + 1e-12);
            let near = a.stem().iter().any(|q| {
                let ab = q - s.p_c;
                let t = ((p - s.p_c).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
                (s.p_c + ab * t - p).norm() <= d_a + 1e-12
            });
            assert!(near);
        }
    }
}
