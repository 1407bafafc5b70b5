//! Where every simulator parameter comes from, and what each written file holds: the
//! `parameter_sources` and `files` maps of `sim.json`.
//!
//! Text only; it must not compute or choose a parameter.

use crate::sim::camera::CameraSimConfig;
use crate::sim::imu_model::ImuConfig;
use std::collections::BTreeMap;

pub(super) fn all_sources() -> BTreeMap<String, String> {
    let mut m: BTreeMap<String, String> = ImuConfig::parameter_sources()
        .into_iter()
        .chain(CameraSimConfig::parameter_sources())
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    m.insert(
        "groundtruth.rate_hz".into(),
        "500 Hz like the real UZH-FPV v3 ground truth".into(),
    );
    m.insert("spline.knot_spacing_s".into(), "0.02 s: keeps FPV dynamics (OpenVINS' 0.05 s clamps them, vio-digest §4.4) while averaging 10 samples per knot against the files' 1e-6 quantisation".into());
    m.insert("racing".into(), "lap extent and mean speed from the real sequence's motion statistics (data README); shape chosen among candidates to be closest to its max speed, p99 |a| and p99 |ω|".into());
    m.insert("attitude".into(), "built-in laps: quadrotor differential flatness with linear rotor drag (Faessler, Franchi, Scaramuzza, RA-L 2018, §IV): a = −g e_z + c R e_z − R D Rᵀ v, so x_b ⟂ a + g e_z + d_x v, y_b ⟂ a + g e_z + d_y v, body x in the vertical plane of the heading, which is the horizontal chord to the position 2 × heading_lead_s ahead (leads the velocity in turns, as the real pilots' does); the accelerometer reads c e_z − D v_body. Spline fit: the real ground-truth orientation".into());
    m.insert("racing.rotor_drag".into(), "identified, not chosen: `icd-data identify-drag --trajectories ../shared/data/uzh-fpv-gt` (least-squares line of the body specific force Rᵀ(a + g e_z) implied by the spline-fitted real ground truth on the body velocity Rᵀv, per body axis). Indoor sequences pooled (12 flights, 453 s): d_x 0.252 (R² 0.77), d_y 0.383 (R² 0.78) 1/s; outdoor pooled (4 flights, 166 s): d_x 0.372 (R² 0.86), d_y 0.315 (R² 0.95); per sequence d_x 0.199–0.460 (std 0.064), d_y 0.280–0.392 (std 0.033); all 16 pooled 0.301 / 0.346, not used because it mixes the faster outdoor flights (the x slope grows with speed) into the indoor laps. d_z = 0: not identifiable (the collective thrust along z is unknown) and without effect on the simulated IMU".into());
    m.insert("racing.lap_variation".into(), "measured, not chosen: `icd-data identify-laps --trajectories ../shared/data/uzh-fpv-gt --sequences indoor_forward_3,indoor_forward_5,indoor_forward_6,indoor_forward_7,indoor_forward_9,indoor_forward_10`: each point of a lap against the closest point of the next lap (same direction, take-off lap excluded), pooled over the lap flights indoor_forward_3, 6, 9, 10 (5: no repeated lap; 7: free flight, 39 % matched): RMS horizontal 0.625 m, vertical 0.408 m, relative speed difference 0.174, relative lap-time spread 0.032. Deformation terms at k + μ cycles per lap (k = 0–3, μ in [0.3, 0.7]) are sized to 1.15 × the position spread (a 2–6-lap realization scatters ±10 % around its expectation; the built-in laps must vary at least as much as the real ones), pace terms (k = 0–2) to the lap-time spread; the speed spread follows from the deformation".into());
    m.insert("racing.heading_lead_s".into(), "measured, not chosen: `icd-data identify-laps` (same lap flights pooled): the real sideslip (yaw of body x minus course) follows the course rate with a slope of 0.38 s (correlation 0.81, sideslip std 27°); the built-in heading is the chord to the position 2 × 0.38 s ahead, which leads the course by 0.38 s × the course rate".into());
    m
}

pub(super) fn files_doc() -> BTreeMap<String, String> {
    BTreeMap::from([
        ("imu.txt".into(), "# id timestamp ang_vel_x ang_vel_y ang_vel_z lin_acc_x lin_acc_y lin_acc_z (s, rad/s, m/s², gravity included, body frame)".into()),
        ("groundtruth.txt".into(), "# timestamp tx ty tz qx qy qz qw (v3; body = IMU frame in the world, z up)".into()),
        ("groundtruth_state.txt".into(), "# timestamp vx vy vz bax bay baz bgx bgy bgz (world velocity m/s; biases in effect, m/s² and rad/s)".into()),
        ("images.txt".into(), "# id timestamp image_name (camera clock; no image files exist)".into()),
        ("features.txt".into(), "# timestamp feature_id x y u v vx vy (VINS front-end form)".into()),
        ("calibration.json".into(), "camera intrinsics/extrinsics (T_imu_cam) and nominal IMU noise densities".into()),
    ])
}
