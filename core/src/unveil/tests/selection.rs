//! The best-first pair selection of `PairIndex::build` against the enumeration of every pair
//! (the oracle): the same set in the same order, ties included, the same status, exactness
//! radius and (when nothing is cut) candidate count, on adversarial, lab-like and seeded
//! random frames.

use super::*;
use std::format;

/// The oracle: every pair's slack ([`reach_slack`]), those ≤ margin + SLACK_EPS sorted by the
/// total order (slack, j, k), the first PAIR_CAP of them, and how many qualified.
fn brute_pairs(
    p_c: Vec3,
    stem: &[Vec3],
    obs: &[Vec3],
    p: &UnveilParams,
    margin: f64,
) -> (Vec<(f64, usize, usize)>, usize) {
    let reach = p.d_a + p.d_o;
    let mut all: Vec<(f64, usize, usize)> = Vec::new();
    for (j, &p_s) in stem.iter().enumerate() {
        for (k, &p_o) in obs.iter().enumerate() {
            let sl = reach_slack(p_o, p_c, p_s, reach);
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

/// Builds `ix` and checks it against the oracle; returns how many pairs qualified.
fn check(
    ix: &mut PairIndex,
    p_c: Vec3,
    stem: &[Vec3],
    obs: &[Vec3],
    margin: f64,
    what: &str,
) -> usize {
    let p = PAPER;
    let st = ix.build(p_c, stem, obs, &p, margin);
    let (want, n) = brute_pairs(p_c, stem, obs, &p, margin);
    let got: Vec<(f64, usize, usize)> = ix.pairs().collect();
    // Bit-identical slacks, same pivots and obstacles, same order.
    let bits = |v: &[(f64, usize, usize)]| -> Vec<(u64, usize, usize)> {
        v.iter().map(|&(s, j, k)| (s.to_bits(), j, k)).collect()
    };
    assert_eq!(bits(&got), bits(&want), "{what}: {n} qualified");
    if n > PAIR_CAP {
        assert_eq!(st, BuildStatus::Truncated, "{what}");
        assert!(ix.candidates() > PAIR_CAP as u64, "{what}");
        assert!(ix.candidates() <= n as u64, "{what}");
        let max_kept = want.last().map_or(0.0, |x| x.0);
        assert_eq!(
            ix.exact_radius().to_bits(),
            (max_kept - SLACK_EPS).min(margin).to_bits(),
            "{what}"
        );
    } else if !stem.is_empty() {
        assert_eq!(st, BuildStatus::Complete, "{what}");
        if !obs.is_empty() && ix.counts().1 > 0 {
            assert_eq!(ix.candidates(), n as u64, "{what}");
        }
    }
    n
}

/// A scaled copy of the benchmark's adversarial frame: `n_s` pivots along a 7 cm stem 0.35 m in
/// front of the camera (±2 mm across), every obstacle within d_a of the ray to a random pivot,
/// in the last 6 cm before it.
fn adversarial(rng: &mut Rng, n_s: usize, n_o: usize) -> (Vec3, Vec<Vec3>, Vec<Vec3>) {
    let p_c = Vec3::new(0.1, -0.2, 0.6);
    let bottom = p_c + Vec3::new(0.0, 0.35, -0.035);
    let stem: Vec<Vec3> = (0..n_s)
        .map(|i| {
            let s = i as f64 / (n_s.max(2) - 1) as f64;
            bottom + Vec3::new(rng.range(-0.002, 0.002), 0.0, 0.07 * s)
        })
        .collect();
    let top = bottom + Vec3::new(0.0, 0.0, 0.07);
    let mut obs = Vec::new();
    while obs.len() < n_o {
        let p_s = stem[(rng.next_u64() % n_s as u64) as usize];
        let ray = p_s - p_c;
        let lam = 1.0 - rng.range(0.05, 0.95) * 0.06 / ray.norm();
        let q = p_c + ray * lam + rng.unit() * (PAPER.d_a * rng.f());
        if (q - top).norm() <= 0.06 {
            obs.push(q);
        }
    }
    (p_c, stem, obs)
}

#[test]
fn selection_equals_the_enumeration_on_adversarial_frames() {
    big_stack(|| {
        let mut rng = Rng(0xBA55_0101);
        let mut ix = Box::new(PairIndex::new());
        let mut truncated = 0;
        for (case, (n_s, n_o)) in [(512, 6000), (64, 3000), (300, 800), (2048, 400)]
            .into_iter()
            .enumerate()
        {
            let (p_c, stem, obs) = adversarial(&mut rng, n_s, n_o);
            for margin in [0.002, 0.02] {
                let n = check(&mut ix, p_c, &stem, &obs, margin, &format!("case {case}"));
                if n > PAIR_CAP {
                    truncated += 1;
                }
            }
        }
        assert!(truncated >= 4, "{truncated}");
    });
}

#[test]
fn selection_equals_the_enumeration_on_lab_like_frames() {
    big_stack(|| {
        let mut rng = Rng(0xBA55_0102);
        let mut ix = Box::new(PairIndex::new());
        for case in 0..6 {
            let s = scene_frac(&mut rng, 191, 3594, 0.05, 0.02);
            let margin = [0.005, 0.02, 0.05][case % 3];
            check(
                &mut ix,
                s.p_c,
                &s.stem,
                &s.obs,
                margin,
                &format!("lab {case}"),
            );
        }
    });
}

/// Many seeds: random sizes, spreads and margins; duplicated pivots and obstacles (exact ties of
/// the slack broken by (j, k)), a pivot at the camera, non-finite points.
#[test]
fn selection_equals_the_enumeration_on_seeded_random_frames() {
    big_stack(|| {
        let mut ix = Box::new(PairIndex::new());
        let mut over = 0;
        for seed in 0..300u64 {
            let mut rng = Rng(0x5E1E_C700 + seed);
            let n_s = 1 + (rng.next_u64() % 120) as usize;
            let n_o = (rng.next_u64() % 1500) as usize;
            let near = rng.range(0.001, 0.08);
            let frac = rng.f();
            let mut s = scene_frac(&mut rng, n_s, n_o, near, frac);
            match seed % 6 {
                0 => {
                    // Duplicated obstacles and pivots: equal slacks.
                    let o = s.obs.clone();
                    s.obs.extend(o.iter().take(200));
                    let st = s.stem.clone();
                    s.stem.extend(st.iter().take(20));
                }
                1 if !s.obs.is_empty() => {
                    // One obstacle everywhere (every slack of a pivot tied).
                    let q = s.obs[0];
                    for o in s.obs.iter_mut().step_by(3) {
                        *o = q;
                    }
                }
                2 => {
                    s.stem.push(s.p_c);
                    s.obs.push(Vec3::new(f64::NAN, 0.0, 0.0));
                    s.stem.push(Vec3::new(0.0, f64::NAN, 0.0));
                }
                3 => {
                    // Obstacles on a sphere around the camera: many near-equal bounds.
                    let r = rng.range(0.1, 0.5);
                    for o in s.obs.iter_mut() {
                        *o = s.p_c + rng.unit() * r;
                    }
                }
                _ => {}
            }
            let margin = [0.0, 0.003, 0.02, 0.1][(seed % 4) as usize];
            let n = check(
                &mut ix,
                s.p_c,
                &s.stem,
                &s.obs,
                margin,
                &format!("seed {seed}"),
            );
            if n > PAIR_CAP {
                over += 1;
            }
        }
        assert!(over >= 3, "{over}");
    });
}

#[test]
fn morton_order_is_a_stable_permutation() {
    let mut rng = Rng(0xBA55_0103);
    for n in [0usize, 1, 2, 7, 1000] {
        let mut pts: Vec<Vec3> = (0..n).map(|_| rng.vec(1.0)).collect();
        if n > 3 {
            pts[1] = pts[0];
            pts[2] = Vec3::new(f64::NAN, 0.0, 0.0);
        }
        let (mut perm, mut tmp, mut keys) = (vec![0u32; n], vec![0u32; n], vec![0u32; n]);
        select::morton_order(&pts, &mut perm, &mut tmp, &mut keys);
        let mut seen = perm.clone();
        seen.sort();
        assert_eq!(seen, (0..n as u32).collect::<Vec<_>>());
        // Sorted by key, ties in index order.
        for w in perm.windows(2) {
            let (a, b) = (w[0] as usize, w[1] as usize);
            assert!(keys[a] < keys[b] || (keys[a] == keys[b] && a < b), "{n}");
        }
    }
}
