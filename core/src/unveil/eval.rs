//! The per-cycle side of the pair index: eqs. (7), (9)–(11) for every kept pair whose slack
//! is within the camera's displacement, laid out so that the compiler vectorises it.
//!
//! [`EvalPairs`] holds the kept pairs as a structure of arrays in slack order: each pair's
//! pivot p_s and obstacle offset b = p_o − p_s copied (so a pair needs no lookup), its slack
//! and its pivot index. [`EvalPairs::omega_sums`] then runs, over the prefix of pairs the
//! cycle evaluates:
//!
//! 1. one branch-free pass computing each pair's ω_j,k ([`lane`]) into per-pair scratch: the
//!    decisions of eqs. (9)–(10) (t in the open interval, r̂ < d_a) are masks that select the
//!    value or +0, never branches, and the barrier's ln and the distance are [`ln_1m`] and
//!    [`rsqrt_iter`], built from ×, ÷, +, − and bit operations only, so that the pass is one
//!    straight-line loop body without calls, which the compiler vectorises (two pairs per
//!    instruction with x86_64's baseline SSE2; no target feature is enabled; `precut bench`
//!    counts the instructions);
//! 2. only when some pair of the prefix has p̂ = p_o (‖p̂ − p_o‖ < [`MIN_DIRECTION`], where the
//!    push direction is undefined): a scalar pass recomputing those pairs with the fallback
//!    direction ([`fallback_normal`]);
//! 3. a scalar pass adding the terms into ω_s_j (eq. 11) in slack order.
//!
//! Determinism: every operation of a pair's term is a basic IEEE-754 binary64 operation (+, −,
//! ×, ÷, comparisons, selections and bit operations; no library call, no fused multiply-add,
//! no reassociation: Rust contracts nothing), and the sums run in one fixed order (pairs in
//! slack order into their pivot's ω_s_j, then pivots in index order). A pair's term, and
//! V_cu, are therefore the same bits run to run, build to build, vectorised or not, and on
//! every target with IEEE-754 binary64 arithmetic in round-to-nearest.

// `!(x < y)` is deliberate: it is true for NaN, which must take the safe branch.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use super::{fallback_normal, Pair, UnveilParams, MIN_DIRECTION, MIN_RAY, PAIR_CAP};
use crate::cloud::STEM_CAP;
use crate::Vec3;

/// Relative error bound of [`ln_1m`] against `libm::log1p(−x²)` over the barrier's whole
/// range x² ∈ [0, 1) (a seeded sweep of 3·10⁶ points in the tests; the largest seen is
/// 4.8e-16, ≈ 2 ulp).
pub const LN_1M_REL_ERR: f64 = 1e-15;

/// Relative error bound of [`rsqrt_iter`] against 1/`libm::sqrt`, and of x · rsqrt_iter(x)
/// against `libm::sqrt` (a seeded sweep of 10⁶ points over 10⁻³⁰⁰ … 10³⁰⁰ in the tests; the
/// largest seen are 4.0e-16 and 4.4e-16).
pub const RSQRT_ITER_REL_ERR: f64 = 1e-15;

/// Coefficients of G(z) ≈ (2 atanh(√z)/√z − 2)/z = 2/3 + 2z/5 + 2z²/7 + … on
/// z ∈ [0, 0.0295] (|s| ≤ 3 − 2√2, with room for rounding): the degree-6 polynomial that
/// interpolates it at the 7 Chebyshev nodes of the interval, computed with 50 digits and
/// rounded to f64. Then 2 + z G(z) is within 4.8e-18 of 2 atanh(√z)/√z relative (checked
/// at 50 digits on 2,001 points of the interval; G's Taylor series needs 9 terms, to 2z⁸/19).
const ATANH_G: [f64; 7] = [
    0.666666666666667,
    0.3999999999989819,
    0.28571428626570206,
    0.2222221103781659,
    0.18182896183483085,
    0.15331487235865734,
    0.14619343453512615,
];

/// ln(1 − x²) for `x2` = x² ∈ [0, 1], what eq. (9)'s gain needs per pair: x = (d_a − r̂)/d_a
/// with r̂ clamped to [floor, d_a), so x² ∈ [0, (1 − floor/d_a)²] ⊂ [0, 1).
///
/// With u = 1 − x² (rounded) = 2^e m, m ∈ [√½, √2) (e read from the bits of u√2):
/// ln u = e ln 2 + ln m and ln m = 2 atanh(s), s = (m − 1)/(m + 1), |s| ≤ 3 − 2√2 < 0.1716,
/// as s (2 + z G(z)), z = s², G the polynomial [`ATANH_G`] (≤ 4.8e-18 relative). The
/// numerator m − 1 is taken as (2⁻ᵉ − 1) − x² 2⁻ᵉ (2⁻ᵉ a power of two, so both terms are exact
/// and the difference is rounded once): the unrounded (1 − x²) 2⁻ᵉ − 1, which is exactly −x²
/// when e = 0. That is where u's own rounding would matter (x² small, ln(1 − x²) ≈ −x²): so the
/// result keeps its relative accuracy down to x² → 0 (as log1p does) without a correction
/// step or a case for u = 1. x² = 1 gives −∞, as log1p(−1) does.
///
/// Branch-free (one selection, for x² = 1), so that the pair loop vectorises: e and 2⁻ᵉ are
/// read from the bits (e turned into a float by the 2⁵² trick: SSE2 has no 64-bit integer
/// conversion). Only +, −, ×, ÷ and bit operations: the same bits on every IEEE-754 target.
/// Error: ≤ [`LN_1M_REL_ERR`] relative to `libm::log1p(−x²)`. For x² > 1 or NaN the result is
/// meaningless (NaN or finite garbage); callers never pass those (the pair loop discards such
/// lanes by its masks). Bounded work: O(1), one division, no loop.
#[inline(always)]
pub fn ln_1m(x2: f64) -> f64 {
    const EXP: u64 = 0x7ff0_0000_0000_0000;
    /// 2⁵² as the bits of an f64 whose low mantissa bits take a small integer exactly.
    const TWO_52: u64 = 0x4330_0000_0000_0000;
    /// 2⁵² + 1023: subtracting it leaves the unbiased exponent.
    const BIAS: f64 = 4_503_599_627_371_519.0;
    /// The bits of 2⁻ᴱ are this minus the exponent field of 2ᴱ.
    const INV: u64 = 0x7fe0_0000_0000_0000;
    let u = 1.0 - x2;
    // u√2 = 2^e m', m' ∈ [1, 2), so u = 2^e m with m = m'/√2 ∈ [√½, √2): e and 2⁻ᵉ from the
    // bits of u√2 (its rounding only moves a u at a boundary to the other side: harmless).
    let bits = (u * core::f64::consts::SQRT_2).to_bits();
    let e = f64::from_bits(TWO_52 | (bits >> 52)) - BIAS;
    let sc = f64::from_bits(INV.wrapping_sub(bits & EXP));
    let s = ((sc - 1.0) - x2 * sc) / (u * sc + 1.0);
    let z = s * s;
    // 2 atanh(s) = s · p(z), p(z) = 2 + z G(z) (see ATANH_G), Horner in z = s².
    let [g0, g1, g2, g3, g4, g5, g6] = ATANH_G;
    let p = 2.0 + z * (g0 + z * (g1 + z * (g2 + z * (g3 + z * (g4 + z * (g5 + z * g6))))));
    let v = e * core::f64::consts::LN_2 + s * p;
    if u > 0.0 {
        v
    } else {
        f64::NEG_INFINITY
    }
}

/// 1/√x by Newton's iteration y ← y (3/2 − (x/2) y²) from the exponent-halving guess (the
/// bits halved and subtracted from a constant, chosen by a search over the mantissa range to
/// be within 3.5 % of 1/√x for every normal x), four times (relative error 3.5e-2 → 1.8e-3
/// → 4.8e-6 → 3.4e-11 → below rounding): within [`RSQRT_ITER_REL_ERR`] of 1/√x for every
/// normal x > 0, and x · rsqrt_iter(x) within it of √x. Only × and − and bit operations (no
/// division: the library's sqrt is an opaque instruction per value and would keep the pair
/// loop from vectorising), the same bits on every IEEE-754 target. For x = 0 or subnormal the
/// result is finite and x · rsqrt_iter(x) ≤ 2⁻⁵⁰⁰, below [`MIN_DIRECTION`], which is all the
/// caller asks of it there (tested); +∞ gives ±∞ or NaN, NaN gives NaN (the caller's distance
/// x · rsqrt_iter(x) is then not finite). Bounded work: O(1), no loop.
#[inline(always)]
pub fn rsqrt_iter(x: f64) -> f64 {
    const K: u64 = 0x5fe6_ec84_0000_0000;
    let h = 0.5 * x;
    let mut y = f64::from_bits(K.wrapping_sub(x.to_bits() >> 1));
    y *= 1.5 - h * y * y;
    y *= 1.5 - h * y * y;
    y *= 1.5 - h * y * y;
    y * (1.5 - h * y * y)
}

/// What one pair's evaluation needs besides its two points: the parameters of eq. (9) and the
/// camera position, taken once per cycle.
#[derive(Clone, Copy, Debug)]
pub(super) struct Consts {
    pub p_c: [f64; 3],
    pub d_a: f64,
    pub two_d_a: f64,
    pub d_o: f64,
    pub floor: f64,
}

impl Consts {
    pub fn new(p_c: Vec3, p: &UnveilParams) -> Consts {
        Consts {
            p_c: [p_c.x, p_c.y, p_c.z],
            d_a: p.d_a,
            two_d_a: 2.0 * p.d_a,
            d_o: p.d_o,
            floor: p.barrier_floor,
        }
    }
}

/// One pair's ω_j,k as the branch-free pass computes it, and what the fallback direction needs.
#[derive(Clone, Copy, Debug)]
pub(super) struct Lane {
    /// ω_j,k, or +0 when the pair does not contribute or needs the fallback direction.
    pub w: [f64; 3],
    /// The pair contributes but ‖p̂ − p_o‖ < [`MIN_DIRECTION`]: its ω uses the fallback
    /// direction ([`fallback`]).
    pub fallback: bool,
    /// p̄_cs = p_s − p_c [m].
    pub p_cs: [f64; 3],
    /// s / (‖p̄_cs‖² (1 − q)), s the barrier gain of eq. (9).
    pub gain: f64,
}

#[inline(always)]
fn sel(m: bool, v: f64) -> f64 {
    if m {
        v
    } else {
        0.0
    }
}

/// Eqs. (7), (9), (10) for the pair (p_s, p_o) and the camera at `c.p_c`, without branches,
/// from the pivot `s` = p_s and the pair's `b` = p_o − p_s (fixed per pair, packed at build).
///
/// - Eq. (7): with p̄_co = p̄_cs + b, q = p̄_csᵀp̄_co/‖p̄_cs‖² = t/‖p̄_cs‖ is 1 + p̄_csᵀb/‖p̄_cs‖²;
///   the code keeps q − 1 = p̄_csᵀb/‖p̄_cs‖² (so 1 − q, which eq. (10) divides by, has no
///   cancellation). Middle case: p̂ = p_c + q p̄_cs, so p̂ − p_o = (q − 1) p̄_cs − b and
///   p̂ − p_s = (q − 1) p̄_cs.
/// - Eq. (10), the open interval: t ∈ (0, ‖p̄_cs‖) is q ∈ (0, 1), i.e. q − 1 ∈ (−1, 0); a ray
///   shorter than [`MIN_RAY`] gives nothing (a non-finite one gives a NaN or zero q − 1).
/// - r̂ = ‖p̂ − p_o‖ − d_o < d_a, clamped below at the floor; eq. (9)'s gain
///   s = −2 (d_a − r̂) ln(1 − x²) / (r̂ (2 d_a − r̂)), x = (d_a − r̂)/d_a ([`ln_1m`]).
/// - Eqs. (9)–(10): ω = (p̂ − p_s) × (p̂ − p_o) · s / (‖p̂ − p_o‖ ‖p̂ − p_s‖²), which with the
///   differences above is (p̄_cs × b) · s / (‖p̂ − p_o‖ ‖p̄_cs‖² (1 − q)): one cross product,
///   and 1 − q > 0 inside the interval.
///
/// Bounded work: O(1), no loop, no call.
#[inline(always)]
pub(super) fn lane(b: [f64; 3], s: [f64; 3], c: &Consts) -> Lane {
    let [pcx, pcy, pcz] = c.p_c;
    let (csx, csy, csz) = (s[0] - pcx, s[1] - pcy, s[2] - pcz);
    let l2 = csx * csx + csy * csy + csz * csz;
    let qm1 = (csx * b[0] + csy * b[1] + csz * b[2]) / l2;
    // Eq. (10): q ∈ (0, 1), on a ray of at least MIN_RAY (false for NaN).
    let on_ray = (l2 >= MIN_RAY * MIN_RAY) & (qm1 > -1.0) & (qm1 < 0.0);
    // Eq. (7), middle case: p̂ − p_o.
    let (dx, dy, dz) = (csx * qm1 - b[0], csy * qm1 - b[1], csz * qm1 - b[2]);
    let d2 = dx * dx + dy * dy + dz * dz;
    let inv_dist = rsqrt_iter(d2);
    let dist = d2 * inv_dist;
    let r_hat = dist - c.d_o;
    let contributes = on_ray & (r_hat < c.d_a);
    let dir_ok = dist >= MIN_DIRECTION;
    let keep = contributes & dir_ok;
    // Eq. (9): r̂ clamped at the floor (a NaN r̂ is masked off by `contributes`).
    let r = if r_hat > c.floor { r_hat } else { c.floor };
    let x = (c.d_a - r) / c.d_a;
    let den = r * (c.two_d_a - r);
    // −s r̂ (2 d_a − r̂) = 2 (d_a − r̂) ln(1 − x²) < 0.
    let num = 2.0 * (c.d_a - r) * ln_1m(x * x);
    // Eqs. (9)–(10): ω = (p̄_cs × b) s / (‖p̂ − p_o‖ ‖p̄_cs‖² (1 − q)), with 1 − q = −(q − 1).
    let g = num / (den * (l2 * qm1));
    let f = g * inv_dist;
    Lane {
        w: [
            sel(keep, (csy * b[2] - csz * b[1]) * f),
            sel(keep, (csz * b[0] - csx * b[2]) * f),
            sel(keep, (csx * b[1] - csy * b[0]) * f),
        ],
        fallback: contributes & !dir_ok,
        p_cs: [csx, csy, csz],
        gain: g,
    }
}

/// b = p_o − p_s, what [`lane`] takes of the obstacle (the same bits at pack and in
/// [`pair_omega`]).
#[inline]
fn rel(p_o: Vec3, p_s: Vec3) -> [f64; 3] {
    [p_o.x - p_s.x, p_o.y - p_s.y, p_o.z - p_s.z]
}

/// A fallback pair's ω_j,k when p̂ = p_o: (p̂ − p_s) × n · s / ‖p̂ − p_s‖², n =
/// [`fallback_normal`]`(p̄_cs)` the fixed direction ⟂ the ray; with p̂ − p_s = (q − 1) p̄_cs
/// that is (n × p̄_cs) · s / (‖p̄_cs‖² (1 − q)). Bounded work: O(1), one sqrt.
#[inline]
pub(super) fn fallback(l: &Lane) -> [f64; 3] {
    let n = fallback_normal(Vec3::new(l.p_cs[0], l.p_cs[1], l.p_cs[2]));
    let [cx, cy, cz] = l.p_cs;
    [
        (n.y * cz - n.z * cy) * l.gain,
        (n.z * cx - n.x * cz) * l.gain,
        (n.x * cy - n.y * cx) * l.gain,
    ]
}

/// One pair's ω_j,k exactly as [`EvalPairs::omega_sums`] computes it (the same [`lane`], then
/// the fallback direction where it needs one): `None` when the pair does not contribute
/// (eq. 10's interval, r̂ < d_a, ‖p̂ − p_s‖ > 0). The scalar reference of the vectorised
/// pass. Bounded work: O(1).
pub(super) fn pair_omega(p_c: Vec3, p_s: Vec3, p_o: Vec3, p: &UnveilParams) -> Option<Vec3> {
    let c = Consts::new(p_c, p);
    let l = lane(rel(p_o, p_s), [p_s.x, p_s.y, p_s.z], &c);
    if l.fallback {
        let [x, y, z] = fallback(&l);
        return Some(Vec3::new(x, y, z));
    }
    let w = Vec3::new(l.w[0], l.w[1], l.w[2]);
    // A contributing pair's ω is zero only when p̄_cs × b is (or underflows): as no term.
    if w == Vec3::zeros() {
        None
    } else {
        Some(w)
    }
}

/// The kept pairs of a [`super::PairIndex`] in evaluation (slack) order, as a structure of
/// arrays, and the per-pair scratch of one evaluation.
///
/// Memory: 82 B per pair of [`PAIR_CAP`] (≈ 670 KB), inline.
pub(super) struct EvalPairs {
    /// Pairs packed (≤ [`PAIR_CAP`]).
    n: usize,
    /// Slack at capture [m], ascending (the build's order).
    slack: [f64; PAIR_CAP],
    /// Pivot index j (< [`STEM_CAP`] ≤ u16::MAX).
    j: [u16; PAIR_CAP],
    /// b = p_o_k − p_s_j [m].
    bx: [f64; PAIR_CAP],
    by: [f64; PAIR_CAP],
    bz: [f64; PAIR_CAP],
    /// The pivot p_s_j [m].
    sx: [f64; PAIR_CAP],
    sy: [f64; PAIR_CAP],
    sz: [f64; PAIR_CAP],
    /// Per-cycle scratch: each evaluated pair's ω_j,k.
    wx: [f64; PAIR_CAP],
    wy: [f64; PAIR_CAP],
    wz: [f64; PAIR_CAP],
}

const _: () = assert!(STEM_CAP <= u16::MAX as usize + 1 && STEM_CAP.is_power_of_two());

impl EvalPairs {
    pub const fn new() -> EvalPairs {
        EvalPairs {
            n: 0,
            slack: [0.0; PAIR_CAP],
            j: [0; PAIR_CAP],
            bx: [0.0; PAIR_CAP],
            by: [0.0; PAIR_CAP],
            bz: [0.0; PAIR_CAP],
            sx: [0.0; PAIR_CAP],
            sy: [0.0; PAIR_CAP],
            sz: [0.0; PAIR_CAP],
            wx: [0.0; PAIR_CAP],
            wy: [0.0; PAIR_CAP],
            wz: [0.0; PAIR_CAP],
        }
    }

    /// Packs the kept pairs (in their order) with copies of their pivot p_s and of the
    /// obstacle's offset b = p_o − p_s. A pair
    /// whose index lies outside `stem` or `obs` (never, from a build) is left out, as the
    /// evaluation always skipped it. Bounded work: O(pairs) copies, ≤ [`PAIR_CAP`].
    pub fn pack(&mut self, pairs: &[Pair], stem: &[Vec3], obs: &[Vec3]) {
        let mut n = 0usize;
        for pair in pairs.iter().take(PAIR_CAP) {
            let (Some(p_s), Some(p_o)) = (stem.get(pair.j as usize), obs.get(pair.k as usize))
            else {
                continue;
            };
            if let (Some(sl), Some(j), Some(bx), Some(by), Some(bz), Some(sx), Some(sy), Some(sz)) = (
                self.slack.get_mut(n),
                self.j.get_mut(n),
                self.bx.get_mut(n),
                self.by.get_mut(n),
                self.bz.get_mut(n),
                self.sx.get_mut(n),
                self.sy.get_mut(n),
                self.sz.get_mut(n),
            ) {
                *sl = pair.slack;
                *j = pair.j as u16;
                [*bx, *by, *bz] = rel(*p_o, *p_s);
                (*sx, *sy, *sz) = (p_s.x, p_s.y, p_s.z);
                n += 1;
            }
        }
        self.n = n;
    }

    /// Makes `self` the same packed pairs as `src` (the used prefix only). Bounded work:
    /// O(pairs) copies.
    pub fn copy_from(&mut self, src: &EvalPairs) {
        let n = src.n.min(PAIR_CAP);
        self.n = n;
        self.slack[..n].copy_from_slice(&src.slack[..n]);
        self.j[..n].copy_from_slice(&src.j[..n]);
        self.bx[..n].copy_from_slice(&src.bx[..n]);
        self.by[..n].copy_from_slice(&src.by[..n]);
        self.bz[..n].copy_from_slice(&src.bz[..n]);
        self.sx[..n].copy_from_slice(&src.sx[..n]);
        self.sy[..n].copy_from_slice(&src.sy[..n]);
        self.sz[..n].copy_from_slice(&src.sz[..n]);
    }

    /// The number of leading pairs with slack ≤ `limit`: the prefix a cycle evaluates (the
    /// slacks ascend). Bounded work: O(log PAIR_CAP), a binary search.
    pub fn prefix(&self, limit: f64) -> usize {
        let n = self.n.min(PAIR_CAP);
        self.slack[..n].partition_point(|&s| !(s > limit))
    }

    /// Eq. (11) over the first `n` pairs: adds each pair's ω_j,k (eqs. 7, 9, 10; see [`lane`])
    /// into `omega[j]`, in slack order. `omega` is not cleared here.
    ///
    /// Bounded work, n ≤ [`PAIR_CAP`]: one branch-free pass of [`lane`] per pair (vectorised:
    /// two pairs per instruction with SSE2), a second scalar pass of [`lane`] per pair only
    /// when some pair needs the fallback direction, and one scalar pass of three additions
    /// per pair.
    pub fn omega_sums(
        &mut self,
        n: usize,
        p_c: Vec3,
        p: &UnveilParams,
        omega: &mut [Vec3; STEM_CAP],
    ) {
        let c = Consts::new(p_c, p);
        let n = n.min(self.n).min(PAIR_CAP);
        let (bx, by, bz) = (&self.bx[..n], &self.by[..n], &self.bz[..n]);
        let (sx, sy, sz) = (&self.sx[..n], &self.sy[..n], &self.sz[..n]);
        let (wx, wy, wz) = (&mut self.wx[..n], &mut self.wy[..n], &mut self.wz[..n]);
        // Pass 1: every pair's ω, branch-free (the loop the compiler vectorises).
        let mut any_fallback = false;
        for i in 0..n {
            let l = lane([bx[i], by[i], bz[i]], [sx[i], sy[i], sz[i]], &c);
            wx[i] = l.w[0];
            wy[i] = l.w[1];
            wz[i] = l.w[2];
            any_fallback |= l.fallback;
        }
        // Pass 2 (rare): the pairs with p̂ = p_o get the fallback direction.
        if any_fallback {
            for i in 0..n {
                let l = lane([bx[i], by[i], bz[i]], [sx[i], sy[i], sz[i]], &c);
                if l.fallback {
                    [wx[i], wy[i], wz[i]] = fallback(&l);
                }
            }
        }
        // Pass 3, eq. (11): ω_s_j = Σ_k ω_j,k in slack order (a pair that does not contribute
        // adds +0, which changes no sum: a sum from +0 is never −0).
        let j = &self.j[..n];
        let mut add = |i: usize| {
            if let (Some(&j), Some(&x), Some(&y), Some(&z)) =
                (j.get(i), wx.get(i), wy.get(i), wz.get(i))
            {
                // j < STEM_CAP (checked at pack); the mask only shows it to the compiler.
                if let Some(acc) = omega.get_mut(j as usize & (STEM_CAP - 1)) {
                    acc.x += x;
                    acc.y += y;
                    acc.z += z;
                }
            }
        };
        // Two pairs per iteration (less loop overhead), still one after the other.
        let mut i = 0;
        while i + 1 < n {
            add(i);
            add(i + 1);
            i += 2;
        }
        if i < n {
            add(i);
        }
    }
}
