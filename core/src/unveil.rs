//! Unveiling, paper §III-B.2, eqs. (7)–(12), the culled pair index and the low-pass filter.
//!
//! Pivots are the stem points p_s_j of the latest frame, obstacles every non-stem point p_o_k
//! of it, each a sphere of radius d_o (clarifications, "Camera arm"). Each pair (j, k) whose
//! ray point p̂_j,k (eq. 7) comes within d_a of the obstacle's surface pushes the ray away
//! (eqs. 8–9); the push becomes a rotation about the pivot (eqs. 10–11), summed into the
//! camera twist V_cu (eq. 12).
//!
//! - [`v_cu_brute`] is the oracle: the plain sum over all n_S × n_O pairs.
//! - [`PairIndex`] is what the controller uses. Built once per frame at ingest, it keeps the
//!   pairs that can contribute while the camera stays within `margin` of its capture position,
//!   sorted by slack, so that each cycle sums only the pairs that can be non-zero. Its result is
//!   the brute-force sum (up to summation order and rounding) while ‖p_c − p_c(capture)‖ ≤
//!   margin; outside, it says so ([`UnveilStatus`]). Its per-cycle sum is `unveil/eval.rs`: a
//!   branch-free, vectorised pass over the kept pairs, the same bits on every IEEE-754 target.
//! - [`UnveilFilter`] is the first-order low-pass of V_cu the paper suggests.
//!
//! Why culling is exact: a pair contributes only if t ∈ (0, ‖p̄_cs‖) (eq. 10) and r̂ < d_a,
//! i.e. when the obstacle lies within d_a + d_o of the segment p_c → p_s (for t inside the
//! segment, p̂ is the nearest point of the segment). That distance is 1-Lipschitz in p_c (every
//! point p_c + λ(p_s − p_c) of the segment moves by (1 − λ)‖Δp_c‖ ≤ ‖Δp_c‖), so a pair whose
//! slack at capture, dist − (d_a + d_o), is ≥ ‖Δp_c‖ contributes exactly zero now. Since the
//! points near the pivot barely move, [`reach_slack`] tightens that slack with the (1 − λ)
//! factor, in closed form and still a lower bound: obstacles near the stem, where they crowd,
//! then need a camera displacement many times their distance before they can count.
//!
//! Nothing here panics, allocates or emits NaN/∞: degenerate geometry (a pivot at the camera,
//! p̂ = p_o) is guarded, r̂ is clamped below at `barrier_floor`, and a sum that overflows is
//! reported as [`UnveilStatus::NonFinite`] with V_cu = 0.

// `!(x < y)` is deliberate throughout: it is true for NaN, which must take the safe branch.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::cloud::{FRAME_CAP, STEM_CAP};
use crate::config::CameraArm;
use crate::Vec3;
use grid::{Grid, Rings};
use nalgebra::Vector6;

mod eval;
mod grid;
pub use eval::{ln_1m, rsqrt_iter, LN_1M_REL_ERR, RSQRT_ITER_REL_ERR};

/// A pivot closer to the camera than this [m] gives no ray (eq. 7 divides by ‖p̄_cs‖²): its
/// terms are zero. 1 nm is far below the camera's resolution.
pub const MIN_RAY: f64 = 1e-9;

/// When ‖p̂ − p_o‖ is below this [m] the push direction (p̂ − p_o)/‖p̂ − p_o‖ is undefined; a
/// fixed direction ⟂ the ray is used instead (see [`fallback_normal`]). Such a pair sits deep
/// inside the obstacle (r̂ = −d_o < floor), so the push has its clamped, largest size anyway.
pub const MIN_DIRECTION: f64 = 1e-12;

/// Slack tolerance of the pair index [m]: the index keeps pairs with slack ≤ margin + this and
/// each cycle sums those with slack ≤ ‖Δp_c‖ + this, so that rounding in the segment distance
/// (≈ 1e-16 m at lab scales) can never drop a contributing pair. Keeping a few extra pairs
/// whose terms are zero changes nothing.
pub const SLACK_EPS: f64 = 1e-9;

/// Capacity of the pair list of [`PairIndex`]: the per-cycle bound of `step` (one ω_j,k of the
/// vectorised pass of `unveil/eval.rs` and its addition into ω_s_j, ≈ 115 instructions per
/// evaluated pair with the loops: 8,192 terms ≈ 0.95M instructions, the adversarial case of
/// `precut bench`). With the tight slack of [`reach_slack`] the
/// simulated scenes keep ≈ 2,000 pairs per frame (the lab mock-up capture: 1,956 of 46,346
/// within the plain distance bound); only `windy-canopy`'s densest frames exceed 8,192, and
/// its run is non-exact in 189 cycles (17 at 32,768, the first cycles before any frame) and
/// reaches the pre-cut state at the same instant. A frame with more candidates keeps the
/// smallest-slack ones (ties by pivot then obstacle index) and reports
/// [`BuildStatus::Truncated`] with the radius it stays exact in.
pub const PAIR_CAP: usize = 8_192;

/// Length of the build's candidate buffer: 1.5 × [`PAIR_CAP`]. While candidates arrive they are
/// appended; when the buffer is full it is cut back to its [`PAIR_CAP`] smallest (slack, j, k),
/// whose largest becomes the threshold below which a later candidate must lie to be appended
/// at all, and the tubes of the search shrink to it. Each cut discards PAIR_CAP/2 entries for
/// O(PAIR_BUF) work, so the selection costs O(1) amortised per candidate; cutting that often
/// tightens the threshold early, which a truncating frame's search gains far more from than
/// the cuts cost (the bench's adversarial ingest: 98M instructions at 2 × PAIR_CAP, 63M at
/// 1.5×, 64M at 1.25×). Only the first [`PAIR_CAP`] are kept after a build; the rest costs 64 KB.
pub const PAIR_BUF: usize = PAIR_CAP + PAIR_CAP / 2;

/// Pivots per group of [`PairIndex::build`] (pivots sorted along the stem's longest extent):
/// a group's tube around its central segment p_c → c_g, radius R + ρ_g with
/// ρ_g = max ‖p_s − c_g‖, holds every obstacle within R of any of its pivots' segments (a
/// point p_c + λ(p_s − p_c) is within λ‖p_s − c_g‖ ≤ ρ_g of the central segment's point at
/// λ). 8 lab pivots span a few mm, so each pivot's exact test sees ≈ (1 + ρ/R)² times the
/// pairs it keeps; a group wider than the tube (ρ_g > R, a truncating frame's thin tubes)
/// queries each pivot's own tube instead.
pub const GROUP: usize = 8;

/// Groups per block: while the survivors are scanned ([`GROUP_SCAN`]), a block of 8 groups (64
/// lab pivots, ≈ 2.5 cm of stem) culls them once for its groups, which then scan only its
/// list.
pub const BLOCK: usize = 8;

/// Survivors of the whole-stem cull up to which a pivot group scans them all rather than walk
/// the grid ([`grid`]): a walk visits cells, most of them empty in a lab frame, so below a few
/// thousand obstacles the scan is the cheaper (a lab frame keeps ≈ 1,800).
pub const GROUP_SCAN: usize = 4096;

/// Slack buckets of the final sort of the kept pairs (a monotone bucketing of [−(d_a + d_o),
/// margin], then each bucket sorted by the total order): 4,096 buckets leave ≈ 10 pairs per
/// bucket in a full 32,768-pair list, so the sort is O(P + buckets) in practice and
/// O(P log P) at worst (a bucket of more than [`INSERTION_MAX`] pairs is heap-sorted).
pub const SORT_BUCKETS: usize = 4096;

/// Largest bucket sorted by insertion (O(b²) moves); larger ones are heap-sorted.
const INSERTION_MAX: usize = 24;

const _: () = assert!(GROUP >= 1 && STEM_CAP <= u16::MAX as usize);

const _: () = assert!(PAIR_CAP > 0 && PAIR_CAP <= u32::MAX as usize);
const _: () = assert!(FRAME_CAP < u32::MAX as usize);

/// Parameters of eqs. (7)–(12).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnveilParams {
    /// Influence distance d_a of the barrier [m] (paper: 0.01).
    pub d_a: f64,
    /// Obstacle sphere radius d_o [m] (paper: 0.001).
    pub d_o: f64,
    /// Gain k_c of eq. (12) (paper: 0.00025).
    pub k_c: f64,
    /// Lower clamp of r̂ in eqs. (8)–(9) [m] (clarifications: 1e-3·d_a).
    pub barrier_floor: f64,
}

/// Why [`UnveilParams::new_checked`] refused a parameter set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UnveilParamsError {
    /// d_a must be finite and > 0.
    DA,
    /// d_o must be finite and ≥ 0.
    DO,
    /// k_c must be finite and ≥ 0.
    KC,
    /// barrier_floor must be finite, > 0 and < d_a.
    Floor,
}

impl core::fmt::Display for UnveilParamsError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            UnveilParamsError::DA => "unveil: d_a must be finite and > 0",
            UnveilParamsError::DO => "unveil: d_o must be finite and >= 0",
            UnveilParamsError::KC => "unveil: k_c must be finite and >= 0",
            UnveilParamsError::Floor => "unveil: barrier_floor must be in (0, d_a)",
        })
    }
}

impl UnveilParams {
    /// Validates a parameter set. Bounded work: O(1).
    pub fn new_checked(
        d_a: f64,
        d_o: f64,
        k_c: f64,
        barrier_floor: f64,
    ) -> Result<Self, UnveilParamsError> {
        if !(d_a.is_finite() && d_a > 0.0) {
            return Err(UnveilParamsError::DA);
        }
        if !(d_o.is_finite() && d_o >= 0.0) {
            return Err(UnveilParamsError::DO);
        }
        if !(k_c.is_finite() && k_c >= 0.0) {
            return Err(UnveilParamsError::KC);
        }
        if !(barrier_floor.is_finite() && barrier_floor > 0.0 && barrier_floor < d_a) {
            return Err(UnveilParamsError::Floor);
        }
        Ok(UnveilParams {
            d_a,
            d_o,
            k_c,
            barrier_floor,
        })
    }

    /// The parameters of a validated configuration's camera arm.
    pub fn from_config(c: &CameraArm) -> Result<Self, UnveilParamsError> {
        Self::new_checked(c.d_a, c.d_o, c.k_c, c.barrier_floor)
    }
}

/// Eq. (7): the point of the ray (segment) p_c → p_s nearest to p_o, with the clarifications'
/// corrected middle case: t = p̄_csᵀp̄_co/‖p̄_cs‖; t ≤ 0 → p_c; t ≥ ‖p̄_cs‖ → p_s; otherwise
/// p_c + (p̄_csᵀp̄_co/‖p̄_cs‖²) p̄_cs. Returns (p̂, t) [m]. A zero-length ray gives (p_c, 0).
/// Bounded work: O(1).
pub fn p_hat(p_c: Vec3, p_s: Vec3, p_o: Vec3) -> (Vec3, f64) {
    let p_cs = p_s - p_c;
    let p_co = p_o - p_c;
    let l = p_cs.norm();
    if !(l >= MIN_RAY && l.is_finite()) {
        return (p_c, 0.0);
    }
    let t = p_cs.dot(&p_co) / l;
    if !(t > 0.0) {
        (p_c, t)
    } else if t >= l {
        (p_s, t)
    } else {
        (p_c + p_cs * (p_cs.dot(&p_co) / (l * l)), t)
    }
}

/// Eq. (8): the barrier potential V(r̂) = ½ ln²(d_a² / (d_a² − (d_a − r̂)²)) for r̂ < d_a, else 0,
/// with r̂ clamped below at `floor` [m]. Computed as ½ log1p(−x²)², x = (d_a − r̂)/d_a, which
/// is the same value but exact near r̂ = d_a. Bounded work: O(1).
pub fn barrier_potential(r_hat: f64, d_a: f64, floor: f64) -> f64 {
    if !(r_hat < d_a) {
        return 0.0;
    }
    let r = r_hat.max(floor);
    let x = (d_a - r) / d_a;
    let ln = libm::log1p(-x * x);
    0.5 * ln * ln
}

/// Eq. (9) as a scalar: ‖u‖ = 2 (d_a − r̂) / (d_a² − (d_a − r̂)²) · ln(d_a² / (d_a² − (d_a − r̂)²))
/// for r̂ < d_a, else 0 [1/m], with r̂ clamped below at `floor`; u = this × (p̂ − p_o)/‖p̂ − p_o‖.
/// Uses d_a² − (d_a − r̂)² = r̂ (2 d_a − r̂) and log1p, so it is > 0 for every r̂ < d_a and
/// finite for every input (given 0 < floor < d_a). Bounded work: O(1).
pub fn barrier_gain(r_hat: f64, d_a: f64, floor: f64) -> f64 {
    if !(r_hat < d_a) {
        return 0.0;
    }
    let r = r_hat.max(floor);
    let x = (d_a - r) / d_a;
    let den = r * (2.0 * d_a - r);
    let ln = -libm::log1p(-x * x);
    2.0 * (d_a - r) / den * ln
}

/// A unit vector ⟂ `a`, chosen deterministically (cross with the axis of a's smallest
/// component); (1, 0, 0) when a = 0. Used as the push direction when p̂ = p_o.
pub fn fallback_normal(a: Vec3) -> Vec3 {
    let ax = a.x.abs();
    let ay = a.y.abs();
    let az = a.z.abs();
    let axis = if ax <= ay && ax <= az {
        Vec3::x()
    } else if ay <= az {
        Vec3::y()
    } else {
        Vec3::z()
    };
    let c = a.cross(&axis);
    let n = c.norm();
    if n > 0.0 && n.is_finite() {
        c / n
    } else {
        Vec3::x()
    }
}

/// Eq. (9): the repulsive velocity u_j,k acting at p̂ (zero unless r̂ < d_a). Bounded: O(1).
pub fn u_jk(p_hat: Vec3, p_o: Vec3, ray: Vec3, p: &UnveilParams) -> Vec3 {
    let d = p_hat - p_o;
    let dist = d.norm();
    let r_hat = dist - p.d_o;
    let s = barrier_gain(r_hat, p.d_a, p.barrier_floor);
    if s == 0.0 {
        return Vec3::zeros();
    }
    let dir = if dist >= MIN_DIRECTION && dist.is_finite() {
        d / dist
    } else {
        fallback_normal(ray)
    };
    dir * s
}

/// Eqs. (7), (9), (10): ω_j,k = S(p̂ − p_s) u / ‖p̂ − p_s‖², non-zero only when t lies in the
/// open interval (0, ‖p̄_cs‖) and r̂ < d_a. Returns (ω_j,k, p̄_cs). Bounded work: O(1).
pub fn omega_jk(p_c: Vec3, p_s: Vec3, p_o: Vec3, p: &UnveilParams) -> (Vec3, Vec3) {
    let p_cs = p_s - p_c;
    let l = p_cs.norm();
    if !(l >= MIN_RAY && l.is_finite()) {
        return (Vec3::zeros(), p_cs);
    }
    let p_co = p_o - p_c;
    let dot = p_cs.dot(&p_co);
    let t = dot / l;
    // Eq. (10): only the open interval.
    if !(t > 0.0 && t < l) {
        return (Vec3::zeros(), p_cs);
    }
    // Eq. (7), middle case.
    let ph = p_c + p_cs * (dot / (l * l));
    let u = u_jk(ph, p_o, p_cs, p);
    if u == Vec3::zeros() {
        return (Vec3::zeros(), p_cs);
    }
    let arm = ph - p_s;
    let n2 = arm.dot(&arm);
    if !(n2 > 0.0) {
        return (Vec3::zeros(), p_cs);
    }
    (arm.cross(&u) / n2, p_cs)
}

/// One pair's term of eq. (12) before k_c: [S(p̄_cs) ω_j,k; ω_j,k], ω_j,k exactly as the cycle
/// computes it ([`eval::lane`], [`ln_1m`], [`rsqrt_iter`], the fallback direction; zero where
/// the pair does not contribute). Equal to [`omega_jk`]'s form up to rounding (tested).
/// Bounded work: O(1).
pub fn pair_term(p_c: Vec3, p_s: Vec3, p_o: Vec3, p: &UnveilParams) -> Vector6<f64> {
    match eval::pair_omega(p_c, p_s, p_o, p) {
        Some(w) => {
            let v = (p_s - p_c).cross(&w);
            Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z)
        }
        None => Vector6::zeros(),
    }
}

/// Eqs. (7)–(12) by brute force, the oracle: V_cu = k_c Σ_j [S(p̄_cs_j); I] ω_s_j with
/// ω_s_j = Σ_k ω_j,k (eq. 11), pivots and obstacles in slice order. No pivot → 0. A sum that is
/// not finite (only possible with absurd inputs) gives 0; [`v_cu_brute_checked`] reports it.
/// Bounded work: O(n_S · n_O).
pub fn v_cu_brute(p_c: Vec3, stem: &[Vec3], obstacles: &[Vec3], p: &UnveilParams) -> Vector6<f64> {
    v_cu_brute_checked(p_c, stem, obstacles, p).0
}

/// [`v_cu_brute`] and whether the sum was finite ([`UnveilStatus::Exact`]) or not
/// ([`UnveilStatus::NonFinite`], V_cu = 0). Bounded work: O(n_S · n_O).
pub fn v_cu_brute_checked(
    p_c: Vec3,
    stem: &[Vec3],
    obstacles: &[Vec3],
    p: &UnveilParams,
) -> (Vector6<f64>, UnveilStatus) {
    let mut sum = Vector6::zeros();
    for &p_s in stem {
        // Eq. (11).
        let mut omega_sj = Vec3::zeros();
        for &p_o in obstacles {
            omega_sj += omega_jk(p_c, p_s, p_o, p).0;
        }
        // Eq. (12).
        let v = (p_s - p_c).cross(&omega_sj);
        sum += Vector6::new(v.x, v.y, v.z, omega_sj.x, omega_sj.y, omega_sj.z);
    }
    finish(sum * p.k_c)
}

fn finish(v: Vector6<f64>) -> (Vector6<f64>, UnveilStatus) {
    if v.iter().all(|x| x.is_finite()) {
        (v, UnveilStatus::Exact)
    } else {
        (Vector6::zeros(), UnveilStatus::NonFinite)
    }
}

/// Distance [m] from `q` to the segment a → b (a point when a = b). Bounded work: O(1).
pub fn point_segment_distance(q: Vec3, a: Vec3, b: Vec3) -> f64 {
    let ab = b - a;
    let l2 = ab.dot(&ab);
    let aq = q - a;
    let lambda = if l2 > 0.0 {
        (aq.dot(&ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (aq - ab * lambda).norm()
}

/// Largest sin θ of the bound in [`reach_slack`] (any θ ∈ [0, π/2] gives a valid bound; this
/// one only keeps cos θ ≥ 0.75 so that the bound stays tight).
const REACH_SIN_MAX: f64 = 0.5;

/// Below this 1 − λ* (the obstacle's projection within 0.1 % of the ray's length from the
/// pivot), [`reach_slack`] falls back to the plain slack: its tight bound divides by 1 − λ*,
/// and 10³ × rounding is still far below [`SLACK_EPS`].
const REACH_U_MIN: f64 = 1e-3;

/// The pair's slack [m]: a lower bound of the smallest camera displacement ‖Δp_c‖ at which the
/// obstacle `p_o` comes within `reach` = d_a + d_o of the segment p_c → p_s (p_c = `p_c0` +
/// Δp_c); negative when it is within reach at `p_c0` already. A pair whose slack is ≥ ‖Δp_c‖
/// contributes exactly zero (eqs. 9–10 need r̂ < d_a, i.e. p_o within reach of the segment).
///
/// The plain bound is the distance to the segment minus `reach` (the distance is 1-Lipschitz in
/// p_c). It is tightened for obstacles towards the pivot: the segment's point at λ moves by only
/// (1 − λ)‖Δp_c‖, so the segments of every p_c within Δ of `p_c0` sweep the union of the balls
/// B(p_c0 + λ(p_s − p_c0), (1 − λ)Δ), and p_o comes within reach only once
/// Δ ≥ Δ* = min_λ (f(λ) − reach)/(1 − λ), f(λ) its distance to the point at λ. With h the
/// obstacle's distance to the line, λ* its projection and L = ‖p_s − p_c0‖,
/// f(λ) = √(h² + (λ − λ*)²L²) ≥ h cos θ + |λ − λ*| L sin θ for every θ, and minimising that
/// bound over λ ∈ [0, 1) in closed form gives, with a = h cos θ − reach > 0:
/// - λ* ∈ (0, 1): Δ* ≥ min(a / (1 − λ*), a + λ* L sin θ);
/// - λ* ≥ 1 (beyond the pivot): Δ* ≥ a + λ* L sin θ, if a + (λ* − 1) L sin θ ≥ 0;
///
/// and the result is the larger of that and the plain bound, less a rounding allowance.
/// θ is chosen so that the two terms balance (λ* L sin θ ≈ (h − reach)/(1 − λ*)), with
/// sin θ ≤ [`REACH_SIN_MAX`] and h cos θ − reach ≥ (h − reach)/2 (cos θ is taken as
/// 1 − sin²θ ≤ √(1 − sin²θ), which the inequality allows). Tested against a brute-force
/// minimisation of Δ* and against the worst displacements. Bounded work: O(1), ≤ 3 sqrt.
pub fn reach_slack(p_o: Vec3, p_c0: Vec3, p_s: Vec3, reach: f64) -> f64 {
    CaptureRay::new(p_c0, p_s).slack_below(p_o, reach, f64::INFINITY)
}

/// The ray p_c(capture) → p_s of one pivot, with what [`reach_slack`] needs of it once per
/// pivot rather than once per pair.
#[derive(Clone, Copy, Debug)]
struct CaptureRay {
    p_c0: Vec3,
    ab: Vec3,
    l2: f64,
    l: f64,
    /// Rounding allowance of the tight bound [m] (≈ 1e-16 × the coordinates, × 1/(1 − λ*)
    /// ≤ 10³, with ample room), without the obstacle's own coordinates.
    allowance: f64,
}

impl CaptureRay {
    #[inline]
    fn new(p_c0: Vec3, p_s: Vec3) -> CaptureRay {
        let ab = p_s - p_c0;
        let l2 = ab.dot(&ab);
        let l = libm::sqrt(l2);
        CaptureRay {
            p_c0,
            ab,
            l2,
            l,
            allowance: 1e-11 * (1.0 + p_c0.amax() + l),
        }
    }

    /// [`reach_slack`] of `p_o`, or any value > `limit` when the plain bound already exceeds
    /// `limit` (the tight bound is ≥ the plain one, so a caller's `> limit` decision is the
    /// same; the build skips the tightening of pairs it would refuse anyway).
    /// Bounded work: O(1), ≤ 3 sqrt.
    #[inline(always)]
    fn slack_below(&self, p_o: Vec3, reach: f64, limit: f64) -> f64 {
        let (ab, l2, l) = (self.ab, self.l2, self.l);
        let aq = p_o - self.p_c0;
        if l2 == 0.0 {
            return aq.norm() - reach;
        }
        if !(l2 > 0.0) {
            // A non-finite pivot: no ray, no pair (NaN compares false everywhere).
            return f64::NAN;
        }
        let lam = aq.dot(&ab) / l2;
        let d = (aq - ab * lam.clamp(0.0, 1.0)).norm();
        let plain = d - reach;
        // Contributing now, behind the camera (nearest point p_c itself), not finite, or
        // refused anyway: plain.
        if !(plain > 0.0) || plain > limit {
            return plain;
        }
        if !(lam > 0.0 && plain.is_finite() && lam.is_finite()) {
            return plain;
        }
        let u = 1.0 - lam;
        // h: the distance to the line (= d for a projection inside the segment).
        let (h, target) = if lam < 1.0 {
            if !(u >= REACH_U_MIN) {
                return plain;
            }
            (d, (d - reach) / u)
        } else {
            ((aq - ab * lam).norm(), f64::INFINITY)
        };
        if !(h > reach) {
            return plain;
        }
        // Any cos² + sin² ≤ 1 gives a valid bound: sin² as chosen, cos = 1 − sin² (≤ √(1 − sin²)),
        // sin² ≤ (h − reach)/(2h) keeping h cos − reach ≥ (h − reach)/2 > 0.
        let t = target / (lam * l);
        let s2 = (t * t)
            .min(REACH_SIN_MAX * REACH_SIN_MAX)
            .min((h - reach) / (2.0 * h));
        let sin = libm::sqrt(s2);
        let a = h * (1.0 - s2) - reach;
        if !(a > 0.0) {
            return plain;
        }
        let along = a + lam * l * sin;
        let tight = if lam < 1.0 {
            (a / u).min(along)
        } else if a + (lam - 1.0) * l * sin >= 0.0 {
            along
        } else {
            return plain;
        };
        let tight = tight - (self.allowance + 1e-11 * aq.amax());
        if tight > plain {
            tight
        } else {
            plain
        }
    }
}

/// How the last [`PairIndex::build`] went.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BuildStatus {
    /// No build yet (or after [`PairIndex::clear`]).
    Empty,
    /// Every pair whose slack ([`reach_slack`]) is ≤ margin is in the list.
    Complete,
    /// More than [`PAIR_CAP`] pairs qualified: the [`PAIR_CAP`] smallest-slack ones were kept
    /// (ties by pivot then obstacle index); the index stays exact only while ‖Δp_c‖ is below
    /// the slack of the first pair left out ([`PairIndex::exact_radius`]).
    Truncated,
    /// Input too large: more than [`STEM_CAP`] pivots or [`FRAME_CAP`] obstacles, or a
    /// non-finite camera position / scene extent. The index holds no pair and reports
    /// [`UnveilStatus::NotBuilt`].
    BadInput,
}

impl BuildStatus {
    /// A stable name for telemetry.
    pub fn as_str(&self) -> &'static str {
        match self {
            BuildStatus::Empty => "empty",
            BuildStatus::Complete => "complete",
            BuildStatus::Truncated => "truncated",
            BuildStatus::BadInput => "bad_input",
        }
    }
}

/// What a per-cycle evaluation of V_cu is worth.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UnveilStatus {
    /// Equal to the brute-force sum (up to summation order and rounding).
    Exact,
    /// ‖p_c − p_c(capture)‖ > margin: pairs outside the list may contribute. The value is the
    /// sum over the kept pairs — not exact; rebuild or treat as degraded.
    OutOfMargin,
    /// Within the margin but beyond the slack of the first pair a truncated build left out:
    /// the value is the sum over the kept pairs — not exact.
    Truncated,
    /// No valid build: V_cu = 0.
    NotBuilt,
    /// The sum overflowed (absurd inputs only): V_cu = 0.
    NonFinite,
}

impl Default for UnveilStatus {
    /// No evaluation yet.
    fn default() -> Self {
        UnveilStatus::NotBuilt
    }
}

impl UnveilStatus {
    /// A stable name for telemetry.
    pub fn as_str(&self) -> &'static str {
        match self {
            UnveilStatus::Exact => "exact",
            UnveilStatus::OutOfMargin => "out_of_margin",
            UnveilStatus::Truncated => "truncated",
            UnveilStatus::NotBuilt => "not_built",
            UnveilStatus::NonFinite => "non_finite",
        }
    }
}

/// One kept pair: its slack at capture [m] and its pivot / obstacle (index into the kept obstacles, slice order) indices.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Pair {
    slack: f64,
    j: u32,
    k: u32,
}

impl Pair {
    const ZERO: Pair = Pair {
        slack: 0.0,
        j: 0,
        k: 0,
    };
    /// Total order (slack, j, k): deterministic ties.
    #[inline]
    fn less(&self, o: &Pair) -> bool {
        match self.slack.total_cmp(&o.slack) {
            core::cmp::Ordering::Less => true,
            core::cmp::Ordering::Greater => false,
            core::cmp::Ordering::Equal => (self.j, self.k) < (o.j, o.k),
        }
    }
}

/// Result of one evaluation of [`PairIndex::v_cu`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnveilEval {
    /// V_cu, eq. (12), unfiltered; [v; ω] in {0}.
    pub v_cu: Vector6<f64>,
    /// What the value is worth.
    pub status: UnveilStatus,
    /// Pair terms evaluated this cycle.
    pub evaluated: u32,
}

/// The culled unveiling pair index of one frame (architecture.md, "What ingest_frame prepares
/// so that step is cheap").
///
/// Built at ingest from the camera position at capture, the stem points (pivots) and every
/// non-stem point (obstacles): the pivots sorted along the stem and grouped ([`GROUP`]), the
/// obstacles culled exactly to the whole stem's reach, then to each block's and group's by the
/// tight slack (the cone and shell [`reach_slack`] allows around each ray, widened by the
/// group's spread) — scanned when few, found through a grid of view directions
/// ([`grid`]) when many, each pivot's tube shrinking to the candidate buffer's threshold once
/// it overflows — then the pairs whose slack ([`reach_slack`]: at least their point–segment
/// distance − (d_a + d_o)) is ≤ margin, the [`PAIR_CAP`] smallest by (slack, j, k), sorted.
/// Each cycle then sums only the prefix with slack ≤ ‖p_c(t) − p_c(capture)‖.
///
/// Memory ≈ 2.7 MB, all inline and owned by the caller: box it once on a host (or put it in a
/// `static`); never build one on a small stack.
pub struct PairIndex {
    status: BuildStatus,
    params: UnveilParams,
    margin: f64,
    p_c0: Vec3,
    /// Exactness radius: margin, or less after truncation [m].
    exact_radius: f64,
    candidates: u64,
    /// No pivot or no obstacle at all: V_cu = 0 wherever the camera is.
    trivial: bool,
    n_s: usize,
    n_o: usize,
    stem: [Vec3; STEM_CAP],
    /// Pivot indices sorted along the stem (the finite ones; build only).
    order: [u16; STEM_CAP],
    /// The obstacles that survive the whole-stem cull, in slice order.
    obs: [Vec3; FRAME_CAP],
    /// Original index (in the slice given to `build`) of each kept obstacle.
    obs_orig: [u32; FRAME_CAP],
    /// The grid over `obs` and its items (indices into `obs`, by cell), and the candidates of
    /// the current pivot group (build only).
    grid: Grid,
    list0: [u32; FRAME_CAP],
    list1: [u32; FRAME_CAP],
    list2: [u32; FRAME_CAP],
    /// The kept pairs (`..n_pairs`, ≤ [`PAIR_CAP`]) in evaluation order; during a build, the
    /// candidate buffer (see [`PAIR_BUF`]).
    pairs: [Pair; PAIR_BUF],
    n_pairs: usize,
    /// Bucket cursors and ends of the final sort (build only).
    bucket_next: [u32; SORT_BUCKETS],
    bucket_end: [u32; SORT_BUCKETS],
    /// Per-cycle scratch of [`PairIndex::v_cu`]: each pivot's ω_s_j (eq. 11) summed over the
    /// evaluated pairs.
    omega: [Vec3; STEM_CAP],
    /// The kept pairs packed for the per-cycle sum (structure of arrays in slack order, see
    /// `unveil/eval.rs`), and its per-pair scratch.
    eval: eval::EvalPairs,
}

impl Default for PairIndex {
    fn default() -> Self {
        Self::new()
    }
}

impl PairIndex {
    /// An empty index (status [`BuildStatus::Empty`]).
    pub const fn new() -> Self {
        PairIndex {
            status: BuildStatus::Empty,
            params: UnveilParams {
                d_a: 0.01,
                d_o: 0.001,
                k_c: 0.0,
                barrier_floor: 1e-5,
            },
            margin: 0.0,
            p_c0: Vec3::new(0.0, 0.0, 0.0),
            exact_radius: 0.0,
            candidates: 0,
            trivial: false,
            n_s: 0,
            n_o: 0,
            stem: [Vec3::new(0.0, 0.0, 0.0); STEM_CAP],
            order: [0; STEM_CAP],
            obs: [Vec3::new(0.0, 0.0, 0.0); FRAME_CAP],
            obs_orig: [0; FRAME_CAP],
            grid: Grid::new(),
            list0: [0; FRAME_CAP],
            list1: [0; FRAME_CAP],
            list2: [0; FRAME_CAP],
            pairs: [Pair::ZERO; PAIR_BUF],
            n_pairs: 0,
            bucket_next: [0; SORT_BUCKETS],
            bucket_end: [0; SORT_BUCKETS],
            omega: [Vec3::new(0.0, 0.0, 0.0); STEM_CAP],
            eval: eval::EvalPairs::new(),
        }
    }

    /// Makes `self` evaluate exactly as `src` does ([`PairIndex::v_cu`] bit-identical), copying
    /// only the used prefixes (pivots, obstacles, kept pairs), not the whole capacity: how a
    /// host hands an index built on another thread to the control thread cheaply. The
    /// build-only buffers are not copied.
    ///
    /// Bounded work: O(n_S + n_O + pairs) copies (≤ the capacities; ~100 KB for a lab frame).
    pub fn copy_from(&mut self, src: &PairIndex) {
        self.status = src.status;
        self.params = src.params;
        self.margin = src.margin;
        self.p_c0 = src.p_c0;
        self.exact_radius = src.exact_radius;
        self.candidates = src.candidates;
        self.trivial = src.trivial;
        let n_s = src.n_s.min(STEM_CAP);
        let n_o = src.n_o.min(FRAME_CAP);
        let n_p = src.n_pairs.min(PAIR_CAP);
        self.n_s = n_s;
        self.n_o = n_o;
        self.n_pairs = n_p;
        for (d, s) in self.stem.iter_mut().zip(src.stem.iter()).take(n_s) {
            *d = *s;
        }
        for (d, s) in self.obs.iter_mut().zip(src.obs.iter()).take(n_o) {
            *d = *s;
        }
        for (d, s) in self.obs_orig.iter_mut().zip(src.obs_orig.iter()).take(n_o) {
            *d = *s;
        }
        for (d, s) in self.pairs.iter_mut().zip(src.pairs.iter()).take(n_p) {
            *d = *s;
        }
        self.eval.copy_from(&src.eval);
    }

    /// Forgets the last build.
    pub fn clear(&mut self) {
        self.status = BuildStatus::Empty;
        self.n_pairs = 0;
        self.n_s = 0;
        self.n_o = 0;
        self.candidates = 0;
        self.trivial = false;
    }

    /// Builds the index for one frame: `p_c0` = camera position at capture [m], `stem` = the
    /// pivots, `obstacles` = every non-stem point, `margin` [m] (> 0; non-finite or ≤ 0 is
    /// taken as 0, i.e. exact only at p_c0). The parameters are stored and used by
    /// [`PairIndex::v_cu`].
    ///
    /// Bounded work, with n_S' ≤ n_S the finite pivots, G = [`GROUP`], B = [`BLOCK`], n_O' the
    /// obstacles left by the whole-stem cull and C the pairs offered to the candidate buffer:
    /// - O(n_S log n_S) to sort the pivots along the stem; n_O box and segment tests (the
    ///   whole-stem cull);
    /// - n_O' ≤ [`GROUP_SCAN`]: ⌈n_S'/(B·G)⌉ · n_O' tight block culls, then per group its
    ///   block's list, per pivot its group's list (a tight cull and an exact slack each):
    ///   ≤ n_S' · n_O' ≤ 2,048 · 4,096 exact slacks;
    /// - n_O' > [`GROUP_SCAN`]: the view grid, O(n_O' + cells) (cells ≤ [`grid::GRID_CELLS`]),
    ///   then ≤ ⌈n_S'/G⌉ group walks and ≤ 2 walks per pivot, each O(cells within its tube's
    ///   direction tolerance + their obstacles) ≤ O(cells + n_O');
    /// - each of the C offered pairs O(1), and ≤ C/([`PAIR_BUF`] − [`PAIR_CAP`]) + 1 cuts of the buffer, each
    ///   O([`PAIR_BUF`] + [`SORT_BUCKETS`]) plus the sort of one bucket (≤ O(PAIR_BUF log
    ///   PAIR_BUF) when every slack ties); C ≤ n_S' · n_O'.
    ///
    /// So the worst case stays O(n_S · (n_O + cells) + (n_S · n_O / PAIR_CAP) · PAIR_BUF log
    /// PAIR_BUF) — a frame whose every obstacle lies at one slack from every ray offers every
    /// pair — while the work of a frame grows with the pairs near its rays: the tubes shrink to
    /// the buffer's threshold as it falls, so a frame crowded along every ray offers
    /// a small fraction of its pairs (the bench's adversarial frame, docs/wcet.md).
    pub fn build(
        &mut self,
        p_c0: Vec3,
        stem: &[Vec3],
        obstacles: &[Vec3],
        params: &UnveilParams,
        margin: f64,
    ) -> BuildStatus {
        self.build_scan(p_c0, stem, obstacles, params, margin, GROUP_SCAN)
    }

    /// [`PairIndex::build`] with the survivors a group scans instead of walking the grid
    /// (tests walk it with 0).
    pub(crate) fn build_scan(
        &mut self,
        p_c0: Vec3,
        stem: &[Vec3],
        obstacles: &[Vec3],
        params: &UnveilParams,
        margin: f64,
        scan_max: usize,
    ) -> BuildStatus {
        self.clear();
        self.params = *params;
        self.margin = if margin.is_finite() && margin > 0.0 {
            margin
        } else {
            0.0
        };
        self.p_c0 = p_c0;
        self.status = self.build_inner(stem, obstacles, scan_max);
        if self.status == BuildStatus::BadInput {
            self.n_pairs = 0;
        }
        // The kept pairs in the per-cycle layout (O(pairs) copies).
        let n_p = self.n_pairs.min(PAIR_CAP);
        let (n_s, n_o) = (self.n_s.min(STEM_CAP), self.n_o.min(FRAME_CAP));
        self.eval
            .pack(&self.pairs[..n_p], &self.stem[..n_s], &self.obs[..n_o]);
        self.status
    }

    /// [`PairIndex::build`] with the parameters and `unveil_margin` of a camera-arm
    /// configuration (what `ingest_frame` calls). Parameters that fail
    /// [`UnveilParams::from_config`] give [`BuildStatus::BadInput`]. Bounded work: as `build`.
    pub fn build_for(
        &mut self,
        p_c0: Vec3,
        stem: &[Vec3],
        obstacles: &[Vec3],
        c: &CameraArm,
    ) -> BuildStatus {
        match UnveilParams::from_config(c) {
            Ok(p) => self.build(p_c0, stem, obstacles, &p, c.unveil_margin),
            Err(_) => {
                self.clear();
                self.status = BuildStatus::BadInput;
                self.status
            }
        }
    }

    fn build_inner(&mut self, stem: &[Vec3], obstacles: &[Vec3], scan_max: usize) -> BuildStatus {
        let p_c0 = self.p_c0;
        self.trivial = stem.is_empty() || obstacles.is_empty();
        if stem.len() > STEM_CAP
            || obstacles.len() > FRAME_CAP
            || !p_c0.iter().all(|x| x.is_finite())
        {
            return BuildStatus::BadInput;
        }
        let reach = self.params.d_a + self.params.d_o;
        let big_r = reach + self.margin + SLACK_EPS;
        // Copy the pivots; the farthest one bounds the region any ray can reach. Non-finite
        // pivots give no pair (their distances are NaN) and are left out of the groups.
        let mut l_max: f64 = 0.0;
        let mut lo = Vec3::repeat(f64::INFINITY);
        let mut hi = Vec3::repeat(f64::NEG_INFINITY);
        let mut n_fin = 0usize;
        for (j, (dst, &p_s)) in self.stem.iter_mut().zip(stem).enumerate() {
            *dst = p_s;
            l_max = l_max.max((p_s - p_c0).norm());
            if p_s.iter().all(|x| x.is_finite()) {
                lo = lo.inf(&p_s);
                hi = hi.sup(&p_s);
                if let Some(o) = self.order.get_mut(n_fin) {
                    *o = j as u16;
                }
                n_fin += 1;
            }
        }
        self.n_s = stem.len();
        let ball = l_max + big_r;
        if !ball.is_finite() {
            return BuildStatus::BadInput;
        }
        if stem.is_empty() {
            self.exact_radius = f64::INFINITY;
            return BuildStatus::Complete;
        }
        // Sort the finite pivots along the longest extent of their box (ties by index), so
        // that consecutive pivots are neighbours and the groups are compact.
        let ext = hi - lo;
        let axis = if ext.x >= ext.y && ext.x >= ext.z {
            0
        } else if ext.y >= ext.z {
            1
        } else {
            2
        };
        {
            let stem_buf = &self.stem;
            let key = |j: u16| {
                stem_buf.get(j as usize).map_or(0.0, |p| match axis {
                    0 => p.x,
                    1 => p.y,
                    _ => p.z,
                })
            };
            let n = n_fin.min(STEM_CAP);
            if let Some(order) = self.order.get_mut(..n) {
                heap_sort_by(order, |a, b| match key(*a).total_cmp(&key(*b)) {
                    core::cmp::Ordering::Less => true,
                    core::cmp::Ordering::Greater => false,
                    core::cmp::Ordering::Equal => a < b,
                });
            }
        }
        // Rounding allowance of the culling tests [m]: the exact test decides, the culls only
        // must never drop a pair it would keep (errors are ≈ 1e-16 × the coordinates' size).
        let scale = p_c0.amax() + l_max + big_r;
        let tol = SLACK_EPS + 1e-12 * scale;
        // Level 0: every obstacle against the whole stem's central segment (exact cull of the
        // ones no ray can reach); the survivors keep their slice order.
        let Some((c0, rho0)) = group_centre(&self.stem, &self.order, 0, n_fin) else {
            self.exact_radius = f64::INFINITY;
            return BuildStatus::Complete;
        };
        let r0 = big_r + rho0 + tol;
        let seg0 = Seg::new(p_c0, c0, r0);
        // The tube's box first: most points of a frame (the background) leave on a compare.
        let (box_lo, box_hi) = (
            p_c0.inf(&c0) - Vec3::repeat(r0),
            p_c0.sup(&c0) + Vec3::repeat(r0),
        );
        let mut n_kept = 0usize;
        for (i, &p_o) in obstacles.iter().enumerate() {
            let in_box = p_o.x >= box_lo.x
                && p_o.x <= box_hi.x
                && p_o.y >= box_lo.y
                && p_o.y <= box_hi.y
                && p_o.z >= box_lo.z
                && p_o.z <= box_hi.z;
            if in_box && seg0.near(p_o) {
                if let (Some(o), Some(oi)) =
                    (self.obs.get_mut(n_kept), self.obs_orig.get_mut(n_kept))
                {
                    *o = p_o;
                    *oi = i as u32;
                }
                n_kept += 1;
            }
        }
        self.n_o = n_kept;
        if n_kept == 0 {
            self.exact_radius = f64::INFINITY;
            return BuildStatus::Complete;
        }

        // The grid over the survivors; then each pivot group's tube (or each pivot's, when
        // the group is wider than the tube), then each pivot's exact test.
        let keep_limit = self.margin + SLACK_EPS;
        let survivors = self.obs.get(..n_kept).unwrap_or(&[]);
        let obs = &self.obs;
        let amax0 = p_c0.amax();
        // The grid is built only when a walk needs it: few survivors are scanned instead.
        let use_grid = n_kept > scan_max;
        let axis0 = (c0 - p_c0).normalize();
        let mut grid_ready = false;
        let grid = &mut self.grid;
        let items = &mut self.list1;
        let stem_buf = &self.stem;
        let order = &self.order;
        let list2 = &mut self.list2;
        let mut sel = Selection {
            pairs: &mut self.pairs,
            count: &mut self.bucket_end,
            len: 0,
            threshold: None,
            limit: keep_limit,
            keep_limit,
            lo: -reach,
            candidates: 0,
        };
        // The groups in bit-reversed order: each next group lies between those already
        // searched, so that a truncating frame's threshold falls fast and later tubes are
        // thin. The kept set does not depend on the order (the buffer keeps the smallest in
        // the total order).
        let n_groups = n_fin.div_ceil(GROUP);
        // The i-th group searched, its block and pivot range: while the survivors are scanned,
        // blocks of BLOCK groups in bit-reversed order and a block's groups in order (they
        // share the block's list); on the grid, the groups themselves in bit-reversed order.
        let per = if use_grid { 1 } else { BLOCK };
        let n_blocks = n_groups.div_ceil(per);
        let bits = usize::BITS - n_blocks.saturating_sub(1).leading_zeros();
        let group_at = |i: usize| {
            let (bi, w) = (i / per, i % per);
            let b = if bits == 0 {
                0
            } else {
                bi.reverse_bits() >> (usize::BITS - bits)
            };
            let g = b * per + w;
            (b < n_blocks && g < n_groups)
                .then(|| (g / BLOCK, g * GROUP, ((g + 1) * GROUP).min(n_fin)))
        };
        let steps = (1usize << bits) * per;
        // The current block's survivors of its own cull (scan path only).
        let mut block_of_list0 = usize::MAX;
        let mut n0 = 0usize;
        let list0 = &mut self.list0;
        // Whether the pivots walk the grid in two passes: first each one's own ray cells, to
        // fill the buffer with near pairs and set its threshold, then the rest of each tube,
        // thin by then. Chosen when the first group alone could overflow the buffer.
        let mut two_pass = false;
        for i in 0..steps {
            let Some((b, from, to)) = group_at(i) else {
                continue;
            };
            let Some((c, rho)) = group_centre(stem_buf, order, from, to) else {
                continue;
            };
            // The tube of one pivot: its plain bound at the current limit.
            let r = sel.limit + reach + tol;
            let mut n2 = usize::MAX;
            if rho <= r && sel.threshold.is_none() && !two_pass {
                // One tube for the group (a pivot's segment point at λ is within λρ ≤ ρ of
                // the central segment's), culled exactly to it: while nothing is cut, the
                // group's pivots share one walk of the grid.
                if use_grid {
                    ensure_grid(&mut grid_ready, grid, survivors, p_c0, axis0, items, list2);
                }
                let seg = Trumpet::new(p_c0, c, rho, reach, sel.limit, tol, amax0);
                let mut n = 0usize;
                let mut keep = |k: u32| {
                    if obs.get(k as usize).is_some_and(|&p_o| seg.admits(p_o)) {
                        if let Some(x) = list2.get_mut(n) {
                            *x = k;
                        }
                        n += 1;
                    }
                    r + rho
                };
                if use_grid {
                    grid.tube(c, r + rho, Rings::All, &items[..], keep);
                } else {
                    if block_of_list0 != b {
                        // The block's own cull of every survivor, once per block (a block
                        // holds this group, so it has a centre; an infinite radius would
                        // admit all).
                        let b_to = ((b + 1) * BLOCK * GROUP).min(n_fin);
                        let (c1, rho1) = group_centre(stem_buf, order, b * BLOCK * GROUP, b_to)
                            .unwrap_or((c, f64::INFINITY));
                        let tr1 = Trumpet::new(p_c0, c1, rho1, reach, sel.limit, tol, amax0);
                        n0 = 0;
                        for (k, &p_o) in survivors.iter().enumerate() {
                            if tr1.admits(p_o) {
                                if let Some(x) = list0.get_mut(n0) {
                                    *x = k as u32;
                                }
                                n0 += 1;
                            }
                        }
                        block_of_list0 = b;
                    }
                    for &k in list0.iter().take(n0) {
                        keep(k);
                    }
                }
                n2 = n;
            }
            let pivots = to.saturating_sub(from);
            if n2.saturating_mul(pivots) <= PAIR_BUF {
                for &j in order.iter().take(to).skip(from) {
                    let Some(&p_s) = stem_buf.get(j as usize) else {
                        continue;
                    };
                    let ray = CaptureRay::new(p_c0, p_s);
                    // The pivot's own tight cull (a group of one) before its exact tests.
                    let own = Trumpet::new(p_c0, p_s, 0.0, reach, sel.limit, tol, amax0);
                    for &k in list2.iter().take(n2) {
                        if let Some(&p_o) = obs.get(k as usize) {
                            if own.admits(p_o) {
                                sel.offer(ray.slack_below(p_o, reach, sel.limit), j as u32, k);
                            }
                        }
                    }
                }
                continue;
            }
            if i == 0 && sel.threshold.is_none() {
                two_pass = true;
                break;
            }
            // Each pivot's own tube, shrinking as the buffer's threshold falls.
            ensure_grid(&mut grid_ready, grid, survivors, p_c0, axis0, items, list2);
            for &j in order.iter().take(to).skip(from) {
                if let Some(&p_s) = stem_buf.get(j as usize) {
                    sel.walk_pivot(
                        grid,
                        items,
                        obs,
                        p_c0,
                        p_s,
                        j as u32,
                        reach,
                        tol,
                        Rings::All,
                    );
                }
            }
        }
        if two_pass {
            ensure_grid(&mut grid_ready, grid, survivors, p_c0, axis0, items, list2);
            for rings in [Rings::First, Rings::Rest] {
                for i in 0..steps {
                    let Some((_, from, to)) = group_at(i) else {
                        continue;
                    };
                    for &j in order.iter().take(to).skip(from) {
                        if let Some(&p_s) = stem_buf.get(j as usize) {
                            sel.walk_pivot(
                                grid, items, obs, p_c0, p_s, j as u32, reach, tol, rings,
                            );
                        }
                    }
                }
            }
        }
        let Selection {
            pairs,
            count,
            len,
            candidates,
            limit,
            ..
        } = sel;
        let range = (-reach, limit + 2.0 * SLACK_EPS);
        self.candidates = candidates;
        let truncated = candidates > PAIR_CAP as u64;
        if len > PAIR_CAP {
            cut_pairs(pairs, len, range, count);
        }
        let len = len.min(PAIR_CAP);
        sort_pairs(pairs, len, range, &mut self.bucket_next, count);
        // The largest kept slack bounds what truncation may have dropped.
        let max_kept = len
            .checked_sub(1)
            .and_then(|i| pairs.get(i))
            .map_or(0.0, |p| p.slack);
        self.n_pairs = len;
        if truncated {
            // Every dropped pair has slack ≥ max_kept, hence contributes nothing while
            // ‖Δp_c‖ + SLACK_EPS ≤ max_kept.
            // Negative when even pairs that contribute at p_c(capture) were dropped.
            self.exact_radius = (max_kept - SLACK_EPS).min(self.margin);
            BuildStatus::Truncated
        } else {
            self.exact_radius = self.margin;
            BuildStatus::Complete
        }
    }

    /// Eq. (12) for the camera at `p_c_now` [m], unfiltered, from the kept pairs whose slack is
    /// ≤ ‖p_c_now − p_c(capture)‖ (+ [`SLACK_EPS`]), in slack order (deterministic).
    ///
    /// Exact (= [`v_cu_brute`] on the build's inputs, up to summation order and the rounding of
    /// [`ln_1m`] and [`rsqrt_iter`]) and [`UnveilStatus::Exact`] while
    /// ‖Δp_c‖ ≤ [`PairIndex::exact_radius`]; otherwise the sum over all kept pairs with status
    /// [`UnveilStatus::OutOfMargin`] or [`UnveilStatus::Truncated`] (the caller decides:
    /// rebuild or degrade). Never NaN/∞.
    ///
    /// The pair terms are the vectorised, branch-free pass of `unveil/eval.rs` (each term the
    /// bits of [`pair_term`]), summed into ω_s_j in slack order, then the pivots in index order:
    /// the same bits run to run, build to build and on every IEEE-754 binary64 target.
    ///
    /// Takes `&mut self` only for its per-cycle scratch (each pivot's ω_s_j, each pair's
    /// ω_j,k): the result depends on the build and `p_c_now` alone.
    ///
    /// Bounded work: a binary search for the prefix (O(log PAIR_CAP)); the evaluated pairs
    /// (≤ [`PAIR_CAP`]): one branch-free term each (no library call; two per SSE2 instruction),
    /// a second scalar pass only when a pair needs the fallback direction, and one addition
    /// into ω_s_j each; n_S pivots (≤ [`STEM_CAP`]): one clear and at most one cross product.
    pub fn v_cu(&mut self, p_c_now: Vec3) -> UnveilEval {
        match self.status {
            BuildStatus::Empty | BuildStatus::BadInput => {
                return UnveilEval {
                    v_cu: Vector6::zeros(),
                    status: UnveilStatus::NotBuilt,
                    evaluated: 0,
                }
            }
            BuildStatus::Complete | BuildStatus::Truncated => {}
        }
        if self.trivial {
            return UnveilEval {
                v_cu: Vector6::zeros(),
                status: UnveilStatus::Exact,
                evaluated: 0,
            };
        }
        let delta = (p_c_now - self.p_c0).norm();
        let status = if !(delta.is_finite() && p_c_now.iter().all(|x| x.is_finite())) {
            return UnveilEval {
                v_cu: Vector6::zeros(),
                status: UnveilStatus::NonFinite,
                evaluated: 0,
            };
        } else if delta > self.margin {
            UnveilStatus::OutOfMargin
        } else if delta > self.exact_radius {
            UnveilStatus::Truncated
        } else {
            UnveilStatus::Exact
        };
        let limit = delta + SLACK_EPS;
        let n = self.eval.prefix(limit);
        if n == 0 {
            // No pair in the prefix: V_cu = 0 without touching the pivots.
            return UnveilEval {
                v_cu: Vector6::zeros(),
                status,
                evaluated: 0,
            };
        }
        // Each pivot's ω_s_j from zero, then eq. (11) over the prefix, in slack order.
        let n_s = self.n_s.min(STEM_CAP);
        for w in self.omega.iter_mut().take(n_s) {
            *w = Vec3::zeros();
        }
        self.eval
            .omega_sums(n, p_c_now, &self.params, &mut self.omega);
        // Eq. (12): V_cu = k_c Σ_j [S(p̄_cs_j); I] ω_s_j, pivots in index order.
        let mut sum = Vector6::zeros();
        for (&p_s, w) in self.stem.iter().zip(self.omega.iter()).take(n_s) {
            if *w != Vec3::zeros() {
                let v = (p_s - p_c_now).cross(w);
                sum += Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z);
            }
        }
        let (v_cu, fin) = finish(sum * self.params.k_c);
        UnveilEval {
            v_cu,
            status: if fin == UnveilStatus::NonFinite {
                fin
            } else {
                status
            },
            evaluated: n as u32,
        }
    }

    /// Status of the last build.
    pub fn status(&self) -> BuildStatus {
        self.status
    }
    /// Pairs kept (≤ [`PAIR_CAP`]).
    pub fn len(&self) -> usize {
        self.n_pairs
    }
    /// True when no pair is kept.
    pub fn is_empty(&self) -> bool {
        self.n_pairs == 0
    }
    /// Pairs that qualified at build (> [`PAIR_CAP`] means truncation). Exact when the
    /// candidate buffer was never cut; after a cut, the tubes shrink to its threshold and the
    /// pairs they no longer reach are not counted, so the count is then only known to exceed
    /// [`PAIR_CAP`].
    pub fn candidates(&self) -> u64 {
        self.candidates
    }
    /// Camera position at capture [m].
    pub fn p_c_capture(&self) -> Vec3 {
        self.p_c0
    }
    /// The margin of the build [m].
    pub fn margin(&self) -> f64 {
        self.margin
    }
    /// ‖Δp_c‖ up to which [`PairIndex::v_cu`] is exact [m]: the margin, or less after a
    /// truncated build (negative: not even exact at the capture position).
    pub fn exact_radius(&self) -> f64 {
        self.exact_radius
    }
    /// Pivots and obstacles (after the exact pre-cull to the reachable ball) of the build.
    pub fn counts(&self) -> (usize, usize) {
        (self.n_s, self.n_o)
    }
    /// The kept pairs as (slack [m], pivot index, obstacle index in the `build` slice), in
    /// evaluation order. Bounded work: O(1) per item.
    pub fn pairs(&self) -> impl Iterator<Item = (f64, usize, usize)> + '_ {
        self.pairs.iter().take(self.n_pairs).map(|p| {
            let k = self.obs_orig.get(p.k as usize).copied().unwrap_or(0);
            (p.slack, p.j as usize, k as usize)
        })
    }
}

/// The candidate buffer of one build (see [`PAIR_BUF`]): what every pivot's exact test offers
/// its pairs to.
struct Selection<'a> {
    pairs: &'a mut [Pair; PAIR_BUF],
    count: &'a mut [u32; SORT_BUCKETS],
    len: usize,
    /// Set at the first cut: the largest pair kept by it.
    threshold: Option<Pair>,
    /// What a slack must not exceed to be offered at all: the threshold's slack, or the
    /// margin's before the first cut [m].
    limit: f64,
    keep_limit: f64,
    /// The smallest slack there is: −(d_a + d_o) [m].
    lo: f64,
    /// Pairs with slack ≤ the margin offered: all of them until the first cut; after it,
    /// those the shrinking tubes still reach (> [`PAIR_CAP`] either way).
    candidates: u64,
}

impl Selection<'_> {
    /// Offers every pair of pivot `j` (at `p_s`) whose obstacle the walk `rings` of its tube
    /// through `grid` reaches (`items` the grid's, `obs` the survivors), the tube following
    /// the buffer's threshold as it falls. Bounded work: one [`Grid::tube`] walk, O(1) per
    /// obstacle visited.
    #[allow(clippy::too_many_arguments)]
    fn walk_pivot(
        &mut self,
        grid: &Grid,
        items: &[u32],
        obs: &[Vec3],
        p_c0: Vec3,
        p_s: Vec3,
        j: u32,
        reach: f64,
        tol: f64,
        rings: Rings,
    ) {
        let ray = CaptureRay::new(p_c0, p_s);
        grid.tube(p_s, self.limit + reach + tol, rings, items, |k| {
            if let Some(&p_o) = obs.get(k as usize) {
                self.offer(ray.slack_below(p_o, reach, self.limit), j, k);
            }
            self.limit + reach + tol
        });
    }

    /// Offers the pair (`slack`, j, k): kept when it is among the [`PAIR_CAP`] smallest so far
    /// in the total order (slack, j, k). Bounded work: O(1) amortised (a cut of the buffer,
    /// O([`PAIR_BUF`] + [`SORT_BUCKETS`]), frees [`PAIR_CAP`] places).
    #[inline]
    fn offer(&mut self, slack: f64, j: u32, k: u32) {
        if !(slack <= self.keep_limit) {
            return;
        }
        self.candidates += 1;
        if slack > self.limit {
            // > the threshold's slack: refused without the total order.
            return;
        }
        let pair = Pair { slack, j, k };
        if self.threshold.is_some_and(|t| !pair.less(&t)) {
            // ≥ the largest of PAIR_CAP smaller pairs already kept.
            return;
        }
        if self.len >= PAIR_BUF {
            // Cut back to the PAIR_CAP smallest (see PAIR_BUF); the buckets span the slacks
            // the buffer can hold.
            let range = (self.lo, self.limit + 2.0 * SLACK_EPS);
            self.threshold = cut_pairs(self.pairs, self.len, range, self.count);
            self.limit = self
                .threshold
                .map_or(self.keep_limit, |t| t.slack.min(self.keep_limit));
            self.len = PAIR_CAP;
            if self.threshold.is_some_and(|t| !pair.less(&t)) {
                return;
            }
        }
        if let Some(x) = self.pairs.get_mut(self.len) {
            *x = pair;
        }
        self.len += 1;
    }
}

/// Builds the view grid over the survivors `obs` the first time a walk needs it (`built`
/// says whether it is). Bounded work: as [`Grid::build`], once per build.
fn ensure_grid(
    built: &mut bool,
    grid: &mut Grid,
    obs: &[Vec3],
    p_c0: Vec3,
    axis0: Vec3,
    items: &mut [u32; FRAME_CAP],
    scratch: &mut [u32; FRAME_CAP],
) {
    if !*built {
        grid.build(obs, p_c0, axis0, items, scratch);
        *built = true;
    }
}

/// A segment a → b with a culling radius: [`Seg::near`] is true when a point lies within
/// `radius` of it (squared distances, no sqrt; NaN points are never near).
#[derive(Clone, Copy, Debug)]
struct Seg {
    a: Vec3,
    ab: Vec3,
    inv_l2: f64,
    r2: f64,
}

impl Seg {
    fn new(a: Vec3, b: Vec3, radius: f64) -> Self {
        let ab = b - a;
        let l2 = ab.dot(&ab);
        Seg {
            a,
            ab,
            inv_l2: if l2 > 0.0 { 1.0 / l2 } else { 0.0 },
            r2: radius * radius,
        }
    }
    #[inline]
    fn near(&self, q: Vec3) -> bool {
        let aq = q - self.a;
        let t = aq.dot(&self.ab) * self.inv_l2;
        // `max`/`min` rather than `clamp`: no assertion (no panic path), and NaN gives 0.
        #[allow(clippy::manual_clamp)]
        let t = t.max(0.0).min(1.0);
        let d = aq - self.ab * t;
        d.dot(&d) <= self.r2
    }
}

/// The cull of one pivot group by the tight slack ([`reach_slack`]) rather than the plain
/// distance: a superset of the obstacles any of the group's pivots keeps at slack ≤ `limit`.
///
/// Why it holds. For one pivot (ray length L, the obstacle's projection s = λL, its distance h
/// to the line, P = h − reach), a kept pair has plain ≤ limit, so h ≤ reach + limit; where the
/// tight bound is computed, a = h(1 − sin²θ) − reach ≥ P/2 and sin θ = min(t, ½, √(P/2h)),
/// so keeping it (tight − allowance ≤ limit, m = limit + allowance) needs P ≤ 2(1 − λ)m, or
/// s ≤ 2m, or P ≤ 2(reach + limit)(m/s)²; the bound's fallbacks (λ ≤ 0, 1 − λ < 10⁻³,
/// h ≤ reach) keep at most the plain cylinder. For a group with central segment p_c → c
/// (length L_c) and radius ρ, every pivot's s lies within σ = ‖p_o − p_c‖ ρ/(L_c − ρ) of the
/// central s_c, its L within ρ of L_c, and its line distance h ≥ h_c − λρ. So the obstacle is
/// kept by some pivot only if h_c ≤ reach + λ_max ρ + max(2 u_max m, 2 (reach + limit)(m/s_min)²)
/// — or anywhere in the plain cylinder when s_min ≤ 2m or the λ range meets [1 − 10⁻³, 1).
/// Tested against the brute force (the kept sets are equal).
#[derive(Clone, Copy, Debug)]
struct Trumpet {
    seg: Seg,
    l_c: f64,
    rho: f64,
    kappa: f64,
    reach: f64,
    limit: f64,
    m: f64,
    tol: f64,
    /// False when the tight part cannot apply (limit ≤ 0, a group as wide as its ray, a
    /// degenerate ray): only the plain cylinder culls.
    tight: bool,
}

impl Trumpet {
    /// The cull of the group (c, ρ) at `limit` [m]; `tol` the build's rounding allowance,
    /// `p_c_amax` = max |p_c| (for the bound's allowance). Bounded work: O(1).
    #[inline]
    fn new(p_c: Vec3, c: Vec3, rho: f64, reach: f64, limit: f64, tol: f64, p_c_amax: f64) -> Self {
        let seg = Seg::new(p_c, c, limit + reach + tol + rho);
        let l_c = (c - p_c).norm();
        // The largest allowance of slack_below over the group's pivots (+ the obstacle's own
        // term, bounded through the plain cylinder's reach of p_c).
        let allowance =
            1e-11 * (1.0 + p_c_amax + l_c + rho) + 1e-11 * (p_c_amax + l_c + rho + reach + limit);
        let m = limit + allowance + tol;
        let tight = limit > 0.0 && l_c > 2.0 * rho && l_c.is_finite() && m.is_finite();
        Trumpet {
            seg,
            l_c,
            rho,
            kappa: if tight { rho / (l_c - rho) } else { 0.0 },
            reach,
            limit,
            m,
            tol,
            tight,
        }
    }

    /// True unless no pivot of the group can keep `p_o` (see the type's note; NaN → true).
    /// Bounded work: O(1), ≤ 2 sqrt.
    #[inline]
    fn admits(&self, p_o: Vec3) -> bool {
        let aq = p_o - self.seg.a;
        let t = aq.dot(&self.seg.ab) * self.seg.inv_l2;
        #[allow(clippy::manual_clamp)]
        let tc = t.max(0.0).min(1.0);
        let d = aq - self.seg.ab * tc;
        if d.dot(&d) > self.seg.r2 {
            return false;
        }
        if !self.tight {
            return true;
        }
        let q2 = aq.dot(&aq);
        let s_c = t * self.l_c;
        let sigma = libm::sqrt(q2) * self.kappa;
        let s_lo = s_c - sigma;
        let s_hi = s_c + sigma;
        let m = self.m;
        if !(s_lo > 2.0 * m) {
            return true;
        }
        let lam_lo = s_lo / (self.l_c + self.rho);
        let lam_hi = s_hi / (self.l_c - self.rho);
        if !(lam_hi < 1.0 - REACH_U_MIN || lam_lo >= 1.0) {
            // The λ range meets the fallback band [1 − 10⁻³, 1): the plain cylinder.
            return true;
        }
        let u_max = (1.0 - lam_lo).max(0.0);
        let shell = 2.0 * (self.reach + self.limit) * (m / s_lo) * (m / s_lo);
        let e = (2.0 * u_max * m).max(shell);
        let rad = self.reach + lam_hi.max(0.0) * self.rho + e + self.tol;
        let h2 = q2 - s_c * s_c;
        !(h2 > rad * rad)
    }
}

/// Centroid c and radius ρ = max ‖p_s − c‖ [m] of the pivots `order[from..to]`, or None when
/// the range is empty. Bounded work: O(to − from).
fn group_centre(stem: &[Vec3], order: &[u16], from: usize, to: usize) -> Option<(Vec3, f64)> {
    let mut c = Vec3::zeros();
    let mut n = 0usize;
    for &j in order.iter().take(to).skip(from) {
        if let Some(p) = stem.get(j as usize) {
            c += p;
            n += 1;
        }
    }
    if n == 0 {
        return None;
    }
    let c = c / n as f64;
    let mut rho: f64 = 0.0;
    for &j in order.iter().take(to).skip(from) {
        if let Some(p) = stem.get(j as usize) {
            rho = rho.max((p - c).norm());
        }
    }
    Some((c, rho))
}

/// In-place heap sort of `v` ascending by the strict order `less` (no allocation, no panic
/// path: every index is checked). O(n log n).
fn heap_sort_by<T: Copy>(v: &mut [T], less: impl Fn(&T, &T) -> bool) {
    fn sift<T: Copy>(v: &mut [T], mut i: usize, len: usize, less: &impl Fn(&T, &T) -> bool) {
        loop {
            let l = 2 * i + 1;
            if l >= len {
                break;
            }
            let mut big = l;
            if let (Some(a), Some(b)) = (v.get(l), v.get(l + 1)) {
                if l + 1 < len && less(a, b) {
                    big = l + 1;
                }
            }
            match (v.get(i), v.get(big)) {
                (Some(a), Some(b)) if less(a, b) => {
                    let (x, y) = (*a, *b);
                    if let Some(s) = v.get_mut(i) {
                        *s = y;
                    }
                    if let Some(s) = v.get_mut(big) {
                        *s = x;
                    }
                    i = big;
                }
                _ => break,
            }
        }
    }
    let len = v.len();
    let mut i = len / 2;
    while i > 0 {
        i -= 1;
        sift(v, i, len, &less);
    }
    let mut end = len;
    while end > 1 {
        end -= 1;
        if let (Some(&a), Some(&b)) = (v.first(), v.get(end)) {
            if let Some(s) = v.get_mut(0) {
                *s = b;
            }
            if let Some(s) = v.get_mut(end) {
                *s = a;
            }
        }
        sift(v, 0, end, &less);
    }
}

/// The monotone slack → bucket map of [`sort_pairs`] and [`cut_pairs`] over `range`: a pair in a
/// lower bucket has a strictly smaller slack.
#[derive(Clone, Copy)]
struct Buckets {
    lo: f64,
    scale: f64,
}

impl Buckets {
    fn new(range: (f64, f64)) -> Self {
        let (lo, hi) = range;
        let width = hi - lo;
        let scale = if width > 0.0 && width.is_finite() {
            SORT_BUCKETS as f64 / width
        } else {
            0.0
        };
        Buckets { lo, scale }
    }
    /// Float → int casts saturate (NaN → 0): always in 0..SORT_BUCKETS.
    #[inline]
    fn of(&self, p: &Pair) -> usize {
        (((p.slack - self.lo) * self.scale) as usize).min(SORT_BUCKETS - 1)
    }
}

/// Keeps in `pairs[..PAIR_CAP]` exactly the [`PAIR_CAP`] smallest of `pairs[..len]` by the total
/// order (slack, j, k), in no particular order except that the largest kept is last, and returns
/// it (the new threshold; `None` when `len` ≤ [`PAIR_CAP`], nothing cut). A histogram of the
/// slack buckets finds the bucket b* where the count reaches [`PAIR_CAP`]; the pairs below it
/// are all kept, those above all dropped, and only b*'s pairs are sorted to take the rest.
///
/// Bounded work: three passes over `len` ≤ [`PAIR_BUF`] pairs, O(SORT_BUCKETS), and a sort of
/// one bucket (insertion ≤ [`INSERTION_MAX`], else heap sort: ≤ O(len log len) when every slack
/// ties).
fn cut_pairs(
    pairs: &mut [Pair; PAIR_BUF],
    len: usize,
    range: (f64, f64),
    count: &mut [u32; SORT_BUCKETS],
) -> Option<Pair> {
    let len = len.min(PAIR_BUF);
    if len <= PAIR_CAP {
        return None;
    }
    let bk = Buckets::new(range);
    for c in count.iter_mut() {
        *c = 0;
    }
    for p in pairs.iter().take(len) {
        if let Some(c) = count.get_mut(bk.of(p)) {
            *c += 1;
        }
    }
    // b*: the first bucket where the running count reaches PAIR_CAP (below < PAIR_CAP ≤
    // below + count[b*]).
    let mut below = 0usize;
    let mut b_star = SORT_BUCKETS - 1;
    for (b, &c) in count.iter().enumerate() {
        if below + c as usize >= PAIR_CAP {
            b_star = b;
            break;
        }
        below += c as usize;
    }
    // Keep the buckets ≤ b* (in place: the write index never passes the read index) ...
    let mut w = 0usize;
    for r in 0..len {
        let Some(&x) = pairs.get(r) else {
            break;
        };
        if bk.of(&x) <= b_star {
            if let Some(d) = pairs.get_mut(w) {
                *d = x;
            }
            w += 1;
        }
    }
    // ... move b*'s pairs behind the others ...
    let mut split = 0usize;
    for r in 0..w {
        let Some(&x) = pairs.get(r) else {
            break;
        };
        if bk.of(&x) < b_star {
            let Some(&y) = pairs.get(split) else {
                break;
            };
            if let Some(d) = pairs.get_mut(split) {
                *d = x;
            }
            if let Some(d) = pairs.get_mut(r) {
                *d = y;
            }
            split += 1;
        }
    }
    // ... and take the smallest of them.
    if let Some(tail) = pairs.get_mut(split..w) {
        if tail.len() <= INSERTION_MAX {
            insertion_sort(tail);
        } else {
            heap_sort_by(tail, |a, b| a.less(b));
        }
    }
    pairs.get(PAIR_CAP - 1).copied()
}

/// Sorts `pairs[..len]` ascending by (slack, j, k) in place: a monotone bucketing of the
/// slacks over `range` (an in-place cycle permutation into buckets, so every inversion left is
/// inside a bucket), then each bucket by insertion (≤ [`INSERTION_MAX`] pairs) or heap sort.
/// Bounded work: O(len + SORT_BUCKETS) + Σ_b min(b², b log b) ≤ O(len log len).
fn sort_pairs(
    pairs: &mut [Pair; PAIR_BUF],
    len: usize,
    range: (f64, f64),
    next: &mut [u32; SORT_BUCKETS],
    end: &mut [u32; SORT_BUCKETS],
) {
    let len = len.min(PAIR_BUF);
    let bk = Buckets::new(range);
    let bucket = |p: &Pair| bk.of(p);
    for c in end.iter_mut() {
        *c = 0;
    }
    for p in pairs.iter().take(len) {
        if let Some(c) = end.get_mut(bucket(p)) {
            *c += 1;
        }
    }
    let mut acc = 0u32;
    for (n, e) in next.iter_mut().zip(end.iter_mut()) {
        *n = acc;
        acc += *e;
        *e = acc;
    }
    for b in 0..SORT_BUCKETS {
        let stop = end.get(b).copied().unwrap_or(0) as usize;
        loop {
            let at = next.get(b).copied().unwrap_or(u32::MAX) as usize;
            if at >= stop {
                break;
            }
            let Some(&x) = pairs.get(at) else {
                break;
            };
            let bx = bucket(&x);
            if bx == b {
                if let Some(n) = next.get_mut(b) {
                    *n += 1;
                }
            } else {
                // Move x to its bucket's cursor; what was there comes here (bx > b: only
                // unfilled buckets have elements out of place).
                let Some(n) = next.get_mut(bx) else {
                    break;
                };
                let to = *n as usize;
                *n += 1;
                let Some(&y) = pairs.get(to) else {
                    break;
                };
                if let Some(s) = pairs.get_mut(to) {
                    *s = x;
                }
                if let Some(s) = pairs.get_mut(at) {
                    *s = y;
                }
            }
        }
    }
    let mut from = 0usize;
    for &e in end.iter() {
        let to = (e as usize).min(len);
        if let Some(seg) = pairs.get_mut(from..to) {
            if seg.len() <= INSERTION_MAX {
                insertion_sort(seg);
            } else {
                heap_sort_by(seg, |a, b| a.less(b));
            }
        }
        from = to;
    }
}

fn insertion_sort(v: &mut [Pair]) {
    for i in 1..v.len() {
        let mut k = i;
        while k > 0 {
            match (v.get(k - 1), v.get(k)) {
                (Some(&a), Some(&b)) if b.less(&a) => {
                    if let Some(s) = v.get_mut(k - 1) {
                        *s = b;
                    }
                    if let Some(s) = v.get_mut(k) {
                        *s = a;
                    }
                    k -= 1;
                }
                _ => break,
            }
        }
    }
}

/// First-order low-pass of V_cu (the paper's remedy for its discontinuity in time):
/// τ ẏ = V_cu − y, discretised exactly for an input held over the step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnveilFilter {
    y: Vector6<f64>,
}

impl Default for UnveilFilter {
    fn default() -> Self {
        Self::new()
    }
}

impl UnveilFilter {
    /// Starts at zero.
    pub const fn new() -> Self {
        UnveilFilter {
            y: Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        }
    }
    /// One step towards `v_cu` over `dt` [s] with time constant `tau` [s]; returns the filtered
    /// twist. A non-finite input leaves the state unchanged. Bounded work: O(1).
    pub fn update(&mut self, v_cu: &Vector6<f64>, dt: f64, tau: f64) -> Vector6<f64> {
        if v_cu.iter().all(|x| x.is_finite()) {
            let a = crate::reach::first_order_alpha(dt, tau);
            self.y += (v_cu - self.y) * a;
        }
        self.y
    }
    /// The filtered twist.
    pub fn value(&self) -> Vector6<f64> {
        self.y
    }
    /// Back to zero.
    pub fn reset(&mut self) {
        self.y = Vector6::zeros();
    }
}

#[cfg(test)]
mod tests;
