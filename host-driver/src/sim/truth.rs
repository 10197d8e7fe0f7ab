//! The simulated world's truth and the judge's verdict (issue 14).
//!
//! Everything here reads the world (the true stem, the true gripper pose, the solids), never
//! the controller's measurements. The only things taken from the controller are its decisions:
//! whether it declared the pre-cut state, and the grasp target p_gd and direction n_c it chose
//! (the paper's projected error is defined against them). The acceptance band is the scene's
//! ([`Acceptance`]), not the controller's configuration.

use crate::report::summary::{Success, Truth};
use crate::sim::camera::{Geometry, Kind};
use crate::sim::scene::Acceptance;
use precut_core::Vec3;

/// Samples along the middle half of the stem for [`stem_free_radius`] (every 1/40 of its
/// length: 1.75 mm on the paper's 70 mm stem, finer than any solid of the scenes).
const FREE_RADIUS_SAMPLES: usize = 21;

/// Radius of the largest obstacle-free cylinder around the middle half of the stem given as
/// a polyline of `segments` (base → knee → bunch top) [m]: the smallest distance from a point
/// of the stem between 25 % and 75 % of its length to any solid of `geo` but the stem. The
/// ends are left out on purpose: the stem is attached to the branch at its base and carries
/// the bunch at its end, so both touch a solid by construction; the cutter cuts in between.
pub fn stem_free_radius(geo: &Geometry, segments: &[(Vec3, Vec3)]) -> f64 {
    let total: f64 = segments.iter().map(|(a, b)| (b - a).norm()).sum();
    if total.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
        return 0.0;
    }
    let mut best = f64::INFINITY;
    for k in 0..FREE_RADIUS_SAMPLES {
        let s = total * (0.25 + 0.5 * k as f64 / (FREE_RADIUS_SAMPLES - 1) as f64);
        if let Some(p) = point_at(segments, s) {
            best = best.min(geo.distance(&p, |kind| kind != Kind::Stem));
        }
    }
    best
}

/// The point at arc length `s` [m] along the polyline.
fn point_at(segments: &[(Vec3, Vec3)], mut s: f64) -> Option<Vec3> {
    for (a, b) in segments {
        let l = (b - a).norm();
        if s <= l && l > 0.0 {
            return Some(a + (b - a) * (s / l));
        }
        s -= l;
    }
    segments.last().map(|(_, b)| *b)
}

/// Angle between two vectors [rad] (atan2 of |a×b| and a·b).
pub fn angle(a: &Vec3, b: &Vec3) -> f64 {
    libm::atan2(a.cross(b).norm(), a.dot(b))
}

/// The paper's projected error ‖(I − n_c n_cᵀ)(p_g − p_gd)‖ with the true gripper position.
pub fn projected_error(p_g_true: Vec3, p_gd: Vec3, n_c: Vec3) -> f64 {
    let e = p_g_true - p_gd;
    (e - n_c * n_c.dot(&e)).norm()
}

/// The judge: `believed` (the controller declared pre-cut) and the truth within `band`, with
/// the desired force `f_d` [N] that the tension band is relative to. A check that cannot be
/// made (no grasp target) fails.
pub fn judge(believed: bool, truth: &Truth, band: &Acceptance, f_d: f64) -> Success {
    let mut out = Vec::new();
    if truth.tension_min_n < band.tension_min_factor * f_d {
        out.push(format!(
            "tension {:.2} N below {:.2} N during the hold",
            truth.tension_min_n,
            band.tension_min_factor * f_d
        ));
    }
    if truth.tension_max_n > band.tension_max_factor * f_d {
        out.push(format!(
            "tension {:.2} N above {:.2} N during the hold",
            truth.tension_max_n,
            band.tension_max_factor * f_d
        ));
    }
    if !matches!(
        truth.alignment_deg.partial_cmp(&band.alignment_max_deg),
        Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal)
    ) {
        out.push(format!(
            "alignment {:.2} deg above {:.2} deg",
            truth.alignment_deg, band.alignment_max_deg
        ));
    }
    match truth.position_error_m {
        Some(e) if e <= band.position_error_max_m => {}
        Some(e) => out.push(format!(
            "position error {:.1} mm above {:.1} mm",
            e * 1e3,
            band.position_error_max_m * 1e3
        )),
        None => out.push("no grasp target".into()),
    }
    if truth.torn {
        out.push("stem torn".into());
    }
    if !matches!(
        truth
            .stem_free_radius_m
            .partial_cmp(&band.stem_free_radius_min_m),
        Some(std::cmp::Ordering::Greater | std::cmp::Ordering::Equal)
    ) {
        out.push(format!(
            "free radius {:.1} mm below {:.1} mm",
            truth.stem_free_radius_m * 1e3,
            band.stem_free_radius_min_m * 1e3
        ));
    }
    let true_ = believed && out.is_empty();
    Success {
        believed,
        true_,
        false_success: believed && !true_,
        outside_band: out,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::camera::Solid;

    fn truth_ok() -> Truth {
        Truth {
            tension_n: 3.0,
            tension_min_n: 2.9,
            tension_max_n: 3.1,
            alignment_deg: 1.0,
            position_error_m: Some(0.001),
            visible_stem_points: 40,
            stem_free_radius_m: 0.02,
            torn: false,
        }
    }

    #[test]
    fn free_radius_of_a_stem_next_to_a_wire_is_the_gap_to_the_wire() {
        // Stem along z from (0,0,1) down 70 mm; a wire of radius 2 mm parallel to it 12 mm
        // away; the branch touching the stem's base (must not count); a berry at its end.
        let stem = [(Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.0, 0.0, 0.93))];
        let solids = vec![
            Solid::Capsule {
                a: stem[0].0,
                b: stem[0].1,
                r: 0.003,
                kind: Kind::Stem,
            },
            Solid::Capsule {
                a: Vec3::new(-0.5, 0.0, 1.005),
                b: Vec3::new(0.5, 0.0, 1.005),
                r: 0.005,
                kind: Kind::Rod,
            },
            Solid::Ball {
                c: Vec3::new(0.0, 0.0, 0.92),
                r: 0.009,
                kind: Kind::Bunch,
            },
            Solid::Capsule {
                a: Vec3::new(0.012, -0.5, 0.95),
                b: Vec3::new(0.012, 0.5, 0.95),
                r: 0.002,
                kind: Kind::Rod,
            },
        ];
        let geo = Geometry::new(&solids);
        let r = stem_free_radius(&geo, &stem);
        // The samples are 1.75 mm apart: the nearest lies 0.75 mm off the wire's height.
        assert!((r - 0.010).abs() < 5e-5, "{r}");
        // Without the wire the branch (25 % down: 17.5 mm − 0 mm above) is the nearest.
        let geo = Geometry::new(&solids[..3]);
        let r = stem_free_radius(&geo, &stem);
        assert!((r - (0.0175 - 0.0)).abs() < 1e-9, "{r}");
    }

    #[test]
    fn projected_error_ignores_the_offset_along_n_c() {
        let n = Vec3::z();
        let e = projected_error(Vec3::new(0.003, 0.004, 0.5), Vec3::zeros(), n);
        assert!((e - 0.005).abs() < 1e-12);
        assert!((angle(&Vec3::x(), &Vec3::y()) - core::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn the_judge_names_every_check_outside_the_band() {
        let band = Acceptance::default();
        let ok = judge(true, &truth_ok(), &band, 3.0);
        assert!(ok.true_ && !ok.false_success && ok.outside_band.is_empty());
        let not_believed = judge(false, &truth_ok(), &band, 3.0);
        assert!(!not_believed.true_ && !not_believed.false_success);
        // The README's case: pre-cut believed while the true tension peaked at 1.4 N.
        let slack = Truth {
            tension_min_n: 0.2,
            tension_max_n: 1.4,
            ..truth_ok()
        };
        let s = judge(true, &slack, &band, 3.0);
        assert!(s.false_success && !s.true_);
        assert_eq!(s.outside_band.len(), 1, "{:?}", s.outside_band);
        assert!(s.outside_band[0].contains("below 2.01 N"));
        let bad = Truth {
            tension_max_n: 5.0,
            alignment_deg: 4.0,
            position_error_m: None,
            stem_free_radius_m: 0.004,
            torn: true,
            ..truth_ok()
        };
        let s = judge(true, &bad, &band, 3.0);
        assert_eq!(s.outside_band.len(), 5, "{:?}", s.outside_band);
        // NaN never passes.
        let nan = Truth {
            alignment_deg: f64::NAN,
            ..truth_ok()
        };
        assert!(judge(true, &nan, &band, 3.0).false_success);
    }
}
