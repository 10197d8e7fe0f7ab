//! Free space around the stem and the grasping arm's target, paper §III-A eq. (3) and eq. (15)
//! (clarifications, "Free space and the grasping target").
//!
//! 1. Obstacles O: non-stem points p with `1e-9 < ‖p − p_sb‖ ≤ r_o`.
//! 2. Projection on the sphere S(p_sb, l): `proj(p) = p_sb + l (p − p_sb)/‖p − p_sb‖`.
//! 3. N spherical Fibonacci samples `x_i = p_sb + l u_i` ([`crate::fibonacci`]).
//! 4. Each obstacle removes the sample nearest to its direction (exact inverse mapping,
//!    [`FibLattice::nearest`]).
//! 5. n_O ≥ 3 and O not collinear: the PCA plane of O through mean(O), normal = eigenvector of
//!    the smallest eigenvalue oriented to the camera; samples with `n_pl·(x_i − mean(O)) < 0`
//!    are behind it. With n_O < 3 or collinear O there is no plane ([`FreeSpaceStatus::NoPlane`]).
//! 6. F = samples neither removed nor behind;
//!    `p_gd = argmax_{x∈F} min_k ‖x − proj(p_ok)‖`, ties to the lowest sample index.
//! 7. No obstacle: `p_gd = p_sb + l·unit(p_g − p_sb)`. F empty: no target.
//! 8. Eq. (15): `n_c = unit(p_gd − p_sb)`.
//!
//! ## The exact, accelerated argmax-min
//! The distances are compared squared (the same order as the distances, and bit-for-bit the
//! order a brute force over `‖x − proj‖²` sees). Obstacles are bucketed by the sample they
//! removed (a counting sort); bucket j's projections lie within chord `r_j` (its measured
//! radius) of `u_j` on the unit sphere, so for a free sample i every obstacle of bucket j is at
//! a distance in `l·(c_ij ∓ r_j)` with `c_ij = ‖u_i − u_j‖` (plus a rounding margin). A
//! branch-and-bound then visits free samples by decreasing upper bound and, for each, scans
//! only the buckets whose lower bound is below its running minimum, giving up on the sample as
//! soon as it cannot beat the best so far. Every pruning step is a strict bound, so the result
//! is the brute force's (value and index), not an approximation.
//!
//! Bounded work: O(n_rest + n_O·c_map + N·MAX_DEG + N log N + P·n_cells + E), where c_map is
//! the constant cost of one exact inverse mapping, P ≤ N the free samples the branch-and-bound
//! examines, n_cells ≤ N the non-empty buckets and E ≤ N·n_O the exact sample–obstacle
//! distances evaluated. The worst case is never above the brute force's O(N·n_O); measured E:
//! 1,228 on a lab-like full frame (brute force: 255 × 6,259 ≈ 1.6·10⁶), 5,047 with all 45,240
//! non-stem points inside r_o (brute force ≈ 10⁷), 2·10⁵ over the 3,000 seeded test cases
//! (brute force 7.4·10⁷). Building the lattice for a new N costs O(N²) once
//! ([`FibLattice::build`]).

use crate::cloud::FRAME_CAP;
use crate::config::FIB_CAP;
use crate::fibonacci::{d2, FibLattice};
use crate::linalg::sym_eigen3;
use crate::Vec3;
use nalgebra::Matrix3;

/// Obstacles closer than this to p_sb have no direction and are ignored [m] (clarifications).
pub const MIN_OBSTACLE_DIST: f64 = 1e-9;

/// O counts as collinear (no plane) when its middle PCA eigenvalue is below this fraction of
/// its largest: a line's rounding noise gives ≈ 1e-16, a real leaf or grape ≫ 1e-6.
pub const COLLINEAR_RATIO: f64 = 1e-12;

/// Outcome of [`compute`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FreeSpaceStatus {
    /// p_gd found in F, with the camera-side plane cut.
    Ok,
    /// p_gd found in F, but O has fewer than 3 points or is collinear: no plane is defined, so
    /// F is every sample not removed.
    NoPlane,
    /// O is empty: p_gd stretches the stem towards the gripper (clarifications 7).
    NoObstacle,
    /// F is empty (every sample removed or behind the plane): no target.
    NoFreeSpace,
    /// O is empty and the gripper is at p_sb: no direction to stretch the stem in.
    GripperAtBase,
    /// A non-finite or out-of-range argument (l, r_o ≤ 0, N outside 2..=2048, too many points).
    InvalidInput,
}

impl FreeSpaceStatus {
    /// Stable snake_case name (the `perceive` status string).
    pub fn as_str(&self) -> &'static str {
        match self {
            FreeSpaceStatus::Ok => "ok",
            FreeSpaceStatus::NoPlane => "no_plane",
            FreeSpaceStatus::NoObstacle => "no_obstacle",
            FreeSpaceStatus::NoFreeSpace => "no_free_space",
            FreeSpaceStatus::GripperAtBase => "gripper_at_stem_base",
            FreeSpaceStatus::InvalidInput => "invalid_input",
        }
    }
}

impl core::fmt::Display for FreeSpaceStatus {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Free space and the grasping target of one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FreeSpace {
    pub status: FreeSpaceStatus,
    /// n_O, obstacles within r_o of p_sb.
    pub n_o: usize,
    /// n_F, samples in F (N when there is no obstacle).
    pub n_f: usize,
    /// Samples removed by an obstacle.
    pub n_removed: usize,
    /// Samples not removed but behind the plane.
    pub n_behind: usize,
    /// Unit plane normal n_pl, oriented to the camera (when a plane is defined).
    pub plane_normal: Option<Vec3>,
    /// mean(O), the plane's point [m].
    pub plane_point: Option<Vec3>,
    /// The grasping target p_gd [m].
    pub p_gd: Option<Vec3>,
    /// Index of p_gd's sample (`None` in the no-obstacle case).
    pub p_gd_index: Option<u32>,
    /// `min_k ‖p_gd − proj(p_ok)‖`, p_gd's clearance on the sphere [m].
    pub clearance: Option<f64>,
    /// Eq. (15): `n_c = unit(p_gd − p_sb)`.
    pub n_c: Option<Vec3>,
    /// Exact sample–obstacle distances evaluated by the argmax-min (work measure).
    pub evaluations: u64,
}

impl FreeSpace {
    fn empty(status: FreeSpaceStatus) -> Self {
        FreeSpace {
            status,
            n_o: 0,
            n_f: 0,
            n_removed: 0,
            n_behind: 0,
            plane_normal: None,
            plane_point: None,
            p_gd: None,
            p_gd_index: None,
            clearance: None,
            n_c: None,
            evaluations: 0,
        }
    }
}

/// Sample states.
const FREE: u8 = 0;
const REMOVED: u8 = 1;
const BEHIND: u8 = 2;

/// Caller-owned per-frame buffers of [`compute`] (≈ 1.6 MB: box it once on a host, a `static`
/// on a bare-metal target; never per call on a stack). Holds the lattice for the last N.
#[derive(Clone, Debug)]
pub struct FreeSpaceScratch {
    lattice: FibLattice,
    /// Per obstacle (in the order of `rest`), the sample it removed and its index in `rest`.
    cell: [u16; FRAME_CAP],
    obs: [u32; FRAME_CAP],
    /// Projected obstacles grouped by sample (counting sort); bucket j is
    /// `bucket[start[j]..start[j+1]]`.
    bucket: [Vec3; FRAME_CAP],
    start: [u32; FIB_CAP + 1],
    /// Unit-sphere chord radius of each bucket around its sample.
    radius: [f64; FIB_CAP],
    /// Samples x_i on S(p_sb, l).
    x: [Vec3; FIB_CAP],
    state: [u8; FIB_CAP],
    /// Non-empty buckets.
    cells: [u16; FIB_CAP],
    /// Free samples: (upper bound of their clearance, index, bucket giving the bound).
    order: [(f64, u16, u16); FIB_CAP],
    /// Breadth-first search: each sample's nearby non-empty bucket, and the queue.
    src: [u16; FIB_CAP],
    queue: [u16; FIB_CAP],
}

impl Default for FreeSpaceScratch {
    fn default() -> Self {
        Self::new()
    }
}

impl FreeSpaceScratch {
    /// Empty buffers (the lattice is built on first use for its N).
    pub const fn new() -> Self {
        FreeSpaceScratch {
            lattice: FibLattice::new(),
            cell: [0; FRAME_CAP],
            obs: [0; FRAME_CAP],
            bucket: [Vec3::new(0.0, 0.0, 0.0); FRAME_CAP],
            start: [0; FIB_CAP + 1],
            radius: [0.0; FIB_CAP],
            x: [Vec3::new(0.0, 0.0, 0.0); FIB_CAP],
            state: [0; FIB_CAP],
            cells: [0; FIB_CAP],
            order: [(0.0, 0, 0); FIB_CAP],
            src: [0; FIB_CAP],
            queue: [0; FIB_CAP],
        }
    }

    /// Builds the lattice for N ahead of the first frame (O(N²), see [`FibLattice::build`]);
    /// otherwise the first [`compute`] with a new N does it.
    pub fn prepare(&mut self, n_samples: u32) -> Result<(), crate::fibonacci::FibError> {
        self.lattice.build(n_samples)
    }

    /// The lattice last built.
    pub fn lattice(&self) -> &FibLattice {
        &self.lattice
    }
}

fn finite3(p: &Vec3) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
}

/// The unit direction `(p − p_sb)/‖p − p_sb‖` of an obstacle, when p is one
/// (`1e-9 < ‖p − p_sb‖ ≤ r_o`).
#[inline]
pub fn obstacle_dir(p_sb: &Vec3, r_o: f64, p: &Vec3) -> Option<Vec3> {
    let v = p - p_sb;
    let dd = v.x * v.x + v.y * v.y + v.z * v.z;
    // Cheap rejection of the far majority (sound: a margin far above rounding).
    if dd > r_o * r_o * (1.0 + 1e-9) {
        return None;
    }
    let dist = libm::sqrt(dd);
    if dist <= r_o && dist > MIN_OBSTACLE_DIST {
        Some(v / dist)
    } else {
        None
    }
}

/// `proj(p) = p_sb + l·dir` for an obstacle direction from [`obstacle_dir`] [m].
#[inline]
pub fn project(p_sb: &Vec3, l: f64, dir: &Vec3) -> Vec3 {
    p_sb + dir * l
}

/// Sample `x_i = p_sb + l·u_i` on S(p_sb, l) [m].
#[inline]
pub fn sample_point(p_sb: &Vec3, l: f64, u: &Vec3) -> Vec3 {
    p_sb + u * l
}

/// Eq. (3) and eq. (15) for one frame: obstacles of `rest` (the non-stem points W − S, [m])
/// around the stem base `p_sb` within `r_o` [m], on the sphere of radius `l` [m] (the stem
/// length) sampled with `n_samples` Fibonacci points; `p_c`, `p_g` camera and gripper
/// positions [m]. Total: every input gives a [`FreeSpace`] with a status, never a panic.
///
/// Bounded work: see the module docs (O(n_rest + N·n_cells + N log N + E), E ≤ N·n_O).
// Index loops run over several parallel per-sample arrays at once.
#[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
pub fn compute(
    p_sb: Vec3,
    l: f64,
    r_o: f64,
    rest: &[Vec3],
    p_c: Vec3,
    p_g: Vec3,
    n_samples: u32,
    scratch: &mut FreeSpaceScratch,
) -> FreeSpace {
    let valid = l.is_finite()
        && l > 0.0
        && r_o.is_finite()
        && r_o > 0.0
        && finite3(&p_sb)
        && finite3(&p_c)
        && finite3(&p_g)
        && rest.len() <= FRAME_CAP
        && (2..=FIB_CAP as u32).contains(&n_samples);
    if !valid || scratch.lattice.build(n_samples).is_err() {
        return FreeSpace::empty(FreeSpaceStatus::InvalidInput);
    }
    let n = n_samples as usize;
    let s = scratch;
    let units = s.lattice.units();

    // Pass 1: classify, map each obstacle to its nearest sample, count, bucket radii, mean(O).
    s.start[..=n].fill(0);
    s.radius[..n].fill(0.0);
    let mut n_o = 0usize;
    let mut sum = Vec3::zeros();
    let mut prev = u32::MAX;
    for (ri, p) in rest.iter().enumerate() {
        let Some(d) = obstacle_dir(&p_sb, r_o, p) else {
            continue;
        };
        // Camera clouds are raster-ordered: the previous obstacle's sample is usually right,
        // and its safe ball proves it in one dot product; otherwise the exact mapping.
        let j = if s.lattice.certainly_nearest(&d, prev) {
            prev
        } else {
            s.lattice.nearest(d)
        };
        prev = j;
        let j = j as usize % n;
        if let (Some(c), Some(o)) = (s.cell.get_mut(n_o), s.obs.get_mut(n_o)) {
            *c = j as u16;
            *o = ri as u32;
        }
        s.start[j + 1] += 1;
        let r2 = d2(&d, &units[j]);
        if r2 > s.radius[j] {
            s.radius[j] = r2;
        }
        sum += p - p_sb;
        n_o += 1;
    }
    let mut out = FreeSpace::empty(FreeSpaceStatus::Ok);
    out.n_o = n_o;

    if n_o == 0 {
        // Clarifications 7: stretch the stem where it hangs.
        let g = p_g - p_sb;
        let gn = libm::sqrt(g.norm_squared());
        out.n_f = n;
        if gn <= MIN_OBSTACLE_DIST {
            out.status = FreeSpaceStatus::GripperAtBase;
            return out;
        }
        let n_c = g / gn;
        out.status = FreeSpaceStatus::NoObstacle;
        out.p_gd = Some(p_sb + n_c * l);
        out.n_c = Some(n_c);
        return out;
    }

    // Counting sort: prefix sums, then pass 2 scatters the projections into their buckets and
    // accumulates the centred covariance of O.
    for j in 0..n {
        s.start[j + 1] += s.start[j];
    }
    let mean_v = sum / n_o as f64;
    let mut fill = [0u32; FIB_CAP];
    fill[..n].copy_from_slice(&s.start[..n]);
    let mut cov = Matrix3::zeros();
    for k in 0..n_o {
        let Some(p) = s.obs.get(k).and_then(|&ri| rest.get(ri as usize)) else {
            continue;
        };
        let Some(d) = obstacle_dir(&p_sb, r_o, p) else {
            continue;
        };
        let j = s.cell.get(k).copied().unwrap_or(0) as usize % n;
        if let Some(slot) = s.bucket.get_mut(fill[j] as usize) {
            *slot = project(&p_sb, l, &d);
        }
        fill[j] += 1;
        let c = (p - p_sb) - mean_v;
        cov += c * c.transpose();
    }
    let mut n_cells = 0usize;
    for j in 0..n {
        if s.start[j + 1] > s.start[j] {
            s.state[j] = REMOVED;
            s.cells[n_cells] = j as u16;
            n_cells += 1;
            s.radius[j] = libm::sqrt(s.radius[j]);
        } else {
            s.state[j] = FREE;
        }
        s.x[j] = sample_point(&p_sb, l, &units[j]);
    }
    out.n_removed = n_cells;

    // Plane of O, oriented to the camera (clarifications 5).
    let mean_o = p_sb + mean_v;
    if n_o >= 3 {
        let e = sym_eigen3(&(cov / n_o as f64));
        let [_, l1, l2] = e.values;
        if l2 > 0.0 && l1 > COLLINEAR_RATIO * l2 {
            let mut n_pl = e.minor();
            if n_pl.dot(&(p_c - mean_o)) < 0.0 {
                n_pl = -n_pl;
            }
            out.plane_normal = Some(n_pl);
            out.plane_point = Some(mean_o);
        }
    }
    if let Some(n_pl) = out.plane_normal {
        for j in 0..n {
            if s.state[j] == FREE && n_pl.dot(&(s.x[j] - mean_o)) < 0.0 {
                s.state[j] = BEHIND;
                out.n_behind += 1;
            }
        }
    } else {
        out.status = FreeSpaceStatus::NoPlane;
    }

    // Upper bound of each free sample's clearance (unit-sphere chords, then world units with a
    // rounding margin `delta`) from a nearby bucket: a multi-source breadth-first search over
    // the lattice's neighbour graph labels every sample with the first non-empty bucket that
    // reached it; a sample's bound is the best over its own and its neighbours' labels.
    // O(N · MAX_DEG). Samples the search did not reach (N ≤ 32: no graph) scan all buckets.
    let delta = 1e-12 * (1.0 + p_sb.amax() + l);
    const NONE: u16 = u16::MAX;
    s.src[..n].fill(NONE);
    let mut tail = 0usize;
    for &j in &s.cells[..n_cells] {
        s.src[j as usize] = j;
        s.queue[tail] = j;
        tail += 1;
    }
    let mut head = 0usize;
    while head < tail {
        let i = s.queue[head];
        head += 1;
        let label = s.src[i as usize];
        for &nb in s.lattice.neighbours(i as u32) {
            if let Some(slot) = s.src.get_mut(nb as usize) {
                if *slot == NONE && tail < FIB_CAP {
                    *slot = label;
                    s.queue[tail] = nb;
                    tail += 1;
                }
            }
        }
    }
    let mut n_free = 0usize;
    for i in 0..n {
        if s.state[i] != FREE {
            continue;
        }
        let ui = &units[i];
        let mut best = (f64::INFINITY, 0u16);
        let consider = |j: u16, best: &mut (f64, u16)| {
            if let (Some(uj), Some(&r)) = (units.get(j as usize), s.radius.get(j as usize)) {
                let ub = libm::sqrt(d2(ui, uj)) + r;
                if ub < best.0 {
                    *best = (ub, j);
                }
            }
        };
        if s.src[i] == NONE {
            for &j in &s.cells[..n_cells] {
                consider(j, &mut best);
            }
        } else {
            consider(s.src[i], &mut best);
            for &nb in s.lattice.neighbours(i as u32) {
                let j = s.src.get(nb as usize).copied().unwrap_or(NONE);
                if j != NONE {
                    consider(j, &mut best);
                }
            }
        }
        s.order[n_free] = (l * best.0 + delta, i as u16, best.1);
        n_free += 1;
    }
    out.n_f = n_free;
    if n_free == 0 {
        out.status = FreeSpaceStatus::NoFreeSpace;
        return out;
    }
    let order = &mut s.order[..n_free];
    order.sort_unstable_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));

    // Branch and bound over free samples, by decreasing upper bound.
    let mut best: Option<(f64, usize)> = None; // (min squared distance, sample index)
    let mut evals = 0u64;
    'samples: for &(ub, i, j0) in order.iter() {
        let i = i as usize;
        if let Some((v, _)) = best {
            if ub * ub < v {
                break; // no later sample (smaller bound) can reach the best value
            }
        }
        let xi = s.x[i];
        let ui = units[i];
        let loses = |m: f64| match best {
            Some((v, bi)) => m < v || (m == v && i > bi),
            None => false,
        };
        let mut m = f64::INFINITY;
        // Bucket j can be skipped when l·(c_ij − r_j) − delta ≥ √m, i.e.
        // c_ij² ≥ ((√m + delta)/l + r_j)²; `tm` = (√m + delta)/l, updated with m.
        let mut tm = f64::INFINITY;
        // The bucket that gave the bound first (a tight running minimum early), then the rest.
        for pass in 0..2 {
            for c in 0..if pass == 0 { 1 } else { n_cells } {
                let j = if pass == 0 { j0 } else { s.cells[c] } as usize;
                if pass == 1 && j == j0 as usize {
                    continue;
                }
                if pass == 1 {
                    let t = tm + s.radius[j];
                    if d2(&ui, &units[j]) >= t * t {
                        continue;
                    }
                }
                let (a, b) = (s.start[j] as usize, s.start[j + 1] as usize);
                for q in s.bucket.get(a..b).unwrap_or(&[]) {
                    let e = d2(&xi, q);
                    evals += 1;
                    if e < m {
                        m = e;
                        if loses(m) {
                            continue 'samples;
                        }
                    }
                }
                tm = (libm::sqrt(m) + delta) / l;
            }
        }
        if !loses(m) {
            best = Some((m, i));
        }
    }
    out.evaluations = evals;
    if let Some((m, i)) = best {
        let p_gd = s.x[i];
        let v = p_gd - p_sb;
        out.p_gd = Some(p_gd);
        out.p_gd_index = Some(i as u32);
        out.clearance = Some(libm::sqrt(m));
        out.n_c = Some(v / libm::sqrt(v.norm_squared()));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fibonacci::{nearest_brute, sample};
    use crate::linalg::test_rng::Rng;
    use std::boxed::Box;
    use std::vec::Vec;

    /// The definition, by brute force: obstacles, removal by exhaustive nearest search, plane,
    /// F, argmax-min over all pairs (squared distances), ties to the lowest index.
    struct Brute {
        n_o: usize,
        n_f: usize,
        p_gd: Option<(u32, f64)>,
    }

    fn brute(p_sb: Vec3, l: f64, r_o: f64, rest: &[Vec3], p_c: Vec3, n: u32) -> Brute {
        let dirs: Vec<Vec3> = rest
            .iter()
            .filter_map(|p| obstacle_dir(&p_sb, r_o, p))
            .collect();
        let obs: Vec<Vec3> = rest
            .iter()
            .filter(|p| obstacle_dir(&p_sb, r_o, p).is_some())
            .copied()
            .collect();
        let proj: Vec<Vec3> = dirs.iter().map(|d| project(&p_sb, l, d)).collect();
        let units: Vec<Vec3> = (0..n).map(|i| sample(i, n)).collect();
        let mut removed = std::vec![false; n as usize];
        for d in &dirs {
            // Exhaustive nearest (the same as `nearest_brute`, on a precomputed table).
            let mut b = (f64::INFINITY, 0usize);
            for (i, u) in units.iter().enumerate() {
                let e = d2(u, d);
                if e < b.0 {
                    b = (e, i);
                }
            }
            removed[b.1] = true;
        }
        let mut plane = None;
        if obs.len() >= 3 {
            let m = obs.iter().fold(Vec3::zeros(), |a, p| a + (p - p_sb)) / obs.len() as f64;
            let mut c = Matrix3::zeros();
            for p in &obs {
                let d = (p - p_sb) - m;
                c += d * d.transpose();
            }
            let e = sym_eigen3(&(c / obs.len() as f64));
            if e.values[2] > 0.0 && e.values[1] > COLLINEAR_RATIO * e.values[2] {
                let mut nn = e.minor();
                if nn.dot(&(p_c - (p_sb + m))) < 0.0 {
                    nn = -nn;
                }
                plane = Some((nn, p_sb + m));
            }
        }
        let mut best: Option<(u32, f64)> = None;
        let mut n_f = 0;
        for i in 0..n {
            let x = sample_point(&p_sb, l, &units[i as usize]);
            if removed[i as usize] {
                continue;
            }
            if let Some((nn, m)) = plane {
                if nn.dot(&(x - m)) < 0.0 {
                    continue;
                }
            }
            n_f += 1;
            let v = proj.iter().map(|q| d2(&x, q)).fold(f64::INFINITY, f64::min);
            if best.is_none_or(|(_, b)| v > b) {
                best = Some((i, v));
            }
        }
        Brute {
            n_o: dirs.len(),
            n_f,
            p_gd: best,
        }
    }

    fn scratch() -> Box<FreeSpaceScratch> {
        Box::new(FreeSpaceScratch::new())
    }

    /// Obstacle clouds of several shapes around p_sb: blobs (grape, bunch), planes (leaves),
    /// a branch segment, uniform noise; some points outside r_o.
    fn scene(rng: &mut Rng, p_sb: Vec3, l: f64, count: usize) -> Vec<Vec3> {
        let mut pts = Vec::with_capacity(count);
        let kinds = 1 + rng.below(4);
        for _ in 0..kinds {
            let kind = rng.below(4);
            let c = p_sb + rng.unit() * rng.range(0.3 * l, 1.2 * l);
            let a = rng.unit();
            let b = {
                let v = rng.unit();
                let v = v - a * v.dot(&a);
                v / v.norm().max(1e-9)
            };
            let size = rng.range(0.2, 1.0) * l;
            for _ in 0..count / kinds {
                let p = match kind {
                    0 => c + rng.in_ball(size),
                    1 => c + a * rng.range(-size, size) + b * rng.range(-size, size),
                    2 => c + a * rng.range(-2.0 * size, 2.0 * size) + rng.in_ball(0.05 * size),
                    _ => p_sb + rng.in_ball(1.3 * l),
                };
                pts.push(p);
            }
        }
        pts
    }

    #[test]
    fn p_gd_equals_brute_force_argmax_min() {
        let mut rng = Rng(0xF5EE);
        let mut s = scratch();
        let mut statuses = [0usize; 6];
        let mut evals = 0u64;
        let mut pairs = 0u64;
        for case in 0..3000 {
            let n = [500u32, 50, 2, 33, 200, 2048][case % 6];
            let n = if case % 6 == 5 && case % 60 != 5 {
                500
            } else {
                n
            };
            let p_sb = Vec3::new(
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(0.0, 1.5),
            );
            let l = rng.range(0.03, 0.09);
            let r_o = l * rng.range(0.8, 1.5);
            let count = match case % 10 {
                0 => 0,
                1 => 1 + rng.below(3),
                2 => 3000 + rng.below(3000), // heavy
                _ => 10 + rng.below(400),
            };
            let rest = scene(&mut rng, p_sb, l, count);
            let p_c = p_sb + rng.unit() * 0.35;
            let p_g = p_sb + rng.unit() * 0.1;
            let f = compute(p_sb, l, r_o, &rest, p_c, p_g, n, &mut s);
            let b = brute(p_sb, l, r_o, &rest, p_c, n);
            assert_eq!(f.n_o, b.n_o, "case {case}");
            statuses[f.status as usize] += 1;
            match f.status {
                FreeSpaceStatus::NoObstacle => assert_eq!(b.n_o, 0),
                FreeSpaceStatus::NoFreeSpace => {
                    assert_eq!(b.n_f, 0);
                    assert!(b.p_gd.is_none());
                }
                FreeSpaceStatus::Ok | FreeSpaceStatus::NoPlane => {
                    assert_eq!(f.n_f, b.n_f, "case {case}");
                    let (bi, bv) = b.p_gd.unwrap();
                    assert_eq!(f.p_gd_index, Some(bi), "case {case} N={n}");
                    assert_eq!(f.clearance.unwrap(), libm::sqrt(bv));
                    let p = f.p_gd.unwrap();
                    assert_eq!(p, sample_point(&p_sb, l, &sample(bi, n)));
                    let nc = f.n_c.unwrap();
                    assert!((nc.norm() - 1.0).abs() < 1e-12);
                    assert!((p_sb + nc * l - p).norm() < 1e-12);
                    evals += f.evaluations;
                    pairs += (b.n_f * b.n_o) as u64;
                }
                other => panic!("case {case}: unexpected {other:?}"),
            }
        }
        assert_eq!(nearest_brute(Vec3::z(), 500), 0);
        std::println!(
            "statuses {statuses:?}; exact distances {evals} of {pairs} brute-force pairs"
        );
        assert!(statuses[FreeSpaceStatus::Ok as usize] > 1000);
        assert!(statuses[FreeSpaceStatus::NoPlane as usize] > 100);
        assert!(statuses[FreeSpaceStatus::NoObstacle as usize] > 100);
        assert!(evals * 20 < pairs, "acceleration: {evals} vs {pairs}");
    }

    #[test]
    fn degenerate_obstacle_sets_have_named_statuses() {
        let mut s = scratch();
        let p_sb = Vec3::new(0.0, 0.0, 1.0);
        let l = 0.06;
        let p_c = Vec3::new(0.0, -0.35, 1.0);
        let p_g = Vec3::new(0.0, 0.0, 0.9);
        // No obstacle: stretch towards the gripper.
        let far = [Vec3::new(1.0, 1.0, 1.0)];
        let f = compute(p_sb, l, l, &far, p_c, p_g, 500, &mut s);
        assert_eq!(f.status, FreeSpaceStatus::NoObstacle);
        assert!((f.p_gd.unwrap() - Vec3::new(0.0, 0.0, 1.0 - l)).norm() < 1e-15);
        assert_eq!(f.n_c, Some(Vec3::new(0.0, 0.0, -1.0)));
        // ... with the gripper at the base.
        let f = compute(p_sb, l, l, &[], p_c, p_sb, 500, &mut s);
        assert_eq!(f.status, FreeSpaceStatus::GripperAtBase);
        assert_eq!(f.p_gd, None);
        // A point at p_sb itself is no obstacle.
        let f = compute(p_sb, l, l, &[p_sb], p_c, p_g, 500, &mut s);
        assert_eq!(f.status, FreeSpaceStatus::NoObstacle);
        // Collinear obstacles (a thin wire): no plane, F = all samples not removed.
        let wire: Vec<Vec3> = (0..50)
            .map(|i| p_sb + Vec3::new(0.001 * i as f64 - 0.025, 0.01, 0.0))
            .collect();
        let f = compute(p_sb, l, l, &wire, p_c, p_g, 500, &mut s);
        assert_eq!(f.status, FreeSpaceStatus::NoPlane);
        assert_eq!(f.plane_normal, None);
        assert_eq!(f.n_f + f.n_removed, 500);
        assert!(f.p_gd.is_some());
        // Two obstacles: no plane either.
        let f = compute(p_sb, l, l, &wire[..2], p_c, p_g, 500, &mut s);
        assert_eq!((f.status, f.n_o), (FreeSpaceStatus::NoPlane, 2));
        // Identical obstacles.
        let f = compute(p_sb, l, l, &[wire[0]; 10], p_c, p_g, 500, &mut s);
        assert_eq!(f.status, FreeSpaceStatus::NoPlane);
        // Every sample removed: a dense shell of obstacles all around.
        let mut rng = Rng(9);
        let shell: Vec<Vec3> = (0..20_000).map(|_| p_sb + rng.unit() * (0.9 * l)).collect();
        let f = compute(p_sb, l, l, &shell, p_c, p_g, 50, &mut s);
        assert_eq!(
            (f.status, f.n_f, f.n_removed),
            (FreeSpaceStatus::NoFreeSpace, 0, 50)
        );
        assert_eq!((f.p_gd, f.n_c), (None, None));
        // Every sample in front of the plane removed, the rest behind it: the camera-side
        // hemisphere is fully covered (obstacles on a cap facing the camera plus a thin
        // disc through p_sb that fixes the plane), nothing free is visible.
        let mut front: Vec<Vec3> = (0..20_000)
            .map(|_| {
                let u = rng.unit();
                let u = if u.y > 0.0 {
                    Vec3::new(u.x, -u.y, u.z)
                } else {
                    u
                };
                p_sb + u * (0.9 * l)
            })
            .collect();
        for _ in 0..20_000 {
            let a = rng.range(0.0, core::f64::consts::TAU);
            let r = 0.9 * l * libm::sqrt(rng.uniform());
            front.push(p_sb + Vec3::new(r * libm::cos(a), 0.0, r * libm::sin(a)));
        }
        let f = compute(p_sb, l, l, &front, p_c, p_g, 50, &mut s);
        assert_eq!(f.status, FreeSpaceStatus::NoFreeSpace, "{f:?}");
        assert!(f.n_behind > 0 && f.n_removed < 50);
        let n_pl = f.plane_normal.unwrap();
        assert!(n_pl.dot(&(p_c - f.plane_point.unwrap())) >= 0.0);
        // Invalid arguments.
        let bad = Vec3::new(f64::NAN, 0.0, 0.0);
        for f in [
            compute(p_sb, 0.0, l, &wire, p_c, p_g, 500, &mut s),
            compute(p_sb, l, -1.0, &wire, p_c, p_g, 500, &mut s),
            compute(bad, l, l, &wire, p_c, p_g, 500, &mut s),
            compute(p_sb, l, l, &wire, p_c, p_g, 1, &mut s),
            compute(p_sb, l, l, &wire, p_c, p_g, 4096, &mut s),
        ] {
            assert_eq!(f.status, FreeSpaceStatus::InvalidInput);
        }
        // Still usable afterwards.
        let f = compute(p_sb, l, l, &wire, p_c, p_g, 500, &mut s);
        assert_eq!(f.status, FreeSpaceStatus::NoPlane);
    }

    #[test]
    fn obstacles_only_behind_the_stem_leave_the_camera_side_free() {
        // Bunch and leaves all on the far side of the stem (y > p_sb.y), camera at −y: the
        // plane through them cuts off their side; p_gd lies towards the camera.
        let mut s = scratch();
        let mut rng = Rng(12);
        let p_sb = Vec3::new(0.0, 0.5, 1.0);
        let l = 0.065;
        let far: Vec<Vec3> = (0..5000)
            .map(|_| {
                let mut q = rng.in_ball(0.06);
                q.y = 0.01 + q.y.abs() * 0.3;
                p_sb + q
            })
            .collect();
        let p_c = p_sb + Vec3::new(0.0, -0.3, 0.0);
        let f = compute(p_sb, l, l, &far, p_c, p_sb, 500, &mut s);
        assert_eq!(f.status, FreeSpaceStatus::Ok);
        assert!(f.plane_normal.unwrap().y < -0.9);
        assert!(f.n_c.unwrap().y < -0.7, "{:?}", f.n_c);
        let b = brute(p_sb, l, l, &far, p_c, 500);
        assert_eq!(f.p_gd_index, b.p_gd.map(|x| x.0));
    }

    #[test]
    fn plane_cut_keeps_the_camera_side() {
        // A flat leaf through p_sb perpendicular to the view: F is on the camera's side.
        let mut s = scratch();
        let mut rng = Rng(11);
        let p_sb = Vec3::new(0.2, 0.1, 0.8);
        let l = 0.06;
        let leaf: Vec<Vec3> = (0..2000)
            .map(|_| {
                p_sb + Vec3::new(
                    rng.range(-0.05, 0.05),
                    rng.range(-0.0005, 0.0005),
                    rng.range(-0.05, 0.05),
                )
            })
            .collect();
        let p_c = p_sb + Vec3::new(0.05, -0.3, 0.1);
        let f = compute(p_sb, l, l, &leaf, p_c, p_sb, 500, &mut s);
        assert_eq!(f.status, FreeSpaceStatus::Ok);
        let n_pl = f.plane_normal.unwrap();
        assert!(n_pl.y < -0.99);
        assert!(f.p_gd.unwrap().y < p_sb.y);
        assert!(f.n_c.unwrap().y < -0.9, "{:?}", f.n_c);
        assert!(f.n_behind > 200);
    }
}
