//! `#[no_panic]` wrappers around the core's per-cycle functions (see Cargo.toml). The test
//! calls each once, so that each is linked.
//!
//! Proven panic-free (links in release with fat LTO): `Controller::step` (the whole control
//! cycle) and `Controller::ingest_frame` (the whole perception and the pair-index build), and
//! on their own: FK, the Jacobian, DLS, `limit_speed`, `limit_accel`, `clamp_total`, `v_cr`,
//! `PairIndex::v_cu`, `v_g`, the joint guard, the force integral, the hold timer, both
//! filters, the clearance frames, distances, damper and projection, and the force channel's
//! re-tare, low-pass and window (issue 14).
//!
//! `step` had four panic paths, found by disassembling a fat-LTO release build of a caller of
//! `step` and following its calls to `core::panicking`: `f64::clamp`'s `min <= max` assertion
//! (the `dt` clamp and `limit_accel`'s per-joint clamp, now `kinematics::clamp_total`), a
//! column view's `into_owned` (nalgebra's iterator-length check, y_g in the controller), the
//! clearance `Link::moved_by` table lookup, and the damper's slices and polish indices whose
//! bounds the optimiser could not see. Each was replaced by code giving bit-identical results.

use nalgebra::{Matrix6, Vector6};
use no_panic::no_panic;
use precut_core::cloud::Frame;
use precut_core::controller::{Command, Controller, IngestReport, Measurements};
use precut_core::kinematics::{self, ArmKinematics};

#[no_panic]
pub fn fk(k: &ArmKinematics, q: &[f64; 6]) -> nalgebra::Isometry3<f64> {
    k.fk(q)
}

#[no_panic]
pub fn jacobian(k: &ArmKinematics, q: &[f64; 6]) -> Matrix6<f64> {
    k.jacobian(q)
}

#[no_panic]
pub fn dls(j: &Matrix6<f64>, v: &Vector6<f64>, eps: f64, lambda_max: f64) -> Vector6<f64> {
    kinematics::dls(j, v, eps, lambda_max)
}

#[no_panic]
pub fn step(c: &mut Controller, m: &Measurements, t: f64) -> Command {
    c.step(m, t)
}

#[no_panic]
pub fn ingest(c: &mut Controller, f: &Frame, t: f64) -> IngestReport {
    c.ingest_frame(f, t)
}

// The pieces of `Controller::step`, to locate a panic path it has.

#[no_panic]
pub fn v_cr(
    p_c: precut_core::Vec3,
    r_c: &nalgebra::Matrix3<f64>,
    p_r: precut_core::Vec3,
    c: &precut_core::config::CameraArm,
) -> (Vector6<f64>, f64) {
    precut_core::reach::v_cr(p_c, r_c, p_r, c.r, c.k_cp, c.k_co)
}

#[no_panic]
pub fn v_cu(i: &mut precut_core::unveil::PairIndex, p_c: precut_core::Vec3) -> Vector6<f64> {
    i.v_cu(p_c).v_cu
}

#[no_panic]
pub fn v_g(
    p: [precut_core::Vec3; 5],
    g: &precut_core::config::GraspArm,
    integral: f64,
) -> Vector6<f64> {
    precut_core::grasp::v_g(p[0], p[1], p[2], p[3], p[4], g, integral)
}

#[no_panic]
pub fn limit_speed(qd: Vector6<f64>, qd_max: &[f64; 6]) -> Vector6<f64> {
    kinematics::limit_speed(qd, qd_max)
}

#[no_panic]
pub fn limit_accel(qd: &Vector6<f64>, prev: &Vector6<f64>, m: &[f64; 6], dt: f64) -> Vector6<f64> {
    kinematics::limit_accel(qd, prev, m, dt)
}

#[no_panic]
pub fn joint_guard(
    q: &[f64; 6],
    qd: &[f64; 6],
    lo: &[f64; 6],
    hi: &[f64; 6],
    m: f64,
) -> Option<u8> {
    precut_core::safety::joint_limit_violation(q, qd, lo, hi, m)
}

#[no_panic]
pub fn rotation_matrix(t: &nalgebra::Isometry3<f64>) -> nalgebra::Matrix3<f64> {
    *t.rotation.to_rotation_matrix().matrix()
}

#[no_panic]
pub fn force_integral(i: &mut precut_core::grasp::ForceIntegral, e: f64, dt: f64, l: f64) -> f64 {
    i.update(e, dt, l)
}

#[no_panic]
pub fn hold(h: &mut precut_core::coordinate::HoldTimer, ok: bool, t: f64, hold: f64) -> bool {
    h.update(ok, t, hold)
}

#[no_panic]
pub fn unveil_filter(
    f: &mut precut_core::unveil::UnveilFilter,
    v: &Vector6<f64>,
    dt: f64,
    tau: f64,
) -> Vector6<f64> {
    f.update(v, dt, tau)
}

#[no_panic]
pub fn roi_filter(
    f: &mut precut_core::reach::RoiFilter,
    p: precut_core::Vec3,
    dt: f64,
    tau: f64,
) -> precut_core::Vec3 {
    f.update(p, dt, tau)
}

#[no_panic]
pub fn clamp_total(x: f64, lo: f64, hi: f64) -> f64 {
    kinematics::clamp_total(x, lo, hi)
}

#[no_panic]
pub fn arm_frames(k: &ArmKinematics, q: &[f64; 6]) -> precut_core::clearance::ArmFrames {
    precut_core::clearance::ArmFrames::of(k, q)
}

#[no_panic]
pub fn clearance_measure(
    c: &precut_core::config::Clearance,
    f_c: &precut_core::clearance::ArmFrames,
    f_g: &precut_core::clearance::ArmFrames,
) -> precut_core::clearance::ClearanceReport {
    precut_core::clearance::measure(c, f_c, f_g)
}

#[no_panic]
pub fn clearance_damper(
    m: &mut precut_core::clearance::ClearanceMonitor,
    f_c: &precut_core::clearance::ArmFrames,
    f_g: &precut_core::clearance::ArmFrames,
    qd_c: &mut [f64; 6],
    qd_g: &mut [f64; 6],
) -> precut_core::clearance::ClearanceReport {
    m.apply_frames(f_c, f_g, qd_c, qd_g)
}

#[no_panic]
pub fn project_half_spaces(
    rows: &[[f64; 12]],
    rhs: &[f64],
    lambda: &mut [f64],
    x: &mut [f64; 12],
) -> bool {
    precut_core::clearance::project_half_spaces(rows, rhs, lambda, x)
}

// ---- the force channel (issue 14) -----------------------------------------------------------

#[no_panic]
pub fn tare_observe(
    t: &mut precut_core::force_channel::Tare,
    f: precut_core::Vec3,
    dt: f64,
    c: &precut_core::config::ForceChannel,
) {
    t.observe(f, dt, c)
}

#[no_panic]
pub fn tare_decide(
    t: &mut precut_core::force_channel::Tare,
    chord: Option<f64>,
    l: Option<f64>,
    c: &precut_core::config::ForceChannel,
) -> precut_core::force_channel::TareStatus {
    t.decide(chord, l, c)
}

#[no_panic]
pub fn force_low_pass(
    lp: &mut precut_core::force_channel::LowPass,
    x: precut_core::Vec3,
    dt: f64,
    tau: f64,
) -> precut_core::Vec3 {
    lp.update(x, dt, tau)
}

#[no_panic]
pub fn force_window(
    w: &mut precut_core::force_channel::ForceWindow,
    x: f64,
    t: f64,
    f_d: f64,
    tol: f64,
    stretch: Option<f64>,
    c: &precut_core::config::ForceChannel,
) -> bool {
    w.update(x, t, f_d, tol, stretch, c)
}
