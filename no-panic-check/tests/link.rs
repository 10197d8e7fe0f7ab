use precut_core::cloud::Frame;
use precut_core::config::Config;
use precut_core::controller::{Controller, Measurements};
use precut_core::kinematics::ArmKinematics;

#[test]
fn wrappers_link_and_run() {
    std::thread::Builder::new()
        .stack_size(64 << 20)
        .spawn(|| {
            let cfg =
                Config::from_json(include_bytes!("../../fixtures/config/paper.json")).unwrap();
            let k = ArmKinematics::new(&cfg.arms.camera);
            let q = [0.1; 6];
            let j = precut_no_panic_check::jacobian(&k, &q);
            let _ = precut_no_panic_check::fk(&k, &q);
            let _ = precut_no_panic_check::dls(&j, &nalgebra::Vector6::zeros(), 0.04, 0.04);
            let mut c = Box::new(Controller::new(&cfg, nalgebra::Vector3::zeros()).unwrap());
            let f = Box::new(Frame::new());
            let _ = precut_no_panic_check::ingest(&mut c, &f, 0.0);
            let _ = precut_no_panic_check::step(&mut c, &Measurements::default(), 0.0);
            let z = nalgebra::Vector3::zeros();
            let _ =
                precut_no_panic_check::v_cr(z, &nalgebra::Matrix3::identity(), z, &cfg.camera_arm);
            let mut idx = Box::new(precut_core::unveil::PairIndex::new());
            let _ = precut_no_panic_check::v_cu(&mut idx, z);
            let _ = precut_no_panic_check::v_g([z; 5], &cfg.grasp_arm, 0.0);
            let v = nalgebra::Vector6::zeros();
            let _ = precut_no_panic_check::limit_speed(v, &[1.0; 6]);
            let _ = precut_no_panic_check::limit_accel(&v, &v, &[1.0; 6], 0.002);
            let _ = precut_no_panic_check::joint_guard(
                &[0.0; 6], &[0.0; 6], &[-1.0; 6], &[1.0; 6], 0.1,
            );
            let _ = precut_no_panic_check::rotation_matrix(&nalgebra::Isometry3::identity());
            let mut fi = precut_core::grasp::ForceIntegral::new();
            let _ = precut_no_panic_check::force_integral(&mut fi, 1.0, 0.002, 50.0);
            let mut h = precut_core::coordinate::HoldTimer::default();
            let _ = precut_no_panic_check::hold(&mut h, true, 0.0, 0.5);
            let fc = cfg.force_channel;
            let mut ta = precut_core::force_channel::Tare::default();
            precut_no_panic_check::tare_observe(&mut ta, z, 0.002, &fc);
            let _ = precut_no_panic_check::tare_decide(&mut ta, Some(0.06), Some(0.07), &fc);
            let mut lp = precut_core::force_channel::LowPass::default();
            let _ = precut_no_panic_check::force_low_pass(&mut lp, z, 0.002, 0.05);
            let mut fw = precut_core::force_channel::ForceWindow::default();
            let _ = precut_no_panic_check::force_window(&mut fw, 3.0, 0.0, 3.0, 0.1, None, &fc);
            let mut uf = precut_core::unveil::UnveilFilter::new();
            let _ = precut_no_panic_check::unveil_filter(&mut uf, &v, 0.002, 0.1);
            let mut rf = precut_core::reach::RoiFilter::new(z);
            let _ = precut_no_panic_check::roi_filter(&mut rf, z, 0.002, 0.5);
            let _ = precut_no_panic_check::clamp_total(2.0, 0.0, 1.0);
            let f_c = precut_no_panic_check::arm_frames(&k, &q);
            let kg = ArmKinematics::new(&cfg.arms.grasp);
            let f_g = precut_no_panic_check::arm_frames(&kg, &[0.0; 6]);
            let _ = precut_no_panic_check::clearance_measure(&cfg.clearance, &f_c, &f_g);
            let mut mon = Box::new(precut_core::clearance::ClearanceMonitor::new(&cfg));
            let (mut qd_c, mut qd_g) = ([0.1; 6], [0.0; 6]);
            let _ =
                precut_no_panic_check::clearance_damper(&mut mon, &f_c, &f_g, &mut qd_c, &mut qd_g);
            let mut x = [0.1; 12];
            let _ = precut_no_panic_check::project_half_spaces(
                &[[1.0; 12]],
                &[0.0],
                &mut [0.0],
                &mut x,
            );
        })
        .unwrap()
        .join()
        .unwrap();
}
