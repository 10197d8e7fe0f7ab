//! Seeded property tests of the clearance module against independent oracles.

use super::*;
use crate::config::{ArmMount, CellCapsule, CellHalfSpace, ShapeName};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion};
use std::vec::Vec;

const PAPER: &str = include_str!("../../../fixtures/config/paper.json");

fn paper() -> Config {
    Config::from_json(PAPER.as_bytes()).unwrap()
}

// xorshift64* — seeded, portable: the generator of the tests of the core.
use crate::reach::tests::Rng;

// ---------------------------------------------------------------------------------------------
// Independent oracles for the segment distance.

/// Distance from `x` to the segment `a + u d`, u ∈ [0, 1] (clamped projection).
fn point_segment(x: &Vec3, a: &Vec3, d: &Vec3) -> f64 {
    let dd = d.dot(d);
    let u = if dd > 0.0 {
        ((x - a).dot(d) / dd).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + d * u - x).norm()
}

/// The box-constrained QP min over (s, t) ∈ [0,1]² of |r + s d1 − t d2|², by enumeration: the
/// interior critical point (Cramer's rule on the normal equations + one refinement step) and
/// the exact minimum on each of the four edges.
fn qp_oracle(p0: &Vec3, p1: &Vec3, q0: &Vec3, q1: &Vec3) -> f64 {
    let d1 = p1 - p0;
    let d2 = q1 - q0;
    let r = p0 - q0;
    let mut best = point_segment(p0, q0, &d2)
        .min(point_segment(p1, q0, &d2))
        .min(point_segment(q0, p0, &d1))
        .min(point_segment(q1, p0, &d1));
    let (a, b, c, e, f) = (
        d1.dot(&d1),
        d1.dot(&d2),
        d1.dot(&r),
        d2.dot(&d2),
        d2.dot(&r),
    );
    let det = a * e - b * b;
    if det > 0.0 {
        let mut s = (b * f - c * e) / det;
        let mut t = (a * f - b * c) / det;
        let r1 = -c - (a * s - b * t);
        let r2 = f - (-b * s + e * t);
        s += (e * r1 + b * r2) / det;
        t += (b * r1 + a * r2) / det;
        if (0.0..=1.0).contains(&s) && (0.0..=1.0).contains(&t) {
            best = best.min((r + d1 * s - d2 * t).norm());
        }
    }
    best
}

/// Golden-section search on the convex g(s) = dist(p(s), segment 2).
fn golden_oracle(p0: &Vec3, p1: &Vec3, q0: &Vec3, q1: &Vec3) -> f64 {
    let d1 = p1 - p0;
    let d2 = q1 - q0;
    let g = |s: f64| point_segment(&(p0 + d1 * s), q0, &d2);
    let phi = (5f64.sqrt() - 1.0) / 2.0;
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    let mut x1 = hi - phi * (hi - lo);
    let mut x2 = lo + phi * (hi - lo);
    let (mut g1, mut g2) = (g(x1), g(x2));
    for _ in 0..90 {
        if g1 <= g2 {
            hi = x2;
            x2 = x1;
            g2 = g1;
            x1 = hi - phi * (hi - lo);
            g1 = g(x1);
        } else {
            lo = x1;
            x1 = x2;
            g1 = g2;
            x2 = lo + phi * (hi - lo);
            g2 = g(x2);
        }
    }
    g(0.0).min(g(1.0)).min(g1).min(g2)
}

/// A random segment pair of one of several kinds (general, parallel, collinear, crossing,
/// zero-length, nearly parallel, touching endpoints).
fn random_pair(rng: &mut Rng, kind: u64) -> [Vec3; 4] {
    let p0 = rng.vec(1.0);
    let d1 = rng.vec(1.0);
    match kind % 8 {
        0 | 1 => [p0, p0 + d1, rng.vec(1.0), rng.vec(1.0)],
        2 => {
            // exactly parallel (possibly reversed, possibly overlapping)
            let q0 = rng.vec(1.0);
            let k = rng.range(-2.0, 2.0);
            [p0, p0 + d1, q0, q0 + d1 * k]
        }
        3 => {
            // collinear
            let u = rng.range(-1.5, 1.5);
            let v = rng.range(-1.5, 1.5);
            [p0, p0 + d1, p0 + d1 * u, p0 + d1 * v]
        }
        4 => {
            // crossing: both through a common point (distance 0)
            let x = p0 + d1 * rng.range(0.0, 1.0);
            let d2 = rng.vec(1.0);
            let t = rng.range(0.0, 1.0);
            [p0, p0 + d1, x - d2 * t, x + d2 * (1.0 - t)]
        }
        5 => {
            // zero-length: one or both
            let q0 = rng.vec(1.0);
            if rng.next_u64().is_multiple_of(2) {
                [p0, p0, q0, q0 + rng.vec(1.0)]
            } else if rng.next_u64().is_multiple_of(2) {
                [p0, p0 + d1, q0, q0]
            } else {
                [p0, p0, q0, q0]
            }
        }
        6 => {
            // nearly parallel: angle 10^-7 .. 10^-2
            let q0 = p0 + rng.vec(0.3);
            let eps = 10f64.powf(rng.range(-7.0, -2.0));
            let d2 = d1 * rng.range(-1.5, 1.5) + rng.unit() * eps * d1.norm();
            [p0, p0 + d1, q0, q0 + d2]
        }
        _ => {
            // sharing an endpoint, or short segments
            let q1 = rng.vec(1.0);
            if rng.next_u64().is_multiple_of(2) {
                [p0, p0 + d1, p0 + d1, q1]
            } else {
                [p0, p0 + d1 * 1e-6, q1, q1 + rng.vec(1e-6)]
            }
        }
    }
}

#[test]
fn segment_distance_equals_the_qp_oracle_on_a_million_seeded_pairs() {
    let mut rng = Rng(0x5EED_0001);
    let mut worst = 0.0f64;
    for i in 0..1_000_000u64 {
        let [p0, p1, q0, q1] = random_pair(&mut rng, i);
        let c = segment_closest(&p0, &p1, &q0, &q1);
        let want = qp_oracle(&p0, &p1, &q0, &q1);
        let err = (c.distance - want).abs();
        worst = worst.max(err);
        assert!(
            err <= 1e-9,
            "pair {i} kind {}: got {} want {want} ({p0:?} {p1:?} {q0:?} {q1:?})",
            i % 8,
            c.distance
        );
        // The witnesses are on the segments and realise the distance.
        assert!((0.0..=1.0).contains(&c.s) && (0.0..=1.0).contains(&c.t));
        assert!(((c.p - c.q).norm() - c.distance).abs() <= 1e-15);
        assert!((c.p - (p0 + (p1 - p0) * c.s)).norm() <= 1e-15);
        if i % 8 == 4 {
            assert!(c.distance <= 1e-9, "crossing pair {i}: {}", c.distance);
        }
    }
    assert!(worst <= 1e-9);
}

#[test]
fn segment_distance_equals_golden_section_search() {
    let mut rng = Rng(0x5EED_0002);
    for i in 0..40_000u64 {
        let [p0, p1, q0, q1] = random_pair(&mut rng, i);
        let c = segment_closest(&p0, &p1, &q0, &q1);
        let want = golden_oracle(&p0, &p1, &q0, &q1);
        assert!(
            (c.distance - want).abs() <= 1e-9,
            "pair {i}: got {} want {want}",
            c.distance
        );
    }
}

#[test]
fn degenerate_segments_give_finite_answers() {
    let z = Vec3::zeros();
    let big = Vec3::new(1e6, -1e6, 1e6);
    let tiny = Vec3::new(1e-300, 0.0, 0.0);
    let cases = [
        [z, z, z, z],
        [z, z, big, big],
        [z, tiny, z, tiny],
        [z, tiny, tiny, z],
        [big, -big, -big, big],
        [z, Vec3::x(), z, Vec3::x()],
        [z, Vec3::x(), Vec3::x(), z],
        [z, Vec3::x(), Vec3::x() * 2.0, Vec3::x() * 3.0],
        [
            z,
            Vec3::x() * 1e-13,
            Vec3::y(),
            Vec3::y() + Vec3::x() * 1e-13,
        ],
    ];
    for [p0, p1, q0, q1] in cases {
        let c = segment_closest(&p0, &p1, &q0, &q1);
        assert!(
            c.distance.is_finite() && c.s.is_finite() && c.t.is_finite(),
            "{c:?}"
        );
        assert!((c.distance - qp_oracle(&p0, &p1, &q0, &q1)).abs() <= 1e-9 * (1.0 + p0.norm()));
        let k = capsule_capsule(
            &Capsule {
                a: p0,
                b: p1,
                radius: 0.1,
            },
            &Capsule {
                a: q0,
                b: q1,
                radius: 0.2,
            },
        );
        assert!(k.distance.is_finite());
        assert!(k.normal.is_none_or(|n| (n.norm() - 1.0).abs() < 1e-12));
    }
}

#[test]
fn capsule_half_space_equals_sampled_minimum() {
    let mut rng = Rng(0x5EED_0003);
    for _ in 0..2000 {
        let cap = Capsule {
            a: rng.vec(1.0),
            b: rng.vec(1.0),
            radius: rng.range(0.0, 0.2),
        };
        let point = rng.vec(1.0);
        let n = rng.unit();
        let r = capsule_half_space(&cap, &point, &n);
        let mut best = f64::INFINITY;
        for k in 0..=1000 {
            let p = cap.a + (cap.b - cap.a) * (k as f64 / 1000.0);
            best = best.min(n.dot(&(p - point)) - cap.radius);
        }
        // The height over the plane is linear along the segment: its minimum is an endpoint.
        assert!(
            (r.distance - best).abs() <= 1e-12,
            "{} vs {best}",
            r.distance
        );
        let (wa, wb) = r.witness(cap.radius, 0.0);
        assert!(
            (n.dot(&(wb - point))).abs() <= 1e-12,
            "witness on the plane"
        );
        assert!(((wa - wb).dot(&n) - r.distance).abs() <= 1e-12);
    }
}

// ---------------------------------------------------------------------------------------------
// A private, test-only UR5e DH forward kinematics (the production frames come from
// `crate::kinematics`; this one is independent of it).

const DH_D: [f64; 6] = [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996];
const DH_A: [f64; 6] = [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0];
const DH_ALPHA: [f64; 6] = [
    core::f64::consts::FRAC_PI_2,
    0.0,
    0.0,
    core::f64::consts::FRAC_PI_2,
    -core::f64::consts::FRAC_PI_2,
    0.0,
];

fn pose_iso(p: &crate::config::Pose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p.p[0], p.p[1], p.p[2]),
        UnitQuaternion::from_euler_angles(p.rpy[0], p.rpy[1], p.rpy[2]),
    )
}

pub(super) fn dh_frames(mount: &ArmMount, q: &[f64; 6]) -> ArmFrames {
    let mut t = pose_iso(&mount.base);
    let mut origins = [Vec3::zeros(); 7];
    let mut axes = [Vec3::zeros(); 6];
    origins[0] = t.translation.vector;
    for i in 0..6 {
        axes[i] = t.rotation * Vec3::z();
        let (s, c) = (q[i].sin(), q[i].cos());
        let link = Isometry3::from_parts(
            Translation3::new(DH_A[i] * c, DH_A[i] * s, DH_D[i]),
            UnitQuaternion::from_axis_angle(&Vec3::z_axis(), q[i])
                * UnitQuaternion::from_axis_angle(&Vec3::x_axis(), DH_ALPHA[i]),
        );
        t *= link;
        origins[i + 1] = t.translation.vector;
    }
    let tool = t * pose_iso(&mount.tool);
    ArmFrames {
        origins,
        axes,
        tool: nalgebra::IsometryMatrix3::from_parts(
            tool.translation,
            tool.rotation.to_rotation_matrix(),
        ),
    }
}

fn random_q(rng: &mut Rng) -> [f64; 6] {
    core::array::from_fn(|_| rng.range(-core::f64::consts::PI, core::f64::consts::PI))
}

fn inside(caps: &[Capsule], p: &Vec3) -> bool {
    caps.iter()
        .any(|c| segment_closest(p, p, &c.a, &c.b).distance <= c.radius)
}

#[test]
fn dh_zero_pose_is_the_ur5e_one() {
    let cfg = paper();
    let f = dh_frames(&cfg.arms.camera, &[0.0; 6]);
    // UR5e at q = 0 (flange): (-0.8172, -0.2329, 0.0628).
    assert!((f.origins[6] - Vec3::new(-0.8172, -0.2329, 0.0628)).norm() < 1e-9);
}

#[test]
fn capsules_enclose_the_joint_origins_and_the_physical_link_centres() {
    let cfg = paper();
    let mut rng = Rng(0x5EED_0004);
    for _ in 0..5000 {
        for (arm, mount) in [
            (Arm::Camera, &cfg.arms.camera),
            (Arm::Grasp, &cfg.arms.grasp),
        ] {
            let q = random_q(&mut rng);
            let f = dh_frames(mount, &q);
            let caps = arm_capsules(&f, &cfg.clearance, arm);
            for (k, o) in f.origins.iter().enumerate() {
                assert!(inside(&caps, o), "origin {k} outside at {q:?}");
            }
            // The UR5e's physical link centre lines (the URDF link origins): the upper arm runs
            // 0.138 m beside the DH plane along z1, the forearm 0.138 − 0.131 = 0.007 m.
            let lat1 = f.axes[1];
            for k in 0..=20 {
                let u = k as f64 / 20.0;
                let ua = f.origins[1] + (f.origins[2] - f.origins[1]) * u + lat1 * 0.138;
                let fa = f.origins[2] + (f.origins[3] - f.origins[2]) * u + lat1 * 0.007;
                assert!(
                    inside(&caps, &ua) && inside(&caps, &fa),
                    "link centre line outside"
                );
            }
            // The tool frame origin and the flange are inside.
            assert!(inside(&caps, &f.tool.translation.vector));
        }
    }
}

#[test]
fn normal_rows_are_the_capsule_points_jacobian() {
    // Finite differences of every capsule end against nᵀJ_v for n = x, y, z: checks the chain
    // table (which joints move which capsule) and the rigidity of each capsule in its link.
    let cfg = paper();
    let mut rng = Rng(0x5EED_0005);
    let h = 1e-6;
    for _ in 0..200 {
        let q = random_q(&mut rng);
        let f = dh_frames(&cfg.arms.grasp, &q);
        let caps = arm_capsules(&f, &cfg.clearance, Arm::Grasp);
        for link in Link::ALL {
            let cap = caps[link.index()];
            for (end, p) in [(0, cap.a), (1, cap.b)] {
                for k in 0..6 {
                    let mut qp = q;
                    let mut qm = q;
                    qp[k] += h;
                    qm[k] -= h;
                    let cp =
                        arm_capsules(&dh_frames(&cfg.arms.grasp, &qp), &cfg.clearance, Arm::Grasp)
                            [link.index()];
                    let cm =
                        arm_capsules(&dh_frames(&cfg.arms.grasp, &qm), &cfg.clearance, Arm::Grasp)
                            [link.index()];
                    let fd = if end == 0 {
                        (cp.a - cm.a) / (2.0 * h)
                    } else {
                        (cp.b - cm.b) / (2.0 * h)
                    };
                    for (dim, n) in [Vec3::x(), Vec3::y(), Vec3::z()].iter().enumerate() {
                        let row = normal_row(&f, link.moved_by(), &p, n);
                        assert!(
                            (row[k] - fd[dim]).abs() < 1e-6,
                            "{} end {end} joint {k}: {} vs {}",
                            link.as_str(),
                            row[k],
                            fd[dim]
                        );
                    }
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The damper.

#[test]
fn one_violated_constraint_is_the_exact_minimal_norm_projection() {
    let mut rng = Rng(0x5EED_0006);
    for _ in 0..5000 {
        let a: [f64; 12] = core::array::from_fn(|_| rng.range(-1.0, 1.0));
        let x0: [f64; 12] = core::array::from_fn(|_| rng.range(-1.0, 1.0));
        let b = -rng.range(0.0, 0.5);
        let mut x = x0;
        let mut lambda = [0.0];
        let changed = project_half_spaces(&[a], &[b], &mut lambda, &mut x);
        let ax0 = dot12(&a, &x0);
        if ax0 >= b {
            assert!(!changed);
            assert_eq!(x.map(f64::to_bits), x0.map(f64::to_bits));
            continue;
        }
        assert!(changed);
        let aa = dot12(&a, &a);
        let k = (b - ax0) / aa;
        for i in 0..12 {
            let want = x0[i] + k * a[i];
            assert!((x[i] - want).abs() <= 1e-12, "{} vs {want}", x[i]);
        }
        assert!(dot12(&a, &x) >= b - 1e-12);
        // Minimal: no random feasible point is closer to x0.
        let dist = |y: &[f64; 12]| -> f64 {
            y.iter()
                .zip(x0.iter())
                .map(|(u, v)| (u - v) * (u - v))
                .sum::<f64>()
        };
        for _ in 0..20 {
            let y: [f64; 12] = core::array::from_fn(|i| x[i] + rng.range(-0.1, 0.1));
            if dot12(&a, &y) >= b {
                assert!(dist(&y) >= dist(&x) - 1e-12);
            }
        }
    }
}

/// The exact minimal-norm projection onto ≤ 3 half-spaces by enumerating active sets.
fn exact_projection(rows: &[[f64; 12]], rhs: &[f64], x0: &[f64; 12]) -> [f64; 12] {
    let m = rows.len();
    let mut best: Option<([f64; 12], f64)> = None;
    for mask in 0u32..(1 << m) {
        let idx: Vec<usize> = (0..m).filter(|k| mask & (1 << k) != 0).collect();
        // Solve G λ = b − A x0 for the active set (G = A Aᵀ), λ ≥ 0.
        let n = idx.len();
        let mut g = Matrix3::<f64>::identity();
        let mut r = Vec3::zeros();
        for (i, &ki) in idx.iter().enumerate() {
            r[i] = rhs[ki] - dot12(&rows[ki], x0);
            for (j, &kj) in idx.iter().enumerate() {
                g[(i, j)] = dot12(&rows[ki], &rows[kj]);
            }
        }
        let lam = if n == 0 {
            Vec3::zeros()
        } else {
            match g.try_inverse() {
                Some(inv) => inv * r,
                None => continue,
            }
        };
        if (0..n).any(|i| lam[i] < -1e-12) {
            continue;
        }
        let mut x = *x0;
        for (i, &ki) in idx.iter().enumerate() {
            for (xv, av) in x.iter_mut().zip(rows[ki].iter()) {
                *xv += lam[i] * av;
            }
        }
        if rows
            .iter()
            .zip(rhs.iter())
            .any(|(a, b)| dot12(a, &x) < b - 1e-9)
        {
            continue;
        }
        let d: f64 = x
            .iter()
            .zip(x0.iter())
            .map(|(u, v)| (u - v) * (u - v))
            .sum();
        if best.is_none_or(|(_, bd)| d < bd) {
            best = Some((x, d));
        }
    }
    best.unwrap().0
}

#[test]
fn several_constraints_end_feasible_and_near_the_exact_projection() {
    let mut rng = Rng(0x5EED_0007);
    let mut near = 0;
    let trials = 3000;
    for _ in 0..trials {
        let m = 2 + (rng.next_u64() % 2) as usize;
        let rows: Vec<[f64; 12]> = (0..m)
            .map(|_| core::array::from_fn(|_| rng.range(-1.0, 1.0)))
            .collect();
        let rhs: Vec<f64> = (0..m).map(|_| -rng.range(0.0, 0.5)).collect();
        let x0: [f64; 12] = core::array::from_fn(|_| rng.range(-1.5, 1.5));
        let mut x = x0;
        let mut lambda = [0.0; 3];
        project_half_spaces(&rows, &rhs, &mut lambda, &mut x);
        for (a, b) in rows.iter().zip(rhs.iter()) {
            assert!(dot12(a, &x) >= b - 1e-9, "infeasible after the damper");
        }
        let want = exact_projection(&rows, &rhs, &x0);
        let err = x
            .iter()
            .zip(want.iter())
            .map(|(u, v)| (u - v).abs())
            .fold(0.0, f64::max);
        if err < 1e-6 {
            near += 1;
        }
    }
    // Random 12-D rows are well conditioned: Hildreth's 12 sweeps converge on nearly all.
    assert!(
        near * 1000 >= trials * 999,
        "{near} of {trials} within 1e-6"
    );
}

fn far_apart_config() -> Config {
    let mut cfg = paper();
    // The table 5 cm below the bases (a mounting plate): with the ground at the bases' plane
    // the upper arm's joint-2 end is always 0.0975 m < d_i above it (a zero-gradient pair).
    cfg.clearance.cell_half_spaces = Default::default();
    cfg.clearance
        .cell_half_spaces
        .push(CellHalfSpace {
            name: ShapeName::new("ground").unwrap(),
            point: [0.0, 0.0, -0.05],
            normal: [0.0, 0.0, 1.0],
        })
        .unwrap();
    // Add a pole and a wire far from both arms, so that the cell path is exercised.
    cfg.clearance
        .cell_capsules
        .push(CellCapsule {
            name: ShapeName::new("pole").unwrap(),
            a: [3.0, 0.5, 0.0],
            b: [3.0, 0.5, 2.0],
            radius: 0.05,
        })
        .unwrap();
    cfg.clearance
        .cell_half_spaces
        .push(CellHalfSpace {
            name: ShapeName::new("wall").unwrap(),
            point: [-3.0, 0.0, 0.0],
            normal: [1.0, 0.0, 0.0],
        })
        .unwrap();
    cfg.validate().unwrap();
    cfg
}

#[test]
fn far_from_contact_the_commands_pass_bit_for_bit() {
    let cfg = far_apart_config();
    let mut mon = ClearanceMonitor::new(&cfg);
    let mut rng = Rng(0x5EED_0008);
    let mut checked = 0;
    let mut active_untouched = 0;
    for _ in 0..20_000 {
        // Upper arms above the table (random full-range poses are mostly in it).
        let mut qc = random_q(&mut rng);
        let mut qg = random_q(&mut rng);
        qc[1] = rng.range(-2.6, -0.5);
        qg[1] = rng.range(-2.6, -0.5);
        let fc = dh_frames(&cfg.arms.camera, &qc);
        let fg = dh_frames(&cfg.arms.grasp, &qg);
        let qd_c0: [f64; 6] = core::array::from_fn(|_| rng.range(-1.0, 1.0));
        let qd_g0: [f64; 6] = core::array::from_fn(|_| rng.range(-1.0, 1.0));
        let (mut qd_c, mut qd_g) = (qd_c0, qd_g0);
        let rep = mon.apply_frames(&fc, &fg, &mut qd_c, &mut qd_g);
        let m = measure(&cfg.clearance, &fc, &fg);
        assert_eq!(m.min(), rep.min());
        if rep.min().distance >= cfg.clearance.clearance_influence {
            checked += 1;
            assert_eq!(rep.active, 0);
            assert!(!rep.damped && !rep.stop);
            assert_eq!(qd_c.map(f64::to_bits), qd_c0.map(f64::to_bits));
            assert_eq!(qd_g.map(f64::to_bits), qd_g0.map(f64::to_bits));
        } else if rep.violated == 0 {
            active_untouched += 1;
            assert!(!rep.damped);
            assert_eq!(qd_c.map(f64::to_bits), qd_c0.map(f64::to_bits));
            assert_eq!(qd_g.map(f64::to_bits), qd_g0.map(f64::to_bits));
        } else {
            assert!(rep.damped);
        }
    }
    assert!(checked > 2000, "only {checked} far poses");
    assert!(
        active_untouched > 100,
        "only {active_untouched} near, not violated"
    );
}

#[test]
fn the_constraint_row_predicts_the_rate_of_the_distance() {
    // For pairs within d_i, ḋ from the row equals the finite difference of the distance along
    // random joint velocities (both arms), away from ties of the closest pair.
    let cfg = paper();
    let mut rng = Rng(0x5EED_0009);
    let mut tested = 0;
    let dt = 1e-6;
    while tested < 300 {
        let qc = random_q(&mut rng);
        let qg = random_q(&mut rng);
        let fc = dh_frames(&cfg.arms.camera, &qc);
        let fg = dh_frames(&cfg.arms.grasp, &qg);
        let rep = measure(&cfg.clearance, &fc, &fg);
        let c = rep.min_arm;
        if !(c.distance > 0.0 && c.distance < 0.3) {
            continue;
        }
        let (ShapeId::Arm(_, la), ShapeId::Arm(_, lb)) = (c.a, c.b) else {
            unreachable!()
        };
        let qdc: [f64; 6] = core::array::from_fn(|_| rng.range(-1.0, 1.0));
        let qdg: [f64; 6] = core::array::from_fn(|_| rng.range(-1.0, 1.0));
        let caps_c = arm_capsules(&fc, &cfg.clearance, Arm::Camera);
        let caps_g = arm_capsules(&fg, &cfg.clearance, Arm::Grasp);
        let r = capsule_capsule(&caps_c[la.index()], &caps_g[lb.index()]);
        let n = r.normal.unwrap();
        let ra = normal_row(&fc, la.moved_by(), &r.axis_a, &n);
        let rb = normal_row(&fg, lb.moved_by(), &r.axis_b, &n);
        let pred: f64 = (0..6).map(|k| ra[k] * qdc[k] - rb[k] * qdg[k]).sum();
        let step = |sgn: f64| {
            let qc2: [f64; 6] = core::array::from_fn(|k| qc[k] + sgn * dt * qdc[k]);
            let qg2: [f64; 6] = core::array::from_fn(|k| qg[k] + sgn * dt * qdg[k]);
            let a = arm_capsules(
                &dh_frames(&cfg.arms.camera, &qc2),
                &cfg.clearance,
                Arm::Camera,
            );
            let b = arm_capsules(
                &dh_frames(&cfg.arms.grasp, &qg2),
                &cfg.clearance,
                Arm::Grasp,
            );
            capsule_capsule(&a[la.index()], &b[lb.index()]).distance
        };
        let fd = (step(1.0) - step(-1.0)) / (2.0 * dt);
        assert!(
            (fd - pred).abs() < 1e-4 * (1.0 + pred.abs()),
            "{fd} vs {pred}"
        );
        tested += 1;
    }
}

/// Joint velocities that drive the tool at `v` [m/s] (damped least squares on J_v, scaled into
/// `qd_max`): the test's "straight at each other" command.
fn drive(f: &ArmFrames, v: &Vec3, qd_max: &[f64; 6]) -> [f64; 6] {
    let p = f.tool.translation.vector;
    let mut j = nalgebra::Matrix3x6::<f64>::zeros();
    for k in 0..6 {
        let c = f.axes[k].cross(&(p - f.origins[k]));
        j.set_column(k, &c);
    }
    let jj = j * j.transpose() + Matrix3::identity() * 0.01;
    let w = jj.try_inverse().unwrap() * v;
    let qd = j.transpose() * w;
    let mut s: f64 = 1.0;
    for k in 0..6 {
        if qd[k].abs() > qd_max[k] {
            s = s.min(qd_max[k] / qd[k].abs());
        }
    }
    core::array::from_fn(|k| qd[k] * s)
}

fn min_all(cfg: &Config, qc: &[f64; 6], qg: &[f64; 6]) -> f64 {
    measure(
        &cfg.clearance,
        &dh_frames(&cfg.arms.camera, qc),
        &dh_frames(&cfg.arms.grasp, qg),
    )
    .min()
    .distance
}

#[test]
fn closed_loop_arms_driven_at_each_other_never_pass_clearance_stop() {
    let cfg = paper();
    let d_s = cfg.clearance.clearance_stop;
    let dt = cfg.joint_space.dt;
    let qd_max = cfg.joint_space.qd_max;
    let mut mon = ClearanceMonitor::new(&cfg);
    let mut rng = Rng(0x5EED_000A);
    let mut runs = 0;
    let mut undamped_hits = 0;
    let mut worst = f64::INFINITY;
    let mut attempts = 0;
    while runs < 24 {
        // Start: camera arm reaching towards +y, grasping arm towards −y, both elbows up,
        // randomised; apart by more than d_i.
        let qc0 = [
            core::f64::consts::FRAC_PI_2 + rng.range(-0.6, 0.6),
            rng.range(-2.2, -1.0),
            rng.range(0.5, 2.0),
            rng.range(-2.5, -0.5),
            rng.range(-2.0, 2.0),
            rng.range(-1.0, 1.0),
        ];
        let qg0 = [
            -core::f64::consts::FRAC_PI_2 + rng.range(-0.6, 0.6),
            rng.range(-2.2, -1.0),
            rng.range(0.5, 2.0),
            rng.range(-2.5, -0.5),
            rng.range(-2.0, 2.0),
            rng.range(-1.0, 1.0),
        ];
        attempts += 1;
        assert!(attempts < 100_000, "no start poses found");
        let start = measure(
            &cfg.clearance,
            &dh_frames(&cfg.arms.camera, &qc0),
            &dh_frames(&cfg.arms.grasp, &qg0),
        );
        if start.min_arm.distance < cfg.clearance.clearance_influence + 0.05
            || start.min().distance < d_s + 0.02
        {
            continue;
        }
        runs += 1;
        let speed = rng.range(0.4, 1.0);
        for damped in [false, true] {
            let (mut qc, mut qg) = (qc0, qg0);
            let mut lowest = f64::INFINITY;
            for _ in 0..1000 {
                let fc = dh_frames(&cfg.arms.camera, &qc);
                let fg = dh_frames(&cfg.arms.grasp, &qg);
                let pc = fc.tool.translation.vector;
                let pg = fg.tool.translation.vector;
                let u = (pg - pc).normalize();
                let mut qdc = drive(&fc, &(u * speed), &qd_max);
                let mut qdg = drive(&fg, &(-u * speed), &qd_max);
                if damped {
                    let rep = mon.apply_frames(&fc, &fg, &mut qdc, &mut qdg);
                    assert!(qdc.iter().chain(qdg.iter()).all(|v| v.is_finite()));
                    for k in 0..6 {
                        assert!(qdc[k].abs() <= qd_max[k] * (1.0 + 1e-12));
                        assert!(qdg[k].abs() <= qd_max[k] * (1.0 + 1e-12));
                    }
                    assert!(!rep.stop || rep.min().distance < d_s);
                }
                for k in 0..6 {
                    qc[k] += qdc[k] * dt;
                    qg[k] += qdg[k] * dt;
                }
                lowest = lowest.min(min_all(&cfg, &qc, &qg));
            }
            if damped {
                worst = worst.min(lowest);
                assert!(lowest >= d_s, "run {runs}: closest {lowest} < d_s = {d_s}");
            } else if lowest < d_s {
                undamped_hits += 1;
            }
        }
    }
    std::println!("closest damped approach {worst} m, undamped collisions {undamped_hits}/{runs}");
    // Not vacuous: without the damper most of these runs collide.
    assert!(
        undamped_hits * 2 >= runs,
        "only {undamped_hits} of {runs} undamped runs collide"
    );
}

#[test]
fn closer_than_clearance_stop_is_a_stop_and_no_pair_approaches() {
    let cfg = paper();
    let mut mon = ClearanceMonitor::new(&cfg);
    let mut rng = Rng(0x5EED_000B);
    let mut seen = 0;
    while seen < 200 {
        let qc = random_q(&mut rng);
        let qg = random_q(&mut rng);
        let fc = dh_frames(&cfg.arms.camera, &qc);
        let fg = dh_frames(&cfg.arms.grasp, &qg);
        let mut qdc: [f64; 6] = core::array::from_fn(|_| rng.range(-1.0, 1.0));
        let mut qdg: [f64; 6] = core::array::from_fn(|_| rng.range(-1.0, 1.0));
        let rep = mon.apply_frames(&fc, &fg, &mut qdc, &mut qdg);
        if rep.min().distance >= cfg.clearance.clearance_stop {
            assert!(!rep.stop);
            continue;
        }
        assert!(rep.stop);
        seen += 1;
        // The damped command: the closest pair does not approach (ḋ ≥ 0 up to rounding), when
        // it has a direction.
        let c = rep.min();
        if let (ShapeId::Arm(Arm::Camera, la), ShapeId::Arm(Arm::Grasp, lb)) = (c.a, c.b) {
            if c.distance > -0.1 {
                let caps_c = arm_capsules(&fc, &cfg.clearance, Arm::Camera);
                let caps_g = arm_capsules(&fg, &cfg.clearance, Arm::Grasp);
                let r = capsule_capsule(&caps_c[la.index()], &caps_g[lb.index()]);
                if let Some(n) = r.normal {
                    let ra = normal_row(&fc, la.moved_by(), &r.axis_a, &n);
                    let rb = normal_row(&fg, lb.moved_by(), &r.axis_b, &n);
                    let rate: f64 = (0..6).map(|k| ra[k] * qdc[k] - rb[k] * qdg[k]).sum();
                    assert!(rate >= -1e-9, "closest pair still approaches at {rate}");
                }
            }
        }
    }
}

#[test]
fn report_names_and_witnesses_agree_with_the_capsules() {
    let cfg = far_apart_config();
    let mut rng = Rng(0x5EED_000C);
    for _ in 0..2000 {
        let fc = dh_frames(&cfg.arms.camera, &random_q(&mut rng));
        let fg = dh_frames(&cfg.arms.grasp, &random_q(&mut rng));
        let rep = measure(&cfg.clearance, &fc, &fg);
        let c = rep.min_arm;
        if c.distance > 0.0 {
            assert!(((c.witness_a - c.witness_b).norm() - c.distance).abs() < 1e-12);
            let caps_c = arm_capsules(&fc, &cfg.clearance, Arm::Camera);
            let (ShapeId::Arm(Arm::Camera, la), ShapeId::Arm(Arm::Grasp, _)) = (c.a, c.b) else {
                panic!("{c:?}")
            };
            let cap = caps_c[la.index()];
            let on = segment_closest(&c.witness_a, &c.witness_a, &cap.a, &cap.b).distance;
            assert!((on - cap.radius).abs() < 1e-12, "witness on the surface");
        }
        assert!(rep.min_cell.distance.is_finite());
        assert_eq!(c.a.owner(), "camera");
        assert_eq!(c.b.owner(), "grasp");
        assert!(!c.a.name(&cfg.clearance).is_empty());
    }
    assert_eq!(ShapeId::CellCapsule(0).name(&cfg.clearance), "pole");
    assert_eq!(ShapeId::CellHalfSpace(0).name(&cfg.clearance), "ground");
    assert_eq!(ShapeId::CellHalfSpace(1).name(&cfg.clearance), "wall");
    assert_eq!(ShapeId::CellHalfSpace(2).name(&cfg.clearance), "?");
}

#[test]
fn frames_from_the_core_kinematics_equal_the_test_dh_chain() {
    let mut cfg = paper();
    cfg.arms.grasp.base.rpy = [0.1, -0.2, 0.7];
    cfg.arms.grasp.tool.rpy = [0.3, 0.0, -0.4];
    let mut rng = Rng(0x5EED_000D);
    for mount in [cfg.arms.camera, cfg.arms.grasp] {
        let kin = ArmKinematics::new(&mount);
        for _ in 0..500 {
            let q = random_q(&mut rng);
            let a = ArmFrames::of(&kin, &q);
            let b = dh_frames(&mount, &q);
            for k in 0..7 {
                assert!((a.origins[k] - b.origins[k]).norm() < 1e-12);
            }
            for k in 0..6 {
                assert!((a.axes[k] - b.axes[k]).norm() < 1e-12);
            }
            assert!((a.tool.translation.vector - b.tool.translation.vector).norm() < 1e-12);
            assert!((a.tool.rotation.matrix() - b.tool.rotation.matrix()).amax() < 1e-12);
        }
    }
}

#[test]
fn the_shoulder_is_not_checked_against_the_table_it_stands_on() {
    let cfg = paper();
    let mut rng = Rng(0x5EED_000E);
    for _ in 0..2000 {
        let fc = dh_frames(&cfg.arms.camera, &random_q(&mut rng));
        let fg = dh_frames(&cfg.arms.grasp, &random_q(&mut rng));
        let rep = measure(&cfg.clearance, &fc, &fg);
        let c = rep.min_cell;
        assert!(
            !matches!(c.a, ShapeId::Arm(_, Link::Base | Link::Shoulder)),
            "{c:?}"
        );
    }
    // A tilted base: joint 1 now changes the shoulder's height, so it is checked.
    let mut tilted = paper();
    tilted.arms.camera.base.rpy = [0.3, 0.0, 0.0];
    tilted.arms.camera.base.p = [0.0, 0.0, 0.05];
    let mut found = false;
    for _ in 0..2000 {
        let fc = dh_frames(&tilted.arms.camera, &random_q(&mut rng));
        let fg = dh_frames(&tilted.arms.grasp, &[0.0, -1.5, 1.5, 0.0, 0.0, 0.0]);
        let rep = measure(&tilted.clearance, &fc, &fg);
        found |= matches!(rep.min_cell.a, ShapeId::Arm(Arm::Camera, Link::Shoulder));
    }
    assert!(found);
}

fn with(from: &str, to: &str) -> Result<Config, crate::config::ConfigError> {
    assert!(PAPER.contains(from), "fixture lacks {from}");
    Config::from_json(PAPER.replacen(from, to, 1).as_bytes())
}

#[test]
fn the_clearance_section_parses_cell_shapes_and_names_bad_values() {
    let c = paper();
    assert_eq!(c.clearance.clearance_influence, 0.10);
    assert_eq!(c.clearance.clearance_stop, 0.02);
    assert_eq!(c.clearance.cell_half_spaces.len(), 1);
    assert!(c.clearance.cell_capsules.is_empty());
    let caps = r#""cell_capsules": [["pole", [0.5, 0.5, 0.0], [0.5, 0.5, 2.0], 0.04], ["wire_1", [0.3, -1, 1.2], [0.3, 2, 1.2], 0.003]]"#;
    let c = with(r#""cell_capsules": []"#, caps).unwrap();
    let list = c.clearance.cell_capsules.as_slice();
    assert_eq!(list.len(), 2);
    assert_eq!(list[0].name.as_str(), "pole");
    assert_eq!(list[1].b, [0.3, 2.0, 1.2]);
    assert_eq!(list[1].radius, 0.003);
    // Too many shapes, wrong arity, a long name: parse errors, never a panic.
    let many: std::string::String = (0..13)
        .map(|i| std::format!(r#"["w{i}", [0,0,0], [0,0,1], 0.01]"#))
        .collect::<Vec<_>>()
        .join(",");
    assert!(with(
        r#""cell_capsules": []"#,
        &std::format!(r#""cell_capsules": [{many}]"#)
    )
    .is_err());
    assert!(with(
        r#""cell_capsules": []"#,
        r#""cell_capsules": [["p", [0,0,0], [0,0,1]]]"#
    )
    .is_err());
    assert!(with(
        r#""cell_capsules": []"#,
        r#""cell_capsules": [["p", [0,0,0], [0,0,1], 0.1, 2]]"#
    )
    .is_err());
    assert!(with(
        r#""cell_capsules": []"#,
        r#""cell_capsules": [["a_name_of_seventeen", [0,0,0], [0,0,1], 0.1]]"#
    )
    .is_err());
    // Rules, each naming its field.
    let rule = |from: &str, to: &str| std::format!("{}", with(from, to).unwrap_err());
    assert_eq!(
        rule(r#""clearance_stop": 0.02"#, r#""clearance_stop": 0.2"#),
        "clearance.clearance_influence must be > clearance.clearance_stop"
    );
    assert_eq!(
        rule(r#""xi": 0.2"#, r#""xi": 0"#),
        "clearance.xi must be > 0"
    );
    assert_eq!(
        rule(
            r#""wrist_2": { "radius": 0.05"#,
            r#""wrist_2": { "radius": -0.05"#
        ),
        "clearance.links.wrist_2.radius must be > 0"
    );
    assert!(
        rule(r#"[0.0, 0.0, 1.0]]]"#, r#"[0.0, 0.0, 0.0]]]"#).contains("normal must be non-zero")
    );
    assert!(rule(
        r#""cell_capsules": []"#,
        r#""cell_capsules": [["ground", [0,0,0], [0,0,1], 0.1]]"#
    )
    .contains("names must be distinct"));
    assert!(rule(
        r#""cell_capsules": []"#,
        r#""cell_capsules": [["", [0,0,0], [0,0,1], 0.1]]"#
    )
    .contains("non-empty"));
    // Unknown and missing keys of the section are named.
    assert!(std::format!(
        "{}",
        with(r#""xi": 0.2"#, r#""xi": 0.2, "zeta": 1"#).unwrap_err()
    )
    .contains("unknown field `clearance.zeta`"));
    assert!(std::format!(
        "{}",
        with(r#", "offset": [0.0, 0.138] }"#, r#" }"#).unwrap_err()
    )
    .contains("missing field `clearance.links.shoulder.offset`"));
}
