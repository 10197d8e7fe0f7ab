//! The bunch, its stem, the tared force sensor, and the wind.
//!
//! - The bunch is rigid and moves with the gripper's frame {G}; its top (where the stem joins
//!   it) is the origin of {G}.
//! - The stem is hinged at its base on the branch. While the distance d from the base to the
//!   bunch top is below the stem's length L it is slack (no force; drawn as two equal segments
//!   bowing towards `bend_dir`). Above L it pulls back elastically: tension
//!   T = max(0, k (d − L) + c ḋ). Above `tear_force` it tears: the run fails.
//! - The sensor reads the force the gripper applies to the crop, f = T u with u the unit vector
//!   from the stem base to the bunch top (tared: the crop's weight is not in it), plus seeded
//!   noise per axis. Campaign perturbations (issue 10): a constant bias (a tare taken under a
//!   load, or drift) and extra noise from its own stream ([`ForceSensor::with_errors`]); the
//!   stem's stiffness and tear force are the scene's, scaled by the campaign before the run.
//! - Wind sways each leaf about its petiole.

use crate::sim::rng::{self, Gauss, Stream};
use crate::sim::scene::{Bunch, Leaf, Stem, Wind};
use nalgebra::{Isometry3, Rotation3, Unit};
use precut_core::Vec3;

/// The stem's mechanical state after one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StemState {
    /// Distance base → bunch top [m].
    pub d: f64,
    /// Tension [N] (0 while slack).
    pub tension: f64,
    /// The force the gripper applies to the crop, world frame, noise-free [N].
    pub f: Vec3,
    /// The stem has torn (at this step or before).
    pub torn: bool,
}

/// The stem and the bunch it carries.
#[derive(Clone, Debug)]
pub struct Crop {
    pub stem: Stem,
    base: Vec3,
    bend: Vec3,
    /// Berries in {G}: (center [m], radius [m]).
    berries_g: Vec<(Vec3, f64)>,
    d_prev: Option<f64>,
    /// Largest tension seen [N].
    pub max_tension: f64,
    pub torn: bool,
}

fn v3(a: &[f64; 3]) -> Vec3 {
    Vec3::new(a[0], a[1], a[2])
}

impl Crop {
    /// Builds the stem and lays out the berries with the scene's layout seed.
    pub fn new(stem: &Stem, bunch: &Bunch) -> Self {
        let mut g = Gauss::new(rng::stream(bunch.layout_seed, Stream::Berries, 0));
        let mut berries_g = Vec::with_capacity(bunch.berries as usize);
        // Berries fill a cone-like volume along +y_g: radius shrinks from top_radius at the top
        // to 0.35 top_radius at the bottom; the first berry sits right below the stem.
        for i in 0..bunch.berries {
            let s = if i == 0 { 0.0 } else { g.uniform() };
            let y = bunch.rachis
                + bunch.berry_radius
                + s * (bunch.length - bunch.rachis - 2.0 * bunch.berry_radius);
            let rad_here = bunch.top_radius * (1.0 - 0.65 * s) - bunch.berry_radius;
            let rho = if i == 0 {
                0.0
            } else {
                rad_here.max(0.0) * libm::sqrt(g.uniform())
            };
            let phi = 2.0 * core::f64::consts::PI * g.uniform();
            berries_g.push((
                Vec3::new(rho * libm::cos(phi), y, rho * libm::sin(phi)),
                bunch.berry_radius,
            ));
        }
        Crop {
            stem: stem.clone(),
            base: v3(&stem.base),
            bend: v3(&stem.bend_dir).normalize(),
            berries_g,
            d_prev: None,
            max_tension: 0.0,
            torn: false,
        }
    }

    /// Stem base [m].
    pub fn base(&self) -> Vec3 {
        self.base
    }

    /// Advances the stem by `dt` [s] with the bunch top at `p_top` [m].
    pub fn step(&mut self, p_top: Vec3, dt: f64) -> StemState {
        let r = p_top - self.base;
        let d = r.norm();
        let d_dot = match self.d_prev {
            Some(p) if dt > 0.0 => (d - p) / dt,
            _ => 0.0,
        };
        self.d_prev = Some(d);
        let stretch = d - self.stem.length;
        let tension = if self.torn || stretch <= 0.0 || d < 1e-9 {
            0.0
        } else {
            (self.stem.stiffness * stretch + self.stem.damping * d_dot).max(0.0)
        };
        if tension > self.stem.tear_force {
            self.torn = true;
        }
        self.max_tension = self.max_tension.max(tension);
        let f = if tension > 0.0 {
            r * (tension / d)
        } else {
            Vec3::zeros()
        };
        StemState {
            d,
            tension: if self.torn { 0.0 } else { tension },
            f: if self.torn { Vec3::zeros() } else { f },
            torn: self.torn,
        }
    }

    /// The stem's two segments (base → knee → bunch top) for drawing; a torn stem hangs from
    /// the bunch only (its upper half stays on the branch).
    pub fn segments(&self, p_top: Vec3) -> [(Vec3, Vec3); 2] {
        let r = p_top - self.base;
        let d = r.norm();
        let half = 0.5 * self.stem.length;
        let mid = self.base + 0.5 * r;
        let knee = if d < self.stem.length && d > 1e-9 {
            let u = r / d;
            let mut w = self.bend - u * u.dot(&self.bend);
            if w.norm() < 1e-9 {
                w = u.cross(&Vec3::x()).normalize();
                if !w.iter().all(|x| x.is_finite()) {
                    w = u.cross(&Vec3::y()).normalize();
                }
            } else {
                w = w.normalize();
            }
            let h = libm::sqrt((half * half - 0.25 * d * d).max(0.0));
            mid + w * h
        } else {
            mid
        };
        if self.torn {
            let down = (p_top - knee).normalize() * (0.5 * half);
            [(self.base, self.base - down), (p_top - down, p_top)]
        } else {
            [(self.base, knee), (knee, p_top)]
        }
    }

    /// Berries in the world with the gripper frame at `pose_g`.
    pub fn berries(&self, pose_g: &Isometry3<f64>) -> impl Iterator<Item = (Vec3, f64)> + '_ {
        let pose = *pose_g;
        self.berries_g
            .iter()
            .map(move |(c, r)| (pose.transform_point(&(*c).into()).coords, *r))
    }
}

/// The tared force sensor.
#[derive(Clone, Debug)]
pub struct ForceSensor {
    noise_n: f64,
    g: Gauss,
    /// Constant error of the tared reading, world frame [N] (`None`: none).
    bias: Option<Vec3>,
    /// Extra σ per axis [N] and its own stream (`None`: none).
    extra: Option<(f64, Gauss)>,
    /// Hardware profile (issue 14): the reading's first-order response to the true force
    /// (gain per sample, state), and the post-tare bias with its drift (direction, bias [N],
    /// drift per sample [N]).
    response: Option<(f64, Option<Vec3>)>,
    drift: Option<(Vec3, f64, f64)>,
}

impl ForceSensor {
    pub fn new(noise_n: f64, seed: u64) -> Self {
        ForceSensor {
            noise_n,
            g: Gauss::new(rng::stream(seed, Stream::Force, 0)),
            bias: None,
            extra: None,
            response: None,
            drift: None,
        }
    }

    /// The hardware profile's sensor (issue 14): the reading follows the true force through
    /// a first-order lag of `bandwidth_hz` (None: at once) sampled every `dt` [s], and carries
    /// a bias of `bias_n` [N] along a direction drawn from the run's `seed` that grows by
    /// `drift_n_per_s` [N/s]. Zero/None values change nothing, bit for bit.
    pub fn with_profile(
        mut self,
        bandwidth_hz: Option<f64>,
        bias_n: f64,
        drift_n_per_s: f64,
        dt: f64,
        seed: u64,
    ) -> Self {
        self.response = bandwidth_hz.map(|b| {
            let tau = 1.0 / (2.0 * core::f64::consts::PI * b);
            (1.0 - libm::exp(-dt / tau), None)
        });
        if bias_n != 0.0 || drift_n_per_s != 0.0 {
            let mut g = Gauss::new(rng::stream(seed, Stream::ForceBias, 0));
            let mut d = Vec3::new(g.sample(), g.sample(), g.sample());
            if d.norm() < 1e-9 {
                d = Vec3::z();
            }
            self.drift = Some((d.normalize(), bias_n, drift_n_per_s * dt));
        }
        self
    }

    /// A worse sensor: every reading is off by `bias` [N] (world frame: the tare was taken
    /// under a load, or the sensor drifted) and carries extra independent noise of σ =
    /// `extra_noise_n` per axis [N] from its own stream, on top of the model's (the variances
    /// add). Zero values change nothing, bit for bit.
    pub fn with_errors(mut self, bias: [f64; 3], extra_noise_n: f64, seed: u64) -> Self {
        self.bias = (bias != [0.0; 3]).then(|| Vec3::new(bias[0], bias[1], bias[2]));
        self.extra = (extra_noise_n > 0.0).then(|| {
            (
                extra_noise_n,
                Gauss::new(rng::stream(seed, Stream::ForceNoiseExtra, 0)),
            )
        });
        self
    }

    /// One reading of the true force `f` [N].
    pub fn read(&mut self, f: Vec3) -> Vec3 {
        let f = match self.response.as_mut() {
            Some((a, y)) => {
                let v = match *y {
                    None => f,
                    Some(p) => p + (f - p) * *a,
                };
                *y = Some(v);
                v
            }
            None => f,
        };
        if let Some((d, b, step)) = self.drift.as_mut() {
            let now = *d * *b;
            *b += *step;
            return self.read_noisy(f) + now;
        }
        self.read_noisy(f)
    }

    fn read_noisy(&mut self, f: Vec3) -> Vec3 {
        let n = self.noise_n;
        let mut r = f + Vec3::new(
            n * self.g.sample(),
            n * self.g.sample(),
            n * self.g.sample(),
        );
        if let Some((s, g)) = self.extra.as_mut() {
            r += Vec3::new(*s * g.sample(), *s * g.sample(), *s * g.sample());
        }
        if let Some(b) = self.bias {
            r += b;
        }
        r
    }
}

/// Wind: per-leaf phases drawn once from the run's seed.
#[derive(Clone, Debug)]
pub struct WindField {
    wind: Option<Wind>,
    axis: Vec3,
    phases: Vec<(f64, f64)>,
}

impl WindField {
    pub fn new(wind: Option<&Wind>, n_leaves: usize, seed: u64) -> Self {
        let mut g = Gauss::new(rng::stream(seed, Stream::Wind, 0));
        let two_pi = 2.0 * core::f64::consts::PI;
        let phases = (0..n_leaves)
            .map(|_| (two_pi * g.uniform(), two_pi * g.uniform()))
            .collect();
        let axis = match wind {
            Some(w) => {
                let d = v3(&w.direction);
                let a = Vec3::z().cross(&d);
                if a.norm() > 1e-9 {
                    a.normalize()
                } else {
                    Vec3::x()
                }
            }
            None => Vec3::x(),
        };
        WindField {
            wind: wind.cloned(),
            axis,
            phases,
        }
    }

    /// The sway angle of leaf `i` at time `t` [rad].
    pub fn angle(&self, i: usize, t: f64) -> f64 {
        let (Some(w), Some((p1, p2))) = (&self.wind, self.phases.get(i)) else {
            return 0.0;
        };
        let om = 2.0 * core::f64::consts::PI * w.frequency_hz;
        w.amplitude_rad * (0.7 * libm::sin(om * t + p1) + 0.3 * libm::sin(2.3 * om * t + p2))
    }

    /// Leaf `i` at time `t`: (center, unit normal).
    pub fn leaf(&self, i: usize, leaf: &Leaf, t: f64) -> (Vec3, Vec3) {
        let a = self.angle(i, t);
        let n = v3(&leaf.normal).normalize();
        let c = v3(&leaf.center);
        if a == 0.0 {
            return (c, n);
        }
        let rot = Rotation3::from_axis_angle(&Unit::new_normalize(self.axis), a);
        let p = v3(&leaf.petiole);
        (p + rot * (c - p), rot * n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stem() -> Stem {
        Stem {
            base: [0.0, 0.0, 1.0],
            length: 0.07,
            radius: 0.003,
            bend_dir: [1.0, 0.0, 0.0],
            stiffness: 500.0,
            damping: 2.0,
            tear_force: 12.0,
        }
    }

    fn bunch() -> Bunch {
        Bunch {
            berries: 30,
            berry_radius: 0.009,
            length: 0.15,
            rachis: 0.0,
            top_radius: 0.05,
            layout_seed: 3,
        }
    }

    #[test]
    fn slack_stem_has_no_force_and_segments_of_half_length() {
        let mut c = Crop::new(&stem(), &bunch());
        let top = Vec3::new(0.0, 0.0, 1.0 - 0.05);
        let s = c.step(top, 0.002);
        assert_eq!(s.tension, 0.0);
        assert_eq!(s.f, Vec3::zeros());
        let [a, b] = c.segments(top);
        assert!(((a.1 - a.0).norm() - 0.035).abs() < 1e-12);
        assert!(((b.1 - b.0).norm() - 0.035).abs() < 1e-12);
        assert!(a.1.x > 0.0, "bows towards bend_dir");
    }

    #[test]
    fn stretched_stem_pulls_back_and_the_sensor_reads_the_gripper_force() {
        let mut c = Crop::new(&stem(), &bunch());
        let top = Vec3::new(0.0, 0.0, 1.0 - 0.076);
        c.step(top, 0.002);
        let s = c.step(top, 0.002); // ḋ = 0 now
        assert!((s.tension - 500.0 * 0.006).abs() < 1e-9);
        // The gripper pulls the crop away from the base: f points down here.
        assert!((s.f - Vec3::new(0.0, 0.0, -3.0)).norm() < 1e-9);
        // Damping adds while stretching.
        let s2 = c.step(Vec3::new(0.0, 0.0, 1.0 - 0.077), 0.002);
        assert!((s2.tension - (500.0 * 0.007 + 2.0 * 0.5)).abs() < 1e-9);
    }

    #[test]
    fn stem_tears_above_the_tear_force_and_stays_torn() {
        let mut c = Crop::new(&stem(), &bunch());
        c.step(Vec3::new(0.0, 0.0, 1.0 - 0.07), 0.002);
        let s = c.step(Vec3::new(0.0, 0.0, 1.0 - 0.1), 0.002);
        assert!(s.torn);
        assert_eq!(s.tension, 0.0);
        assert!(c.max_tension > 12.0);
        let s = c.step(Vec3::new(0.0, 0.0, 1.0 - 0.07), 0.002);
        assert!(s.torn);
    }

    #[test]
    fn berries_follow_the_gripper_and_layout_is_seeded() {
        let c1 = Crop::new(&stem(), &bunch());
        let c2 = Crop::new(&stem(), &bunch());
        let id = Isometry3::identity();
        let a: Vec<_> = c1.berries(&id).collect();
        let b: Vec<_> = c2.berries(&id).collect();
        assert_eq!(a, b);
        assert_eq!(a.len(), 30);
        assert!(a.iter().all(|(p, _)| p.y > 0.0 && p.y < 0.15));
        let moved = Isometry3::translation(1.0, 2.0, 3.0);
        let m: Vec<_> = c1.berries(&moved).collect();
        assert!((m[5].0 - a[5].0 - Vec3::new(1.0, 2.0, 3.0)).norm() < 1e-12);
    }

    #[test]
    fn force_bias_shifts_the_tared_reading_by_the_bias_and_extra_noise_adds_variance() {
        let f = Vec3::new(0.3, -1.0, 2.0);
        let bias = [0.5, -0.25, 1.0];
        let mut plain = ForceSensor::new(0.02, 9);
        let mut zero = ForceSensor::new(0.02, 9).with_errors([0.0; 3], 0.0, 9);
        let mut biased = ForceSensor::new(0.02, 9).with_errors(bias, 0.0, 9);
        let mut noisy = ForceSensor::new(0.02, 9).with_errors([0.0; 3], 0.3, 9);
        let n = 20_000;
        let mut s2 = 0.0;
        for _ in 0..n {
            let a = plain.read(f);
            assert_eq!(a, zero.read(f), "no error, same bits");
            let b = biased.read(f);
            assert!((b - a - Vec3::new(bias[0], bias[1], bias[2])).norm() < 1e-12);
            s2 += (noisy.read(f) - f).norm_squared() / 3.0;
        }
        let var = s2 / n as f64;
        let want = 0.02f64.powi(2) + 0.3f64.powi(2);
        assert!((var / want - 1.0).abs() < 0.03, "variance {var} vs {want}");
    }

    #[test]
    fn wind_sways_leaves_about_their_petiole_and_still_air_does_not() {
        let leaf = Leaf {
            center: [0.0, 0.0, 0.9],
            normal: [1.0, 0.0, 0.0],
            radius: 0.05,
            petiole: [0.0, 0.0, 1.0],
        };
        let still = WindField::new(None, 1, 1);
        assert_eq!(still.leaf(0, &leaf, 3.0).0, Vec3::new(0.0, 0.0, 0.9));
        let w = Wind {
            amplitude_rad: 0.2,
            frequency_hz: 0.5,
            direction: [1.0, 0.0, 0.0],
        };
        let f = WindField::new(Some(&w), 1, 1);
        let mut moved = false;
        for k in 0..50 {
            let (c, n) = f.leaf(0, &leaf, k as f64 * 0.1);
            assert!(((c - Vec3::new(0.0, 0.0, 1.0)).norm() - 0.1).abs() < 1e-12);
            assert!((n.norm() - 1.0).abs() < 1e-12);
            assert!(f.angle(0, k as f64 * 0.1).abs() <= 0.2 + 1e-12);
            moved |= (c - Vec3::new(0.0, 0.0, 0.9)).norm() > 1e-3;
        }
        assert!(moved);
    }
}
