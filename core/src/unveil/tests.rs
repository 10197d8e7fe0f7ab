use super::*;
use crate::reach::tests::Rng;
use std::boxed::Box;
use std::vec;
use std::vec::Vec;

const PAPER: UnveilParams = UnveilParams {
    d_a: 0.01,
    d_o: 0.001,
    k_c: 0.00025,
    barrier_floor: 1e-5,
};

/// The index is ≈ 3 MB: run on a thread with room for it (test threads have 2 MB stacks).
fn big_stack<F: FnOnce() + Send + 'static>(f: F) {
    std::thread::Builder::new()
        .stack_size(64 << 20)
        .spawn(f)
        .unwrap()
        .join()
        .unwrap();
}

fn finite6(v: &Vector6<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

#[test]
fn barrier_is_zero_iff_r_hat_at_least_d_a() {
    let mut rng = Rng(0xBA55_0001);
    let (d_a, floor) = (PAPER.d_a, PAPER.barrier_floor);
    let mut edge = vec![
        d_a,
        f64::from_bits(d_a.to_bits() - 1),
        f64::from_bits(d_a.to_bits() + 1),
        d_a * (1.0 - 1e-12),
        0.0,
        -d_a,
        floor,
        f64::MAX,
        -f64::MAX,
    ];
    for _ in 0..20_000 {
        edge.push(rng.range(-2.0 * d_a, 2.0 * d_a));
    }
    for r in edge {
        let s = barrier_gain(r, d_a, floor);
        let v = barrier_potential(r, d_a, floor);
        assert!(s.is_finite() && v.is_finite(), "r̂ = {r}");
        assert_eq!(s == 0.0, r >= d_a, "gain at r̂ = {r:e}: {s:e}");
        assert_eq!(v == 0.0, r >= d_a, "potential at r̂ = {r:e}: {v:e}");
        assert!(s >= 0.0 && v >= 0.0);
    }
}

#[test]
fn barrier_grows_without_bound_yet_is_finite_under_the_floor() {
    let d_a = 0.01;
    // Strictly decreasing on (floor, d_a): sample a log grid.
    let floor = 1e-5;
    let mut prev = f64::INFINITY;
    for i in 0..2000 {
        let r = floor * libm::pow(d_a / floor, i as f64 / 2000.0);
        let s = barrier_gain(r, d_a, floor);
        assert!(s < prev, "not decreasing at r̂ = {r}");
        prev = s;
    }
    // Without bound as r̂ → 0: with smaller floors the gain at the floor keeps growing, like
    // ~ ln(1/r̂)/r̂.
    let mut prev = 0.0;
    for e in 3..14 {
        let f = d_a * libm::pow(10.0, -(e as f64));
        let s = barrier_gain(f, d_a, f);
        assert!(s.is_finite() && s > 10.0 * prev, "floor {f}: {s}");
        assert!(s > 1.0 / f, "floor {f}: {s}");
        prev = s;
    }
    // Under the floor: constant, the floor's value (finite, also at r̂ ≤ 0 and r̂ = −∞).
    let at = barrier_gain(floor, d_a, floor);
    for r in [floor * 0.5, 0.0, -0.001, -1.0, f64::NEG_INFINITY] {
        assert_eq!(barrier_gain(r, d_a, floor), at);
        assert_eq!(
            barrier_potential(r, d_a, floor),
            barrier_potential(floor, d_a, floor)
        );
    }
    // NaN r̂ is treated as "not < d_a": zero, never NaN.
    assert_eq!(barrier_gain(f64::NAN, d_a, floor), 0.0);
}

#[test]
fn u_is_minus_the_gradient_of_v_and_continuous_in_p_hat() {
    let mut rng = Rng(0xBA55_0002);
    let p = PAPER;
    for _ in 0..5000 {
        let p_o = rng.vec(1.0);
        let dir = rng.unit();
        // r̂ in (2·floor, 1.2 d_a): both sides of the influence boundary.
        let r_hat = rng.range(2.0 * p.barrier_floor, 1.2 * p.d_a);
        let ph = p_o + dir * (r_hat + p.d_o);
        let ray = rng.unit();
        let u = u_jk(ph, p_o, ray, &p);
        assert!(u.iter().all(|x| x.is_finite()));
        // Finite-difference gradient of V(r̂(p̂)).
        let v_at = |q: Vec3| barrier_potential((q - p_o).norm() - p.d_o, p.d_a, p.barrier_floor);
        let h = 1e-3 * r_hat.min((p.d_a - r_hat).abs().max(1e-7));
        let mut grad = Vec3::zeros();
        for i in 0..3 {
            let mut e = Vec3::zeros();
            e[i] = h;
            grad[i] = (v_at(ph + e) - v_at(ph - e)) / (2.0 * h);
        }
        let tol = 1e-4 * u.norm().max(grad.norm()) + 1e-9;
        assert!((u + grad).norm() <= tol, "u {u:?} vs −∇V {:?}", -grad);
        // Continuity: a tiny move of p̂ changes u by a tiny relative amount.
        let d = rng.unit() * (1e-10 * r_hat);
        let u2 = u_jk(ph + d, p_o, ray, &p);
        assert!((u2 - u).norm() <= 1e-6 * u.norm() + 1e-9);
    }
    // Continuous across r̂ = d_a: the gain goes to zero there.
    let s = barrier_gain(p.d_a * (1.0 - 1e-9), p.d_a, p.barrier_floor);
    assert!(s > 0.0 && s < 1e-12, "{s}");
    // p̂ = p_o: a finite push ⟂ the ray, never NaN.
    let ray = Vec3::new(0.3, -0.2, 1.0);
    let u = u_jk(Vec3::new(1.0, 2.0, 3.0), Vec3::new(1.0, 2.0, 3.0), ray, &p);
    assert!(u.iter().all(|x| x.is_finite()) && u.norm() > 0.0);
    assert!(u.dot(&ray).abs() < 1e-9 * u.norm());
}

#[test]
fn p_hat_is_the_nearest_point_of_the_segment() {
    let mut rng = Rng(0xBA55_0003);
    for _ in 0..5000 {
        let p_c = rng.vec(1.0);
        let p_s = rng.vec(1.0);
        let p_o = rng.vec(1.0);
        let (ph, t) = p_hat(p_c, p_s, p_o);
        let l = (p_s - p_c).norm();
        if t <= 0.0 {
            assert_eq!(ph, p_c);
        } else if t >= l {
            assert_eq!(ph, p_s);
        }
        let d = point_segment_distance(p_o, p_c, p_s);
        assert!(((ph - p_o).norm() - d).abs() < 1e-12);
        // No sampled segment point is nearer.
        for i in 0..=50 {
            let q = p_c + (p_s - p_c) * (i as f64 / 50.0);
            assert!((q - p_o).norm() >= d - 1e-12);
        }
    }
    // Zero-length ray.
    let a = Vec3::new(0.1, 0.2, 0.3);
    assert_eq!(p_hat(a, a, Vec3::zeros()), (a, 0.0));
}

/// A seeded scene: a camera, pivots on a "stem" 0.15–0.6 m away, and obstacles of which many
/// lie near the camera → pivot rays (so that many pairs contribute).
struct Scene {
    p_c: Vec3,
    stem: Vec<Vec3>,
    obs: Vec<Vec3>,
}

fn scene(rng: &mut Rng, n_s: usize, n_o: usize, near: f64) -> Scene {
    scene_frac(rng, n_s, n_o, near, 0.7)
}

fn scene_frac(rng: &mut Rng, n_s: usize, n_o: usize, near: f64, frac: f64) -> Scene {
    let p_c = rng.vec(0.5);
    let base = p_c + rng.unit() * rng.range(0.15, 0.6);
    let axis = rng.unit();
    let stem: Vec<Vec3> = (0..n_s)
        .map(|_| base + axis * rng.range(0.0, 0.07) + rng.vec(0.003))
        .collect();
    let obs: Vec<Vec3> = (0..n_o)
        .map(|_| {
            if rng.f() < frac && !stem.is_empty() {
                let p_s = stem[(rng.next_u64() % stem.len() as u64) as usize];
                let lam = rng.range(-0.1, 1.1);
                p_c + (p_s - p_c) * lam + rng.unit() * rng.range(0.0, near)
            } else {
                base + rng.vec(0.4)
            }
        })
        .collect();
    Scene { p_c, stem, obs }
}

/// Σ‖term‖ over all pairs: the scale for "equal up to summation order".
fn abs_scale(p_c: Vec3, s: &Scene, p: &UnveilParams) -> f64 {
    let mut a = 0.0;
    for &p_s in &s.stem {
        for &p_o in &s.obs {
            a += pair_term(p_c, p_s, p_o, p).norm() * p.k_c;
        }
    }
    a
}

#[test]
fn linear_part_of_each_v_cu_term_is_orthogonal_to_the_ray() {
    let mut rng = Rng(0xBA55_0004);
    let p = PAPER;
    let mut nonzero = 0;
    for _ in 0..300 {
        let s = scene(&mut rng, 8, 60, 0.012);
        for &p_s in &s.stem {
            let mut omega_sj = Vec3::zeros();
            for &p_o in &s.obs {
                let t = pair_term(s.p_c, p_s, p_o, &p);
                let lin = Vec3::new(t[0], t[1], t[2]);
                let ray = p_s - s.p_c;
                assert!(lin.dot(&ray).abs() <= 1e-12 * lin.norm() * ray.norm());
                omega_sj += Vec3::new(t[3], t[4], t[5]);
                if lin != Vec3::zeros() {
                    nonzero += 1;
                }
            }
            // And of the per-pivot term of eq. (12).
            let lin = (p_s - s.p_c).cross(&omega_sj);
            assert!(lin.dot(&(p_s - s.p_c)).abs() <= 1e-12 * lin.norm() * (p_s - s.p_c).norm());
        }
    }
    assert!(nonzero > 1000, "too few contributing pairs: {nonzero}");
}

#[test]
fn omega_only_on_the_open_interval() {
    let p = PAPER;
    let p_c = Vec3::zeros();
    let p_s = Vec3::new(0.0, 0.0, 0.4);
    // An obstacle beside the camera (t ≤ 0) and one beyond the pivot (t ≥ ‖p̄_cs‖): zero even
    // though r̂ < d_a.
    for p_o in [
        Vec3::new(0.003, 0.0, -0.001),
        Vec3::new(0.003, 0.0, 0.0),
        Vec3::new(0.003, 0.0, 0.4),
        Vec3::new(0.003, 0.0, 0.41),
    ] {
        assert_eq!(omega_jk(p_c, p_s, p_o, &p).0, Vec3::zeros(), "{p_o:?}");
    }
    let w = omega_jk(p_c, p_s, Vec3::new(0.003, 0.0, 0.2), &p).0;
    assert!(w.norm() > 0.0);
    // The push rotates the ray away from the obstacle: p̂ moves along −x.
    let v_at_camera = (p_s - p_c).cross(&w);
    assert!(v_at_camera.x < 0.0, "{v_at_camera:?}");
    // A pivot at the camera gives nothing.
    assert_eq!(
        omega_jk(p_c, p_c, Vec3::new(0.0, 0.0, 0.1), &p).0,
        Vec3::zeros()
    );
}

#[test]
fn culled_unveiling_equals_brute_force_on_random_scenes() {
    big_stack(|| {
        let mut rng = Rng(0xBA55_0005);
        let mut ix = Box::new(PairIndex::new());
        let p = PAPER;
        let margin = 0.02;
        let mut contributing = 0;
        for case in 0..2000 {
            let n_s = (rng.next_u64() % 12) as usize;
            let n_o = (rng.next_u64() % 300) as usize;
            let s = scene(&mut rng, n_s, n_o, 0.04);
            let st = ix.build(s.p_c, &s.stem, &s.obs, &p, margin);
            assert_eq!(st, BuildStatus::Complete, "case {case}");
            for m in 0..4 {
                let dp = if m == 0 {
                    Vec3::zeros()
                } else {
                    rng.unit() * (margin * rng.f())
                };
                let p_c = s.p_c + dp;
                let e = ix.v_cu(p_c);
                let b = v_cu_brute(p_c, &s.stem, &s.obs, &p);
                let scale = abs_scale(p_c, &s, &p);
                assert_eq!(e.status, UnveilStatus::Exact);
                assert!(
                    (e.v_cu - b).norm() <= 1e-9 * scale + 1e-300,
                    "case {case}: culled {:?} vs brute {b:?} (scale {scale})",
                    e.v_cu
                );
                if b != Vector6::zeros() {
                    contributing += 1;
                }
            }
            // Beyond the margin it says so.
            if !(s.stem.is_empty() || s.obs.is_empty()) {
                let e = ix.v_cu(s.p_c + rng.unit() * (margin * 1.01));
                assert_eq!(e.status, UnveilStatus::OutOfMargin);
            }
        }
        assert!(
            contributing > 3000,
            "too few contributing cases: {contributing}"
        );
    });
}

#[test]
fn culled_unveiling_equals_brute_force_on_lab_sized_frames() {
    big_stack(|| {
        let mut rng = Rng(0xBA55_0006);
        let mut ix = Box::new(PairIndex::new());
        let p = PAPER;
        for margin in [0.005, 0.02] {
            for case in 0..3 {
                let s = scene_frac(&mut rng, 191, 3594, 0.05, 0.02);
                let st = ix.build(s.p_c, &s.stem, &s.obs, &p, margin);
                std::eprintln!(
                    "margin {margin}: {} pairs of {} ({} candidates, exact within {} m)",
                    ix.len(),
                    191 * 3594,
                    ix.candidates(),
                    ix.exact_radius()
                );
                // 5 mm fits the pair capacity; 20 mm may be truncated (then exact within
                // the reported radius, which must still cover a few mm).
                let radius = match st {
                    BuildStatus::Complete => margin,
                    BuildStatus::Truncated if margin > 0.005 => ix.exact_radius(),
                    other => panic!("margin {margin}: {other:?}"),
                };
                assert!(radius > 0.002, "{radius}");
                for m in 0..3 {
                    let p_c = s.p_c + rng.unit() * (radius * m as f64 / 2.0 * (1.0 - 1e-9));
                    let e = ix.v_cu(p_c);
                    let b = v_cu_brute(p_c, &s.stem, &s.obs, &p);
                    let scale = abs_scale(p_c, &s, &p);
                    assert_eq!(e.status, UnveilStatus::Exact);
                    assert!(b != Vector6::zeros());
                    assert!(
                        (e.v_cu - b).norm() <= 1e-9 * scale,
                        "margin {margin} case {case}: {:?} vs {b:?}",
                        e.v_cu
                    );
                    assert!(e.evaluated as usize <= ix.len());
                }
            }
        }
    });
}

#[test]
fn index_keeps_exactly_the_pairs_within_the_margin_sorted_by_slack() {
    big_stack(|| {
        let mut rng = Rng(0xBA55_0007);
        let mut ix = Box::new(PairIndex::new());
        let p = PAPER;
        let margin = 0.01;
        let reach = p.d_a + p.d_o;
        for _ in 0..200 {
            let s = scene(&mut rng, 10, 200, 0.05);
            ix.build(s.p_c, &s.stem, &s.obs, &p, margin);
            let mut expect: Vec<(usize, usize)> = Vec::new();
            for (j, &p_s) in s.stem.iter().enumerate() {
                for (k, &p_o) in s.obs.iter().enumerate() {
                    if reach_slack(p_o, s.p_c, p_s, reach) <= margin {
                        expect.push((j, k));
                    }
                }
            }
            let mut got: Vec<(usize, usize)> = ix.pairs().map(|(_, j, k)| (j, k)).collect();
            let slacks: Vec<f64> = ix.pairs().map(|(sl, _, _)| sl).collect();
            assert!(slacks.windows(2).all(|w| w[0] <= w[1]), "not sorted");
            got.sort();
            expect.sort();
            assert_eq!(got, expect);
        }
    });
}

/// The candidate buffer's cuts (PAIR_BUF, threshold) keep exactly the PAIR_CAP smallest
/// (slack, pivot, obstacle) of every candidate, ties included (duplicated obstacles give equal
/// slacks): against a brute-force total-order sort, for candidate counts below the capacity,
/// between capacity and buffer, and several buffers long.
#[test]
fn buffer_cuts_keep_exactly_the_smallest_pairs_in_total_order() {
    big_stack(|| {
        let mut rng = Rng(0xBA55_0010);
        let mut ix = Box::new(PairIndex::new());
        let p = PAPER;
        let margin = 0.02;
        let p_c = Vec3::zeros();
        let mut counts = Vec::new();
        // Candidate counts ≈ 2,100, 44,000, 240,000 and 10,000 (for PAIR_CAP = 8,192).
        for (n_s, n_o, dup) in [(40, 150, 1), (260, 520, 1), (640, 1150, 1), (100, 100, 4)] {
            let stem: Vec<Vec3> = (0..n_s)
                .map(|_| Vec3::new(0.0, 0.0, 0.5) + rng.vec(0.003))
                .collect();
            let base: Vec<Vec3> = (0..n_o)
                .map(|_| {
                    let a = rng.range(0.0, core::f64::consts::TAU);
                    let rad = 0.05 * libm::sqrt(rng.f());
                    Vec3::new(rad * libm::cos(a), rad * libm::sin(a), rng.range(0.03, 0.2))
                })
                .collect();
            let obs: Vec<Vec3> = base
                .iter()
                .flat_map(|o| core::iter::repeat_n(*o, dup))
                .collect();
            ix.build(p_c, &stem, &obs, &p, margin);
            let (all, n) = brute_kept(p_c, &stem, &obs, &p, margin);
            // Exact until the buffer's first cut; beyond PAIR_CAP after it.
            if n <= PAIR_BUF {
                assert_eq!(ix.candidates(), n as u64, "{n_s}x{n_o}x{dup}");
            } else {
                assert!(ix.candidates() > PAIR_CAP as u64, "{n_s}x{n_o}x{dup}");
            }
            counts.push(n);
            let kept: Vec<(f64, usize, usize)> = ix.pairs().collect();
            assert_eq!(
                kept,
                all,
                "{n_s}x{n_o}x{dup}: {} candidates",
                ix.candidates()
            );
        }
        // The cases span every regime of the buffer.
        assert!(counts.iter().any(|&c| c < PAIR_CAP), "{counts:?}");
        assert!(
            counts.iter().any(|&c| c > PAIR_CAP && c <= PAIR_BUF),
            "{counts:?}"
        );
        assert!(counts.iter().any(|&c| c > 2 * PAIR_BUF), "{counts:?}");
    });
}

#[test]
fn truncation_keeps_the_smallest_slack_pairs_and_says_so() {
    big_stack(|| {
        let mut rng = Rng(0xBA55_0008);
        let mut ix = Box::new(PairIndex::new());
        let p = PAPER;
        let margin = 0.02;
        // PAIR_CAP / 25 pivots × 400 obstacles in the camera's half of every ray: 16 × PAIR_CAP
        // pairs.
        let p_c = Vec3::zeros();
        let stem: Vec<Vec3> = (0..PAIR_CAP / 25)
            .map(|_| Vec3::new(0.0, 0.0, 0.5) + rng.vec(0.002))
            .collect();
        // Radial offsets up to 60 mm: about 1/30 of the pairs have negative slack, so the
        // PAIR_CAP smallest include every pair that contributes at the capture position,
        // while about a sixth (≈ 2.6 × PAIR_CAP) are candidates.
        let obs: Vec<Vec3> = (0..400)
            .map(|_| {
                let a = rng.range(0.0, core::f64::consts::TAU);
                let rad = 0.06 * libm::sqrt(rng.f());
                Vec3::new(rad * libm::cos(a), rad * libm::sin(a), rng.range(0.03, 0.2))
            })
            .collect();
        let st = ix.build(p_c, &stem, &obs, &p, margin);
        assert_eq!(st, BuildStatus::Truncated);
        assert_eq!(ix.len(), PAIR_CAP);
        assert!(ix.candidates() > PAIR_CAP as u64);
        let mut all: Vec<f64> = Vec::new();
        for &p_s in &stem {
            for &p_o in &obs {
                let sl = reach_slack(p_o, p_c, p_s, p.d_a + p.d_o);
                if sl <= margin {
                    all.push(sl);
                }
            }
        }
        all.sort_by(|a, b| a.total_cmp(b));
        let kept: Vec<f64> = ix.pairs().map(|(s, _, _)| s).collect();
        assert_eq!(kept, all[..PAIR_CAP].to_vec());
        let r = ix.exact_radius();
        assert!(r > 0.0 && r < margin, "{r}");
        // Exact inside the exactness radius; flagged beyond it.
        let e = ix.v_cu(p_c);
        assert_eq!(e.status, UnveilStatus::Exact);
        let b = v_cu_brute(p_c, &stem, &obs, &p);
        let scale = abs_scale(
            p_c,
            &Scene {
                p_c,
                stem: stem.clone(),
                obs: obs.clone(),
            },
            &p,
        );
        assert!((e.v_cu - b).norm() <= 1e-9 * scale);
        let e = ix.v_cu(p_c + Vec3::new(r + 1e-6, 0.0, 0.0));
        assert_eq!(e.status, UnveilStatus::Truncated);
        // Deterministic: the same frame gives the same bits.
        let first: Vec<(u64, usize, usize)> =
            ix.pairs().map(|(s, j, k)| (s.to_bits(), j, k)).collect();
        let v1 = ix.v_cu(p_c + Vec3::new(0.001, 0.0, 0.0)).v_cu;
        ix.build(p_c, &stem, &obs, &p, margin);
        let again: Vec<(u64, usize, usize)> =
            ix.pairs().map(|(s, j, k)| (s.to_bits(), j, k)).collect();
        assert_eq!(first, again);
        let v2 = ix.v_cu(p_c + Vec3::new(0.001, 0.0, 0.0)).v_cu;
        assert_eq!(v1.map(f64::to_bits), v2.map(f64::to_bits));
    });
}

#[test]
fn degenerate_and_absurd_inputs_never_give_nan() {
    big_stack(|| {
        let mut ix = Box::new(PairIndex::new());
        let p = PAPER;
        assert_eq!(ix.v_cu(Vec3::zeros()).status, UnveilStatus::NotBuilt);
        let p_c = Vec3::new(0.1, 0.2, 0.3);
        // Pivot at the camera, obstacle at the camera, obstacle on the ray, duplicates.
        let stem = [
            p_c,
            p_c + Vec3::new(0.0, 0.0, 0.3),
            p_c + Vec3::new(0.0, 0.0, 0.3),
        ];
        let obs = [
            p_c,
            p_c + Vec3::new(0.0, 0.0, 0.15),
            p_c + Vec3::new(0.0, 0.0, 0.3),
            p_c + Vec3::new(0.0, 0.0, 0.3 - 1e-15),
        ];
        let b = v_cu_brute(p_c, &stem, &obs, &p);
        assert!(finite6(&b) && b.norm() > 0.0);
        ix.build(p_c, &stem, &obs, &p, 0.02);
        let e = ix.v_cu(p_c);
        assert!(finite6(&e.v_cu));
        assert_eq!(e.status, UnveilStatus::Exact);
        // Huge coordinates: finite output or a NonFinite status with zero, never NaN.
        let huge = [
            Vec3::new(1e300, -1e300, 1e300),
            Vec3::new(-1e300, 1e300, 0.0),
        ];
        let (v, _) = v_cu_brute_checked(Vec3::zeros(), &huge, &huge, &p);
        assert!(finite6(&v));
        let st = ix.build(Vec3::zeros(), &huge, &huge, &p, 0.02);
        let e = ix.v_cu(Vec3::zeros());
        assert!(finite6(&e.v_cu), "{st:?} {e:?}");
        let e = ix.v_cu(Vec3::new(f64::NAN, 0.0, 0.0));
        assert!(finite6(&e.v_cu));
        // No pivots: V_cu = 0 and exact wherever the camera is.
        ix.build(p_c, &[], &obs, &p, 0.02);
        let e = ix.v_cu(p_c + Vec3::new(5.0, 0.0, 0.0));
        assert_eq!((e.v_cu, e.status), (Vector6::zeros(), UnveilStatus::Exact));
        // Too many pivots is refused, not truncated silently.
        let many = vec![p_c; STEM_CAP + 1];
        assert_eq!(ix.build(p_c, &many, &obs, &p, 0.02), BuildStatus::BadInput);
        assert_eq!(ix.v_cu(p_c).status, UnveilStatus::NotBuilt);
    });
}

#[test]
fn params_are_validated() {
    assert!(UnveilParams::new_checked(0.01, 0.001, 0.00025, 1e-5).is_ok());
    assert_eq!(
        UnveilParams::new_checked(0.0, 0.001, 0.1, 1e-5),
        Err(UnveilParamsError::DA)
    );
    assert_eq!(
        UnveilParams::new_checked(0.01, -1.0, 0.1, 1e-5),
        Err(UnveilParamsError::DO)
    );
    assert_eq!(
        UnveilParams::new_checked(0.01, 0.001, f64::NAN, 1e-5),
        Err(UnveilParamsError::KC)
    );
    assert_eq!(
        UnveilParams::new_checked(0.01, 0.001, 0.1, 0.01),
        Err(UnveilParamsError::Floor)
    );
}

#[test]
fn unveil_filter_is_a_first_order_low_pass() {
    let mut f = UnveilFilter::new();
    let x = Vector6::new(1.0, -1.0, 0.5, 0.1, 0.2, -0.3);
    for _ in 0..50 {
        f.update(&x, 0.002, 0.1);
    }
    let expect = x * (1.0 - libm::exp(-1.0));
    assert!((f.value() - expect).norm() < 1e-12);
    let before = f.value();
    f.update(&Vector6::repeat(f64::INFINITY), 0.002, 0.1);
    assert_eq!(f.value(), before);
    f.reset();
    assert_eq!(f.value(), Vector6::zeros());
}

/// Closed loop with unveiling: V_c = V_cr + filtered V_cu (eq. 4) from the pair index, rebuilt
/// at camera rate (every 16 cycles ≈ 30 FPS at 2 ms) and whenever it reports that the camera
/// left its margin, as a controller does. From 20 seeded start poses the point-model camera
/// reaches the ROI and comes to rest; every V_cu it used was exact. It ends centered (θ < 1°)
/// unless a leaf stays within d_a of a ray, where the law's own equilibrium holds the camera off
/// center (V_cr's rotation balanced by V_cu's): then V_cu ≠ 0 at rest, and θ stays below 5°.
#[test]
fn closed_loop_camera_with_unveiling_enters_roi_and_centers() {
    use crate::reach::tests::{integrate_rotation, Rng as R};
    use crate::reach::{v_cr, RoiFilter};
    big_stack(|| {
        let mut rng = R(0xBA55_0009);
        let mut ix = Box::new(PairIndex::new());
        let p = PAPER;
        let (r, dt, margin) = (0.35, 0.002, 0.02);
        let mut rebuilds_out_of_margin = 0;
        let mut active = 0;
        let mut centered = 0;
        for case in 0..20 {
            let p_r0 = Vec3::new(0.5, 0.0, 1.0);
            // A 7 cm stem hanging from p_r0 and a few leaves around it.
            let stem: Vec<Vec3> = (0..8)
                .map(|i| p_r0 + Vec3::new(0.0, 0.0, -0.01 * i as f64))
                .collect();
            let obs: Vec<Vec3> = (0..40)
                .map(|_| p_r0 + rng.unit() * rng.range(0.03, 0.08))
                .collect();
            let mut roi = RoiFilter::new(p_r0 + rng.vec(0.05));
            let mut filt = UnveilFilter::new();
            let mut p_c = p_r0 + rng.unit() * rng.range(0.4, 1.0);
            let mut r_c = rng.rotation();
            let mut theta = 0.0;
            let mut v_last = Vector6::zeros();
            let mut v_cu_last = Vector6::zeros();
            for k in 0..20_000 {
                if k % 16 == 0 {
                    ix.build(p_c, &stem, &obs, &p, margin);
                }
                let mut e = ix.v_cu(p_c);
                if e.status == UnveilStatus::OutOfMargin {
                    rebuilds_out_of_margin += 1;
                    ix.build(p_c, &stem, &obs, &p, margin);
                    e = ix.v_cu(p_c);
                }
                assert_eq!(e.status, UnveilStatus::Exact);
                if e.v_cu != Vector6::zeros() {
                    active += 1;
                }
                let v_cu = filt.update(&e.v_cu, dt, 0.1);
                let p_r = roi.update(p_r0, dt, 0.5);
                let (v, th) = v_cr(p_c, &r_c, p_r, r, 1.0, 1.0);
                theta = th;
                let v = v + v_cu;
                assert!(v.iter().all(|x| x.is_finite()));
                v_last = v;
                v_cu_last = v_cu;
                p_c += Vec3::new(v[0], v[1], v[2]) * dt;
                r_c = integrate_rotation(&r_c, Vec3::new(v[3], v[4], v[5]), dt);
            }
            let d = (p_r0 - p_c).norm();
            assert!(d <= 1.05 * r, "case {case}: distance {d}");
            std::eprintln!(
                "case {case}: θ = {theta:.4} rad, ‖V_c‖ = {:.2e}, ‖V_cu‖ = {:.2e}",
                v_last.norm(),
                v_cu_last.norm()
            );
            if theta < 1f64.to_radians() {
                centered += 1;
            } else {
                assert!(
                    v_cu_last.norm() > 0.0,
                    "case {case}: off center without cause"
                );
                assert!(theta < 5f64.to_radians(), "case {case}: θ = {theta}");
            }
        }
        std::eprintln!(
            "centered {centered}/20, out-of-margin rebuilds: {rebuilds_out_of_margin}, \
             cycles with V_cu ≠ 0: {active}"
        );
        assert!(centered >= 10, "only {centered}/20 centered");
        assert!(active > 0, "the scene never exercised unveiling");
    });
}

#[test]
fn build_for_uses_the_camera_arm_configuration() {
    big_stack(|| {
        let cfg =
            crate::config::Config::from_json(include_bytes!("../../../fixtures/config/paper.json"))
                .unwrap();
        let mut rng = Rng(0xBA55_000A);
        let s = scene(&mut rng, 10, 200, 0.03);
        let mut a = Box::new(PairIndex::new());
        let mut b = Box::new(PairIndex::new());
        let p = UnveilParams::from_config(&cfg.camera_arm).unwrap();
        a.build(s.p_c, &s.stem, &s.obs, &p, cfg.camera_arm.unveil_margin);
        b.build_for(s.p_c, &s.stem, &s.obs, &cfg.camera_arm);
        assert_eq!(b.margin(), cfg.camera_arm.unveil_margin);
        let x = a.v_cu(s.p_c).v_cu.map(f64::to_bits);
        assert_eq!(x, b.v_cu(s.p_c).v_cu.map(f64::to_bits));
        let mut bad = cfg.camera_arm;
        bad.barrier_floor = 1.0;
        assert_eq!(
            b.build_for(s.p_c, &s.stem, &s.obs, &bad),
            BuildStatus::BadInput
        );
        assert_eq!(b.v_cu(s.p_c).status, UnveilStatus::NotBuilt);
    });
}

/// The reference form of one pair's term, from [`omega_jk`] (eqs. 7, 9, 10 step by step).
fn pair_term_reference(p_c: Vec3, p_s: Vec3, p_o: Vec3, p: &UnveilParams) -> Vector6<f64> {
    let (w, p_cs) = omega_jk(p_c, p_s, p_o, p);
    let v = p_cs.cross(&w);
    Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z)
}

#[test]
fn folded_pair_term_equals_the_step_by_step_form() {
    let mut rng = Rng(0xBA55_000A);
    let p = PAPER;
    let mut nonzero = 0;
    for case in 0..200_000 {
        let p_c = rng.vec(0.5);
        let p_s = p_c + rng.unit() * rng.range(0.0, 0.7);
        let lam = rng.range(-0.1, 1.1);
        let near = if case % 4 == 0 { 1e-6 } else { 0.015 };
        let p_o = p_c + (p_s - p_c) * lam + rng.unit() * rng.range(0.0, near);
        let a = pair_term(p_c, p_s, p_o, &p);
        let b = pair_term_reference(p_c, p_s, p_o, &p);
        assert!(finite6(&a));
        assert_eq!(a == Vector6::zeros(), b == Vector6::zeros(), "case {case}");
        // The two forms round differently (the cycle's p̂ − p_o, ln and 1/√ are its own), so
        // they agree to the problem's condition: p̂ − p_o is a difference of points of size
        // L ≈ ‖p_c‖ + ‖p̄_cs‖, with an error of ≈ ε L in any rounded evaluation, i.e.
        // ε L / ‖p̂ − p_o‖ relative in the direction and, the gain being ∝ (d_a − r̂)³ at the
        // edge, 3 ε L / (d_a − r̂) relative in the gain; and the step-by-step form's
        // ‖p̂ − p_s‖², 2 ε L / ‖p̂ − p_s‖ relative (the folded form has 1 − q without
        // cancellation); on top of 1e-12 for the folding.
        let (ph, _) = p_hat(p_c, p_s, p_o);
        let dist = (ph - p_o).norm();
        let edge = p.d_a - (dist - p.d_o).max(p.barrier_floor);
        let cond = (p_c.norm() + (p_s - p_c).norm() + 1e-3)
            * (1.0 / dist + 3.0 / edge + 2.0 / (ph - p_s).norm());
        assert!(
            a == b || (a - b).norm() <= (1e-12 + 64.0 * f64::EPSILON * cond) * b.norm(),
            "case {case}: {a:?} vs {b:?}"
        );
        if b != Vector6::zeros() {
            nonzero += 1;
        }
    }
    assert!(nonzero > 50_000, "{nonzero}");
    // Degenerate: p̂ = p_o (fallback direction), pivot at the camera, obstacle at the pivot.
    let p_c = Vec3::new(0.1, 0.2, 0.3);
    let p_s = p_c + Vec3::new(0.0, 0.0, 0.3);
    for p_o in [p_c + Vec3::new(0.0, 0.0, 0.15), p_c, p_s] {
        for p_s in [p_s, p_c] {
            let a = pair_term(p_c, p_s, p_o, &p);
            let b = pair_term_reference(p_c, p_s, p_o, &p);
            assert!((a - b).norm() <= 1e-12 * b.norm(), "{a:?} vs {b:?}");
        }
    }
}

#[test]
fn pivot_groups_keep_exactly_the_pairs_within_the_margin() {
    // Many pivots (several groups and sub-groups), curved and scattered stems, pivots tied
    // along the sort axis, a non-finite pivot: the kept set is the brute-force set.
    big_stack(|| {
        let mut rng = Rng(0xBA55_000B);
        let mut ix = Box::new(PairIndex::new());
        let p = PAPER;
        let reach = p.d_a + p.d_o;
        for case in 0..60 {
            let margin = [0.005, 0.02, 0.03][case % 3];
            let n_s = [GROUP + 1, 8 * GROUP + 3, 300][(case / 3) % 3];
            let n_o = (15_000 / n_s).min(1500);
            let mut s = scene_frac(&mut rng, n_s, n_o, 0.05, 0.3);
            match case % 4 {
                // A curved stem.
                0 => {
                    let (b, a) = (s.stem[0], rng.unit());
                    for (i, q) in s.stem.iter_mut().enumerate() {
                        let u = i as f64 / n_s as f64;
                        *q = b + a * (0.1 * u) + Vec3::new(0.0, 0.05 * u * u, 0.0);
                    }
                }
                // Scattered pivots (wide groups).
                1 => {
                    for q in s.stem.iter_mut() {
                        *q += rng.vec(0.1);
                    }
                }
                // Ties: every pivot at the same coordinate along x.
                2 => {
                    let x = s.stem[0].x;
                    for q in s.stem.iter_mut() {
                        q.x = x;
                    }
                }
                _ => s.stem[n_s / 2] = Vec3::new(f64::NAN, 0.0, 0.0),
            }
            // Odd cases walk the grid instead of scanning the survivors.
            let scan = if case % 2 == 1 { 0 } else { GROUP_SCAN };
            ix.build_scan(s.p_c, &s.stem, &s.obs, &p, margin, scan);
            let mut expect: Vec<(usize, usize)> = Vec::new();
            for (j, &p_s) in s.stem.iter().enumerate() {
                for (k, &p_o) in s.obs.iter().enumerate() {
                    if reach_slack(p_o, s.p_c, p_s, reach) <= margin + SLACK_EPS {
                        expect.push((j, k));
                    }
                }
            }
            assert!(expect.len() < PAIR_CAP, "case {case}");
            let mut got: Vec<(usize, usize)> = ix.pairs().map(|(_, j, k)| (j, k)).collect();
            got.sort();
            assert_eq!(got, expect, "case {case}");
            assert_eq!(ix.status(), BuildStatus::Complete);
            if case % 4 != 3 {
                let e = ix.v_cu(s.p_c + rng.unit() * (margin * 0.9));
                assert_eq!(e.status, UnveilStatus::Exact);
            }
        }
    });
}

#[test]
fn bucket_sort_of_pairs_equals_a_total_order_sort() {
    big_stack(|| {
        let mut rng = Rng(0xBA55_000C);
        let mut pairs = Box::new([Pair::ZERO; PAIR_BUF]);
        let mut next = Box::new([0u32; SORT_BUCKETS]);
        let mut end = Box::new([0u32; SORT_BUCKETS]);
        let range = (-0.011, 0.02 + 2.0 * SLACK_EPS);
        for case in 0..40 {
            let len = match case % 4 {
                0 => PAIR_BUF,
                1 => (rng.next_u64() % 100) as usize,
                _ => (rng.next_u64() % PAIR_BUF as u64) as usize,
            };
            // Spread slacks, heavy ties (one value: a bucket far above INSERTION_MAX), the
            // range's ends.
            let mut v: Vec<Pair> = (0..len)
                .map(|_| Pair {
                    slack: match case % 3 {
                        0 => rng.range(range.0, range.1),
                        1 => 0.001 * (rng.next_u64() % 3) as f64,
                        _ => [range.0, range.1, 0.0][(rng.next_u64() % 3) as usize],
                    },
                    j: (rng.next_u64() % 50) as u32,
                    k: (rng.next_u64() % 5000) as u32,
                })
                .collect();
            for (d, s) in pairs.iter_mut().zip(&v) {
                *d = *s;
            }
            sort_pairs(&mut pairs, len, range, &mut next, &mut end);
            v.sort_by(|a, b| {
                a.slack
                    .total_cmp(&b.slack)
                    .then((a.j, a.k).cmp(&(b.j, b.k)))
            });
            assert_eq!(&pairs[..len], &v[..], "case {case}");
        }
    });
}

/// The cut keeps exactly the PAIR_CAP smallest by (slack, j, k), the largest of them last,
/// with spread slacks, heavy ties (a boundary bucket far above INSERTION_MAX) and one value.
#[test]
fn cut_of_the_buffer_keeps_the_smallest_pairs_and_returns_the_largest_kept() {
    big_stack(|| {
        let mut rng = Rng(0xBA55_0011);
        let mut pairs = Box::new([Pair::ZERO; PAIR_BUF]);
        let mut count = Box::new([0u32; SORT_BUCKETS]);
        let range = (-0.011, 0.02 + 2.0 * SLACK_EPS);
        for case in 0..12 {
            let len = PAIR_CAP + 1 + (rng.next_u64() % (PAIR_BUF - PAIR_CAP) as u64) as usize;
            let v: Vec<Pair> = (0..len)
                .map(|_| Pair {
                    slack: match case % 3 {
                        0 => rng.range(range.0, range.1),
                        1 => 0.001 * (rng.next_u64() % 3) as f64,
                        _ => 0.004,
                    },
                    j: (rng.next_u64() % 50) as u32,
                    k: (rng.next_u64() % 5000) as u32,
                })
                .collect();
            for (d, s) in pairs.iter_mut().zip(&v) {
                *d = *s;
            }
            let max = cut_pairs(&mut pairs, len, range, &mut count);
            let mut want = v.clone();
            want.sort_by(|a, b| {
                a.slack
                    .total_cmp(&b.slack)
                    .then((a.j, a.k).cmp(&(b.j, b.k)))
            });
            want.truncate(PAIR_CAP);
            assert_eq!(max, want.last().copied(), "case {case}");
            let mut got = pairs[..PAIR_CAP].to_vec();
            assert_eq!(got.last().copied(), max, "case {case}: largest not last");
            got.sort_by(|a, b| {
                a.slack
                    .total_cmp(&b.slack)
                    .then((a.j, a.k).cmp(&(b.j, b.k)))
            });
            assert_eq!(got, want, "case {case}");
        }
        assert_eq!(cut_pairs(&mut pairs, PAIR_CAP, range, &mut count), None);
    });
}

/// Δ* = min over λ ∈ [0, 1) of (f(λ) − reach)/(1 − λ), f(λ) = ‖p_o − (p_c + λ(p_s − p_c))‖:
/// the smallest camera displacement that brings p_o within reach of the segment, by a dense
/// grid over λ refined by golden-section search (the oracle of [`reach_slack`]).
fn reach_oracle(p_o: Vec3, p_c: Vec3, p_s: Vec3, reach: f64) -> (f64, f64) {
    let g = |lam: f64| ((p_o - (p_c + (p_s - p_c) * lam)).norm() - reach) / (1.0 - lam);
    let n = 4000;
    let mut best = (g(0.0), 0.0);
    for i in 1..n {
        let lam = i as f64 / n as f64;
        let v = g(lam);
        if v < best.0 {
            best = (v, lam);
        }
    }
    // Refine around the best grid point.
    let (mut a, mut b) = (
        (best.1 - 1.0 / n as f64).max(0.0),
        (best.1 + 1.0 / n as f64).min(1.0 - 1e-12),
    );
    for _ in 0..100 {
        let m1 = a + (b - a) * 0.382;
        let m2 = a + (b - a) * 0.618;
        if g(m1) < g(m2) {
            b = m2;
        } else {
            a = m1;
        }
    }
    let lam = 0.5 * (a + b);
    if g(lam) < best.0 {
        best = (g(lam), lam);
    }
    best
}

/// The slack of a pair is a valid bound (never above the true Δ*, so no contributing pair is
/// ever left out of a cycle's prefix), no looser than the plain distance bound, and much
/// tighter where the obstacle is near the pivot; and the worst displacement of that size
/// (each segment point pushed straight at p_o) does not bring the obstacle within reach.
#[test]
fn reach_slack_is_a_valid_and_tight_bound() {
    let mut rng = Rng(0xBA55_000C);
    let reach = PAPER.d_a + PAPER.d_o;
    let mut tighter = 0;
    for case in 0..20_000 {
        let p_c = rng.vec(0.5);
        let p_s = p_c + rng.unit() * rng.range(0.05, 0.7);
        let lam = match case % 5 {
            0 => rng.range(-0.2, 0.1),
            1 => rng.range(0.95, 1.2),
            _ => rng.range(0.0, 1.0),
        };
        let off = rng.range(0.0, 0.06);
        let p_o = p_c + (p_s - p_c) * lam + rng.unit() * off;
        let sl = reach_slack(p_o, p_c, p_s, reach);
        let plain = point_segment_distance(p_o, p_c, p_s) - reach;
        assert!(sl >= plain, "case {case}: {sl} < plain {plain}");
        if plain <= 0.0 {
            assert_eq!(sl, plain);
            continue;
        }
        let (truth, lam_w) = reach_oracle(p_o, p_c, p_s, reach);
        assert!(
            sl <= truth + 1e-12,
            "case {case}: slack {sl} above the true Δ* {truth} (λ {lam_w})"
        );
        if sl > 1.5 * plain {
            tighter += 1;
        }
        // The worst displacements of size just below the slack, at many λ: the point of the
        // segment at λ moves by (1 − λ) Δ straight towards p_o.
        let d = sl * (1.0 - 1e-9);
        for i in 0..50 {
            let l = i as f64 / 50.0;
            let q = p_c + (p_s - p_c) * l;
            let dir = (p_o - q).normalize();
            if !dir.iter().all(|x| x.is_finite()) {
                continue;
            }
            let p_c2 = p_c + dir * d;
            let dist = point_segment_distance(p_o, p_c2, p_s);
            assert!(
                dist >= reach - 1e-12,
                "case {case}: displaced by {d} at λ {l}, distance {dist} < reach"
            );
        }
    }
    assert!(tighter > 5000, "{tighter}");
}

/// Brute force of the build: every pair with slack ≤ margin (+ SLACK_EPS), sorted by the
/// total order (slack, j, k), cut to PAIR_CAP.
fn brute_kept(
    p_c: Vec3,
    stem: &[Vec3],
    obs: &[Vec3],
    p: &UnveilParams,
    margin: f64,
) -> (Vec<(f64, usize, usize)>, usize) {
    let mut all = Vec::new();
    for (j, &p_s) in stem.iter().enumerate() {
        for (k, &p_o) in obs.iter().enumerate() {
            let sl = reach_slack(p_o, p_c, p_s, p.d_a + p.d_o);
            if sl <= margin + SLACK_EPS {
                all.push((sl, j, k));
            }
        }
    }
    all.sort_by(|a, b| a.0.total_cmp(&b.0).then((a.1, a.2).cmp(&(b.1, b.2))));
    let n = all.len();
    all.truncate(PAIR_CAP);
    (all, n)
}

/// Frames with more survivors than [`GROUP_SCAN`] walk the view grid: crowded along every
/// ray (the bench's adversarial frame in small: truncating, two passes), spread around the
/// stem (complete, the groups' walks), with obstacles behind and beside the camera (the near
/// cell) and duplicated obstacles (ties): the kept pairs are the brute force's, in order.
#[test]
fn grid_walks_keep_exactly_the_brute_force_pairs() {
    big_stack(|| {
        let mut rng = Rng(0xBA55_0021);
        let mut ix = Box::new(PairIndex::new());
        let p = PAPER;
        let margin = 0.02;
        let p_c = Vec3::new(0.1, -0.2, 0.3);
        let mut truncated = 0;
        for case in 0..6 {
            let n_s = [120, 300, 64][case % 3];
            let centre = p_c + Vec3::new(0.0, 0.3, 0.0);
            let stem: Vec<Vec3> = (0..n_s)
                .map(|i| {
                    let s = i as f64 / n_s as f64 - 0.5;
                    centre + Vec3::new(rng.range(-0.002, 0.002), 0.0, 0.07 * s)
                })
                .collect();
            let mut obs: Vec<Vec3> = Vec::new();
            while obs.len() < GROUP_SCAN + 1500 {
                let q = match (case / 3, obs.len() % 10) {
                    // Behind or beside the camera, and very near it.
                    (_, 0) => p_c + rng.vec(0.03),
                    // Crowded: within d_a of a ray, in its last 6 cm.
                    (0, _) => {
                        let p_s = stem[(rng.next_u64() % n_s as u64) as usize];
                        let ray = p_s - p_c;
                        let lam = 1.0 - rng.range(0.05, 0.95) * 0.06 / ray.norm();
                        p_c + ray * lam + rng.unit() * (p.d_a * rng.f())
                    }
                    // Spread around the stem.
                    _ => centre + rng.vec(0.08),
                };
                obs.push(q);
                if obs.len().is_multiple_of(7) {
                    obs.push(q);
                }
            }
            let st = ix.build(p_c, &stem, &obs, &p, margin);
            let (expect, n) = brute_kept(p_c, &stem, &obs, &p, margin);
            let kept: Vec<(f64, usize, usize)> = ix.pairs().collect();
            assert_eq!(kept, expect, "case {case}: {n} qualifying");
            // The same frame with every group walking the grid.
            ix.build_scan(p_c, &stem, &obs, &p, margin, 0);
            let kept: Vec<(f64, usize, usize)> = ix.pairs().collect();
            assert_eq!(kept, expect, "case {case}: {n} qualifying");
            if n > PAIR_CAP {
                truncated += 1;
                assert_eq!(st, BuildStatus::Truncated, "case {case}");
                assert!(ix.candidates() > PAIR_CAP as u64);
            } else {
                assert_eq!(st, BuildStatus::Complete, "case {case}");
                assert_eq!(ix.candidates(), n as u64);
            }
        }
        assert!(truncated >= 2, "{truncated}");
    });
}

/// The tight group cull never refuses an obstacle that one of the group's pivots keeps: seeded
/// random groups (up to a quarter of the ray wide) and obstacles around the stem, behind it,
/// near the camera and on the rays, at every limit sign, against each pivot's reach_slack.
#[test]
fn trumpet_admits_every_obstacle_a_pivot_of_the_group_keeps() {
    let mut rng = Rng(0xBA55_0031);
    let reach = PAPER.d_a + PAPER.d_o;
    let (mut kept, mut refused) = (0u64, 0u64);
    for _ in 0..40_000 {
        let p_c = rng.vec(0.5);
        let l = rng.range(0.05, 0.6);
        let c = p_c + rng.unit() * l;
        let rho = l * [0.0, 0.002, 0.01, 0.05, 0.25][(rng.next_u64() % 5) as usize];
        let pivots: Vec<Vec3> = (0..GROUP)
            .map(|_| c + rng.unit() * (rho * rng.f()))
            .collect();
        let (c_g, rho_g) = {
            let m = pivots.iter().fold(Vec3::zeros(), |a, p| a + p) / GROUP as f64;
            let r = pivots.iter().map(|p| (p - m).norm()).fold(0.0, f64::max);
            (m, r)
        };
        let limit = rng.range(-0.5 * reach, 0.04);
        let tr = Trumpet::new(p_c, c_g, rho_g, reach, limit, SLACK_EPS, p_c.amax());
        for _ in 0..20 {
            let p_s = pivots[(rng.next_u64() % GROUP as u64) as usize];
            let o = match rng.next_u64() % 4 {
                0 => c + rng.vec(0.05),
                1 => p_c + (p_s - p_c) * rng.range(-0.1, 1.2) + rng.unit() * (0.04 * rng.f()),
                2 => p_c + rng.vec(0.05),
                _ => p_s + (p_s - p_c).normalize() * rng.range(0.0, 0.05) + rng.vec(0.02),
            };
            let keeps = pivots
                .iter()
                .any(|&q| reach_slack(o, p_c, q, reach) <= limit);
            if keeps {
                kept += 1;
                assert!(
                    tr.admits(o),
                    "refused a kept obstacle: {o:?} {p_c:?} {c_g:?} {rho_g} {limit}"
                );
            } else if !tr.admits(o) {
                refused += 1;
            }
        }
    }
    // Both sides are well populated (the cull is not the whole space, nor empty).
    assert!(
        kept > 20_000 && refused > 20_000,
        "{kept} kept, {refused} refused"
    );
}

/// Relative error of `a` against `b` (0 when both are equal, ∞ when only one is 0).
fn rel_err(a: f64, b: f64) -> f64 {
    if a == b {
        0.0
    } else {
        ((a - b) / b).abs()
    }
}

#[test]
fn ln_1m_matches_log1p_over_the_barriers_whole_range() {
    let mut rng = Rng(0xBA55_0010);
    let mut worst: f64 = 0.0;
    let mut worst_at = 0.0;
    let mut check = |x: f64, worst: &mut f64| {
        let x2 = x * x;
        let got = ln_1m(x2);
        let want = libm::log1p(-x2);
        let e = rel_err(got, want);
        assert!(
            got.is_finite() && e <= LN_1M_REL_ERR,
            "x² = {x2:e}: {got:e} vs {want:e}"
        );
        if e > *worst {
            *worst = e;
            worst_at = x2;
        }
    };
    // x = (d_a − r̂)/d_a ∈ (0, 1): uniform in x, dense towards x → 1 (r̂ at the floor, down to
    // a floor of 1e-16·d_a) and towards x → 0 (r̂ at d_a, x² down to 1e-300).
    for _ in 0..1_000_000 {
        check(rng.f(), &mut worst);
        check(1.0 - libm::pow(10.0, -rng.range(0.0, 15.9)), &mut worst);
        check(libm::pow(10.0, -rng.range(0.0, 150.0)), &mut worst);
    }
    // The boundaries of the range reduction, u = 1 − x² at √½·2ᵏ, and their neighbours.
    for k in 0..50 {
        let u = core::f64::consts::FRAC_1_SQRT_2 * libm::ldexp(1.0, -k);
        for d in -4i64..=4 {
            let u = f64::from_bits((u.to_bits() as i64 + d) as u64);
            check(libm::sqrt(1.0 - u), &mut worst);
        }
    }
    std::eprintln!("ln_1m: largest relative error {worst:e} (at x² = {worst_at:e})");
    assert_eq!(ln_1m(0.0), 0.0);
    assert_eq!(ln_1m(1e-300), -1e-300);
    assert_eq!(ln_1m(1.0), f64::NEG_INFINITY);
}

#[test]
fn rsqrt_iter_matches_the_library_sqrt() {
    let mut rng = Rng(0xBA55_0011);
    let (mut worst_r, mut worst_d): (f64, f64) = (0.0, 0.0);
    for i in 0..1_000_000 {
        let x = if i % 2 == 0 {
            libm::pow(10.0, rng.range(-300.0, 300.0))
        } else {
            // The squared distances the barrier sees: (d_a + d_o)² and below.
            libm::pow(10.0, rng.range(-24.0, -3.0))
        };
        let s = libm::sqrt(x);
        let y = rsqrt_iter(x);
        let (er, ed) = (rel_err(y, 1.0 / s), rel_err(x * y, s));
        assert!(
            er <= RSQRT_ITER_REL_ERR && ed <= RSQRT_ITER_REL_ERR,
            "x = {x:e}: {y:e}"
        );
        worst_r = worst_r.max(er);
        worst_d = worst_d.max(ed);
    }
    std::eprintln!("rsqrt_iter: largest relative error {worst_r:e}, of x·rsqrt(x) {worst_d:e}");
    // Zero and subnormal squared distances: a finite distance far below MIN_DIRECTION (the
    // fallback direction takes over).
    for x in [0.0, f64::from_bits(1), 1e-310, f64::MIN_POSITIVE / 2.0] {
        let d = x * rsqrt_iter(x);
        assert!((0.0..MIN_DIRECTION).contains(&d), "{x:e}: {d:e}");
    }
    // +∞ and NaN: never a finite distance (the pair does not contribute).
    assert!(!(f64::INFINITY * rsqrt_iter(f64::INFINITY)).is_finite());
    assert!(rsqrt_iter(f64::NAN).is_nan());
}

/// A pivot, obstacle pair for the vectorised-pass test: mostly near the ray, some exactly on
/// it (fallback), at the camera, at the pivot, beyond either end, and non-finite ones.
fn odd_pair(rng: &mut Rng, p_c: Vec3) -> (Vec3, Vec3) {
    let p_s = p_c + rng.unit() * rng.range(0.0, 0.7);
    let lam = rng.range(-0.1, 1.1);
    let on = p_c + (p_s - p_c) * lam;
    match rng.next_u64() % 16 {
        0 => (p_s, on),
        1 => (p_s, p_c),
        2 => (p_s, p_s),
        3 => (p_c, on),
        4 => (p_c + Vec3::new(1e-10, 0.0, 0.0), on),
        5 => (p_s, Vec3::new(f64::NAN, on.y, on.z)),
        6 => (Vec3::new(p_s.x, f64::INFINITY, p_s.z), on),
        7 => (p_s, on * 1e200),
        8 => (p_s, on + rng.unit() * 1e-13),
        _ => (p_s, on + rng.unit() * rng.range(0.0, 0.015)),
    }
}

#[test]
fn vectorised_pass_equals_the_scalar_reference_bit_for_bit() {
    big_stack(|| {
        let mut rng = Rng(0xBA55_0012);
        let mut ev = Box::new(eval::EvalPairs::new());
        let mut omega = Box::new([Vec3::zeros(); STEM_CAP]);
        let mut reference = vec![Vec3::zeros(); STEM_CAP];
        let (mut fallbacks, mut contributing) = (0, 0);
        for case in 0..300 {
            let p_c = rng.vec(0.5);
            let n_s = 1 + (rng.next_u64() % 40) as usize;
            let n_p = (rng.next_u64() % 600) as usize;
            let mut stem = Vec::new();
            let mut obs = Vec::new();
            let mut pairs = Vec::new();
            for k in 0..n_p {
                let j = (rng.next_u64() % n_s as u64) as usize;
                let (p_s, p_o) = odd_pair(&mut rng, p_c);
                if stem.len() <= j {
                    stem.resize(j + 1, p_s);
                }
                // Every pair of pivot j uses the pivot's one position.
                let p_s = stem[j];
                let p_o = if k % 7 == 0 {
                    p_c + (p_s - p_c) * 0.5
                } else {
                    p_o
                };
                obs.push(p_o);
                pairs.push(Pair {
                    slack: k as f64,
                    j: j as u32,
                    k: k as u32,
                });
            }
            ev.pack(&pairs, &stem, &obs);
            let n = (rng.next_u64() % (n_p as u64 + 1)) as usize;
            for w in omega.iter_mut() {
                *w = Vec3::zeros();
            }
            ev.omega_sums(n, p_c, &PAPER, &mut omega);
            for w in reference.iter_mut() {
                *w = Vec3::zeros();
            }
            for pair in pairs.iter().take(n) {
                let (p_s, p_o) = (stem[pair.j as usize], obs[pair.k as usize]);
                let l = eval::lane(
                    [p_o.x - p_s.x, p_o.y - p_s.y, p_o.z - p_s.z],
                    [p_s.x, p_s.y, p_s.z],
                    &eval::Consts::new(p_c, &PAPER),
                );
                fallbacks += l.fallback as usize;
                if let Some(w) = eval::pair_omega(p_c, p_s, p_o, &PAPER) {
                    assert!(w.iter().all(|x| x.is_finite()), "case {case}: {w:?}");
                    reference[pair.j as usize] += w;
                    contributing += 1;
                }
            }
            for (j, (a, b)) in omega.iter().zip(reference.iter()).enumerate() {
                let bits = |v: &Vec3| [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()];
                assert_eq!(bits(a), bits(b), "case {case} pivot {j}: {a:?} vs {b:?}");
            }
        }
        std::eprintln!(
            "{contributing} contributing pairs, {fallbacks} with the fallback direction"
        );
        assert!(fallbacks > 100, "{fallbacks}");
        assert!(contributing > 3_000, "{contributing}");
    });
}

/// [`PairIndex::v_cu`] step by step: the prefix by a linear scan of the kept pairs, each term
/// by the scalar [`eval::pair_omega`], ω_s_j in slack order, then eq. (12) over the pivots.
fn v_cu_scalar(
    ix: &PairIndex,
    p_c: Vec3,
    stem: &[Vec3],
    obstacles: &[Vec3],
    p: &UnveilParams,
) -> Vector6<f64> {
    let limit = (p_c - ix.p_c_capture()).norm() + SLACK_EPS;
    let mut omega = vec![Vec3::zeros(); stem.len()];
    for (slack, j, k) in ix.pairs() {
        if slack > limit {
            break;
        }
        if let Some(w) = eval::pair_omega(p_c, stem[j], obstacles[k], p) {
            omega[j] += w;
        }
    }
    let mut sum = Vector6::zeros();
    for (&p_s, w) in stem.iter().zip(&omega) {
        if *w != Vec3::zeros() {
            let v = (p_s - p_c).cross(w);
            sum += Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z);
        }
    }
    finish(sum * p.k_c).0
}

#[test]
fn v_cu_equals_its_scalar_reference_bit_for_bit() {
    big_stack(|| {
        let mut rng = Rng(0xBA55_0013);
        let mut ix = Box::new(PairIndex::new());
        let mut copy = Box::new(PairIndex::new());
        let p = PAPER;
        let mut nonzero = 0;
        for case in 0..400 {
            let n_s = (rng.next_u64() % 40) as usize;
            let n_o = (rng.next_u64() % 800) as usize;
            let s = scene(&mut rng, n_s, n_o, 0.03);
            ix.build(s.p_c, &s.stem, &s.obs, &p, 0.02);
            copy.copy_from(&ix);
            for m in 0..4 {
                let p_c = s.p_c + rng.unit() * (0.025 * m as f64 / 3.0);
                let e = ix.v_cu(p_c);
                let r = v_cu_scalar(&ix, p_c, &s.stem, &s.obs, &p);
                let bits = |v: &Vector6<f64>| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(
                    bits(&e.v_cu),
                    bits(&r),
                    "case {case}: {:?} vs {r:?}",
                    e.v_cu
                );
                assert_eq!(
                    copy.v_cu(p_c),
                    e,
                    "case {case}: the copy evaluates differently"
                );
                nonzero += (r != Vector6::zeros()) as usize;
            }
        }
        assert!(nonzero > 500, "{nonzero}");
    });
}
