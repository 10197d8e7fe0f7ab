//! The view grid of [`super::PairIndex::build`]: the obstacles that survive the whole-stem
//! cull, bucketed by their direction as seen from the camera at capture and by depth, so that
//! a pivot (or a group of pivots) visits only the obstacles near its ray's direction, not
//! every obstacle of the frame.
//!
//! Every ray of eq. (7) starts at the camera p_c, so in view coordinates (depth z along the
//! axis e₀, direction w = (o·e₁, o·e₂)/z of o = p_o − p_c) a ray p_c → p_s is one direction
//! w_s. Why a query is exact: let p_o lie within r of the ray's point τ(1, w_s), τ ∈ [0, z_s].
//! Then |z − τ| ≤ r and |z w − τ w_s| ≤ r, and z w − τ w_s = z (w − w_s) + (z − τ) w_s, so
//! |w − w_s| ≤ r (1 + |w_s|) / z. The obstacles are kept in depth bands [z_max 2^−(b+1),
//! z_max 2^−b) (b < [`BANDS`]), each with its least depth z_b, and a query visits in each band
//! the cells within r (1 + |w_s|) / z_b of w_s. What lies nearer than the last band, beside
//! or behind the camera (z ≤ 0), or is not finite, is in one more cell that every query
//! visits whole. A pivot not in front of the camera (z_s ≤ 0) visits every obstacle. The
//! caller's r carries its rounding allowance (≫ the 1e-16 relative error of a cell's bounds).

use super::{fallback_normal, Vec3};
use crate::cloud::FRAME_CAP;

/// Most cells of the grid: 32,768 `u32` cell starts (128 KB), shared by the depth bands.
pub const GRID_CELLS: usize = 1 << 16;

/// Depth bands, each halving the depth of the one before: the direction tolerance of a query
/// grows as 1/z, so a band's least depth z_b is at most 2× smaller than its points' depths.
pub const BANDS: usize = 4;

/// Most cells per depth band: the grid's cells less the near cell, shared by the bands that
/// hold a point.
const BAND_CELLS: usize = (GRID_CELLS - 1) / BANDS;

/// Obstacles per cell the grid is sized for (over its directions' box): 2 keeps the cells
/// small next to a thin tube without making the walk over empty cells the larger cost.
pub const GRID_FILL: usize = 2;

const _: () = assert!(BANDS * BAND_CELLS < GRID_CELLS && FRAME_CAP <= u32::MAX as usize);

/// The grid's geometry and its per-cell starts into the items array (obstacle indices,
/// ascending within a cell) that [`Grid::build`] fills.
pub struct Grid {
    p_c: Vec3,
    e0: Vec3,
    e1: Vec3,
    e2: Vec3,
    /// Least direction of the box [1] and the cell edge with its inverse.
    w_lo: (f64, f64),
    c: f64,
    inv_c: f64,
    /// Cells along u and v, cells per band (nu · nv ≤ [`BAND_CELLS`]) and in all (the bands'
    /// and the near cell, the last).
    nu: usize,
    nv: usize,
    per_band: usize,
    cells: usize,
    /// Depth of the deepest obstacle, and each band's least depth [m].
    z_max: f64,
    z_band: [f64; BANDS],
    /// Each band's place among the bands that hold a point (BANDS: none).
    slot: [usize; BANDS],
    /// `start[i]..start[i + 1]` are cell i's items.
    start: [u32; GRID_CELLS + 1],
}

/// Which rings a [`Grid::tube`] walks: all of them, only each band's ray cell (a first,
/// cheap pass), or all but those (the pass after it). The near cell belongs to the last walk.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rings {
    All,
    First,
    Rest,
}

/// View coordinates of `p`: its depth z along e₀ and, when z > 0, its direction (u, v).
#[inline]
fn view(g: &Grid, p: Vec3) -> (f64, f64, f64) {
    let (x, y, w) = (p.x - g.p_c.x, p.y - g.p_c.y, p.z - g.p_c.z);
    let z = x * g.e0.x + y * g.e0.y + w * g.e0.z;
    let inv = 1.0 / z;
    (
        z,
        (x * g.e1.x + y * g.e1.y + w * g.e1.z) * inv,
        (x * g.e2.x + y * g.e2.y + w * g.e2.z) * inv,
    )
}

impl Grid {
    /// An empty grid (no cell).
    pub const fn new() -> Self {
        Grid {
            p_c: Vec3::new(0.0, 0.0, 0.0),
            e0: Vec3::new(0.0, 0.0, 1.0),
            e1: Vec3::new(1.0, 0.0, 0.0),
            e2: Vec3::new(0.0, 1.0, 0.0),
            w_lo: (0.0, 0.0),
            c: 1.0,
            inv_c: 1.0,
            nu: 0,
            nv: 0,
            per_band: 0,
            cells: 0,
            z_max: 0.0,
            z_band: [0.0; BANDS],
            slot: [BANDS; BANDS],
            start: [0; GRID_CELLS + 1],
        }
    }

    /// Band of depth z (BANDS: the near cell).
    #[inline]
    fn band(&self, z: f64) -> usize {
        let mut lim = 0.5 * self.z_max;
        for b in 0..BANDS {
            if z >= lim {
                return b;
            }
            lim *= 0.5;
        }
        BANDS
    }

    /// Cell coordinate of direction component x (saturating: NaN and below → 0).
    #[inline]
    fn coord(&self, x: f64, lo: f64, n: usize) -> usize {
        // Float → int casts saturate (NaN → 0).
        (((x - lo) * self.inv_c) as usize).min(n.saturating_sub(1))
    }

    /// Depth, band and cell of `p` (the near cell, the last, for a point in no band).
    #[inline]
    fn cell_of(&self, p: Vec3) -> (f64, usize, usize) {
        let (z, u, v) = view(self, p);
        let b = self.band(z);
        let slot = self.slot.get(b).copied().unwrap_or(BANDS);
        if slot >= BANDS || !(u.is_finite() && v.is_finite()) {
            return (z, b, self.cells - 1);
        }
        let iu = self.coord(u, self.w_lo.0, self.nu);
        let iv = self.coord(v, self.w_lo.1, self.nv);
        (z, b, slot * self.per_band + iu + self.nu * iv)
    }

    /// Buckets `obs` into cells as seen from `p_c` along the axis `e0` (any unit vector gives
    /// an exact grid; one that is not is replaced by z): `items[..n]` becomes the obstacle
    /// indices ordered by cell, ascending within a cell.
    /// Bounded work: O(n + cells), n = `obs.len()` ≤ [`FRAME_CAP`], cells ≤ [`GRID_CELLS`].
    pub fn build(
        &mut self,
        obs: &[Vec3],
        p_c: Vec3,
        e0: Vec3,
        items: &mut [u32; FRAME_CAP],
        scratch: &mut [u32; FRAME_CAP],
    ) {
        let n = obs.len().min(FRAME_CAP);
        let e0 = if (e0.norm() - 1.0).abs() < 1e-9 {
            e0
        } else {
            Vec3::z()
        };
        self.p_c = p_c;
        self.e0 = e0;
        self.e1 = fallback_normal(e0);
        self.e2 = e0.cross(&self.e1);
        // Deepest point and the box of the directions.
        let mut z_max: f64 = 0.0;
        let (mut lo, mut hi) = (
            (f64::INFINITY, f64::INFINITY),
            (f64::NEG_INFINITY, f64::NEG_INFINITY),
        );
        for p in obs.iter().take(n) {
            let (z, u, v) = view(self, *p);
            // z > 0 and every coordinate finite (a sum that overflows sends the point to the
            // near cell, which every walk visits).
            if z > 0.0 && (z + u + v).is_finite() {
                z_max = z_max.max(z);
                lo = (lo.0.min(u), lo.1.min(v));
                hi = (hi.0.max(u), hi.1.max(v));
            }
        }
        self.z_max = z_max;
        // The bands that hold a point share the cells.
        let mut held = [false; BANDS];
        for p in obs.iter().take(n) {
            let z = (p - p_c).dot(&e0);
            if let Some(h) = held.get_mut(self.band(z)) {
                *h = true;
            }
        }
        let mut used = 0usize;
        for (slot, &h) in self.slot.iter_mut().zip(held.iter()) {
            *slot = if h {
                used += 1;
                used - 1
            } else {
                BANDS
            };
        }
        let band_cells = (GRID_CELLS - 1) / used.max(1);
        let (eu, ev) = (hi.0 - lo.0, hi.1 - lo.1);
        let big = eu.max(ev);
        // One cell per band unless the box is finite (nothing in front of the camera).
        let (mut c, mut nu, mut nv) = (1.0, 1usize, 1usize);
        self.w_lo = (0.0, 0.0);
        if z_max > 0.0 && big.is_finite() {
            // Square cells, GRID_FILL points each over the box, at most BAND_CELLS per band.
            let floor = (big * 1e-3).max(1e-9);
            let area = eu.max(floor) * ev.max(floor);
            let target = (n / GRID_FILL).clamp(1, band_cells) as f64;
            let mut cc = libm::sqrt(area / target).max(floor);
            for _ in 0..64 {
                let (a, b) = (
                    ((eu / cc) as usize).saturating_add(1),
                    ((ev / cc) as usize).saturating_add(1),
                );
                if a.saturating_mul(b) <= band_cells {
                    (c, nu, nv) = (cc, a, b);
                    self.w_lo = lo;
                    break;
                }
                cc *= 1.25;
            }
        }
        self.c = c;
        self.inv_c = 1.0 / c;
        self.nu = nu;
        self.nv = nv;
        self.per_band = nu * nv;
        self.cells = used * self.per_band + 1;
        let cells = self.cells;
        // Each band's least depth, and the counting sort by cell (stable).
        self.z_band = [f64::INFINITY; BANDS];
        for s in self.start.iter_mut().take(cells + 1) {
            *s = 0;
        }
        for (p, c) in obs.iter().zip(scratch.iter_mut()).take(n) {
            let (z, b, i) = self.cell_of(*p);
            *c = i as u32;
            if i + 1 < cells {
                if let Some(zb) = self.z_band.get_mut(b) {
                    *zb = zb.min(z);
                }
            }
            if let Some(s) = self.start.get_mut(i + 1) {
                *s += 1;
            }
        }
        let mut acc = 0u32;
        for s in self.start.iter_mut().take(cells + 1) {
            acc += *s;
            *s = acc;
        }
        // start[i + 1] ends cell i; fill backwards from the ends, so that start[i + 1] ends up
        // where cell i begins, each cell in slice order.
        for (k, &i) in scratch.iter().enumerate().take(n).rev() {
            if let Some(s) = self.start.get_mut(i as usize + 1) {
                *s -= 1;
                if let Some(x) = items.get_mut(*s as usize) {
                    *x = k as u32;
                }
            }
        }
        // Shift: cell i's items begin at start[i].
        for i in 0..cells {
            let next = self.start.get(i + 1).copied().unwrap_or(0);
            if let Some(s) = self.start.get_mut(i) {
                *s = next;
            }
        }
        if let Some(s) = self.start.get_mut(cells) {
            *s = n as u32;
        }
    }

    /// Calls `f` with every item index (into the `items` given to [`Grid::build`]) of the
    /// cells that hold the obstacles within r of the segment p_c → `p_s` (see the module's
    /// note): a superset of them, each once. `f` returns the radius r the rest of the walk
    /// must cover (the caller's tube may shrink while it is walked; `r0` to begin with).
    /// Within a band the cells are walked row by row outwards from the ray's, each row's cells
    /// within the direction tolerance r (1 + |w_s|)/z_b of w_s for the r of the moment, until
    /// a row lies beyond it on both sides.
    ///
    /// Bounded work: O(cells visited + items visited); in each band the cells within
    /// r₀ (1 + |w_s|)/z_b of w_s (+ one ring), ≤ [`GRID_CELLS`] in all.
    pub fn tube(
        &self,
        p_s: Vec3,
        r0: f64,
        rings: Rings,
        items: &[u32],
        mut f: impl FnMut(u32) -> f64,
    ) {
        if self.cells == 0 {
            return;
        }
        let mut r = r0;
        let mut visit = |i: usize, r: &mut f64| {
            let from = self.start.get(i).copied().unwrap_or(0) as usize;
            let to = self.start.get(i + 1).copied().unwrap_or(0) as usize;
            if let Some(ks) = items.get(from..to) {
                for &k in ks {
                    *r = f(k);
                }
            }
        };
        let (z_s, u_s, v_s) = view(self, p_s);
        if !(z_s > 0.0 && u_s.is_finite() && v_s.is_finite() && r0 >= 0.0) {
            // Not in front of the camera (or no radius): every obstacle, in the last walk.
            if rings == Rings::First {
                return;
            }
            for i in 0..self.cells {
                visit(i, &mut r);
            }
            return;
        }
        let grow = (1.0 + libm::sqrt(u_s * u_s + v_s * v_s)) * (1.0 + 1e-12);
        let nv = self.nv as isize;
        let iu0 = self.coord(u_s, self.w_lo.0, self.nu) as isize;
        let iv0 = self.coord(v_s, self.w_lo.1, self.nv) as isize;
        for (&slot, &z_b) in self.slot.iter().zip(self.z_band.iter()) {
            if slot >= BANDS || !(z_b > 0.0 && z_b.is_finite()) {
                continue;
            }
            let base = slot * self.per_band;
            if rings == Rings::First {
                visit(base + iu0 as usize + self.nu * iv0 as usize, &mut r);
                continue;
            }
            // Rows outwards from the ray's (iv0, iv0 + 1, iv0 − 1, …): each one's cells within
            // the direction tolerance a = r (1 + |w_s|)/z_b of w_s (for the r of the moment),
            // until a row's distance from w_s exceeds it on both sides.
            let (mut up, mut down) = (true, true);
            for step in 0..(2 * nv + 1) {
                let (iv, going_up) = if step % 2 == 0 {
                    (iv0 + step / 2, true)
                } else {
                    (iv0 - (step + 1) / 2, false)
                };
                if (going_up && !up) || (!going_up && !down) {
                    if !up && !down {
                        break;
                    }
                    continue;
                }
                if iv < 0 || iv >= nv {
                    if going_up {
                        up = false;
                    } else {
                        down = false;
                    }
                    continue;
                }
                let a = r * grow / z_b;
                let cv = self.w_lo.1 + iv as f64 * self.c;
                let dv = (cv - v_s).max(v_s - cv - self.c).max(0.0);
                if !(dv <= a) {
                    if going_up {
                        up = false;
                    } else {
                        down = false;
                    }
                    continue;
                }
                let half = libm::sqrt(a * a - dv * dv);
                let u_lo = self.coord(u_s - half, self.w_lo.0, self.nu);
                let u_hi = self.coord(u_s + half, self.w_lo.0, self.nu);
                for iu in u_lo..=u_hi {
                    if rings == Rings::Rest && iv == iv0 && iu as isize == iu0 {
                        continue;
                    }
                    visit(base + iu + self.nu * iv as usize, &mut r);
                }
            }
        }
        if rings == Rings::First {
            return;
        }
        visit(self.cells - 1, &mut r);
    }
}
