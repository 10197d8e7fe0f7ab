//! Small fixed-work linear algebra: the 3×3 symmetric eigen-solver behind every PCA of §III-A
//! (the stem's line fits of eq. (2), the obstacle plane of eq. (3)), and the covariance it is fed.
//!
//! Promise: total on finite input (never NaN, never a panic), bit-identical across runs, and a
//! fixed amount of work (a fixed number of Jacobi sweeps, no convergence loop).

use crate::Vec3;
use nalgebra::Matrix3;

/// Jacobi sweeps of [`sym_eigen3`]. Cyclic Jacobi converges quadratically; on a 3×3 matrix
/// scaled to unit norm the off-diagonal part is below 1e-300 after at most 5–6 sweeps, so 10
/// leaves a wide margin while keeping the work fixed (30 plane rotations).
pub const JACOBI_SWEEPS: usize = 10;

/// Eigen-decomposition of a symmetric 3×3 matrix.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SymEigen3 {
    /// Eigenvalues in ascending order.
    pub values: [f64; 3],
    /// Unit eigenvectors as columns, column `k` belonging to `values[k]`; right-handed
    /// (`det = +1`).
    pub vectors: Matrix3<f64>,
}

impl SymEigen3 {
    /// Unit eigenvector of the largest eigenvalue (the major principal axis).
    pub fn major(&self) -> Vec3 {
        self.vectors.column(2).into_owned()
    }
    /// Unit eigenvector of the smallest eigenvalue (a plane's normal).
    pub fn minor(&self) -> Vec3 {
        self.vectors.column(0).into_owned()
    }
}

/// Eigenvalues and eigenvectors of the symmetric matrix `m` (only its upper triangle is read),
/// by cyclic Jacobi with [`JACOBI_SWEEPS`] sweeps after scaling `m` by its largest entry (so
/// no intermediate overflows or underflows for any finite input).
///
/// Total: the zero matrix gives values 0 and the identity; a non-finite entry gives NaN values
/// and the identity (never a panic). Bounded work: O(1), 3·[`JACOBI_SWEEPS`] rotations.
pub fn sym_eigen3(m: &Matrix3<f64>) -> SymEigen3 {
    let mut a = [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(0, 1)], m[(1, 1)], m[(1, 2)]],
        [m[(0, 2)], m[(1, 2)], m[(2, 2)]],
    ];
    let identity = Matrix3::identity();
    let mut scale = 0.0f64;
    for row in &a {
        for &x in row {
            if !x.is_finite() {
                return SymEigen3 {
                    values: [f64::NAN; 3],
                    vectors: identity,
                };
            }
            scale = scale.max(x.abs());
        }
    }
    if scale == 0.0 {
        return SymEigen3 {
            values: [0.0; 3],
            vectors: identity,
        };
    }
    for row in a.iter_mut() {
        for x in row.iter_mut() {
            *x /= scale;
        }
    }
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _ in 0..JACOBI_SWEEPS {
        for &(p, q) in &[(0usize, 1usize), (0, 2), (1, 2)] {
            rotate(&mut a, &mut v, p, q);
        }
    }
    // Sort ascending (stable: equal eigenvalues keep their column order).
    let mut order = [0usize, 1, 2];
    let d = [a[0][0], a[1][1], a[2][2]];
    for i in 1..3 {
        let mut j = i;
        while j > 0 && d[order[j]] < d[order[j - 1]] {
            order.swap(j, j - 1);
            j -= 1;
        }
    }
    let mut vectors = Matrix3::zeros();
    let mut values = [0.0; 3];
    for (k, &o) in order.iter().enumerate() {
        values[k] = d[o] * scale;
        for (r, row) in v.iter().enumerate() {
            vectors[(r, k)] = row[o];
        }
    }
    // Renormalise (rotations keep the columns unit up to rounding) and make right-handed.
    for k in 0..3 {
        let n = vectors.column(k).norm();
        if n > 0.0 {
            let c = vectors.column(k) / n;
            vectors.set_column(k, &c);
        }
    }
    if vectors.determinant() < 0.0 {
        let c = -vectors.column(0);
        vectors.set_column(0, &c);
    }
    SymEigen3 { values, vectors }
}

// Index loops mirror the textbook formulas over the rows of `a` and `v`.
#[allow(clippy::needless_range_loop)]
/// One Jacobi rotation zeroing `a[p][q]` (Rutishauser's stable formulas), accumulated in `v`.
fn rotate(a: &mut [[f64; 3]; 3], v: &mut [[f64; 3]; 3], p: usize, q: usize) {
    let apq = a[p][q];
    if apq == 0.0 {
        return;
    }
    let theta = (a[q][q] - a[p][p]) / (2.0 * apq);
    // t = sgn(θ)/(|θ| + √(θ²+1)); for huge |θ| use 1/(2θ) to avoid θ² overflowing.
    let t = if theta.abs() > 1e150 {
        0.5 / theta
    } else {
        let t = 1.0 / (theta.abs() + libm::sqrt(theta * theta + 1.0));
        if theta < 0.0 {
            -t
        } else {
            t
        }
    };
    let c = 1.0 / libm::sqrt(t * t + 1.0);
    let s = t * c;
    let tau = s / (1.0 + c);
    a[p][p] -= t * apq;
    a[q][q] += t * apq;
    a[p][q] = 0.0;
    a[q][p] = 0.0;
    for r in 0..3 {
        if r != p && r != q {
            let arp = a[r][p];
            let arq = a[r][q];
            let np = arp - s * (arq + tau * arp);
            let nq = arq + s * (arp - tau * arq);
            a[r][p] = np;
            a[p][r] = np;
            a[r][q] = nq;
            a[q][r] = nq;
        }
    }
    for row in v.iter_mut() {
        let vp = row[p];
        let vq = row[q];
        row[p] = vp - s * (vq + tau * vp);
        row[q] = vq + s * (vp - tau * vq);
    }
}

/// Mean and covariance `(1/n) Σ (x−m)(x−m)ᵀ` of `pts` (two passes, so no cancellation from a
/// far origin). `None` when `pts` is empty. Bounded work: O(n).
pub fn mean_cov(pts: &[Vec3]) -> Option<(Vec3, Matrix3<f64>)> {
    if pts.is_empty() {
        return None;
    }
    let n = pts.len() as f64;
    let mut sum = Vec3::zeros();
    for p in pts {
        sum += p;
    }
    let m = sum / n;
    let mut c = Matrix3::zeros();
    for p in pts {
        let d = p - m;
        c += d * d.transpose();
    }
    Some((m, c / n))
}

#[cfg(test)]
pub(crate) mod test_rng {
    //! The seeded generator ([`crate::splitmix`]) with the draws the property tests of the
    //! perception modules use.
    use crate::Vec3;

    pub use crate::splitmix::SplitMix64 as Rng;

    impl Rng {
        /// Uniform in [lo, hi).
        pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.uniform()
        }
        pub fn below(&mut self, n: usize) -> usize {
            (self.next_u64() % n as u64) as usize
        }
        /// Approximately standard normal (sum of 12 uniforms − 6).
        pub fn normal(&mut self) -> f64 {
            let mut s = 0.0;
            for _ in 0..12 {
                s += self.uniform();
            }
            s - 6.0
        }
        /// Uniform on the unit sphere.
        pub fn unit(&mut self) -> Vec3 {
            let z = self.range(-1.0, 1.0);
            let phi = self.range(0.0, 2.0 * core::f64::consts::PI);
            let s = libm::sqrt((1.0 - z * z).max(0.0));
            Vec3::new(s * libm::cos(phi), s * libm::sin(phi), z)
        }
        pub fn in_ball(&mut self, r: f64) -> Vec3 {
            loop {
                let p = Vec3::new(
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                );
                if p.norm_squared() <= 1.0 {
                    return p * r;
                }
            }
        }
    }
}

/// On-CPU time of the calling thread [ns] from `/proc/thread-self/schedstat` (0 if
/// unavailable): benchmarks on a shared, loaded machine measure this, not wall time.
#[cfg(test)]
pub(crate) fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|t| t.parse().ok()))
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::test_rng::Rng;
    use super::*;
    use nalgebra::Rotation3;

    fn check(m: &Matrix3<f64>, e: &SymEigen3, tol: f64) {
        let scale = m.abs().max().max(1e-300);
        assert!(e.values[0] <= e.values[1] && e.values[1] <= e.values[2]);
        for k in 0..3 {
            let v = e.vectors.column(k);
            assert!((v.norm() - 1.0).abs() < 1e-12);
            let r = (m / scale) * v - v * (e.values[k] / scale);
            assert!(r.norm() <= tol, "residual {} for {:?}", r.norm(), m);
        }
        assert!((e.vectors.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn random_symmetric_matrices_are_diagonalised() {
        let mut rng = Rng(1);
        for case in 0..5000 {
            // Random rotation times chosen spectra, including repeated and zero eigenvalues.
            let axis = rng.unit();
            let rot = Rotation3::from_axis_angle(
                &nalgebra::Unit::new_normalize(axis),
                rng.range(0.0, 6.3),
            );
            let mut d = [rng.normal(), rng.normal(), rng.normal()];
            match case % 4 {
                1 => d[1] = d[0],
                2 => d = [0.0, 0.0, d[2]],
                3 => d = [d[0] * 1e-9, d[1], d[2] * 1e9],
                _ => {}
            }
            let r = rot.matrix();
            let m = r * Matrix3::from_diagonal(&Vec3::new(d[0], d[1], d[2])) * r.transpose();
            let m = (m + m.transpose()) * 0.5;
            let e = sym_eigen3(&m);
            check(&m, &e, 1e-12);
            d.sort_by(|a, b| a.partial_cmp(b).unwrap());
            let s = m.abs().max();
            #[allow(clippy::needless_range_loop)]
            for k in 0..3 {
                assert!((e.values[k] - d[k]).abs() <= 1e-12 * s.max(1e-300));
            }
        }
    }

    #[test]
    fn degenerate_and_extreme_inputs_are_total() {
        let z = sym_eigen3(&Matrix3::zeros());
        assert_eq!(z.values, [0.0; 3]);
        assert_eq!(z.vectors, Matrix3::identity());
        let big = Matrix3::new(1e300, 1e300, 0.0, 1e300, 1e300, 0.0, 0.0, 0.0, -1e300);
        let e = sym_eigen3(&big);
        assert!(e.values.iter().all(|v| v.is_finite()));
        check(&big, &e, 1e-12);
        let tiny = Matrix3::new(1e-310, 2e-310, 0.0, 2e-310, 1e-310, 0.0, 0.0, 0.0, 3e-310);
        let e = sym_eigen3(&tiny);
        assert!(e.values.iter().all(|v| v.is_finite()));
        assert!((e.values[0] + 1e-310).abs() < 1e-320 && (e.values[2] - 3e-310).abs() < 1e-320);
        let nan = Matrix3::new(f64::NAN, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        assert!(sym_eigen3(&nan).values[0].is_nan());
        // Already diagonal, unsorted.
        let e = sym_eigen3(&Matrix3::from_diagonal(&Vec3::new(3.0, -1.0, 2.0)));
        assert_eq!(e.values, [-1.0, 2.0, 3.0]);
        assert_eq!(e.major().x.abs(), 1.0);
        assert_eq!(e.minor().y.abs(), 1.0);
    }

    #[test]
    fn mean_cov_matches_definition() {
        assert!(mean_cov(&[]).is_none());
        let pts = [Vec3::new(1.0, 0.0, 0.0), Vec3::new(-1.0, 0.0, 0.0)];
        let (m, c) = mean_cov(&pts).unwrap();
        assert_eq!(m, Vec3::zeros());
        assert_eq!(c[(0, 0)], 1.0);
        assert_eq!(c[(1, 1)], 0.0);
    }
}
