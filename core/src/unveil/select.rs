//! Output-sensitive selection of the [`PAIR_CAP`] smallest pairs of [`super::PairIndex::build`]:
//! best-first branch and bound over a box tree of the pivots × a box tree of the obstacles.
//!
//! Both point sets are put in Morton (z-curve) order and split by halving index ranges into an
//! implicit binary tree (node i covers `[(o·n) >> ℓ, ((o + 1)·n) >> ℓ)`, ℓ = ⌊log₂ i⌋,
//! o = i − 2^ℓ) whose nodes hold their points' bounding box. A node pair (P, O) gets a lower
//! bound of the slack of every pair in it (see [`node_bound`]); node pairs are expanded from
//! the smallest bound up, and the search stops when the next bound exceeds what can still enter
//! the kept set. What is kept is defined by the total order (slack, j, k) alone, so the order in
//! which node pairs are visited changes the work, never the result.

// `!(x <= y)` is deliberate: it is true for NaN, which must take the safe branch.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use super::{CaptureRay, Pair, PAIR_CAP};
use crate::Vec3;

/// Pivots per leaf of the pivot tree: 4 neighbouring pivots of a lab stem span ≈ 0.5 mm, so a
/// leaf's bound is within ≈ 0.5 mm of its pairs' slacks; smaller leaves add node pairs (each
/// ≈ 40 instructions) for little gain. ≥ 2, so that no leaf is empty.
pub const LEAF_S: usize = 4;

/// Obstacles per leaf of the obstacle tree: 8 (a leaf box of a few mm in the densest
/// adversarial frame). Each leaf pair costs LEAF_S × LEAF_O exact slack tests at most. ≥ 2.
pub const LEAF_O: usize = 8;

/// Depth of the implicit tree over `n` points with leaves of at most `leaf`: the smallest d with
/// ⌈n / 2^d⌉ ≤ leaf.
pub const fn depth_for(n: usize, leaf: usize) -> u32 {
    let mut d = 0u32;
    // ⌈n / 2^d⌉ by shifts: no division, no panic path.
    while d < 31 && (n + (1usize << d) - 1) >> d > leaf {
        d += 1;
    }
    d
}

/// Node slots of the pivot tree: a full binary tree of depth `depth_for(STEM_CAP, LEAF_S)`
/// (2,048 pivots in leaves of 4: depth 9, 1,024 slots).
pub const NODES_S: usize = 1 << (depth_for(crate::cloud::STEM_CAP, LEAF_S) + 1);

/// Node slots of the obstacle tree: depth `depth_for(FRAME_CAP, LEAF_O)` (45,440 obstacles in
/// leaves of ≤ 8: depth 13, 16,384 slots, 768 KB of boxes).
pub const NODES_O: usize = 1 << (depth_for(crate::cloud::FRAME_CAP, LEAF_O) + 1);

/// Capacity of the queue of open node pairs. Each expansion removes one and adds ≤ 2, so the
/// queue holds ≤ 1 + expansions; the adversarial frame peaks at a few thousand. A node pair
/// that finds the queue full is evaluated at once, pair by pair (still exact: only the work
/// bound of that node pair becomes its size, see [`super::PairIndex::build`]). 16 bytes each.
pub const NODE_QUEUE: usize = 16_384;

/// Stack of the depth-first descent of a node pair that finds the queue full: 1 + the depths
/// of both trees (≤ 10 + 14) entries suffice; 64 leave room.
pub const DFS_STACK: usize = 64;

const _: () = assert!(
    DFS_STACK
        > 2 + depth_for(crate::cloud::STEM_CAP, LEAF_S) as usize
            + depth_for(crate::cloud::FRAME_CAP, LEAF_O) as usize
);

const _: () = assert!(LEAF_S >= 2 && LEAF_O >= 2 && NODE_QUEUE >= 1);

/// Spreads the low 10 bits of `v` to every third bit (Morton interleave).
#[inline]
fn spread10(v: u32) -> u32 {
    let mut x = v & 0x3ff;
    x = (x | (x << 16)) & 0x0300_00ff;
    x = (x | (x << 8)) & 0x0300_f00f;
    x = (x | (x << 4)) & 0x030c_30c3;
    x = (x | (x << 2)) & 0x0924_9249;
    x
}

/// Writes to `perm[..n]` the indices `0..n` of `pts` in Morton order (10 bits per axis over the
/// points' bounding box; ties in slice order: a stable LSD radix sort, 3 passes of 10 bits),
/// using `keys` and `tmp` (≥ n) as scratch. Non-finite coordinates map to cell 0. Bounded
/// work: O(n + 1,024) per pass.
pub(super) fn morton_order(pts: &[Vec3], perm: &mut [u32], tmp: &mut [u32], keys: &mut [u32]) {
    let n = pts.len().min(perm.len()).min(tmp.len()).min(keys.len());
    let mut lo = Vec3::repeat(f64::INFINITY);
    let mut hi = Vec3::repeat(f64::NEG_INFINITY);
    for p in pts.iter().take(n) {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let ext = hi - lo;
    let scale = |e: f64| {
        if e > 0.0 && e.is_finite() {
            1023.0 / e
        } else {
            0.0
        }
    };
    let s = Vec3::new(scale(ext.x), scale(ext.y), scale(ext.z));
    for (k, p) in keys.iter_mut().zip(pts.iter()).take(n) {
        // Float → int casts saturate (NaN → 0).
        let q = |x: f64, l: f64, s: f64| (((x - l) * s) as u32).min(1023);
        *k = spread10(q(p.x, lo.x, s.x))
            | (spread10(q(p.y, lo.y, s.y)) << 1)
            | (spread10(q(p.z, lo.z, s.z)) << 2);
    }
    for (i, x) in perm.iter_mut().take(n).enumerate() {
        *x = i as u32;
    }
    let mut count = [0u32; 1024];
    for pass in 0..3u32 {
        let shift = 10 * pass;
        let digit = |i: u32| (keys.get(i as usize).copied().unwrap_or(0) >> shift) as usize & 1023;
        let (src, dst): (&mut [u32], &mut [u32]) = if pass % 2 == 0 {
            (&mut *perm, &mut *tmp)
        } else {
            (&mut *tmp, &mut *perm)
        };
        for c in count.iter_mut() {
            *c = 0;
        }
        for &i in src.iter().take(n) {
            if let Some(c) = count.get_mut(digit(i)) {
                *c += 1;
            }
        }
        let mut acc = 0u32;
        for c in count.iter_mut() {
            let x = *c;
            *c = acc;
            acc += x;
        }
        for &i in src.iter().take(n) {
            if let Some(c) = count.get_mut(digit(i)) {
                if let Some(d) = dst.get_mut(*c as usize) {
                    *d = i;
                }
                *c += 1;
            }
        }
    }
    // Three passes end in `tmp`.
    for (d, s) in perm.iter_mut().zip(tmp.iter()).take(n) {
        *d = *s;
    }
}

/// An implicit binary tree of bounding boxes over `n` points taken in a permutation's order.
pub(super) struct BoxTree<const N: usize> {
    n: usize,
    depth: u32,
    lo: [Vec3; N],
    hi: [Vec3; N],
}

impl<const N: usize> BoxTree<N> {
    pub(super) const fn new() -> Self {
        BoxTree {
            n: 0,
            depth: 0,
            lo: [Vec3::new(0.0, 0.0, 0.0); N],
            hi: [Vec3::new(0.0, 0.0, 0.0); N],
        }
    }

    /// The index range of node `i` (≥ 1) into the permutation.
    #[inline]
    pub(super) fn range(&self, i: usize) -> (usize, usize) {
        let level = usize::BITS - 1 - (i | 1).leading_zeros();
        let off = i - (1usize << level);
        ((off * self.n) >> level, ((off + 1) * self.n) >> level)
    }

    #[inline]
    pub(super) fn is_leaf(&self, i: usize) -> bool {
        usize::BITS - 1 - (i | 1).leading_zeros() >= self.depth
    }

    /// Centre and radius (half the box diagonal) of node `i`: every point of it lies within
    /// the radius of the centre. NaN for a missing node (which no bound then admits).
    #[inline]
    pub(super) fn ball(&self, i: usize) -> (Vec3, f64) {
        match (self.lo.get(i), self.hi.get(i)) {
            (Some(l), Some(h)) => ((l + h) * 0.5, (h - l).norm() * 0.5),
            _ => (Vec3::repeat(f64::NAN), f64::NAN),
        }
    }

    /// Builds the tree over `pts[perm[..n]]` with leaves of at most `leaf` points (≥ 2).
    /// Bounded work: O(n + N): one pass over the points for the leaves, one union per node.
    pub(super) fn build(&mut self, pts: &[Vec3], perm: &[u32], n: usize, leaf: usize) {
        let max_depth = usize::BITS - 1 - N.leading_zeros() - 1;
        self.n = n.min(perm.len());
        self.depth = depth_for(self.n, leaf).min(max_depth);
        let first = 1usize << self.depth;
        for i in first..2 * first {
            let (a, b) = self.range(i);
            let mut lo = Vec3::repeat(f64::INFINITY);
            let mut hi = Vec3::repeat(f64::NEG_INFINITY);
            for &k in perm.iter().take(b).skip(a) {
                if let Some(p) = pts.get(k as usize) {
                    lo = lo.inf(p);
                    hi = hi.sup(p);
                }
            }
            if let (Some(l), Some(h)) = (self.lo.get_mut(i), self.hi.get_mut(i)) {
                *l = lo;
                *h = hi;
            }
        }
        for i in (1..first).rev() {
            let (Some(&l0), Some(&l1), Some(&h0), Some(&h1)) = (
                self.lo.get(2 * i),
                self.lo.get(2 * i + 1),
                self.hi.get(2 * i),
                self.hi.get(2 * i + 1),
            ) else {
                continue;
            };
            if let (Some(l), Some(h)) = (self.lo.get_mut(i), self.hi.get_mut(i)) {
                *l = l0.inf(&l1);
                *h = h0.sup(&h1);
            }
        }
    }
}

/// Lower bound [m] of the slack of every pair (pivot of node `pi`, obstacle of node `oi`):
/// with (c_P, ρ_P) and (c_O, ρ_O) the nodes' balls, the segment p_c0 → p_s of a pivot in P is
/// within ρ_P of p_c0 → c_P (its point at λ is λ‖p_s − c_P‖ ≤ ρ_P away) and an obstacle is
/// within ρ_O of c_O, so its distance to its ray is ≥ dist(c_O, p_c0 → c_P) − ρ_P − ρ_O, and
/// the slack ([`super::reach_slack`]) is ≥ that distance − reach. `reach_tol` = reach + the
/// rounding allowance. NaN (never admitted) for a missing node. Bounded work: O(1), 3 sqrt.
#[inline]
pub(super) fn node_bound<const A: usize, const B: usize>(
    p_c0: Vec3,
    pt: &BoxTree<A>,
    pi: usize,
    ot: &BoxTree<B>,
    oi: usize,
    reach_tol: f64,
) -> f64 {
    let (c_p, r_p) = pt.ball(pi);
    let (c_o, r_o) = ot.ball(oi);
    let ab = c_p - p_c0;
    let aq = c_o - p_c0;
    let l2 = ab.dot(&ab);
    let t = if l2 > 0.0 { aq.dot(&ab) / l2 } else { 0.0 };
    // `max`/`min` rather than `clamp`: no assertion, and NaN gives 0.
    #[allow(clippy::manual_clamp)]
    let t = t.max(0.0).min(1.0);
    (aq - ab * t).norm() - r_p - r_o - reach_tol
}

/// One open node pair of the search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct NodePair {
    bound: f64,
    p: u32,
    o: u32,
}

impl NodePair {
    pub(super) const ZERO: NodePair = NodePair {
        bound: 0.0,
        p: 0,
        o: 0,
    };
    /// Total order (bound, p, o): a deterministic visiting order.
    #[inline]
    fn less(&self, x: &NodePair) -> bool {
        match self.bound.total_cmp(&x.bound) {
            core::cmp::Ordering::Less => true,
            core::cmp::Ordering::Greater => false,
            core::cmp::Ordering::Equal => (self.p, self.o) < (x.p, x.o),
        }
    }
}

/// A bounded binary min-heap of node pairs on a caller's array.
struct Queue<'a> {
    v: &'a mut [NodePair],
    len: usize,
}

impl Queue<'_> {
    /// Adds `x`; false (and nothing added) when full. O(log len).
    fn push(&mut self, x: NodePair) -> bool {
        let Some(slot) = self.v.get_mut(self.len) else {
            return false;
        };
        *slot = x;
        let mut i = self.len;
        self.len += 1;
        while i > 0 {
            let up = (i - 1) / 2;
            match (self.v.get(up), self.v.get(i)) {
                (Some(&a), Some(&b)) if b.less(&a) => {
                    if let Some(s) = self.v.get_mut(up) {
                        *s = b;
                    }
                    if let Some(s) = self.v.get_mut(i) {
                        *s = a;
                    }
                    i = up;
                }
                _ => break,
            }
        }
        true
    }
    /// Removes the smallest. O(log len).
    fn pop(&mut self) -> Option<NodePair> {
        if self.len == 0 {
            return None;
        }
        let top = self.v.first().copied()?;
        self.len -= 1;
        if let Some(&last) = self.v.get(self.len) {
            if let Some(s) = self.v.first_mut() {
                *s = last;
            }
        }
        let mut i = 0usize;
        loop {
            let l = 2 * i + 1;
            if l >= self.len {
                break;
            }
            let mut m = l;
            if l + 1 < self.len {
                if let (Some(a), Some(b)) = (self.v.get(l), self.v.get(l + 1)) {
                    if b.less(a) {
                        m = l + 1;
                    }
                }
            }
            match (self.v.get(i), self.v.get(m)) {
                (Some(&a), Some(&b)) if b.less(&a) => {
                    if let Some(s) = self.v.get_mut(i) {
                        *s = b;
                    }
                    if let Some(s) = self.v.get_mut(m) {
                        *s = a;
                    }
                    i = m;
                }
                _ => break,
            }
        }
        Some(top)
    }
}

/// The kept pairs: a bounded max-heap (by the total order) of the [`PAIR_CAP`] smallest seen.
pub(super) struct Kept<'a> {
    pub(super) v: &'a mut [Pair],
    pub(super) len: usize,
    /// A qualifying pair (slack ≤ keep_limit) did not fit: more than PAIR_CAP qualify.
    pub(super) overflowed: bool,
    /// Qualifying pairs whose slack was computed in full.
    pub(super) candidates: u64,
    pub(super) keep_limit: f64,
}

impl Kept<'_> {
    /// The slack up to which an evaluated pair must be computed in full: the keep limit while
    /// fewer than [`PAIR_CAP`] are held or no pair overflowed yet (so that overflow is decided
    /// on the exact slack), then the largest held slack.
    #[inline]
    fn limit(&self) -> f64 {
        if self.len >= PAIR_CAP && self.overflowed {
            self.v.first().map_or(self.keep_limit, |p| p.slack)
        } else {
            self.keep_limit
        }
    }

    /// Offers one pair. O(log PAIR_CAP).
    #[inline]
    fn offer(&mut self, pair: Pair) {
        if self.len < PAIR_CAP {
            let Some(slot) = self.v.get_mut(self.len) else {
                return;
            };
            *slot = pair;
            let mut i = self.len;
            self.len += 1;
            while i > 0 {
                let up = (i - 1) / 2;
                match (self.v.get(up), self.v.get(i)) {
                    (Some(&a), Some(&b)) if a.less(&b) => {
                        if let Some(s) = self.v.get_mut(up) {
                            *s = b;
                        }
                        if let Some(s) = self.v.get_mut(i) {
                            *s = a;
                        }
                        i = up;
                    }
                    _ => break,
                }
            }
            return;
        }
        self.overflowed = true;
        if !self.v.first().is_some_and(|t| pair.less(t)) {
            return;
        }
        if let Some(s) = self.v.first_mut() {
            *s = pair;
        }
        let len = self.len.min(self.v.len());
        let mut i = 0usize;
        loop {
            let l = 2 * i + 1;
            if l >= len {
                break;
            }
            let mut m = l;
            if l + 1 < len {
                if let (Some(a), Some(b)) = (self.v.get(l), self.v.get(l + 1)) {
                    if a.less(b) {
                        m = l + 1;
                    }
                }
            }
            match (self.v.get(i), self.v.get(m)) {
                (Some(&a), Some(&b)) if a.less(&b) => {
                    if let Some(s) = self.v.get_mut(i) {
                        *s = b;
                    }
                    if let Some(s) = self.v.get_mut(m) {
                        *s = a;
                    }
                    i = m;
                }
                _ => break,
            }
        }
    }

    /// The bound above which a node pair cannot hold a pair that changes the result.
    #[inline]
    fn admit(&self) -> f64 {
        self.limit()
    }
}

/// What the search reads: the capture rays, the trees and the permutations.
pub(super) struct Search<'a, const A: usize, const B: usize> {
    pub(super) p_c0: Vec3,
    pub(super) reach: f64,
    pub(super) reach_tol: f64,
    pub(super) rays: &'a [CaptureRay],
    pub(super) obs: &'a [Vec3],
    pub(super) pperm: &'a [u32],
    pub(super) operm: &'a [u32],
    pub(super) pt: &'a BoxTree<A>,
    pub(super) ot: &'a BoxTree<B>,
}

impl<const A: usize, const B: usize> Search<'_, A, B> {
    /// Every pair of node pair (pi, oi), pivot by pivot (a pivot whose ray is too far from
    /// the obstacle node's ball skips it whole). Bounded work: O(|P|) ball tests and
    /// O(|P| · |O|) slack tests, O(log PAIR_CAP) per pair kept.
    fn evaluate(&self, pi: usize, oi: usize, kept: &mut Kept<'_>) {
        let (pa, pb) = self.pt.range(pi);
        let (oa, ob) = self.ot.range(oi);
        let (c_o, r_o) = self.ot.ball(oi);
        for &j in self.pperm.iter().take(pb).skip(pa) {
            let Some(ray) = self.rays.get(j as usize) else {
                continue;
            };
            // The obstacle node's ball against this pivot's own ray: a lower bound of the
            // slack of each of its obstacles (as in `node_bound`, with ρ_P = 0).
            if !(ray.point_bound(c_o) - r_o - self.reach_tol <= kept.limit()) {
                continue;
            }
            for &k in self.operm.iter().take(ob).skip(oa) {
                let Some(&p_o) = self.obs.get(k as usize) else {
                    continue;
                };
                let limit = kept.limit();
                let slack = ray.slack_below(p_o, self.reach, limit);
                if !(slack <= limit) {
                    // Above the keep limit, or (after an overflow) above the largest held
                    // slack: then possibly only its plain bound, and never counted.
                    continue;
                }
                kept.candidates += 1;
                kept.offer(Pair { slack, j, k });
            }
        }
    }

    /// Depth-first branch and bound from node pair `start` (the smaller-bound child first), on
    /// a stack of [`DFS_STACK`] entries: each step pops one node pair and pushes ≤ 2 children
    /// one level deeper, so the stack never holds more than 1 + the two trees' depths. A push
    /// that finds it full (impossible by that count) evaluates the node pair pair by pair.
    /// Bounded work: as the best-first search on the node pairs below `start`.
    fn descend(&self, start: NodePair, kept: &mut Kept<'_>) {
        let mut stack = [NodePair::ZERO; DFS_STACK];
        let mut n = 0usize;
        if let Some(s) = stack.get_mut(0) {
            *s = start;
            n = 1;
        }
        while n > 0 {
            n -= 1;
            let Some(&e) = stack.get(n) else {
                break;
            };
            if !(e.bound <= kept.admit()) {
                continue;
            }
            let (pi, oi) = (e.p as usize, e.o as usize);
            let (p_leaf, o_leaf) = (self.pt.is_leaf(pi), self.ot.is_leaf(oi));
            if p_leaf && o_leaf {
                self.evaluate(pi, oi, kept);
                continue;
            }
            let split_p = !p_leaf && (o_leaf || self.pt.ball(pi).1 >= self.ot.ball(oi).1);
            let child = |c: usize| {
                let (ci, co) = if split_p {
                    (2 * pi + c, oi)
                } else {
                    (pi, 2 * oi + c)
                };
                NodePair {
                    bound: node_bound(self.p_c0, self.pt, ci, self.ot, co, self.reach_tol),
                    p: ci as u32,
                    o: co as u32,
                }
            };
            let (a, b) = (child(0), child(1));
            let (first, second) = if b.less(&a) { (b, a) } else { (a, b) };
            // The larger below, the smaller on top (popped first).
            for x in [second, first] {
                if !(x.bound <= kept.admit()) {
                    continue;
                }
                match stack.get_mut(n) {
                    Some(s) => {
                        *s = x;
                        n += 1;
                    }
                    None => self.evaluate(x.p as usize, x.o as usize, kept),
                }
            }
        }
    }

    /// The best-first search from the root pair, on the queue storage `q`. Returns the number
    /// of node pairs expanded or evaluated.
    pub(super) fn run(&self, q: &mut [NodePair], kept: &mut Kept<'_>) -> u64 {
        let mut queue = Queue { v: q, len: 0 };
        let mut visited = 0u64;
        let root = NodePair {
            bound: node_bound(self.p_c0, self.pt, 1, self.ot, 1, self.reach_tol),
            p: 1,
            o: 1,
        };
        if root.bound <= kept.admit() && !queue.push(root) {
            self.evaluate(1, 1, kept);
        }
        while let Some(e) = queue.pop() {
            // Every open node pair's bound is ≥ e's: none can change the result.
            if !(e.bound <= kept.admit()) {
                break;
            }
            visited += 1;
            let (pi, oi) = (e.p as usize, e.o as usize);
            let (p_leaf, o_leaf) = (self.pt.is_leaf(pi), self.ot.is_leaf(oi));
            if p_leaf && o_leaf {
                self.evaluate(pi, oi, kept);
                continue;
            }
            // Split the node with the larger ball (the one that is not a leaf).
            let split_p = !p_leaf && (o_leaf || self.pt.ball(pi).1 >= self.ot.ball(oi).1);
            for c in 0..2usize {
                let (ci, co) = if split_p {
                    (2 * pi + c, oi)
                } else {
                    (pi, 2 * oi + c)
                };
                let bound = node_bound(self.p_c0, self.pt, ci, self.ot, co, self.reach_tol);
                if !(bound <= kept.admit()) {
                    continue;
                }
                let x = NodePair {
                    bound,
                    p: ci as u32,
                    o: co as u32,
                };
                if !queue.push(x) {
                    // Queue full: this node pair depth first, now (exact; only the visiting
                    // order differs, so the threshold may tighten later).
                    self.descend(x, kept);
                }
            }
        }
        visited
    }
}
