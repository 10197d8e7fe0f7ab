//! The stem model of paper §III-A, eq. (2): two line segments fitted to the stem points S,
//! giving the stem's base p_sb and its length l (clarifications, "Stem model").
//!
//! 1. Deterministic k-means(2): seeds are the points of S with the smallest and the largest
//!    projection on the major principal axis of S (lowest index on ties); Lloyd iterations assign
//!    each point to the nearer centroid (ties to the first), at most `kmeans_max_iter` of them,
//!    stopping early when no assignment changes; an emptied cluster keeps its centroid.
//! 2. Top T = the cluster whose mean is farther from the gripper p_g, bottom B the nearer one.
//! 3. PCA line fit per cluster; directions oriented branch → crop: `n·(mean(B) − mean(T)) ≥ 0`;
//!    a segment's length is `max − min` of `(x − m)·n`.
//! 4. Eq. (2): `p_sb = mean(T) − (l_t/2) n_st`, `l = l_t + l_b`.
//!
//! Promise: total (a [`StemError`] for every input it cannot model, never a panic), and
//! bounded work: O(kmeans_max_iter · n_S) with n_S ≤ [`STEM_CAP`].

use crate::cloud::STEM_CAP;
use crate::linalg::{mean_cov, sym_eigen3};
use crate::Vec3;

/// The two-segment stem model of eq. (2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StemModel {
    /// Stem base p_sb, eq. (2) [m].
    pub p_sb: Vec3,
    /// Unit direction n_st of the top segment (branch → crop).
    pub n_st: Vec3,
    /// Unit direction n_sb of the bottom segment (branch → crop).
    pub n_sb: Vec3,
    /// Length l_t of the top segment [m].
    pub l_t: f64,
    /// Length l_b of the bottom segment [m].
    pub l_b: f64,
    /// Stem length l = l_t + l_b [m].
    pub l: f64,
    /// mean(T) [m].
    pub mean_t: Vec3,
    /// mean(B) [m].
    pub mean_b: Vec3,
    /// n_T, points in the top cluster.
    pub n_t: usize,
    /// n_B, points in the bottom cluster.
    pub n_b: usize,
}

/// The stem's direction as one frame shows it, branch → crop: `mean(B) − mean(T)`, normalised.
/// A difference of two means of the same frame's points, so an offset of every point (a
/// translation error of the hand–eye calibration) does not move it. `None` when the two means
/// coincide or are not finite. Bounded work: O(1).
pub fn live_direction(m: &StemModel) -> Option<Vec3> {
    let d = m.mean_b - m.mean_t;
    let n = d.norm();
    if n.is_finite() && n > 1e-6 {
        Some(d / n)
    } else {
        None
    }
}

/// Why the stem could not be modelled from this frame (the caller keeps its last estimate).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StemError {
    /// Fewer than 4 stem points (clarifications, step 1).
    TooFewPoints,
    /// More than [`STEM_CAP`] points were passed (a `Frame` never holds more).
    TooManyPoints,
    /// k-means left a cluster with fewer than 2 points.
    ClusterTooSmall,
    /// The points do not span a segment: all identical, or a cluster of identical points
    /// (zero length), or a non-finite result.
    Degenerate,
}

impl StemError {
    /// Stable snake_case name (used in the `perceive` status).
    pub fn as_str(&self) -> &'static str {
        match self {
            StemError::TooFewPoints => "too_few_stem_points",
            StemError::TooManyPoints => "too_many_stem_points",
            StemError::ClusterTooSmall => "stem_cluster_too_small",
            StemError::Degenerate => "stem_degenerate",
        }
    }
}

impl core::fmt::Display for StemError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            StemError::TooFewPoints => "stem: fewer than 4 stem points",
            StemError::TooManyPoints => "stem: more than STEM_CAP (2,048) stem points",
            StemError::ClusterTooSmall => "stem: a k-means cluster has fewer than 2 points",
            StemError::Degenerate => "stem: the stem points do not span a segment",
        })
    }
}

/// Minimum stem points (clarifications, "Stem model" 1).
pub const MIN_STEM_POINTS: usize = 4;
/// Minimum points per cluster (clarifications, "Stem model" 2).
pub const MIN_CLUSTER_POINTS: usize = 2;

/// RMS spread of S below which the stem points count as identical [m]: 1 nm, far below the
/// camera's resolution and far above the rounding of a mean (≈ 1e-16 m at 1 m).
pub const MIN_SPREAD: f64 = 1e-9;

/// A PCA line fit: mean, unit major direction, and extent along it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LineFit {
    /// Mean m of the points [m].
    pub mean: Vec3,
    /// Unit major eigenvector of the covariance `(1/n) Σ (x−m)(x−m)ᵀ` (sign as the solver gives).
    pub dir: Vec3,
    /// `max − min` of `(x − m)·dir` [m].
    pub length: f64,
}

/// PCA line fit of `pts`; `None` when empty. Bounded work: O(n).
pub fn fit_line(pts: impl Iterator<Item = Vec3> + Clone) -> Option<LineFit> {
    let mut n = 0usize;
    let mut sum = Vec3::zeros();
    for p in pts.clone() {
        sum += p;
        n += 1;
    }
    if n == 0 {
        return None;
    }
    let mean = sum / n as f64;
    let mut cov = nalgebra::Matrix3::zeros();
    for p in pts.clone() {
        let d = p - mean;
        cov += d * d.transpose();
    }
    let dir = sym_eigen3(&(cov / n as f64)).major();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in pts {
        let t = (p - mean).dot(&dir);
        lo = lo.min(t);
        hi = hi.max(t);
    }
    Some(LineFit {
        mean,
        dir,
        length: hi - lo,
    })
}

/// The deterministic k-means(2) of the clarifications on `s` (≤ [`STEM_CAP`] points): writes
/// each point's cluster (0 or 1) into `label[..s.len()]`. Cluster 0 is seeded by the point of
/// smallest projection on the major axis of S. Returns the Lloyd iterations done (≥ 1).
/// Bounded work: O(max(kmeans_max_iter, 1) · n).
pub fn kmeans2(s: &[Vec3], kmeans_max_iter: u32, label: &mut [u8]) -> u32 {
    let n = s.len().min(label.len());
    let s = &s[..n];
    let Some((_, cov)) = mean_cov(s) else {
        return 0;
    };
    let a = sym_eigen3(&cov).major();
    // Seeds: smallest and largest projection on a, lowest index on ties (strict comparisons).
    let (mut i_lo, mut i_hi) = (0usize, 0usize);
    let (mut t_lo, mut t_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (i, p) in s.iter().enumerate() {
        let t = p.dot(&a);
        if t < t_lo {
            t_lo = t;
            i_lo = i;
        }
        if t > t_hi {
            t_hi = t;
            i_hi = i;
        }
    }
    let mut c = [s[i_lo], s[i_hi]];
    for l in label.iter_mut().take(n) {
        *l = u8::MAX; // "unassigned": the first assignment always counts as a change
    }
    let mut iters = 0;
    for _ in 0..kmeans_max_iter.max(1) {
        iters += 1;
        let mut changed = false;
        let mut sum = [Vec3::zeros(); 2];
        let mut cnt = [0usize; 2];
        for (p, l) in s.iter().zip(label.iter_mut()) {
            let k = if (p - c[0]).norm_squared() <= (p - c[1]).norm_squared() {
                0u8
            } else {
                1u8
            };
            if *l != k {
                changed = true;
                *l = k;
            }
            sum[k as usize] += p;
            cnt[k as usize] += 1;
        }
        if !changed {
            break;
        }
        for k in 0..2 {
            if cnt[k] > 0 {
                c[k] = sum[k] / cnt[k] as f64;
            }
        }
    }
    iters
}

/// Eq. (2): the two-segment stem model of the stem points `s` (world frame [m]) with the
/// gripper at `p_g` [m]. Bounded work: O(max(kmeans_max_iter, 1) · n_S), n_S ≤ [`STEM_CAP`].
pub fn estimate(s: &[Vec3], p_g: Vec3, kmeans_max_iter: u32) -> Result<StemModel, StemError> {
    if s.len() < MIN_STEM_POINTS {
        return Err(StemError::TooFewPoints);
    }
    if s.len() > STEM_CAP {
        return Err(StemError::TooManyPoints);
    }
    // All points identical, i.e. an RMS spread below MIN_SPREAD (or a non-finite cloud): no
    // axis, no segment.
    let (_, cov) = mean_cov(s).ok_or(StemError::TooFewPoints)?;
    let spread = cov[(0, 0)] + cov[(1, 1)] + cov[(2, 2)];
    if spread.is_nan() || spread <= MIN_SPREAD * MIN_SPREAD || !spread.is_finite() {
        return Err(StemError::Degenerate);
    }
    let mut label = [0u8; STEM_CAP];
    kmeans2(s, kmeans_max_iter, &mut label);
    let label = &label[..s.len()];
    let cluster = |k: u8| {
        s.iter()
            .zip(label.iter())
            .filter(move |(_, &l)| l == k)
            .map(|(p, _)| *p)
    };
    let n0 = label.iter().filter(|&&l| l == 0).count();
    let n1 = s.len() - n0;
    if n0 < MIN_CLUSTER_POINTS || n1 < MIN_CLUSTER_POINTS {
        return Err(StemError::ClusterTooSmall);
    }
    let f0 = fit_line(cluster(0)).ok_or(StemError::ClusterTooSmall)?;
    let f1 = fit_line(cluster(1)).ok_or(StemError::ClusterTooSmall)?;
    // Top = the cluster whose mean is farther from p_g (cluster 0 on an exact tie).
    let ((t, n_t), (b, n_b)) = if (f0.mean - p_g).norm_squared() >= (f1.mean - p_g).norm_squared() {
        ((f0, n0), (f1, n1))
    } else {
        ((f1, n1), (f0, n0))
    };
    // Orient branch → crop: n·(mean(B) − mean(T)) ≥ 0.
    let down = b.mean - t.mean;
    let orient = |d: Vec3| if d.dot(&down) < 0.0 { -d } else { d };
    let n_st = orient(t.dir);
    let n_sb = orient(b.dir);
    let (l_t, l_b) = (t.length, b.length);
    if !(l_t > 0.0 && l_b > 0.0) {
        return Err(StemError::Degenerate);
    }
    // Eq. (2).
    let p_sb = t.mean - n_st * (l_t / 2.0);
    let l = l_t + l_b;
    if !(l.is_finite() && p_sb.iter().all(|x| x.is_finite())) {
        return Err(StemError::Degenerate);
    }
    Ok(StemModel {
        p_sb,
        n_st,
        n_sb,
        l_t,
        l_b,
        l,
        mean_t: t.mean,
        mean_b: b.mean,
        n_t,
        n_b,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::test_rng::Rng;
    use std::vec::Vec;

    fn angle(a: &Vec3, b: &Vec3) -> f64 {
        libm::acos((a.dot(b) / (a.norm() * b.norm())).clamp(-1.0, 1.0))
    }

    /// A random unit vector perpendicular to `d`.
    fn perp(rng: &mut Rng, d: &Vec3) -> Vec3 {
        loop {
            let v = rng.unit();
            let p = v - d * v.dot(d);
            if p.norm() > 0.1 {
                return p / p.norm();
            }
        }
    }

    /// The live direction of a straight (taut) stem against its closed form: the segment's
    /// own direction, branch → crop, and unchanged (to rounding) when every point is offset
    /// by the same vector, as a hand–eye translation error offsets them.
    #[test]
    fn live_direction_is_the_straight_stems_and_no_offset_moves_it() {
        let mut rng = Rng(14);
        for case in 0..2000 {
            let dir = {
                let d = Vec3::new(rng.range(-0.3, 0.3), rng.range(-0.3, 0.3), -1.0);
                d / d.norm()
            };
            let p0 = Vec3::new(
                rng.range(-0.5, 0.5),
                rng.range(-0.5, 0.5),
                rng.range(0.5, 1.0),
            );
            let len = rng.range(0.04, 0.12);
            let n = 40 + rng.below(100);
            let pts: Vec<Vec3> = (0..n)
                .map(|k| p0 + dir * (len * (k as f64 + 0.5) / n as f64))
                .collect();
            let p_g = p0 + dir * (len + 0.02);
            let m = estimate(&pts, p_g, 20).unwrap();
            let s = live_direction(&m).unwrap();
            assert!(angle(&s, &dir) < 1e-6, "case {case}: {}", angle(&s, &dir));
            let delta = Vec3::new(
                rng.range(-0.02, 0.02),
                rng.range(-0.02, 0.02),
                rng.range(-0.02, 0.02),
            );
            let moved: Vec<Vec3> = pts.iter().map(|p| p + delta).collect();
            let m2 = estimate(&moved, p_g + delta, 20).unwrap();
            let s2 = live_direction(&m2).unwrap();
            // 1e-7: the test's acos resolves angles near 0 to ≈ 1.5e-8 only.
            assert!(
                angle(&s, &s2) < 1e-7,
                "case {case}: offset moved it by {}",
                angle(&s, &s2)
            );
        }
    }

    #[test]
    fn pca_recovers_noisy_segments() {
        let mut rng = Rng(2);
        for _ in 0..2000 {
            let len = rng.range(0.01, 0.1);
            let dir = rng.unit();
            let a = Vec3::new(
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(0.0, 1.0),
            );
            let sigma = rng.range(0.0, 0.0005); // ≤ 0.5 mm, RealSense-like at 0.3 m
            let n = 50 + rng.below(200);
            let pts: Vec<Vec3> = (0..n)
                .map(|_| {
                    a + dir * (len * rng.uniform())
                        + Vec3::new(rng.normal(), rng.normal(), rng.normal()) * sigma
                })
                .collect();
            let f = fit_line(pts.iter().copied()).unwrap();
            let err = angle(&f.dir, &dir).min(angle(&-f.dir, &dir));
            assert!(err < 0.05 + 6.0 * sigma / len, "direction error {err}");
            // max − min of n uniform samples ≈ len (n−1)/(n+1); noise widens it a little.
            let tol = 14.0 * len / (n as f64 + 1.0) + 8.0 * sigma;
            assert!((f.length - len).abs() < tol, "length {} vs {len}", f.length);
            assert!((f.mean - (a + dir * (len / 2.0))).norm() < 0.2 * len + 3.0 * sigma);
        }
    }

    /// A bent stem: top segment from the branch point `p0` along `d_t` (length `lt`), then the
    /// bottom segment along `d_b` (length `lb`) towards the crop; the gripper below.
    fn bent_stem(
        rng: &mut Rng,
        n: usize,
        sigma: f64,
    ) -> (Vec<Vec3>, Vec<bool>, Vec3, Vec3, f64, Vec3) {
        let p0 = Vec3::new(
            rng.range(-0.3, 0.3),
            rng.range(-0.3, 0.3),
            rng.range(0.5, 1.0),
        );
        let d_t = {
            let d = Vec3::new(rng.range(-0.3, 0.3), rng.range(-0.3, 0.3), -1.0);
            d / d.norm()
        };
        let bend = rng.range(0.5, 1.4); // 30°..80°
        let d_b = d_t * libm::cos(bend) + perp(rng, &d_t) * libm::sin(bend);
        let lt = rng.range(0.03, 0.035);
        let lb = rng.range(0.03, 0.035);
        let joint = p0 + d_t * lt;
        let mut pts = Vec::new();
        let mut is_top = Vec::new();
        for _ in 0..n {
            let t = rng.range(0.0, lt + lb);
            let noise = Vec3::new(rng.normal(), rng.normal(), rng.normal()) * sigma;
            if t < lt {
                pts.push(p0 + d_t * t + noise);
                is_top.push(true);
            } else {
                pts.push(joint + d_b * (t - lt) + noise);
                is_top.push(false);
            }
        }
        let p_g = joint + d_b * (lb + 0.05); // holding the crop below the stem
        (pts, is_top, p0, d_t, lt + lb, p_g)
    }

    #[test]
    fn kmeans_separates_a_bent_stem() {
        let mut rng = Rng(3);
        let (mut worst, mut total_wrong, mut total) = (0.0f64, 0usize, 0usize);
        for case in 0..1000 {
            let (pts, is_top, p0, d_t, l_true, p_g) = bent_stem(&mut rng, 100 + case % 300, 0.0003);
            let mut label = [0u8; STEM_CAP];
            let it = kmeans2(&pts, 20, &mut label);
            assert!((1..=20).contains(&it));
            // Which cluster is the top one (by majority), and how many points disagree.
            let top_label = {
                let c0 = pts
                    .iter()
                    .zip(&is_top)
                    .zip(&label)
                    .filter(|((_, &t), &l)| t && l == 0)
                    .count();
                let tops = is_top.iter().filter(|&&t| t).count();
                if 2 * c0 >= tops {
                    0
                } else {
                    1
                }
            };
            let wrong = is_top
                .iter()
                .zip(&label)
                .filter(|(&t, &l)| t != (l == top_label))
                .count();
            worst = worst.max(wrong as f64 / pts.len() as f64);
            total_wrong += wrong;
            total += pts.len();
            let m = estimate(&pts, p_g, 20).unwrap();
            assert_eq!(m.n_t + m.n_b, pts.len());
            assert!((m.l - l_true).abs() < 0.2 * l_true, "l {} vs {l_true}", m.l);
            assert!(
                (m.p_sb - p0).norm() < 0.012,
                "p_sb off by {}",
                (m.p_sb - p0).norm()
            );
            assert!(
                angle(&m.n_st, &d_t) < 0.4,
                "n_st off by {}",
                angle(&m.n_st, &d_t)
            );
            assert!(m.n_st.dot(&(m.mean_b - m.mean_t)) >= 0.0);
            assert!(m.n_sb.dot(&(m.mean_b - m.mean_t)) >= 0.0);
            assert!((m.n_st.norm() - 1.0).abs() < 1e-12 && (m.n_sb.norm() - 1.0).abs() < 1e-12);
            // Determinism: the same input gives bit-identical output.
            assert_eq!(estimate(&pts, p_g, 20), Ok(m));
        }
        // Measured: worst 17 %, mean 2.7 % of points on the wrong side of the bend (k-means splits
        // at the middle of the principal axis, not exactly at the bend).
        let mean = total_wrong as f64 / total as f64;
        assert!(worst <= 0.2 && mean <= 0.04, "worst {worst}, mean {mean}");
    }

    #[test]
    fn straight_stem_gives_eq2_exactly() {
        // 8 evenly spaced collinear points from (0,0,1) down to (0,0,0.93), gripper below.
        let pts: Vec<Vec3> = (0..8)
            .map(|i| Vec3::new(0.0, 0.0, 1.0 - 0.01 * i as f64))
            .collect();
        let m = estimate(&pts, Vec3::new(0.0, 0.0, 0.8), 20).unwrap();
        assert_eq!((m.n_t, m.n_b), (4, 4));
        assert!((m.n_st - Vec3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
        assert!((m.l_t - 0.03).abs() < 1e-12 && (m.l_b - 0.03).abs() < 1e-12);
        assert!((m.p_sb - Vec3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
        assert!((m.l - 0.06).abs() < 1e-12);
        // Gripper on the other side: top and bottom swap, p_sb is the other end.
        let m2 = estimate(&pts, Vec3::new(0.0, 0.0, 1.2), 20).unwrap();
        assert!((m2.p_sb - Vec3::new(0.0, 0.0, 0.93)).norm() < 1e-12);
    }

    #[test]
    fn degenerate_stems_are_named_errors() {
        let p = Vec3::new(0.1, 0.2, 0.3);
        let g = Vec3::zeros();
        for n in 0..4 {
            assert_eq!(estimate(&[p; 4][..n], g, 20), Err(StemError::TooFewPoints));
        }
        assert_eq!(estimate(&[p; 10], g, 20), Err(StemError::Degenerate));
        // One outlier: a cluster of 1.
        let mut pts = [p; 10];
        pts[9] = p + Vec3::new(0.05, 0.0, 0.0);
        assert_eq!(estimate(&pts, g, 20), Err(StemError::ClusterTooSmall));
        // Two clusters of identical points: zero-length segments.
        let pts = [p, p, p + Vec3::x() * 0.05, p + Vec3::x() * 0.05];
        assert_eq!(estimate(&pts, g, 20), Err(StemError::Degenerate));
        // Too many.
        let many = std::vec![p; STEM_CAP + 1];
        assert_eq!(estimate(&many, g, 20), Err(StemError::TooManyPoints));
        // kmeans_max_iter = 0 still assigns once.
        let pts: Vec<Vec3> = (0..8)
            .map(|i| Vec3::new(0.0, 0.0, 0.01 * i as f64))
            .collect();
        assert!(estimate(&pts, g, 0).is_ok());
        for e in [
            StemError::TooFewPoints,
            StemError::TooManyPoints,
            StemError::ClusterTooSmall,
            StemError::Degenerate,
        ] {
            assert!(!std::format!("{e}").is_empty());
            assert!(!e.as_str().is_empty());
        }
    }
}
