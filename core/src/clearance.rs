//! Inter-arm and cell clearance (issue 5): both UR5e arms as chains of capsules, exact
//! segment–segment distances, and a velocity damper that keeps every checked pair of shapes
//! apart by shaping the commanded joint velocities of both arms.
//!
//! # Geometry
//! A capsule is a segment `a → b` and a radius: every point within `radius` of the segment.
//! Each arm is [`ARM_CAPSULES`] = 9 capsules ([`Link`]), recomputed every cycle from the arm's
//! [`ArmFrames`] (its DH joint origins O₀…O₆, its joint axes z₀…z₅ and its tool pose, all in
//! the world frame {0}). Link capsule `k` runs from `O_from + offset[0]·z_axis` to
//! `O_to + offset[1]·z_axis` with `(from, to, axis)` fixed by the UR5e chain:
//!
//! | link      | from | to | axis | moved by joints | default radius, offsets [m] and why |
//! |-----------|------|----|------|-----------------|--------------------------------------|
//! | base      | O₀   | O₁ | z₀   | 1 (about its own axis) | 0.08, [0, 0]: the base and joint-1 housing, Ø 149 mm (UR5e data sheet) + 5 mm |
//! | shoulder  | O₁   | O₁ | z₁   | 1               | 0.08, [0, 0.138]: the joint-2 housing (same size as joint 1) from the base axis out to the upper-arm plane, 0.138 m (UR5e shoulder offset) |
//! | upper_arm | O₁   | O₂ | z₁   | 1–2             | 0.06, [0.138, 0.138]: the upper-arm tube in its plane 0.138 m beside the DH plane; tube Ø ≈ 0.1 + 1 cm (the housings at its ends are the shoulder and elbow capsules); its joint-2 end stays 0.1625 − 0.06 = 0.1025 m > d_i above the table |
//! | elbow     | O₂   | O₂ | z₂   | 1–2             | 0.07, [0.138, 0.007]: the joint-3 housing spanning the upper-arm plane (0.138) to the forearm plane (0.138 − 0.131 elbow offset = 0.007) |
//! | forearm   | O₂   | O₃ | z₂   | 1–3             | 0.055, [0.007, 0.007]: the forearm tube, Ø ≈ 0.09 + margin |
//! | wrist_1   | O₃   | O₄ | z₃   | 1–4             | 0.05, [0.007, 0]: joint-4 housing out to the wrist-2 axis (d₄ = 0.1333); wrist housings Ø ≈ 0.09 + 5 mm |
//! | wrist_2   | O₄   | O₅ | z₄   | 1–5             | 0.05, [0, 0]: joint-5 housing along d₅ = 0.0997 |
//! | wrist_3   | O₅   | O₆ | z₅   | 1–6             | 0.05, [0, 0]: joint-6 housing and flange (Ø 63 mm) along d₆ = 0.0996 |
//! | tool      | `camera_tool` / `grasp_tool`, in the tool frame {C}/{G} | | | 1–6 | camera: flange → 3 cm past p_c, r 0.06 (D415 body 99 mm wide, cutter tip); gripper: flange → grasp point, r 0.08 (holder and the top of the held bunch) |
//!
//! The physical link centre lines of the UR5e lie beside the DH plane (shoulder offset 0.138,
//! elbow offset −0.131, wrist-1 offset 0.127; their sum is d₄): the offsets put the segments
//! on them. Each capsule's points are rigid in one link frame (its `from`/`to` origins and its
//! axis belong to that link or lie on the axis of the joint that moves it), so the velocity of a
//! point `p` on it is `J_v(q, p) q̇` with columns `z_k × (p − O_k)` for the joints that move it.
//! The radii are the housings' radii from the UR5e data-sheet drawings rounded up, with a margin
//! of ≥ 5 mm: measure your arms and tools and change the configuration when they differ.
//!
//! The cell is [`Clearance::cell_capsules`] (pole, wires) and [`Clearance::cell_half_spaces`]
//! (ground, table, walls), fixed in the world frame.
//!
//! # Which pairs are checked
//! - Arm–arm: every camera-arm capsule against every grasping-arm capsule (9 × 9 = 81).
//! - Within one arm ([`SELF_PAIRS`]): {wrist_2, wrist_3, tool} × {base, shoulder, upper_arm}
//!   (9 per arm): the tool reaching back to its own arm. Capsules closer in the chain touch or
//!   overlap by construction (neighbours share a joint; the three wrist capsules and the tool
//!   are always within a few cm of each other), so they are not checked.
//! - Arm–cell: every capsule of each arm except `base` against every cell shape
//!   (2 × 8 × (n_capsules + n_half_spaces)). The base is bolted to the cell: no joint can
//!   change its clearance, so checking it could only raise a fault that nothing can clear. For
//!   the same reason the shoulder (moved by joint 1 only) is not checked against a half-space
//!   whose normal is parallel to the arm's joint-1 axis (the table the arm stands on: the
//!   shoulder's height over it is constant, 0.1625 − 0.08 = 0.0825 m < d_i by default).
//!
//! # Distance
//! [`segment_closest`] is the exact closest pair of two segments in closed form (the clamped
//! critical point of the 2-variable convex quadratic, then the edge re-clamps), robust for
//! parallel and zero-length segments (never NaN for finite input). Capsule distance = segment
//! distance − radii (negative: overlap); capsule–half-space = the lower endpoint's height over
//! the plane − radius. Witness points are the two closest points of the capsules' surfaces.
//!
//! # Velocity damper
//! For every checked pair with d < d_i (`clearance_influence`), with n the unit direction from
//! the second shape's witness to the first's and `p`, `p'` the witness points on the axes,
//! `ḋ = nᵀ(J_v(p) q̇ − J_v'(p') q̇')` is linear in the 12-vector `x = [q̇_c; q̇_g]`: `ḋ = aᵀx`.
//! The damper requires `aᵀx ≥ b`, `b = −ξ·max(d − d_s, 0)/(d_i − d_s)` (d_s =
//! `clearance_stop`): the approach speed falls linearly to zero at d_s, and below d_s no pair may
//! approach further. `b ≤ 0` always, so `x = 0` satisfies every constraint.
//! - No constraint violated (in particular when no pair is within d_i): the commands are
//!   returned untouched, bit for bit.
//! - Otherwise `x` is projected onto {aₖᵀx ≥ bₖ} in the Euclidean norm of joint velocities by
//!   Hildreth's dual coordinate ascent ([`HILDRETH_SWEEPS`] fixed sweeps over the active
//!   constraints in a fixed order). With one active constraint the first sweep is the exact
//!   minimal-norm correction `x + (b − aᵀx)/‖a‖² · a` and later sweeps change nothing; with
//!   several it converges to the minimal-norm correction. The sweeps are then finished exactly:
//!   the constraints they left with a positive multiplier are taken as the active set and its
//!   KKT system is solved by Cholesky (≤ 12 constraints), accepted only if every multiplier is
//!   ≥ 0 and every constraint holds — then `x` is the exact projection (on seeded random
//!   2–3-constraint problems: ≥ 99.9 % within 1e-6 of an exact enumeration). Whatever still
//!   violates a constraint is removed by scaling `x` towards 0 by the largest factor that
//!   satisfies them all (closed form, exact feasibility up to rounding). Finally both arms are
//!   scaled together, if needed, to `joint_space.qd_max` (0 is feasible and the constraint set
//!   is convex, so scaling towards 0 keeps every constraint).
//! - Below d_s the report says `stop`: the caller latches [`crate::safety::Fault::Clearance`]
//!   and ramps both arms to zero; the damper keeps forbidding any further approach meanwhile.
//! - A pair whose axis segments touch (d = −r₁ − r₂) has no direction n: it gives no
//!   constraint, only the stop.
//!
//! # Per-cycle cost (bounded)
//! With [`MAX_PAIRS`] = 81 + 18 + 16·(12 + 4) = 355 pairs at most (99 + 16·n_cell actually):
//! 18 capsule placements (one isometry or two axpys each), ≤ 355 segment–segment or
//! segment–plane distances (~80 flops each, ~28 k flops), one 12-entry constraint row per pair
//! within d_i (~150 flops each), and, only when a constraint is violated, ≤ 12 sweeps × m rows ×
//! ~50 flops (m ≤ 355: ≤ 0.21 M flops; a few active pairs in practice) plus one ≤ 12 × 12
//! Cholesky. The frames themselves (two UR5e chains per arm) come from [`crate::kinematics`].
//! Measured (release, this 2-core shared machine, `cargo run --release -p precut-core --example
//! clearance_bench`): 8 µs per cycle with the paper's cell, 12 µs with the arms pushed together
//! (damper active), 31–32 µs with a full 12-capsule + 4-plane cell.

use nalgebra::IsometryMatrix3;

use crate::config::{Clearance, Config, LinkCapsule, ToolCapsule};
use crate::kinematics::ArmKinematics;
use crate::safety::Arm;
use crate::Vec3;

/// Capsules per arm: the eight UR5e links and the tool.
pub const ARM_CAPSULES: usize = 9;

/// Capsules of one arm checked against the cell (all but the base).
const CELL_CHECKED: usize = ARM_CAPSULES - 1;

/// Checked pairs within one arm: (first, second) — the tool and the last two wrists against the
/// links near the base (see the module docs).
pub const SELF_PAIRS: [(Link, Link); 9] = [
    (Link::Wrist2, Link::Base),
    (Link::Wrist2, Link::Shoulder),
    (Link::Wrist2, Link::UpperArm),
    (Link::Wrist3, Link::Base),
    (Link::Wrist3, Link::Shoulder),
    (Link::Wrist3, Link::UpperArm),
    (Link::Tool, Link::Base),
    (Link::Tool, Link::Shoulder),
    (Link::Tool, Link::UpperArm),
];

/// Most pairs a cycle can check: arm–arm + both arms' own + both arms against a full cell.
pub const MAX_PAIRS: usize = ARM_CAPSULES * ARM_CAPSULES
    + 2 * SELF_PAIRS.len()
    + 2 * CELL_CHECKED * (crate::config::CELL_CAPSULE_CAP + crate::config::CELL_HALF_SPACE_CAP);

/// Sweeps of Hildreth's procedure when several constraints are violated. Each sweep projects
/// onto every active constraint once; 12 sweeps settle the typical 2–6 nearly independent
/// contacts of two arms to well below 1e-6 rad/s, and the closing feasibility scaling covers
/// badly conditioned rest.
pub const HILDRETH_SWEEPS: usize = 12;

/// Segments shorter than `sqrt` of this [m²] are treated as points (≤ 1e-12 m error).
const DEGENERATE: f64 = 1e-24;
/// Segments whose directions have sin²(angle) below this are treated as parallel.
const PARALLEL: f64 = 1e-20;
/// Constraint rows with ‖a‖² below this [m²/s² per (rad/s)²] are left alone: no joint changes
/// that distance to first order.
const ROW_TINY: f64 = 1e-24;
/// A constraint counts as violated when aᵀx < b − this [m/s] (rounding of the projection).
const SLACK: f64 = 1e-12;

/// One capsule of an arm, base to tool.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Link {
    Base,
    Shoulder,
    UpperArm,
    Elbow,
    Forearm,
    Wrist1,
    Wrist2,
    Wrist3,
    Tool,
}

impl Link {
    /// All capsules in chain order.
    pub const ALL: [Link; ARM_CAPSULES] = [
        Link::Base,
        Link::Shoulder,
        Link::UpperArm,
        Link::Elbow,
        Link::Forearm,
        Link::Wrist1,
        Link::Wrist2,
        Link::Wrist3,
        Link::Tool,
    ];

    /// Stable name (the configuration's key; `tool` for the tool).
    pub fn as_str(&self) -> &'static str {
        match self {
            Link::Base => "base",
            Link::Shoulder => "shoulder",
            Link::UpperArm => "upper_arm",
            Link::Elbow => "elbow",
            Link::Forearm => "forearm",
            Link::Wrist1 => "wrist_1",
            Link::Wrist2 => "wrist_2",
            Link::Wrist3 => "wrist_3",
            Link::Tool => "tool",
        }
    }

    /// Position in [`Link::ALL`].
    pub fn index(&self) -> usize {
        *self as usize
    }

    /// Joints 1..=this move the capsule.
    pub fn moved_by(&self) -> usize {
        // A match, not an index into a table: no bounds check left in release builds.
        match self {
            Link::Base | Link::Shoulder => 1,
            Link::UpperArm | Link::Elbow => 2,
            Link::Forearm => 3,
            Link::Wrist1 => 4,
            Link::Wrist2 => 5,
            Link::Wrist3 | Link::Tool => 6,
        }
    }
}

/// (from origin, to origin, offset axis) of the eight link capsules (module docs' table).
const CHAIN: [(usize, usize, usize); 8] = [
    (0, 1, 0),
    (1, 1, 1),
    (1, 2, 1),
    (2, 2, 2),
    (2, 3, 2),
    (3, 4, 3),
    (4, 5, 4),
    (5, 6, 5),
];

/// One arm's kinematic frames at a joint position, world frame {0}.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmFrames {
    /// DH frame origins O₀ (base) … O₆ (flange) [m].
    pub origins: [Vec3; 7],
    /// Joint axes: `axes[k]` is joint k+1's unit axis z_k, through `origins[k]`.
    pub axes: [Vec3; 6],
    /// The tool frame ({C} or {G}) in {0}.
    pub tool: IsometryMatrix3<f64>,
}

impl ArmFrames {
    /// The frames from the core's kinematics: the DH joint origins, the joint axes (the angular
    /// rows of the geometric Jacobian are z₀…z₅) and the tool pose. Bounded work: two UR5e
    /// chains ([`ArmKinematics::joint_origins`], [`ArmKinematics::fk_and_jacobian`]).
    pub fn of(kin: &ArmKinematics, q: &[f64; 6]) -> Self {
        let origins = kin.joint_origins(q);
        let (tool, j) = kin.fk_and_jacobian(q);
        let mut axes = [Vec3::zeros(); 6];
        for (k, axis) in axes.iter_mut().enumerate() {
            *axis = Vec3::new(j[(3, k)], j[(4, k)], j[(5, k)]);
        }
        ArmFrames {
            origins,
            axes,
            tool,
        }
    }
}

/// A capsule: every point within `radius` of the segment `a → b` [m].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Capsule {
    pub a: Vec3,
    pub b: Vec3,
    pub radius: f64,
}

/// The world-frame capsules of one arm in [`Link::ALL`] order. Bounded work: 8 × two axpys and
/// one isometry applied to two points.
pub fn arm_capsules(frames: &ArmFrames, cfg: &Clearance, arm: Arm) -> [Capsule; ARM_CAPSULES] {
    let l = &cfg.links;
    let links: [&LinkCapsule; 8] = [
        &l.base,
        &l.shoulder,
        &l.upper_arm,
        &l.elbow,
        &l.forearm,
        &l.wrist_1,
        &l.wrist_2,
        &l.wrist_3,
    ];
    let tool: &ToolCapsule = match arm {
        Arm::Camera => &cfg.camera_tool,
        Arm::Grasp => &cfg.grasp_tool,
    };
    let mut out = [Capsule {
        a: Vec3::zeros(),
        b: Vec3::zeros(),
        radius: 0.0,
    }; ARM_CAPSULES];
    for ((slot, link), (from, to, axis)) in out.iter_mut().zip(links.iter()).zip(CHAIN.iter()) {
        let z = frames.axes[*axis];
        *slot = Capsule {
            a: frames.origins[*from] + z * link.offset[0],
            b: frames.origins[*to] + z * link.offset[1],
            radius: link.radius,
        };
    }
    let pa = frames.tool * nalgebra::Point3::from(Vec3::from(tool.a));
    let pb = frames.tool * nalgebra::Point3::from(Vec3::from(tool.b));
    out[Link::Tool.index()] = Capsule {
        a: pa.coords,
        b: pb.coords,
        radius: tool.radius,
    };
    out
}

/// The closest points of two segments.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentClosest {
    /// Parameters in [0, 1]: `p = p0 + s (p1 − p0)`, `q = q0 + t (q1 − q0)`.
    pub s: f64,
    pub t: f64,
    /// The closest points [m].
    pub p: Vec3,
    pub q: Vec3,
    /// ‖p − q‖ [m].
    pub distance: f64,
}

fn clamp01(x: f64) -> f64 {
    // NaN cannot reach here (no 0/0 for finite input), but map it to 0 anyway.
    if x > 0.0 {
        if x < 1.0 {
            x
        } else {
            1.0
        }
    } else {
        0.0
    }
}

/// The exact closest points of segments `p0 → p1` and `q0 → q1`, closed form.
///
/// The squared distance is a convex quadratic in (s, t) ∈ [0, 1]²: take the critical point of
/// the two lines (s from cross products, well conditioned down to sin(angle) ≈ 1e-10), clamp s,
/// take the best t for it, and when t clamps, the best s for that t. Zero-length segments
/// (‖d‖² ≤ 1e-24 m²) are points; parallel ones (sin² < 1e-20) take s = 0 first, which the
/// re-clamps make optimal. Total: never NaN for finite input. Bounded work: ~80 flops.
pub fn segment_closest(p0: &Vec3, p1: &Vec3, q0: &Vec3, q1: &Vec3) -> SegmentClosest {
    let d1 = p1 - p0;
    let d2 = q1 - q0;
    let r = p0 - q0;
    let a = d1.dot(&d1);
    let e = d2.dot(&d2);
    let (s, t) = if a <= DEGENERATE && e <= DEGENERATE {
        (0.0, 0.0)
    } else if a <= DEGENERATE {
        (0.0, clamp01(d2.dot(&r) / e))
    } else if e <= DEGENERATE {
        (clamp01(-d1.dot(&r) / a), 0.0)
    } else {
        let n = d1.cross(&d2);
        let nn = n.dot(&n);
        let s = if nn > PARALLEL * a * e {
            clamp01(d2.cross(&r).dot(&n) / nn)
        } else {
            0.0
        };
        let t = d2.dot(&(r + d1 * s)) / e;
        if t < 0.0 {
            (clamp01(-d1.dot(&r) / a), 0.0)
        } else if t > 1.0 {
            (clamp01(d1.dot(&(q1 - p0)) / a), 1.0)
        } else {
            (s, t)
        }
    };
    let p = p0 + d1 * s;
    let q = q0 + d2 * t;
    SegmentClosest {
        s,
        t,
        p,
        q,
        distance: (p - q).norm(),
    }
}

/// The closest approach of a capsule to another shape.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShapeClosest {
    /// Surface distance [m]; negative when they overlap.
    pub distance: f64,
    /// Closest points on the two axes (for a half-space: on its boundary plane) [m].
    pub axis_a: Vec3,
    pub axis_b: Vec3,
    /// Unit direction from the second shape towards the first (None: the axes touch).
    pub normal: Option<Vec3>,
}

impl ShapeClosest {
    /// The witness points on the two surfaces [m] (the axis points when the axes touch).
    pub fn witness(&self, r_a: f64, r_b: f64) -> (Vec3, Vec3) {
        match self.normal {
            Some(n) => (self.axis_a - n * r_a, self.axis_b + n * r_b),
            None => (self.axis_a, self.axis_a),
        }
    }
}

/// Capsule–capsule: segment distance − radii. Bounded work: one [`segment_closest`].
pub fn capsule_capsule(x: &Capsule, y: &Capsule) -> ShapeClosest {
    let c = segment_closest(&x.a, &x.b, &y.a, &y.b);
    let normal = if c.distance > 1e-12 {
        Some((c.p - c.q) / c.distance)
    } else {
        None
    };
    ShapeClosest {
        distance: c.distance - x.radius - y.radius,
        axis_a: c.p,
        axis_b: c.q,
        normal,
    }
}

/// Capsule–half-space {x : n·(x − point) ≤ 0}, `n_hat` unit: the lower endpoint's height over
/// the plane − radius (ties: `a`). Bounded work: two dot products.
pub fn capsule_half_space(x: &Capsule, point: &Vec3, n_hat: &Vec3) -> ShapeClosest {
    let h_a = n_hat.dot(&(x.a - point));
    let h_b = n_hat.dot(&(x.b - point));
    let (p, h) = if h_b < h_a { (x.b, h_b) } else { (x.a, h_a) };
    ShapeClosest {
        distance: h - x.radius,
        axis_a: p,
        axis_b: p - n_hat * h,
        normal: Some(*n_hat),
    }
}

/// Which shape of the scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ShapeId {
    /// A capsule of an arm.
    Arm(Arm, Link),
    /// `clearance.cell_capsules[i]`.
    CellCapsule(u8),
    /// `clearance.cell_half_spaces[i]`.
    CellHalfSpace(u8),
}

impl ShapeId {
    /// "camera", "grasp" or "cell".
    pub fn owner(&self) -> &'static str {
        match self {
            ShapeId::Arm(arm, _) => arm.as_str(),
            _ => "cell",
        }
    }

    /// The link name, or the cell shape's configured name.
    pub fn name<'a>(&self, cfg: &'a Clearance) -> &'a str {
        match self {
            ShapeId::Arm(_, link) => link.as_str(),
            ShapeId::CellCapsule(i) => cfg
                .cell_capsules
                .as_slice()
                .get(*i as usize)
                .map_or("?", |c| c.name.as_str()),
            ShapeId::CellHalfSpace(i) => cfg
                .cell_half_spaces
                .as_slice()
                .get(*i as usize)
                .map_or("?", |h| h.name.as_str()),
        }
    }
}

/// The closest pair of a category and its witness points.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Closest {
    /// Surface distance [m] (negative: overlap; +∞ when the category has no pair).
    pub distance: f64,
    pub a: ShapeId,
    pub b: ShapeId,
    /// Closest points on the surfaces of `a` and `b` [m].
    pub witness_a: Vec3,
    pub witness_b: Vec3,
}

impl Closest {
    const NONE: Closest = Closest {
        distance: f64::INFINITY,
        a: ShapeId::Arm(Arm::Camera, Link::Base),
        b: ShapeId::Arm(Arm::Grasp, Link::Base),
        witness_a: Vec3::new(0.0, 0.0, 0.0),
        witness_b: Vec3::new(0.0, 0.0, 0.0),
    };

    fn offer(&mut self, distance: f64, a: ShapeId, b: ShapeId, w: (Vec3, Vec3)) {
        // Strictly closer wins: ties keep the first pair in the fixed order.
        if distance < self.distance {
            *self = Closest {
                distance,
                a,
                b,
                witness_a: w.0,
                witness_b: w.1,
            };
        }
    }
}

/// What one cycle of the clearance monitor found and did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClearanceReport {
    /// Closest camera-arm/grasping-arm pair.
    pub min_arm: Closest,
    /// Closest pair within one arm ([`SELF_PAIRS`]).
    pub min_self: Closest,
    /// Closest arm/cell pair (distance +∞ when the cell is empty).
    pub min_cell: Closest,
    /// Pairs within d_i (constraints formed).
    pub active: u16,
    /// Constraints the incoming command violated.
    pub violated: u16,
    /// The commands were changed.
    pub damped: bool,
    /// Some pair is closer than d_s: latch `Fault::Clearance`, stop both arms.
    pub stop: bool,
}

impl Default for ClearanceReport {
    /// Nothing measured: every distance +∞, nothing damped, no stop (e.g. for telemetry before
    /// the first cycle).
    fn default() -> Self {
        empty_report()
    }
}

impl ClearanceReport {
    /// The closest pair over all categories.
    pub fn min(&self) -> Closest {
        let mut m = self.min_arm;
        if self.min_self.distance < m.distance {
            m = self.min_self;
        }
        if self.min_cell.distance < m.distance {
            m = self.min_cell;
        }
        m
    }
}

/// `nᵀ J_v(p)` for a point `p` moved by joints 1..=`moved_by`: entry k is
/// `z_k · ((p − O_k) × n)`. Bounded work: ≤ 6 cross and dot products.
fn normal_row(frames: &ArmFrames, moved_by: usize, p: &Vec3, n: &Vec3) -> [f64; 6] {
    let mut row = [0.0; 6];
    for (k, v) in row.iter_mut().enumerate().take(moved_by) {
        *v = frames.axes[k].dot(&(p - frames.origins[k]).cross(n));
    }
    row
}

fn dot12(a: &[f64; 12], x: &[f64; 12]) -> f64 {
    a.iter().zip(x.iter()).map(|(u, v)| u * v).sum()
}

/// Projects `x` towards {aₖᵀx ≥ bₖ, k < m} (rows with ‖a‖² ≤ `ROW_TINY` are skipped): Hildreth's
/// procedure ([`HILDRETH_SWEEPS`] sweeps, exact for one row), then the feasibility scaling
/// towards 0 (valid because every bₖ ≤ 0). `lambda` is scratch (the multipliers). Returns
/// whether `x` changed. Bounded work: O(HILDRETH_SWEEPS · m · 12).
pub fn project_half_spaces(
    rows: &[[f64; 12]],
    rhs: &[f64],
    lambda: &mut [f64],
    x: &mut [f64; 12],
) -> bool {
    let m = rows.len().min(rhs.len()).min(lambda.len());
    let (rows, rhs, lambda) = (&rows[..m], &rhs[..m], &mut lambda[..m]);
    let violated = rows
        .iter()
        .zip(rhs.iter())
        .any(|(a, b)| dot12(a, x) < *b - SLACK);
    if !violated {
        return false;
    }
    let x0 = *x;
    lambda.iter_mut().for_each(|l| *l = 0.0);
    for _ in 0..HILDRETH_SWEEPS {
        for ((a, b), l) in rows.iter().zip(rhs.iter()).zip(lambda.iter_mut()) {
            let aa = dot12(a, a);
            if aa <= ROW_TINY {
                continue;
            }
            let delta = ((*b - dot12(a, x)) / aa).max(-*l);
            if delta != 0.0 {
                *l += delta;
                for (xi, ai) in x.iter_mut().zip(a.iter()) {
                    *xi += delta * ai;
                }
            }
        }
    }
    polish(rows, rhs, lambda, &x0, x);
    let mut scale: f64 = 1.0;
    for (a, b) in rows.iter().zip(rhs.iter()) {
        let ax = dot12(a, x);
        if ax < *b - SLACK && ax < 0.0 {
            scale = scale.min(*b / ax);
        }
    }
    if scale < 1.0 {
        let scale = scale.max(0.0);
        x.iter_mut().for_each(|v| *v *= scale);
    }
    true
}

/// Most constraints the exact polish solves together: x has 12 entries, so at most 12
/// independent constraints can be active at the projection.
const POLISH_CAP: usize = 12;

/// The exact finish of the projection: the constraints Hildreth's sweeps left with a positive
/// multiplier are taken as the active set S, and the KKT system (A_S A_Sᵀ) λ_S = b_S − A_S x0
/// is solved exactly (Cholesky, |S| ≤ 12). The result replaces `x` only when it is a true
/// projection: every λ ≥ 0 and every constraint holds. Bounded work: one ≤ 12 × 12 Cholesky
/// and O(m · 12).
fn polish(rows: &[[f64; 12]], rhs: &[f64], lambda: &[f64], x0: &[f64; 12], x: &mut [f64; 12]) {
    let mut set = [0usize; POLISH_CAP];
    let mut k = 0;
    for (i, l) in lambda.iter().enumerate() {
        if *l > 0.0 {
            match set.get_mut(k) {
                Some(slot) => *slot = i,
                None => return,
            }
            k += 1;
        }
    }
    if k == 0 {
        return;
    }
    // `k <= POLISH_CAP` (the loop above returns first); `min` and `get` let the optimiser see
    // it, so no index below keeps a panic path in release builds.
    let set = set.get(..k.min(POLISH_CAP)).unwrap_or(&[]);
    let mut g = nalgebra::SMatrix::<f64, POLISH_CAP, POLISH_CAP>::identity();
    let mut r = nalgebra::SVector::<f64, POLISH_CAP>::zeros();
    for (u, &i) in set.iter().enumerate() {
        let (Some(ai), Some(bi)) = (rows.get(i), rhs.get(i)) else {
            return;
        };
        if let Some(ru) = r.get_mut(u) {
            *ru = *bi - dot12(ai, x0);
        }
        for (v, &j) in set.iter().enumerate() {
            if let (Some(aj), Some(guv)) = (rows.get(j), g.get_mut((u, v))) {
                *guv = dot12(ai, aj);
            }
        }
    }
    let Some(chol) = nalgebra::linalg::Cholesky::new(g) else {
        return;
    };
    let lam = chol.solve(&r);
    if lam.iter().take(k).any(|l| l.is_nan() || *l < 0.0) {
        return;
    }
    let mut y = *x0;
    for (&i, l) in set.iter().zip(lam.iter()) {
        if let Some(ai) = rows.get(i) {
            for (yv, av) in y.iter_mut().zip(ai.iter()) {
                *yv += l * av;
            }
        }
    }
    let feasible = rows
        .iter()
        .zip(rhs.iter())
        .all(|(a, b)| dot12(a, &y) >= *b - SLACK);
    if feasible && y.iter().all(|v| v.is_finite()) {
        *x = y;
    }
}

/// The distance part of one cycle, without the damper: every checked pair, both arms' capsules.
/// `each` sees every pair (first shape, second shape, result, radii) in the fixed order.
/// Bounded work: ≤ [`MAX_PAIRS`] distances.
fn for_each_pair(
    cfg: &Clearance,
    (caps_c, z0_c): (&[Capsule; ARM_CAPSULES], &Vec3),
    (caps_g, z0_g): (&[Capsule; ARM_CAPSULES], &Vec3),
    mut each: impl FnMut(ShapeId, ShapeId, &ShapeClosest, f64, f64),
) {
    for (lc, cc) in Link::ALL.iter().zip(caps_c.iter()) {
        for (lg, cg) in Link::ALL.iter().zip(caps_g.iter()) {
            let r = capsule_capsule(cc, cg);
            each(
                ShapeId::Arm(Arm::Camera, *lc),
                ShapeId::Arm(Arm::Grasp, *lg),
                &r,
                cc.radius,
                cg.radius,
            );
        }
    }
    for (arm, caps) in [(Arm::Camera, caps_c), (Arm::Grasp, caps_g)] {
        for (x, y) in SELF_PAIRS.iter() {
            let (cx, cy) = (&caps[x.index()], &caps[y.index()]);
            let r = capsule_capsule(cx, cy);
            each(
                ShapeId::Arm(arm, *x),
                ShapeId::Arm(arm, *y),
                &r,
                cx.radius,
                cy.radius,
            );
        }
    }
    for (arm, caps, z0) in [(Arm::Camera, caps_c, z0_c), (Arm::Grasp, caps_g, z0_g)] {
        for (link, cap) in Link::ALL.iter().zip(caps.iter()).skip(1) {
            for (i, s) in cfg.cell_capsules.as_slice().iter().enumerate() {
                let cell = Capsule {
                    a: Vec3::from(s.a),
                    b: Vec3::from(s.b),
                    radius: s.radius,
                };
                let r = capsule_capsule(cap, &cell);
                each(
                    ShapeId::Arm(arm, *link),
                    ShapeId::CellCapsule(i as u8),
                    &r,
                    cap.radius,
                    cell.radius,
                );
            }
            for (i, h) in cfg.cell_half_spaces.as_slice().iter().enumerate() {
                let n = Vec3::from(h.normal);
                let norm = n.norm();
                // Validation guarantees |n| > 1e-6; stay total anyway.
                let n_hat = if norm > 0.0 { n / norm } else { Vec3::z() };
                if link.moved_by() == 1 && libm::fabs(n_hat.dot(z0)) >= 1.0 - 1e-12 {
                    // Only joint 1 moves this capsule, about an axis normal to the plane: its
                    // height over the plane is constant (the shoulder over the mounting table).
                    continue;
                }
                let r = capsule_half_space(cap, &Vec3::from(h.point), &n_hat);
                each(
                    ShapeId::Arm(arm, *link),
                    ShapeId::CellHalfSpace(i as u8),
                    &r,
                    cap.radius,
                    0.0,
                );
            }
        }
    }
}

/// The closest pairs of a scene (no damping): for the CLI and telemetry. Bounded work: two arms'
/// capsules and ≤ [`MAX_PAIRS`] distances.
pub fn measure(cfg: &Clearance, frames_c: &ArmFrames, frames_g: &ArmFrames) -> ClearanceReport {
    let caps_c = arm_capsules(frames_c, cfg, Arm::Camera);
    let caps_g = arm_capsules(frames_g, cfg, Arm::Grasp);
    let mut rep = empty_report();
    for_each_pair(
        cfg,
        (&caps_c, &frames_c.axes[0]),
        (&caps_g, &frames_g.axes[0]),
        |a, b, r, ra, rb| offer(&mut rep, a, b, r, ra, rb),
    );
    rep.stop = rep.min().distance < cfg.clearance_stop;
    rep
}

fn empty_report() -> ClearanceReport {
    ClearanceReport {
        min_arm: Closest::NONE,
        min_self: Closest::NONE,
        min_cell: Closest::NONE,
        active: 0,
        violated: 0,
        damped: false,
        stop: false,
    }
}

fn offer(rep: &mut ClearanceReport, a: ShapeId, b: ShapeId, r: &ShapeClosest, ra: f64, rb: f64) {
    let w = r.witness(ra, rb);
    let slot = match (a, b) {
        (ShapeId::Arm(x, _), ShapeId::Arm(y, _)) if x != y => &mut rep.min_arm,
        (ShapeId::Arm(_, _), ShapeId::Arm(_, _)) => &mut rep.min_self,
        _ => &mut rep.min_cell,
    };
    slot.offer(r.distance, a, b, w);
}

/// The clearance monitor: owns the configuration and the damper's constraint buffers
/// (~40 KB: keep it inside the controller, not on a per-call stack).
pub struct ClearanceMonitor {
    cfg: Clearance,
    qd_max: [f64; 6],
    rows: [[f64; 12]; MAX_PAIRS],
    rhs: [f64; MAX_PAIRS],
    lambda: [f64; MAX_PAIRS],
}

impl ClearanceMonitor {
    /// From a configuration validated by [`Config::from_json`] / [`Config::validate`].
    pub fn new(cfg: &Config) -> Self {
        ClearanceMonitor {
            cfg: cfg.clearance,
            qd_max: cfg.joint_space.qd_max,
            rows: [[0.0; 12]; MAX_PAIRS],
            rhs: [0.0; MAX_PAIRS],
            lambda: [0.0; MAX_PAIRS],
        }
    }

    /// The clearance configuration in force.
    pub fn config(&self) -> &Clearance {
        &self.cfg
    }

    /// One cycle with the core's kinematics: frames of both arms at the measured `q_c`, `q_g`
    /// [rad], then [`ClearanceMonitor::apply_frames`] on the commands `qd_c`, `qd_g` [rad/s].
    /// Bounded work: two [`ArmFrames::of`] plus `apply_frames`.
    pub fn apply(
        &mut self,
        kin_c: &ArmKinematics,
        kin_g: &ArmKinematics,
        q_c: &[f64; 6],
        q_g: &[f64; 6],
        qd_c: &mut [f64; 6],
        qd_g: &mut [f64; 6],
    ) -> ClearanceReport {
        let fc = ArmFrames::of(kin_c, q_c);
        let fg = ArmFrames::of(kin_g, q_g);
        self.apply_frames(&fc, &fg, qd_c, qd_g)
    }

    /// One cycle on given frames: every checked pair's distance, one constraint per pair within
    /// d_i, and the damper (module docs). The commands change only when a constraint is
    /// violated. Bounded work: see the module docs (≤ [`MAX_PAIRS`] distances and rows, ≤
    /// [`HILDRETH_SWEEPS`] sweeps).
    pub fn apply_frames(
        &mut self,
        frames_c: &ArmFrames,
        frames_g: &ArmFrames,
        qd_c: &mut [f64; 6],
        qd_g: &mut [f64; 6],
    ) -> ClearanceReport {
        let cfg = self.cfg;
        let caps_c = arm_capsules(frames_c, &cfg, Arm::Camera);
        let caps_g = arm_capsules(frames_g, &cfg, Arm::Grasp);
        let d_i = cfg.clearance_influence;
        let d_s = cfg.clearance_stop;
        let span = d_i - d_s;
        let span = if span > 0.0 { span } else { f64::MIN_POSITIVE };
        let xi = cfg.xi;
        let mut rep = empty_report();
        let mut m = 0usize;
        let mut x = [0.0; 12];
        x[..6].copy_from_slice(qd_c);
        x[6..].copy_from_slice(qd_g);
        let mut violated = 0u16;
        let (rows, rhs) = (&mut self.rows, &mut self.rhs);
        let arm_c = (&caps_c, &frames_c.axes[0]);
        let arm_g = (&caps_g, &frames_g.axes[0]);
        for_each_pair(&cfg, arm_c, arm_g, |a, b, r, ra, rb| {
            offer(&mut rep, a, b, r, ra, rb);
            if r.distance >= d_i {
                return;
            }
            let Some(n) = r.normal else { return };
            let (Some(row), Some(bk)) = (rows.get_mut(m), rhs.get_mut(m)) else {
                return;
            };
            *row = [0.0; 12];
            if let ShapeId::Arm(arm, link) = a {
                let (frames, off) = match arm {
                    Arm::Camera => (frames_c, 0),
                    Arm::Grasp => (frames_g, 6),
                };
                let ra6 = normal_row(frames, link.moved_by(), &r.axis_a, &n);
                for (dst, v) in row[off..off + 6].iter_mut().zip(ra6.iter()) {
                    *dst += v;
                }
            }
            if let ShapeId::Arm(arm, link) = b {
                let (frames, off) = match arm {
                    Arm::Camera => (frames_c, 0),
                    Arm::Grasp => (frames_g, 6),
                };
                let rb6 = normal_row(frames, link.moved_by(), &r.axis_b, &n);
                for (dst, v) in row[off..off + 6].iter_mut().zip(rb6.iter()) {
                    *dst -= v;
                }
            }
            // ḋ ≥ −ξ (d − d_s)/(d_i − d_s), and no approach at all below d_s.
            let excess = if r.distance > d_s {
                r.distance - d_s
            } else {
                0.0
            };
            *bk = -xi * excess / span;
            if dot12(row, &x) < *bk - SLACK {
                violated = violated.saturating_add(1);
            }
            m += 1;
        });
        // m <= MAX_PAIRS (a row is formed only where `get_mut` found one); `min` lets the
        // optimiser see it, so the slices below keep no panic path in release builds.
        let m = m.min(MAX_PAIRS);
        rep.active = m as u16;
        rep.violated = violated;
        rep.stop = rep.min().distance < d_s;
        if violated > 0
            && project_half_spaces(
                &self.rows[..m],
                &self.rhs[..m],
                &mut self.lambda[..m],
                &mut x,
            )
        {
            // Both arms together back under qd_max (towards 0 keeps every constraint).
            let mut scale: f64 = 1.0;
            for (i, v) in x.iter().enumerate() {
                let lim = self.qd_max[i % 6];
                let av = libm::fabs(*v);
                if av > lim {
                    scale = scale.min(lim / av);
                }
            }
            if scale < 1.0 {
                x.iter_mut().for_each(|v| *v *= scale);
            }
            qd_c.copy_from_slice(&x[..6]);
            qd_g.copy_from_slice(&x[6..]);
            rep.damped = true;
        }
        rep
    }
}

#[cfg(test)]
mod tests;
