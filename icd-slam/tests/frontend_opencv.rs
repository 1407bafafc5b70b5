//! The front-end's image primitives on the real EuRoC V1_01 frames against OpenCV
//! (opencv-python-headless 5.1.0 on the same files; the fixtures below were printed by a
//! script that ran `cv2.createCLAHE(3.0, (8, 8)).apply` and `cv2.goodFeaturesToTrack(eq, 150,
//! 0.01, 30)`), and the feature-count target. Skipped when the shared data is absent.

use icd_data::image::{GrayImage, read_png_gray};
use icd_slam::frontend::clahe::Clahe;
use icd_slam::frontend::corners::{CornerParams, good_features_to_track};
use std::path::{Path, PathBuf};

/// Sorted PNG paths of one EuRoC camera, or `None` (with a message) when absent.
fn frames(cam: &str) -> Option<Vec<PathBuf>> {
    let Some(shared) = icd_data::dataset::shared_data_dir() else {
        println!("skipping: the shared data directory is absent");
        return None;
    };
    let dir = shared
        .join("euroc/V1_01_easy_first5s_images/mav0")
        .join(cam)
        .join("data");
    let Ok(entries) = std::fs::read_dir(&dir) else {
        println!("skipping: {} not found", dir.display());
        return None;
    };
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| Some(e.ok()?.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    files.sort();
    Some(files)
}

fn load_png(path: &Path) -> GrayImage {
    let decoded = read_png_gray(path).expect("a real EuRoC frame decodes");
    assert_eq!(decoded.bit_depth, 8);
    decoded.image
}

fn fnv1a64(data: &[u8]) -> u64 {
    data.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

#[test]
fn every_frame_has_at_least_140_corners_after_clahe() {
    for cam in ["cam0", "cam1"] {
        let Some(files) = frames(cam) else { return };
        assert_eq!(files.len(), 95);
        let counts: Vec<usize> = files
            .iter()
            .map(|f| {
                let eq = Clahe::default().apply(&load_png(f));
                let pts = good_features_to_track(&eq, &CornerParams::default(), None);
                assert!(
                    pts.iter()
                        .all(|p| p[0] >= 1.0 && p[1] >= 1.0 && p[0] <= 750.0 && p[1] <= 478.0)
                );
                pts.len()
            })
            .collect();
        println!("{cam} corners per frame: {counts:?}");
        assert!(counts.iter().all(|&n| n >= 140), "{cam}: {counts:?}");
    }
}

/// Frame 0 of cam0 (1403715273262142976.png) through `cv2.createCLAHE(3.0, (8, 8)).apply` and
/// `cv2.goodFeaturesToTrack(eq, 150, 0.01, 30)`, printed by OpenCV
/// (opencv-python-headless 5.1.0): FNV-1a 64 and histogram of the equalised frame, and the
/// corner list in OpenCV's order.
const CV_CLAHE_FNV: u64 = 0x86c11998624fb227;
const CV_CLAHE_HISTOGRAM: [u32; 256] = [
    0, 0, 5, 10, 14, 15, 24, 46, 79, 82, 128, 237, 198, 318, 285, 344, 440, 372, 469, 509, 515,
    506, 502, 528, 546, 590, 585, 609, 607, 649, 639, 628, 628, 698, 718, 709, 675, 673, 653, 740,
    653, 646, 733, 657, 717, 682, 791, 606, 776, 756, 718, 722, 727, 714, 761, 753, 812, 822, 833,
    827, 851, 782, 945, 885, 913, 963, 981, 996, 951, 959, 1007, 984, 956, 992, 1044, 1013, 963,
    1145, 1021, 978, 1165, 1033, 1080, 1126, 1201, 1163, 1191, 1203, 1200, 1145, 1149, 1372, 1231,
    1234, 1421, 1329, 1298, 1280, 1505, 1359, 1430, 1425, 1442, 1501, 1678, 1634, 1525, 1661, 1709,
    1625, 1796, 1769, 1693, 1713, 1957, 1859, 2001, 2023, 2134, 2080, 2163, 2170, 2216, 2371, 2478,
    2359, 2432, 2513, 2504, 2533, 2780, 2720, 2709, 2751, 2895, 2815, 2868, 2930, 3143, 2912, 3068,
    3227, 3099, 3233, 3246, 3280, 3169, 3227, 3256, 3088, 3280, 3222, 3343, 3066, 3114, 3145, 3098,
    2920, 3066, 3080, 2834, 2839, 2786, 2784, 2762, 2619, 2648, 2567, 2463, 2435, 2448, 2307, 2291,
    2284, 2170, 2025, 2166, 1880, 1958, 1891, 1882, 1757, 1735, 1768, 1628, 1640, 1542, 1475, 1451,
    1381, 1283, 1182, 1258, 1149, 1135, 1051, 1081, 1040, 920, 944, 901, 926, 884, 885, 856, 808,
    782, 730, 674, 737, 642, 643, 647, 550, 608, 587, 562, 518, 571, 528, 425, 463, 430, 370, 484,
    337, 380, 345, 351, 271, 310, 324, 277, 289, 324, 235, 289, 260, 270, 259, 294, 229, 357, 219,
    282, 229, 270, 306, 170, 275, 252, 215, 339, 13, 6, 36476,
];
const CV_CORNERS: [[u16; 2]; 150] = [
    [571, 270],
    [632, 184],
    [474, 376],
    [395, 295],
    [653, 254],
    [480, 409],
    [138, 338],
    [370, 275],
    [97, 352],
    [61, 378],
    [676, 214],
    [511, 440],
    [629, 227],
    [30, 398],
    [555, 452],
    [421, 329],
    [687, 184],
    [448, 358],
    [189, 310],
    [600, 285],
    [692, 425],
    [645, 305],
    [699, 331],
    [684, 261],
    [729, 345],
    [565, 379],
    [629, 449],
    [547, 319],
    [474, 274],
    [679, 124],
    [598, 326],
    [730, 397],
    [536, 89],
    [599, 463],
    [405, 79],
    [132, 149],
    [471, 452],
    [105, 57],
    [112, 97],
    [10, 92],
    [690, 89],
    [514, 400],
    [675, 295],
    [503, 265],
    [697, 21],
    [525, 290],
    [533, 204],
    [543, 412],
    [214, 82],
    [130, 195],
    [498, 477],
    [103, 27],
    [193, 212],
    [539, 137],
    [204, 145],
    [676, 156],
    [685, 361],
    [17, 126],
    [338, 250],
    [694, 59],
    [630, 275],
    [517, 335],
    [219, 405],
    [543, 251],
    [488, 326],
    [537, 174],
    [184, 382],
    [286, 450],
    [396, 355],
    [459, 88],
    [169, 334],
    [137, 119],
    [91, 280],
    [265, 417],
    [220, 469],
    [307, 474],
    [161, 449],
    [6, 62],
    [251, 448],
    [117, 387],
    [218, 375],
    [669, 388],
    [113, 457],
    [239, 340],
    [552, 55],
    [198, 180],
    [389, 470],
    [132, 427],
    [350, 426],
    [158, 304],
    [433, 476],
    [263, 387],
    [622, 347],
    [134, 25],
    [147, 399],
    [346, 478],
    [662, 449],
    [343, 322],
    [485, 214],
    [265, 77],
    [31, 305],
    [204, 112],
    [231, 222],
    [308, 226],
    [372, 334],
    [3, 15],
    [235, 54],
    [682, 478],
    [603, 250],
    [470, 127],
    [409, 442],
    [137, 79],
    [194, 426],
    [284, 330],
    [325, 405],
    [405, 385],
    [572, 127],
    [706, 300],
    [387, 158],
    [87, 425],
    [320, 439],
    [269, 475],
    [205, 344],
    [353, 388],
    [436, 423],
    [41, 218],
    [71, 335],
    [15, 186],
    [39, 260],
    [572, 200],
    [90, 237],
    [600, 375],
    [172, 478],
    [40, 449],
    [425, 187],
    [268, 266],
    [307, 190],
    [382, 204],
    [313, 320],
    [295, 400],
    [469, 159],
    [635, 128],
    [425, 217],
    [153, 369],
    [635, 395],
    [233, 159],
    [726, 431],
    [647, 476],
    [456, 200],
    [618, 26],
];

#[test]
fn first_frame_is_bit_exact_with_opencv() {
    let Some(files) = frames("cam0") else { return };
    let eq = Clahe::default().apply(&load_png(&files[0]));
    let mut hist = [0u32; 256];
    for &v in &eq.data {
        hist[v as usize] += 1;
    }
    assert_eq!(hist, CV_CLAHE_HISTOGRAM);
    assert_eq!(fnv1a64(&eq.data), CV_CLAHE_FNV);
    let pts = good_features_to_track(&eq, &CornerParams::default(), None);
    let want: Vec<[f32; 2]> = CV_CORNERS
        .iter()
        .map(|p| [p[0] as f32, p[1] as f32])
        .collect();
    assert_eq!(pts, want);
}

/// The camera models' lift against OpenCV.
mod undistort {
    // Cross-check of `CameraModel::undistort` against OpenCV (`cv2.undistortPoints` for radtan,
    // `cv2.fisheye.undistortPoints` for equidistant) on 300 pixels per real calibration, from the
    // fixture `tests/fixtures/opencv_undistort.csv` written by `tests/fixtures/opencv_undistort_fixture.py`
    // (OpenCV 5.1.0). The independent checks are the round trips in `camera.rs`; this one only
    // shows the two implementations agree, and how far OpenCV's default iteration count is from
    // converged.

    use icd_slam::frontend::camera::{CameraModel, LensDistortion};
    use nalgebra::Vector2;

    const FIXTURE: &str = include_str!("fixtures/opencv_undistort.csv");

    #[test]
    fn undistort_agrees_with_opencv() {
        let mut cam: Option<(String, CameraModel)> = None;
        let mut stats: Vec<(String, usize, f64, f64, f64)> = Vec::new();
        for line in FIXTURE.lines().filter(|l| !l.starts_with('#')) {
            let f: Vec<&str> = line.split(',').collect();
            if f[0] == "cam" {
                let v: Vec<f64> = f[3..].iter().map(|s| s.parse().unwrap()).collect();
                let distortion = match f[2] {
                    "radtan" => LensDistortion::Radtan {
                        k1: v[4],
                        k2: v[5],
                        p1: v[6],
                        p2: v[7],
                    },
                    _ => LensDistortion::Equidistant {
                        k1: v[4],
                        k2: v[5],
                        k3: v[6],
                        k4: v[7],
                    },
                };
                let model =
                    CameraModel::new(v[0], v[1], v[2], v[3], distortion, v[8] as u32, v[9] as u32);
                cam = Some((f[1].to_string(), model));
                stats.push((f[1].to_string(), 0, 0.0, 0.0, 0.0));
                continue;
            }
            let v: Vec<f64> = f[1..].iter().map(|s| s.parse().unwrap()).collect();
            let (_, model) = cam.as_ref().expect("cam line first");
            let uv = Vector2::new(v[0], v[1]);
            let cv_default = Vector2::new(v[2], v[3]);
            let cv_converged = Vector2::new(v[4], v[5]);
            let ours = model.undistort(&uv).expect("lift");
            let s = stats.last_mut().unwrap();
            s.1 += 1;
            // Differences expressed in pixels of this camera (× fx).
            s.2 = s.2.max((ours - cv_converged).norm() * model.fx());
            s.3 = s.3.max((ours - cv_default).norm() * model.fx());
            // Round-trip error of OpenCV's default-criteria lift.
            s.4 = s.4.max((model.distort(&cv_default) - uv).norm());
        }
        for (name, n, conv, def, def_rt) in &stats {
            println!(
                "{name}: {n} pts, max |ours − cv converged| {conv:.2e} px, |ours − cv default| \
                 {def:.2e} px, cv default round trip {def_rt:.2e} px"
            );
            assert!(*conv < 1e-6, "{name}: {conv}");
        }
        assert_eq!(stats.len(), 5);
    }
}
