//! The spherical Fibonacci point set and its inverse mapping (Keinert et al. 2015, "Spherical
//! Fibonacci Mapping"), used by eq. (3) to remove, for every obstacle, the sphere sample nearest
//! to its direction without searching all samples (paper §III-A, clarifications "Free space" 3–4).
//!
//! Convention (clarifications): for `i = 0..N−1`, `z_i = 1 − (2i+1)/N`,
//! `φ_i = 2π·frac(i(Φ−1))`, `Φ = (1+√5)/2`, `u_i = (cos φ_i √(1−z_i²), sin φ_i √(1−z_i²), z_i)`.
//!
//! Three ways to find the sample nearest to a direction `d` (nearest = smallest squared chord
//! `‖u_i − d‖²`, lowest index on exact ties):
//! - [`nearest_brute`]: the definition, O(N) — the test oracle.
//! - [`inverse_mapping`]: Keinert's constant-time mapping as the paper states it: pick the
//!   lattice zone `k` from `z`, express `(φ, z)` in the local basis of the Fibonacci numbers
//!   `F_k, F_{k+1}`, and take the nearest of the 4 corners of the lattice cell. It is right for
//!   almost every direction but not all (near cell edges, near the poles, small N).
//! - [`FibLattice::nearest`]: exact. The same mapping gives a start sample, then a certificate:
//!   the start is the nearest iff no sample of its *Voronoi neighbour set* is nearer (a
//!   spherical Voronoi cell is the intersection of the hemispheres of its Delaunay neighbours),
//!   and if one is, we step to it (a greedy walk on the Delaunay graph ends at the nearest
//!   sample). The neighbour sets are computed and *certified* once per N by
//!   [`FibLattice::build`]. Work per query: one `atan2`, 5 + ≤ 7 dot products (measured: the
//!   mapping's start was already the nearest for every one of 1,010,000 test directions, so
//!   the walk only certifies; from an arbitrary start it walks ~√N steps).

use crate::config::FIB_CAP;
use crate::Vec3;
use core::f64::consts::PI;

/// The golden ratio Φ = (1+√5)/2.
pub const PHI: f64 = 1.618_033_988_749_895;

/// Below this N, [`FibLattice::nearest`] scans all samples: N ≤ 32 dot products cost less than
/// the mapping, and for a handful of samples the Voronoi cells are too large (up to a
/// hemisphere at N = 2) for the certificate's tangent-plane construction.
pub const BRUTE_MAX_N: u32 = 32;

/// Most Voronoi neighbours kept per sample. Fibonacci cells are near-hexagonal (5–7
/// neighbours); the stored set is the samples whose bisector touches the certified cell
/// (with a tolerance for cocircular ones), measured ≤ 7 for every N tested (33..=100 and 14
/// values up to 2048), so 16 leaves a wide margin.
pub const MAX_DEG: usize = 16;

/// Nearest samples considered when constructing a sample's Voronoi cell at build time.
const KNN: usize = 24;

/// Largest lattice zone used. For N ≤ 2048 the zone formula never exceeds 9; 16 keeps
/// F_{k+1} = 1597 well inside N-independent integer range.
const ZONE_MAX: usize = 16;

/// Fibonacci numbers F_0..=F_{ZONE_MAX+1}.
const FIB: [i64; ZONE_MAX + 2] = {
    let mut f = [0i64; ZONE_MAX + 2];
    f[1] = 1;
    let mut i = 2;
    while i < ZONE_MAX + 2 {
        f[i] = f[i - 1] + f[i - 2];
        i += 1;
    }
    f
};

/// Marks a sample whose neighbour set could not be certified (then `nearest` falls back to a
/// full scan when the walk reaches it — never observed for N in 2..=2048).
const UNCERTIFIED: u8 = u8::MAX;

/// Why [`FibLattice::build`] refused N.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FibError {
    /// N must be in 2..=[`FIB_CAP`].
    BadCount,
}

impl core::fmt::Display for FibError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("fibonacci: sample count must be in 2..=2048")
    }
}

/// Sample `i` of the N-point spherical Fibonacci set, a unit vector (clarifications
/// convention). Meaningful for `i < n`; total for any input (never NaN for `n ≥ 1`).
/// Bounded work: O(1).
pub fn sample(i: u32, n: u32) -> Vec3 {
    let nf = n.max(1) as f64;
    let fi = i as f64;
    let z = 1.0 - (2.0 * fi + 1.0) / nf;
    let t = fi * (PHI - 1.0);
    let phi = 2.0 * PI * (t - libm::floor(t));
    let s = libm::sqrt((1.0 - z * z).max(0.0));
    Vec3::new(libm::cos(phi) * s, libm::sin(phi) * s, z)
}

/// Squared chord distance, the metric of "nearest sample" everywhere in this module and in
/// [`crate::free_space`].
#[inline]
pub(crate) fn d2(a: &Vec3, b: &Vec3) -> f64 {
    let x = a.x - b.x;
    let y = a.y - b.y;
    let z = a.z - b.z;
    x * x + y * y + z * z
}

/// The sample nearest to `dir` by exhaustive search (lowest index on ties). The oracle.
/// Bounded work: O(n).
pub fn nearest_brute(dir: Vec3, n: u32) -> u32 {
    let mut best = 0u32;
    let mut best_d = f64::INFINITY;
    for i in 0..n.max(1) {
        let d = d2(&sample(i, n), &dir);
        if d < best_d {
            best_d = d;
            best = i;
        }
    }
    best
}

/// Local lattice basis of zone `k` for N samples: the index steps `F_k`, `F_{k+1}` and the
/// inverse of the 2×2 matrix whose columns are their (φ, z) displacements.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Zone {
    f0: i64,
    f1: i64,
    inv: [[f64; 2]; 2],
}

impl Zone {
    const EMPTY: Zone = Zone {
        f0: 1,
        f1: 2,
        inv: [[0.0; 2]; 2],
    };

    fn new(k: usize, n: u32) -> Zone {
        let k = k.clamp(2, ZONE_MAX);
        let (fm, f0, f1) = (FIB[k - 1], FIB[k], FIB[k + 1]);
        let nf = n.max(1) as f64;
        // Displacement of index step F: φ by 2π(F(Φ−1) − round(F(Φ−1))), z by −2F/N; for
        // Fibonacci F_k the rounding is F_{k−1}.
        let b00 = 2.0 * PI * (f0 as f64 * (PHI - 1.0) - fm as f64);
        let b01 = 2.0 * PI * (f1 as f64 * (PHI - 1.0) - f0 as f64);
        let b10 = -2.0 * f0 as f64 / nf;
        let b11 = -2.0 * f1 as f64 / nf;
        let det = b00 * b11 - b01 * b10;
        Zone {
            f0,
            f1,
            inv: [[b11 / det, -b01 / det], [-b10 / det, b00 / det]],
        }
    }

    /// The indices of the 4 corners of the lattice cell containing (φ, z); `None` outside
    /// 0..n. Bounded work: O(1).
    fn corners(&self, phi: f64, z: f64, n: u32) -> [Option<u32>; 4] {
        let nf = n as f64;
        let dz = z - (1.0 - 1.0 / nf);
        let a = floor_i64(self.inv[0][0] * phi + self.inv[0][1] * dz);
        let b = floor_i64(self.inv[1][0] * phi + self.inv[1][1] * dz);
        // `as` saturates (NaN → 0), and the arithmetic saturates: no overflow for any input.
        let (a, b) = (a, b);
        let mut out = [None; 4];
        for (s, slot) in out.iter_mut().enumerate() {
            let (du, dv) = ((s & 1) as i64, (s >> 1) as i64);
            let i = self
                .f0
                .saturating_mul(a.saturating_add(du))
                .saturating_add(self.f1.saturating_mul(b.saturating_add(dv)));
            if (0..n as i64).contains(&i) {
                *slot = Some(i as u32);
            }
        }
        out
    }
}

/// `⌊x⌋` as an integer (saturating; NaN → 0), without a libm call.
#[inline]
fn floor_i64(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) > x {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// Keinert's zone number `k = max(2, ⌊log_{Φ²}(N π √5 (1 − z²))⌋)`.
fn zone_number(z: f64, n: u32) -> usize {
    let s2 = 1.0 - z * z;
    let x = n as f64 * PI * libm::sqrt(5.0) * s2;
    if x.is_nan() || x <= 1.0 {
        return 2;
    }
    let k = libm::floor(libm::log(x) / libm::log(PHI * PHI));
    if k < 2.0 {
        2
    } else if k > ZONE_MAX as f64 {
        ZONE_MAX
    } else {
        k as usize
    }
}

/// The index of the sample in a same-z band, used when no cell corner is a valid index.
fn z_index(z: f64, n: u32) -> u32 {
    let i = libm::floor((1.0 - z) * n as f64 / 2.0);
    if i.is_nan() || i < 0.0 {
        0
    } else if i >= n as f64 {
        n.saturating_sub(1)
    } else {
        i as u32
    }
}

/// Keinert et al.'s inverse spherical Fibonacci mapping as published: constant time, the
/// nearest of the 4 lattice-cell corners around `dir` (a unit vector). Not exact everywhere —
/// use [`FibLattice::nearest`] for the exact answer. Total for any input; returns an index
/// `< n` for `n ≥ 1`. Bounded work: O(1) (one `atan2`, one `log`, 4 samples).
pub fn inverse_mapping(dir: Vec3, n: u32) -> u32 {
    if n <= 1 {
        return 0;
    }
    let z = dir.z.clamp(-1.0, 1.0);
    let phi = libm::atan2(dir.y, dir.x);
    let zone = Zone::new(zone_number(z, n), n);
    let mut best = z_index(z, n);
    let mut best_d = d2(&sample(best, n), &dir);
    for i in zone.corners(phi, z, n).into_iter().flatten() {
        let d = d2(&sample(i, n), &dir);
        if d < best_d || (d == best_d && i < best) {
            best_d = d;
            best = i;
        }
    }
    best
}

/// The N-sample lattice with certified Voronoi-neighbour sets, built once per N (caller-owned,
/// ≈ 130 KB: keep it in a scratch/state struct, not on the stack).
#[derive(Clone, Debug)]
pub struct FibLattice {
    n: u32,
    u: [Vec3; FIB_CAP],
    deg: [u8; FIB_CAP],
    nbr: [[u16; MAX_DEG]; FIB_CAP],
    /// Squared radius of the ball around u_j inside which u_j is certainly the nearest sample
    /// (just under half the distance to its nearest other sample).
    safe2: [f64; FIB_CAP],
    /// `(1 − z²)` thresholds of zones 2..=ZONE_MAX and their bases.
    zone_min: [f64; ZONE_MAX + 1],
    zones: [Zone; ZONE_MAX + 1],
}

impl Default for FibLattice {
    fn default() -> Self {
        Self::new()
    }
}

impl FibLattice {
    /// An unbuilt lattice (`n() == 0`); [`FibLattice::build`] it before use.
    pub const fn new() -> Self {
        FibLattice {
            n: 0,
            u: [Vec3::new(0.0, 0.0, 1.0); FIB_CAP],
            deg: [0; FIB_CAP],
            nbr: [[0; MAX_DEG]; FIB_CAP],
            safe2: [0.0; FIB_CAP],
            zone_min: [0.0; ZONE_MAX + 1],
            zones: [Zone::EMPTY; ZONE_MAX + 1],
        }
    }

    /// N of the built lattice (0 when not built).
    pub fn n(&self) -> u32 {
        self.n
    }

    /// Unit sample `i` (bit-identical to [`sample`]`(i, n)`); `None` for `i ≥ n`.
    pub fn unit(&self, i: u32) -> Option<Vec3> {
        if i < self.n {
            self.u.get(i as usize).copied()
        } else {
            None
        }
    }

    /// The built samples u_0..u_{N−1}.
    pub fn units(&self) -> &[Vec3] {
        self.u.get(..self.n as usize).unwrap_or(&[])
    }

    /// The certified Voronoi-neighbour set of sample `i` (a superset of its Delaunay
    /// neighbours); empty for N ≤ [`BRUTE_MAX_N`], for an uncertified sample or `i ≥ n`.
    pub fn neighbours(&self, i: u32) -> &[u16] {
        let (Some(&d), Some(nb)) = (self.deg.get(i as usize), self.nbr.get(i as usize)) else {
            return &[];
        };
        if i >= self.n || self.n <= BRUTE_MAX_N || d == UNCERTIFIED {
            return &[];
        }
        nb.get(..d as usize).unwrap_or(&[])
    }

    /// Samples whose neighbour set could not be certified (0 for every N tested).
    pub fn uncertified(&self) -> usize {
        self.deg
            .iter()
            .take(self.n as usize)
            .filter(|&&d| d == UNCERTIFIED)
            .count()
    }

    /// Largest stored neighbour-set size.
    pub fn max_degree(&self) -> usize {
        self.deg
            .iter()
            .take(self.n as usize)
            .filter(|&&d| d != UNCERTIFIED)
            .map(|&d| d as usize)
            .max()
            .unwrap_or(0)
    }

    /// Builds the samples, the zone table and the certified Voronoi-neighbour sets for N.
    /// A no-op if already built for N. On error the lattice is left unbuilt.
    ///
    /// Bounded work: O(N²) (an exhaustive k-nearest search per sample; ≈ 4·10⁶ dot products at
    /// N = 2048) — run it at configuration time, not per frame.
    ///
    /// Certificate for sample j: clip its tangent-plane (gnomonic) cell by the bisectors of its
    /// [`KNN`] nearest samples; the result contains the true Voronoi cell and has circumradius R
    /// (chord). If the (KNN+1)-th nearest sample is farther than 2R, no further sample's
    /// bisector can cut the cell (for q in the cell, ‖q − u_i‖ ≥ ‖u_i − u_j‖ − R > R ≥
    /// ‖q − u_j‖), so the clipped polygon *is* the Voronoi cell, and every sample within 2R
    /// (stored, at most [`MAX_DEG`]) is a superset of its Delaunay neighbours.
    pub fn build(&mut self, n: u32) -> Result<(), FibError> {
        if !(2..=FIB_CAP as u32).contains(&n) {
            self.n = 0;
            return Err(FibError::BadCount);
        }
        if self.n == n {
            return Ok(());
        }
        self.n = 0;
        let nu = n as usize;
        for (i, u) in self.u.iter_mut().enumerate().take(nu) {
            *u = sample(i as u32, n);
        }
        let c = n as f64 * PI * libm::sqrt(5.0);
        for k in 2..=ZONE_MAX {
            self.zones[k] = Zone::new(k, n);
            // Zone k holds for N π √5 (1−z²) ≥ Φ^{2k}.
            self.zone_min[k] = libm::pow(PHI * PHI, k as f64) / c;
        }
        if n > BRUTE_MAX_N {
            for j in 0..nu {
                let (deg, nbr, nearest2) = certify(&self.u[..nu], j);
                self.deg[j] = deg;
                self.nbr[j] = nbr;
                // Inside half the nearest-neighbour distance h: ‖q − u_i‖ ≥ 2h − ‖q − u_j‖ >
                // ‖q − u_j‖ for every other i.
                let h = 0.5 * libm::sqrt(nearest2) * (1.0 - 1e-9);
                self.safe2[j] = h * h;
            }
        }
        self.n = n;
        Ok(())
    }

    /// Start sample for the walk: Keinert's mapping on the table (nearest cell corner).
    fn start(&self, dir: &Vec3) -> (u32, f64) {
        let n = self.n;
        let z = dir.z.clamp(-1.0, 1.0);
        let s2 = 1.0 - z * z;
        let mut k = 2;
        while k < ZONE_MAX && s2 >= self.zone_min[k + 1] {
            k += 1;
        }
        let phi = libm::atan2(dir.y, dir.x);
        let mut best = z_index(z, n);
        let mut best_d = d2(&self.u[best as usize % FIB_CAP], dir);
        for i in self.zones[k].corners(phi, z, n).into_iter().flatten() {
            let d = d2(&self.u[i as usize % FIB_CAP], dir);
            if d < best_d || (d == best_d && i < best) {
                best_d = d;
                best = i;
            }
        }
        (best, best_d)
    }

    fn scan(&self, dir: &Vec3) -> u32 {
        let mut best = 0u32;
        let mut best_d = f64::INFINITY;
        for (i, u) in self.units().iter().enumerate() {
            let d = d2(u, dir);
            if d < best_d {
                best_d = d;
                best = i as u32;
            }
        }
        best
    }

    /// The sample nearest to the unit vector `dir`: the same index as [`nearest_brute`]
    /// except on exact ties (equal squared chords up to rounding), where either tied index may
    /// be returned. Returns 0 on an unbuilt lattice. Total for any input.
    ///
    /// Bounded work: O(1) — one `atan2`, 5 start candidates, then either the safe-ball test
    /// (one dot product) or the certificate (≤ [`MAX_DEG`], measured ≤ 7, dot products). The
    /// walk from the mapping's start took 0 steps on all 1,010,000 test directions (poles and
    /// cell edges included); its hard bound is N steps (each strictly decreases (distance,
    /// index)). N ≤ [`BRUTE_MAX_N`] is a plain scan of ≤ 32 samples.
    pub fn nearest(&self, dir: Vec3) -> u32 {
        self.nearest_steps(dir).0
    }

    /// True when `dir` is certainly nearest to sample `j` (inside its safe ball: just under
    /// half the distance to j's nearest other sample). One dot product; lets a caller with
    /// spatially coherent queries (raster-ordered clouds) try its previous answer first.
    #[inline]
    pub fn certainly_nearest(&self, dir: &Vec3, j: u32) -> bool {
        j < self.n
            && self.n > BRUTE_MAX_N
            && d2(&self.u[j as usize % FIB_CAP], dir) < self.safe2[j as usize % FIB_CAP]
    }

    /// [`FibLattice::nearest`] and the number of walk steps it took (for tests and benchmarks).
    pub fn nearest_steps(&self, dir: Vec3) -> (u32, u32) {
        if self.n <= BRUTE_MAX_N {
            return (self.scan(&dir), 0);
        }
        let (j, dj) = self.start(&dir);
        if dj < self.safe2[j as usize % FIB_CAP] {
            return (j, 0);
        }
        self.walk(&dir, j, dj)
    }

    /// The exact nearest sample by the certified walk from an arbitrary `start` sample
    /// (`start ≥ n` is treated as 0), with the steps taken. [`FibLattice::nearest`] starts it
    /// from the inverse mapping; tests start it anywhere to exercise the walk. Bounded work:
    /// ≤ N steps of ≤ [`MAX_DEG`] dot products (from a far start, ~√N steps).
    pub fn nearest_from(&self, dir: Vec3, start: u32) -> (u32, u32) {
        if self.n <= BRUTE_MAX_N {
            return (self.scan(&dir), 0);
        }
        let j = if start < self.n { start } else { 0 };
        self.walk(&dir, j, d2(&self.u[j as usize % FIB_CAP], &dir))
    }

    /// Greedy walk over the certified neighbour sets: stops at a sample no neighbour of which is
    /// nearer (then it is the nearest: its Voronoi cell is the intersection of its neighbours'
    /// hemispheres). Each step strictly decreases (distance, index): ≤ N steps.
    fn walk(&self, dir: &Vec3, mut j: u32, mut dj: f64) -> (u32, u32) {
        let mut steps = 0u32;
        while steps < self.n {
            let deg = self.deg[j as usize % FIB_CAP];
            if deg == UNCERTIFIED {
                return (self.scan(dir), steps);
            }
            let mut next = j;
            let mut dn = dj;
            for &i in self.nbr[j as usize % FIB_CAP].iter().take(deg as usize) {
                let d = d2(&self.u[i as usize % FIB_CAP], dir);
                if d < dn || (d == dn && (i as u32) < next) {
                    dn = d;
                    next = i as u32;
                }
            }
            if next == j {
                break;
            }
            j = next;
            dj = dn;
            steps += 1;
        }
        (j, steps)
    }
}

/// Polygon vertex capacity for the cell construction: 4 corners + at most one net new vertex
/// per clip of a convex polygon, 24 clips.
const POLY_CAP: usize = 4 + KNN + 4;

/// The certified neighbour set of sample `j` of `u` (see [`FibLattice::build`]).
fn certify(u: &[Vec3], j: usize) -> (u8, [u16; MAX_DEG], f64) {
    let mut nbr = [0u16; MAX_DEG];
    let Some(&uj) = u.get(j) else {
        return (UNCERTIFIED, nbr, 0.0);
    };
    // The KNN+1 nearest other samples, ascending (insertion into a fixed array).
    let mut near = [(f64::INFINITY, 0u16); KNN + 1];
    for (i, ui) in u.iter().enumerate() {
        if i == j {
            continue;
        }
        let d = d2(ui, &uj);
        if d < near[KNN].0 {
            let mut p = KNN;
            while p > 0 && near[p - 1].0 > d {
                near[p] = near[p - 1];
                p -= 1;
            }
            near[p] = (d, i as u16);
        }
    }
    // Tangent basis at u_j.
    let helper = if uj.x.abs() < 0.6 {
        Vec3::new(1.0, 0.0, 0.0)
    } else {
        Vec3::new(0.0, 1.0, 0.0)
    };
    let e1 = helper.cross(&uj);
    let e1 = e1 / libm::sqrt(e1.norm_squared());
    let e2 = uj.cross(&e1);
    // Gnomonic square of half-width L (≈ 76° from u_j), clipped by each bisector:
    // (u_j + x e1 + y e2)·(u_j − u_i) ≥ 0  ⇔  a x + b y ≤ c.
    const L: f64 = 4.0;
    let mut poly = [(0.0f64, 0.0f64); POLY_CAP];
    let mut tmp = [(0.0f64, 0.0f64); POLY_CAP];
    poly[..4].copy_from_slice(&[(-L, -L), (L, -L), (L, L), (-L, L)]);
    let mut len = 4usize;
    for &(_, i) in near.iter().take(KNN) {
        let Some(ui) = u.get(i as usize) else {
            return (UNCERTIFIED, nbr, near[0].0);
        };
        let (a, b, c) = (e1.dot(ui), e2.dot(ui), 1.0 - uj.dot(ui));
        let mut out = 0usize;
        for k in 0..len {
            let p = poly[k];
            let q = poly[(k + 1) % len];
            let fp = a * p.0 + b * p.1 - c;
            let fq = a * q.0 + b * q.1 - c;
            if fp <= 0.0 {
                if out >= POLY_CAP {
                    return (UNCERTIFIED, nbr, near[0].0);
                }
                tmp[out] = p;
                out += 1;
            }
            if (fp <= 0.0) != (fq <= 0.0) {
                let t = fp / (fp - fq);
                if out >= POLY_CAP {
                    return (UNCERTIFIED, nbr, near[0].0);
                }
                tmp[out] = (p.0 + t * (q.0 - p.0), p.1 + t * (q.1 - p.1));
                out += 1;
            }
        }
        if out < 3 {
            return (UNCERTIFIED, nbr, near[0].0);
        }
        poly[..out].copy_from_slice(&tmp[..out]);
        len = out;
    }
    // Circumradius (chord) of the cell; it must lie strictly inside the gnomonic square.
    let mut r2 = 0.0f64;
    for &(x, y) in poly.iter().take(len) {
        if x.abs() >= L * 0.999 || y.abs() >= L * 0.999 {
            return (UNCERTIFIED, nbr, near[0].0);
        }
        let q = uj + e1 * x + e2 * y;
        let q = q / libm::sqrt(q.norm_squared());
        r2 = r2.max(d2(&q, &uj));
    }
    let reach = 2.0 * libm::sqrt(r2) + 1e-9;
    if libm::sqrt(near[KNN].0) <= reach {
        return (UNCERTIFIED, nbr, near[0].0);
    }
    // Keep the candidates whose bisector touches the cell (its Delaunay neighbours), with a
    // tolerance that keeps near-touching ones (cocircular samples) too: the cell is the
    // intersection of exactly these hemispheres.
    let mut deg = 0usize;
    for &(d, i) in near.iter().take(KNN) {
        if libm::sqrt(d) > reach {
            continue;
        }
        let Some(ui) = u.get(i as usize) else {
            return (UNCERTIFIED, nbr, near[0].0);
        };
        let (a, b, c) = (e1.dot(ui), e2.dot(ui), 1.0 - uj.dot(ui));
        let slack = poly
            .iter()
            .take(len)
            .map(|&(x, y)| c - (a * x + b * y))
            .fold(f64::INFINITY, f64::min);
        if slack <= 1e-6 * c {
            if deg >= MAX_DEG {
                return (UNCERTIFIED, nbr, near[0].0);
            }
            nbr[deg] = i;
            deg += 1;
        }
    }
    (deg as u8, nbr, near[0].0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::test_rng::Rng;
    use std::boxed::Box;

    fn lattice(n: u32) -> Box<FibLattice> {
        let mut l = Box::new(FibLattice::new());
        l.build(n).unwrap();
        l
    }

    /// Direction whose nearest sample is ambiguous up to rounding: accept either answer.
    fn same_or_tie(dir: &Vec3, n: u32, got: u32, want: u32) -> bool {
        got == want || {
            let dg = d2(&sample(got, n), dir);
            let dw = d2(&sample(want, n), dir);
            (dg - dw).abs() <= 1e-12
        }
    }

    #[test]
    fn samples_follow_the_clarified_convention() {
        let n = 500;
        for i in [0u32, 1, 7, 250, 499] {
            let u = sample(i, n);
            assert!((u.norm() - 1.0).abs() < 1e-15);
            assert_eq!(u.z, 1.0 - (2.0 * i as f64 + 1.0) / n as f64);
            let t = i as f64 * (PHI - 1.0);
            let phi = 2.0 * PI * (t - libm::floor(t));
            let a = libm::atan2(u.y, u.x);
            let a = if a < 0.0 { a + 2.0 * PI } else { a };
            assert!((a - phi).abs() < 1e-12 || i == 0);
        }
        assert_eq!(sample(0, 500).x, libm::sqrt(1.0 - sample(0, 500).z.powi(2)));
        let l = lattice(500);
        for i in 0..500 {
            assert_eq!(l.unit(i), Some(sample(i, 500)));
        }
        assert_eq!(l.unit(500), None);
    }

    #[test]
    fn neighbour_sets_are_certified_for_many_n() {
        let mut l = Box::new(FibLattice::new());
        let mut ns: std::vec::Vec<u32> = (BRUTE_MAX_N + 1..=100).collect();
        ns.extend([
            127, 128, 200, 255, 256, 333, 500, 512, 777, 1000, 1024, 1597, 2000, 2047,
        ]);
        ns.push(2048);
        let mut max_deg = 0;
        for n in ns {
            l.build(n).unwrap();
            assert_eq!(l.uncertified(), 0, "N = {n}");
            max_deg = max_deg.max(l.max_degree());
        }
        std::println!("largest certified neighbour set: {max_deg}");
        assert!(max_deg <= 12, "max degree {max_deg}");
        assert_eq!(l.build(1), Err(FibError::BadCount));
        assert_eq!(l.n(), 0);
        assert_eq!(l.build(2049), Err(FibError::BadCount));
    }

    /// 10⁶+ directions across N ∈ {2, 50, 500, 2048}: uniform, within 1e-6 of the poles, exactly
    /// at the poles, and on/near cell boundaries (midpoints of neighbouring samples).
    #[test]
    fn nearest_equals_brute_force() {
        let mut rng = Rng(0x5eed_f1b0);
        let plan: [(u32, usize); 4] = [(2, 200_000), (50, 500_000), (500, 250_000), (2048, 60_000)];
        let mut total = 0usize;
        let mut max_steps = 0;
        let mut walked = 0usize;
        for (n, count) in plan {
            let l = lattice(n);
            let units: std::vec::Vec<Vec3> = (0..n).map(|i| sample(i, n)).collect();
            let brute = |d: &Vec3| {
                let mut best = (f64::INFINITY, 0u32);
                for (i, u) in units.iter().enumerate() {
                    let e = d2(u, d);
                    if e < best.0 {
                        best = (e, i as u32);
                    }
                }
                best.1
            };
            for c in 0..count {
                let dir = match c % 8 {
                    // Within 1e-6 (chord) of a pole.
                    0 | 1 => {
                        let pole = if c % 16 < 8 { 1.0 } else { -1.0 };
                        let off = rng.range(0.0, 1e-6);
                        let a = rng.range(-PI, PI);
                        let d = Vec3::new(off * libm::cos(a), off * libm::sin(a), pole);
                        d / d.norm()
                    }
                    // Near the midpoint of two nearby samples (the hard cases).
                    2 => {
                        let i = rng.below(n as usize) as u32;
                        let j = (i + 1 + rng.below(13.min(n as usize - 1)) as u32) % n;
                        let m = sample(i, n) + sample(j, n) + rng.unit() * 1e-9;
                        if m.norm() < 1e-6 {
                            rng.unit()
                        } else {
                            m / m.norm()
                        }
                    }
                    _ => rng.unit(),
                };
                let want = brute(&dir);
                let (got, steps) = l.nearest_steps(dir);
                max_steps = max_steps.max(steps);
                walked += (steps > 0) as usize;
                assert!(
                    same_or_tie(&dir, n, got, want),
                    "N={n} dir={dir:?} got {got} want {want}"
                );
                total += 1;
            }
            // The exact poles and axis directions.
            for d in [
                Vec3::new(0.0, 0.0, 1.0),
                Vec3::new(0.0, 0.0, -1.0),
                Vec3::new(1.0, 0.0, 0.0),
                Vec3::new(-1.0, 0.0, 0.0),
                Vec3::new(0.0, 1.0, 0.0),
                Vec3::new(0.0, -1.0, 0.0),
            ] {
                assert!(same_or_tie(&d, n, l.nearest(d), brute(&d)));
                assert_eq!(brute(&d), nearest_brute(d, n));
            }
        }
        std::println!("{total} directions, longest walk {max_steps} steps, {walked} walked");
        assert!(total >= 1_000_000);
        assert!(max_steps <= 3, "walk took {max_steps} steps");
    }

    /// The certificate walk itself, from random (far) starts: it always ends at the nearest.
    #[test]
    fn walk_from_any_start_reaches_the_nearest() {
        let mut rng = Rng(0xA11);
        for (n, count) in [(50u32, 20_000usize), (500, 20_000), (2048, 5_000)] {
            let l = lattice(n);
            let mut longest = 0;
            for _ in 0..count {
                let d = rng.unit();
                let start = rng.below(n as usize) as u32;
                let (got, steps) = l.nearest_from(d, start);
                longest = longest.max(steps);
                assert!(same_or_tie(&d, n, got, nearest_brute(d, n)));
            }
            assert!(longest > 3, "N={n}: far starts must walk");
        }
    }

    #[test]
    fn published_mapping_is_mostly_right_and_always_in_range() {
        let mut rng = Rng(77);
        for n in [2u32, 3, 50, 500, 2048] {
            let mut wrong = 0;
            for _ in 0..5_000 {
                let d = rng.unit();
                let i = inverse_mapping(d, n);
                assert!(i < n);
                if !same_or_tie(&d, n, i, nearest_brute(d, n)) {
                    wrong += 1;
                }
            }
            // The published mapping alone is an excellent start (measured: 0 wrong of 5000
            // uniform directions for each N here); the certificate is what makes it exact.
            assert!(wrong <= 5, "N={n}: {wrong} wrong of 5000");
        }
        for bad in [
            Vec3::new(f64::NAN, 0.0, 0.0),
            Vec3::zeros(),
            Vec3::new(1e308, 1e308, 0.0),
        ] {
            assert!(inverse_mapping(bad, 500) < 500);
            assert!(lattice(500).nearest(bad) < 500);
        }
        assert_eq!(FibLattice::new().nearest(Vec3::z()), 0);
    }
}
#[cfg(test)]
mod bench {
    use super::*;
    use crate::linalg::test_rng::Rng;
    #[test]
    #[ignore]
    fn nearest_timing() {
        let mut l = std::boxed::Box::new(FibLattice::new());
        for n in [500u32, 2048] {
            l.build(n).unwrap();
            let mut rng = Rng(1);
            let dirs: std::vec::Vec<Vec3> = (0..1_000_000).map(|_| rng.unit()).collect();
            let t = crate::linalg::thread_cpu_ns();
            let mut acc = 0u64;
            let mut steps = [0u32; 8];
            for d in &dirs {
                let (i, s) = l.nearest_steps(*d);
                acc += i as u64;
                steps[(s as usize).min(7)] += 1;
            }
            let el = (crate::linalg::thread_cpu_ns() - t) / 1_000_000;
            let t = crate::linalg::thread_cpu_ns();
            for d in &dirs {
                acc += inverse_mapping(*d, n) as u64;
            }
            let el2 = (crate::linalg::thread_cpu_ns() - t) / 1_000_000;
            let t = crate::linalg::thread_cpu_ns();
            for d in &dirs {
                acc += libm::atan2(d.y, d.x) as u64;
            }
            let el3 = (crate::linalg::thread_cpu_ns() - t) / 1_000_000;
            std::println!(
                "N={n}: nearest {el} ns/query, raw {el2} ns, atan2 {el3} ns, steps {steps:?} {acc}"
            );
        }
    }
}
