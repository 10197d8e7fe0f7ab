//! The force channel around eq. (14): what turns a real sensor's reading into the `f` that the
//! paper's law and the pre-cut criterion use. The laws stay as they are; this module only
//! decides which force they see and when the force part of the pre-cut state counts as held.
//!
//! A UR5e's wrist sensor reads newtons of noise per axis and a bias left after the tare (see
//! `docs/hardware.md`). Three pieces, each O(1) per cycle and allocation-free:
//!
//! 1. **Re-tare in the reach phase** ([`Tare`]). Before the bimanual phase the grasping arm
//!    holds still and the crop hangs on a slack stem, so the true force is the tared zero
//!    (clarifications, "Grasping arm"). The channel averages the reading over the reach phase
//!    (first-order average, time constant `tare_tau`) and, at the bimanual start, subtracts
//!    that average from every later reading — but only when the perceived geometry says the
//!    stem is slack (chord ‖p_g − p_sb‖ shorter than the perceived stem length l by more than
//!    `stretch_tolerance`) and the reach phase lasted at least `tare_min_s`. Otherwise nothing
//!    is subtracted and [`TareStatus`] says why. A bias that changes after the bimanual start
//!    (drift) cannot be seen by any sensor at hand: that is a named limit (`docs/hardware.md`).
//! 2. **Low-pass filter** ([`LowPass`]) of the re-tared force before eq. (14): first order,
//!    time constant `filter_tau`; its delay is `filter_tau` for slow signals (phase lag
//!    ≈ ω·τ). It only smooths the command; the pre-cut decision uses the raw samples (3.).
//! 3. **Windowed pre-cut statistic** ([`ForceWindow`]): while the other pre-cut tolerances
//!    hold, the unfiltered re-tared n_cᵀf is accumulated over windows of `window` seconds
//!    (Welford's mean and spread). At the end of a window the force part of the pre-cut
//!    state holds when |mean − f_d| + `k_sigma`·s/√n < `tol_force` — noise cannot fake it,
//!    because the standard error s/√n enters the test — and the force is plausible against
//!    the stem's stretch: a stem that the perception shows slack (chord < l −
//!    `stretch_tolerance`) cannot pull, so a mean pull above `tol_force` on a slack stem is a
//!    sensor error and the window fails with [`WindowVerdict::Implausible`]. A failed window
//!    starts the next one; the controller keeps working and never declares pre-cut on it.

use crate::config::ForceChannel as Cfg;
use crate::Vec3;

/// Why the re-tare did or did not take effect at the bimanual start.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum TareStatus {
    /// Still in the reach phase (or no bimanual start yet).
    #[default]
    Pending,
    /// The reach-phase average was subtracted.
    Applied,
    /// Disabled by the configuration (`tare_min_s` = 0).
    Disabled,
    /// The reach phase was shorter than `tare_min_s`.
    TooShort,
    /// The perceived stem was not slack at the bimanual start (or its geometry unknown): the
    /// true force need not be zero, so the average is not a bias.
    StemNotSlack,
}

impl TareStatus {
    pub fn as_str(&self) -> &'static str {
        match self {
            TareStatus::Pending => "pending",
            TareStatus::Applied => "applied",
            TareStatus::Disabled => "disabled",
            TareStatus::TooShort => "reach_too_short",
            TareStatus::StemNotSlack => "stem_not_slack",
        }
    }
}

/// First-order average of the reach-phase reading and the offset it yields.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Tare {
    avg: Vec3,
    time: f64,
    offset: Vec3,
    status: TareStatus,
}

/// One first-order step y ← y + a (x − y), a = dt/(τ + dt) (a = 1 for τ = 0), exact for a
/// constant input and stable for every dt ≥ 0. O(1).
fn lp_gain(dt: f64, tau: f64) -> f64 {
    if !(dt.is_finite() && dt > 0.0) {
        return 0.0;
    }
    if !(tau.is_finite() && tau > 0.0) {
        return 1.0;
    }
    dt / (tau + dt)
}

impl Tare {
    /// Feeds one reach-phase reading `f` [N] of a cycle of `dt` [s]. Non-finite input is
    /// ignored. O(1).
    pub fn observe(&mut self, f: Vec3, dt: f64, c: &Cfg) {
        if !(f.iter().all(|x| x.is_finite()) && dt.is_finite() && dt > 0.0) {
            return;
        }
        let a = if self.time <= 0.0 {
            1.0
        } else {
            lp_gain(dt, c.tare_tau)
        };
        self.avg += (f - self.avg) * a;
        self.time += dt;
    }

    /// At the bimanual start: subtract the average when the stem is perceived slack. `chord` =
    /// ‖p_g − p_sb‖ and `l` the perceived stem length [m] (None: unknown). O(1).
    pub fn decide(&mut self, chord: Option<f64>, l: Option<f64>, c: &Cfg) -> TareStatus {
        self.offset = Vec3::zeros();
        self.status = if c.tare_min_s <= 0.0 {
            TareStatus::Disabled
        } else if self.time < c.tare_min_s {
            TareStatus::TooShort
        } else {
            match (chord, l) {
                (Some(d), Some(l)) if d < l - c.stretch_tolerance => {
                    self.offset = self.avg;
                    TareStatus::Applied
                }
                _ => TareStatus::StemNotSlack,
            }
        };
        self.status
    }

    /// The reading with the offset removed [N].
    pub fn apply(&self, f: Vec3) -> Vec3 {
        f - self.offset
    }

    /// The subtracted offset [N] (zero unless applied).
    pub fn offset(&self) -> Vec3 {
        self.offset
    }

    pub fn status(&self) -> TareStatus {
        self.status
    }
}

/// First-order low-pass of a 3-vector; its delay for slow signals is τ. O(1).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct LowPass {
    y: Option<Vec3>,
}

impl LowPass {
    /// Feeds `x`; returns the filtered value. The first sample initialises the state; a
    /// non-finite sample is not taken in. O(1).
    pub fn update(&mut self, x: Vec3, dt: f64, tau: f64) -> Vec3 {
        if !x.iter().all(|v| v.is_finite()) {
            return self.y.unwrap_or_else(Vec3::zeros);
        }
        let y = match self.y {
            None => x,
            Some(y) => y + (x - y) * lp_gain(dt, tau),
        };
        self.y = Some(y);
        y
    }
    pub fn reset(&mut self) {
        self.y = None;
    }
}

/// What the latest window of the force statistic said.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum WindowVerdict {
    /// No window completed yet (or the other tolerances broke it).
    #[default]
    Pending,
    /// |mean − f_d| + k·s/√n < tol_force and plausible.
    Held,
    /// The mean is off f_d by more than the tolerance allows.
    OffTarget,
    /// The standard error alone uses up the tolerance: the noise hides the force.
    TooNoisy,
    /// A pull on a stem that the perception shows slack: the force is not believed.
    Implausible,
}

impl WindowVerdict {
    pub fn as_str(&self) -> &'static str {
        match self {
            WindowVerdict::Pending => "pending",
            WindowVerdict::Held => "held",
            WindowVerdict::OffTarget => "off_target",
            WindowVerdict::TooNoisy => "too_noisy",
            WindowVerdict::Implausible => "implausible",
        }
    }
}

/// The statistic of one completed window.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct WindowStats {
    /// Mean of n_cᵀf over the window [N].
    pub mean: f64,
    /// Sample standard deviation [N].
    pub spread: f64,
    /// Samples.
    pub n: u32,
    /// Perceived stretch ‖p_g − p_sb‖ − l at the window's end [m].
    pub stretch: f64,
}

/// Windows of the pre-cut force statistic (Welford accumulation). O(1) per sample.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ForceWindow {
    start: Option<f64>,
    n: u32,
    mean: f64,
    m2: f64,
    verdict: WindowVerdict,
    last: WindowStats,
}

impl ForceWindow {
    /// Drops the running window (the other tolerances broke, or a new phase).
    pub fn reset(&mut self) {
        self.start = None;
        self.n = 0;
        self.mean = 0.0;
        self.m2 = 0.0;
        self.verdict = WindowVerdict::Pending;
    }

    /// Adds the sample `x` = n_cᵀf [N] at time `t` [s]; when the window of `c.window` seconds
    /// is complete, judges it against `f_d`, `tol_force` and the perceived `stretch` [m]
    /// (None: unknown, not checked) and starts the next one. Returns true on the cycle a
    /// window is judged [`WindowVerdict::Held`]. A non-finite sample breaks the window. O(1).
    pub fn update(
        &mut self,
        x: f64,
        t: f64,
        f_d: f64,
        tol_force: f64,
        stretch: Option<f64>,
        c: &Cfg,
    ) -> bool {
        if !(x.is_finite() && t.is_finite()) {
            self.reset();
            return false;
        }
        let start = *self.start.get_or_insert(t);
        self.n = self.n.saturating_add(1);
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
        if t - start < c.window {
            return false;
        }
        let n = self.n as f64;
        let spread = if self.n > 1 {
            libm::sqrt((self.m2 / (n - 1.0)).max(0.0))
        } else {
            0.0
        };
        let sem = spread / libm::sqrt(n);
        let s = stretch.unwrap_or(0.0);
        let slack = stretch.is_some_and(|s| s < -c.stretch_tolerance);
        let verdict = if slack && self.mean > tol_force {
            WindowVerdict::Implausible
        } else if c.k_sigma * sem >= tol_force {
            WindowVerdict::TooNoisy
        } else if libm::fabs(self.mean - f_d) + c.k_sigma * sem < tol_force {
            WindowVerdict::Held
        } else {
            WindowVerdict::OffTarget
        };
        self.last = WindowStats {
            mean: self.mean,
            spread,
            n: self.n,
            stretch: s,
        };
        self.reset();
        self.verdict = verdict;
        verdict == WindowVerdict::Held
    }

    /// The verdict of the latest completed window.
    pub fn verdict(&self) -> WindowVerdict {
        self.verdict
    }

    /// The statistic of the latest completed window.
    pub fn last(&self) -> WindowStats {
        self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reach::tests::Rng;

    const C: Cfg = Cfg {
        filter_tau: 0.05,
        tare_tau: 1.0,
        tare_min_s: 0.5,
        window: 2.0,
        k_sigma: 2.0,
        stretch_tolerance: 0.003,
    };

    fn gauss(rng: &mut Rng) -> f64 {
        // Sum of 12 uniforms − 6: unit variance, enough for these tests.
        (0..12).map(|_| rng.range(0.0, 1.0)).sum::<f64>() - 6.0
    }

    #[test]
    fn tare_removes_a_constant_bias_only_on_a_slack_stem() {
        let bias = Vec3::new(1.5, -2.0, 3.0);
        let mut rng = Rng(0xF0_0001);
        let mut t = Tare::default();
        for _ in 0..5000 {
            let n = Vec3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * 1.2;
            t.observe(bias + n, 0.002, &C);
        }
        assert_eq!(t.decide(Some(0.06), Some(0.07), &C), TareStatus::Applied);
        assert!((t.offset() - bias).norm() < 0.15, "{:?}", t.offset());
        let mut u = t;
        assert_eq!(
            u.decide(Some(0.069), Some(0.07), &C),
            TareStatus::StemNotSlack
        );
        assert_eq!(u.offset(), Vec3::zeros());
        assert_eq!(u.decide(None, Some(0.07), &C), TareStatus::StemNotSlack);
        let mut short = Tare::default();
        short.observe(bias, 0.002, &C);
        assert_eq!(
            short.decide(Some(0.0), Some(0.07), &C),
            TareStatus::TooShort
        );
        let off = Cfg {
            tare_min_s: 0.0,
            ..C
        };
        assert_eq!(t.decide(Some(0.0), Some(0.07), &off), TareStatus::Disabled);
        t.observe(Vec3::new(f64::NAN, 0.0, 0.0), 0.002, &C);
        assert!(t.avg.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn low_pass_settles_to_a_constant_with_its_time_constant() {
        let mut lp = LowPass::default();
        assert_eq!(lp.update(Vec3::zeros(), 0.002, 0.05), Vec3::zeros());
        let mut y = Vec3::zeros();
        for _ in 0..25 {
            y = lp.update(Vec3::x(), 0.002, 0.05);
        }
        // After one τ the step response is ≈ 1 − 1/e.
        assert!((y.x - (1.0 - (-1.0f64).exp())).abs() < 0.01, "{y:?}");
        assert_eq!(lp.update(Vec3::x() * f64::NAN, 0.002, 0.05), y);
        let mut pass = LowPass::default();
        pass.update(Vec3::zeros(), 0.002, 0.0);
        assert_eq!(pass.update(Vec3::x(), 0.002, 0.0), Vec3::x());
    }

    fn run_window(mean: f64, sigma: f64, stretch: Option<f64>, seed: u64) -> WindowVerdict {
        let mut w = ForceWindow::default();
        let mut rng = Rng(seed);
        for k in 0..=1000 {
            let x = mean + sigma * gauss(&mut rng);
            if w.update(x, k as f64 * 0.002, 3.0, 0.1, stretch, &C) {
                return WindowVerdict::Held;
            }
        }
        w.verdict()
    }

    #[test]
    fn the_window_holds_only_when_noise_cannot_fake_it() {
        // On target, little noise: held.
        assert_eq!(run_window(3.0, 0.02, Some(0.006), 1), WindowVerdict::Held);
        // On target but with σ = 3.5 N over 1000 samples: s/√n ≈ 0.11 N, too noisy to tell.
        assert_eq!(
            run_window(3.0, 3.5, Some(0.006), 2),
            WindowVerdict::TooNoisy
        );
        // Off target by 0.3 N with σ = 1 N: the mean shows it.
        assert_eq!(
            run_window(3.3, 1.0, Some(0.006), 3),
            WindowVerdict::OffTarget
        );
        // A 3 N pull on a stem perceived 10 mm slack: implausible.
        assert_eq!(
            run_window(3.0, 0.02, Some(-0.01), 4),
            WindowVerdict::Implausible
        );
        // Unknown stretch is not checked.
        assert_eq!(run_window(3.0, 0.02, None, 5), WindowVerdict::Held);
        // Non-finite input breaks the window.
        let mut w = ForceWindow::default();
        w.update(3.0, 0.0, 3.0, 0.1, None, &C);
        w.update(f64::NAN, 0.002, 3.0, 0.1, None, &C);
        assert_eq!(w.n, 0);
    }

    #[test]
    fn a_noisy_mean_never_passes_more_often_than_k_sigma_allows() {
        // σ = 1.2 N, true mean 0.3 N off f_d: with k = 2 no window of 1000 samples may hold
        // (s/√n ≈ 0.038 N, so |mean − f_d| ≥ 0.3 − 4·0.038 > 0.1 − 2·0.038 with certainty here).
        for seed in 0..50 {
            assert_ne!(
                run_window(3.3, 1.2, Some(0.006), 100 + seed),
                WindowVerdict::Held
            );
        }
    }
}
