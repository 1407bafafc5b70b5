//! Lucas–Kanade against analytic truth: rendered shifts and homographies of a smooth texture,
//! exact integer shifts of a real EuRoC frame, borders, flat areas, and a real frame pair.
//!
//! Pyramid:
//! Pyramid construction against direct formulas.

mod lk {

    use icd_data::image::GrayImage;
    use icd_slam::frontend::lk::{LkParams, track, track_with_simd};
    use icd_slam::frontend::pyramid::build;

    /// Band-limited texture: a sum of 24 sinusoids with periods 10–80 px (by default) and fixed-seed (LCG)
    /// directions, phases and amplitudes, evaluated anywhere in the plane.
    struct Texture {
        waves: Vec<[f64; 4]>, // kx, ky, phase, amplitude
    }

    impl Texture {
        fn new(seed: u64) -> Self {
            Self::with_periods(seed, 10.0, 80.0)
        }
        fn with_periods(seed: u64, min_period: f64, max_period: f64) -> Self {
            let mut s = seed;
            let mut next = || {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (s >> 11) as f64 / (1u64 << 53) as f64
            };
            let waves = (0..24)
                .map(|_| {
                    let period = min_period + (max_period - min_period) * next();
                    let angle = std::f64::consts::TAU * next();
                    let k = std::f64::consts::TAU / period;
                    [
                        k * angle.cos(),
                        k * angle.sin(),
                        std::f64::consts::TAU * next(),
                        8.0 + 8.0 * next(),
                    ]
                })
                .collect();
            Texture { waves }
        }
        fn value(&self, x: f64, y: f64) -> f64 {
            let s: f64 = self
                .waves
                .iter()
                .map(|w| w[3] * (w[0] * x + w[1] * y + w[2]).sin())
                .sum();
            (128.0 + s * 0.5).clamp(0.0, 255.0)
        }
        /// Renders `img(x, y) = texture(map(x, y))`.
        fn render(&self, w: usize, h: usize, map: impl Fn(f64, f64) -> (f64, f64)) -> GrayImage {
            let mut data = Vec::with_capacity(w * h);
            for y in 0..h {
                for x in 0..w {
                    let (u, v) = map(x as f64, y as f64);
                    data.push(self.value(u, v).round() as u8);
                }
            }
            GrayImage::from_vec(w, h, data).unwrap()
        }
    }

    fn grid(w: usize, h: usize, margin: usize, step: usize) -> Vec<[f32; 2]> {
        let mut pts = Vec::new();
        let mut y = margin;
        while y + margin < h {
            let mut x = margin;
            while x + margin < w {
                pts.push([x as f32 + 0.25, y as f32 + 0.6]);
                x += step;
            }
            y += step;
        }
        pts
    }

    /// (median, max) of |tracked - truth| over points; panics if fewer than `min_tracked` tracked.
    fn errors(
        got: &[Option<[f32; 2]>],
        pts: &[[f32; 2]],
        truth: impl Fn([f32; 2]) -> [f64; 2],
        min_tracked: usize,
    ) -> (f64, f64) {
        let mut e: Vec<f64> = got
            .iter()
            .zip(pts)
            .filter_map(|(g, &p)| {
                let g = (*g)?;
                let t = truth(p);
                Some((g[0] as f64 - t[0]).hypot(g[1] as f64 - t[1]))
            })
            .collect();
        assert!(
            e.len() >= min_tracked,
            "only {} of {} tracked",
            e.len(),
            pts.len()
        );
        e.sort_by(|a, b| a.partial_cmp(b).unwrap());
        (e[e.len() / 2], e[e.len() - 1])
    }

    #[test]
    fn synthetic_subpixel_and_large_shifts() {
        let tex = Texture::new(1);
        let (w, h) = (400, 300);
        let prev = tex.render(w, h, |x, y| (x, y));
        let pp = build(&prev, 3);
        let pts = grid(w, h, 40, 20);
        assert!(pts.len() >= 100);
        for (sx, sy) in [
            (0.3, -0.7),
            (2.25, 1.5),
            (-4.6, 3.1),
            (12.4, -9.7),
            (-19.3, 14.8),
        ] {
            // next(x) = prev(x - s): content moves by +s.
            let next = tex.render(w, h, |x, y| (x - sx, y - sy));
            let np = build(&next, 3);
            let got = track(&pp, &np, &pts, None, &LkParams::default());
            let truth = |p: [f32; 2]| [p[0] as f64 + sx, p[1] as f64 + sy];
            let (med, max) = errors(&got, &pts, truth, pts.len());
            println!(
                "shift ({sx}, {sy}): median {med:.4} px, max {max:.4} px over {}",
                pts.len()
            );
            assert!(
                med < 0.05 && max < 0.05,
                "shift ({sx},{sy}): median {med} max {max}"
            );
            if sx.abs() > 15.0 {
                // Without the pyramid, a 21-px window cannot follow a 24-px shift (on this texture,
                // a 16-px one still mostly converges).
                let p0 = LkParams {
                    max_level: 0,
                    ..LkParams::default()
                };
                let got0 = track(&pp, &np, &pts, None, &p0);
                let good = got0
                    .iter()
                    .zip(&pts)
                    .filter(|(g, p)| {
                        g.is_some_and(|g| {
                            let t = truth(**p);
                            (g[0] as f64 - t[0]).hypot(g[1] as f64 - t[1]) < 0.05
                        })
                    })
                    .count();
                println!("  maxLevel 0: {good} of {} within 0.05 px", pts.len());
                assert!(
                    good * 2 < pts.len(),
                    "maxLevel 0 tracked {good} of {}",
                    pts.len()
                );
            }
        }
    }

    #[test]
    fn initial_flow_guess_is_used() {
        // A 40-px shift is beyond maxLevel 1 from scratch, but a guess within a few px converges.
        let tex = Texture::new(2);
        let (w, h) = (400, 300);
        let (sx, sy) = (40.35, -25.8);
        let prev = tex.render(w, h, |x, y| (x, y));
        let next = tex.render(w, h, |x, y| (x - sx, y - sy));
        let (pp, np) = (build(&prev, 3), build(&next, 3));
        let pts: Vec<_> = grid(w, h, 60, 20);
        let guess: Vec<_> = pts.iter().map(|p| [p[0] + 38.0, p[1] - 24.0]).collect();
        let p1 = LkParams {
            max_level: 1,
            ..LkParams::default()
        };
        let got = track(&pp, &np, &pts, Some(&guess), &p1);
        let (med, max) = errors(
            &got,
            &pts,
            |p| [p[0] as f64 + sx, p[1] as f64 + sy],
            pts.len() * 9 / 10,
        );
        println!("initial flow: median {med:.4} max {max:.4}");
        assert!(med < 0.05, "median {med}");
    }

    #[test]
    fn synthetic_homography() {
        // A translational window does not model the warp, so the error grows with it (measured,
        // cv2 alike: 1 degree + 1.5% scale gives a 0.052-px median, 3 degrees + 4% 0.17 px); the
        // warp below is what a 21-px window tolerates at 0.05 px. Periods 8-40 px: smoother
        // textures make translational windows more warp-sensitive (0.14 px at 1 degree).
        let tex = Texture::with_periods(3, 8.0, 40.0);
        let (w, h) = (480, 360);
        let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
        // H = T(c) * [s R | 0; p^T 1] * T(-c): 0.5 degree, scale 1.01, mild perspective (at 200 px
        // from the centre the local scale changes by a further ~0.2%).
        let (th, s, p1, p2) = (0.5f64.to_radians(), 1.01, 1e-5, -0.8e-5);
        let fwd = move |x: f64, y: f64| {
            let (u, v) = (x - cx, y - cy);
            let d = 1.0 + p1 * u + p2 * v;
            let xr = s * (th.cos() * u - th.sin() * v) / d;
            let yr = s * (th.sin() * u + th.cos() * v) / d;
            (xr + cx, yr + cy)
        };
        // Inverse of the same map, solved by Newton iterations (so rendering needs only fwd).
        let inv = move |x: f64, y: f64| {
            let (mut u, mut v) = (x, y);
            for _ in 0..20 {
                let (fx, fy) = fwd(u, v);
                let e = 1e-4;
                let (ax, ay) = fwd(u + e, v);
                let (bx, by) = fwd(u, v + e);
                let (j11, j21, j12, j22) =
                    ((ax - fx) / e, (ay - fy) / e, (bx - fx) / e, (by - fy) / e);
                let det = j11 * j22 - j12 * j21;
                let (rx, ry) = (x - fx, y - fy);
                u += (j22 * rx - j12 * ry) / det;
                v += (-j21 * rx + j11 * ry) / det;
            }
            (u, v)
        };
        let prev = tex.render(w, h, |x, y| (x, y));
        let next = tex.render(w, h, inv);
        let pts = grid(w, h, 40, 24);
        let got = track(
            &build(&prev, 3),
            &build(&next, 3),
            &pts,
            None,
            &LkParams::default(),
        );
        let truth = |p: [f32; 2]| {
            let (x, y) = fwd(p[0] as f64, p[1] as f64);
            [x, y]
        };
        let (med, max) = errors(&got, &pts, truth, pts.len());
        println!(
            "homography: median {med:.4} px, max {max:.4} px over {} points",
            pts.len()
        );
        assert!(med < 0.05, "median {med}");
        assert!(max < 0.15, "max {max}");
    }

    #[test]
    fn border_and_flat_points() {
        let tex = Texture::new(4);
        let (w, h) = (200, 150);
        // Left half textured, right half flat (constant 128).
        let flat_from = 120.0;
        let render = |sx: f64| {
            let mut im = tex.render(w, h, |x, y| (x - sx, y));
            for y in 0..h {
                for x in flat_from as usize..w {
                    im.data[y * w + x] = 128;
                }
            }
            im
        };
        let (prev, next) = (render(0.0), render(1.3));
        let (pp, np) = (build(&prev, 3), build(&next, 3));
        let p = LkParams::default();
        // Window (21 px, plus the bilinear neighbour) wholly outside the image: lost.
        let outside = [
            [-11.5f32, 60.0],
            [60.0, -12.0],
            [w as f32 + 10.0, 60.0],
            [60.0, h as f32 + 10.5],
        ];
        assert!(
            track(&pp, &np, &outside, None, &p)
                .iter()
                .all(|r| r.is_none())
        );
        // Deep in the flat half: minimum eigenvalue 0, lost.
        let flat = [[170.0f32, 75.0], [185.0, 40.0]];
        assert!(track(&pp, &np, &flat, None, &p).iter().all(|r| r.is_none()));
        // Non-finite inputs are lost, not a panic.
        assert!(
            track(&pp, &np, &[[f32::NAN, 3.0], [f32::INFINITY, 3.0]], None, &p)
                .iter()
                .all(|r| r.is_none())
        );
        // Windows partly past the left/top border are still tracked (OpenCV pads the image), and
        // accurately while most of the window is inside.
        let near = [[4.0f32, 70.0], [50.0, 3.0], [6.5, 8.5]];
        for (q, r) in near.iter().zip(track(&pp, &np, &near, None, &p)) {
            let r = r.expect("near-border point tracked");
            assert!(
                (r[0] - q[0] - 1.3).abs() < 0.1 && (r[1] - q[1]).abs() < 0.1,
                "{q:?} -> {r:?}"
            );
        }
        // Mismatched pyramids and a degenerate window give None, not a panic.
        let small = build(&GrayImage::new(50, 40), 3);
        assert!(
            track(&pp, &small, &near, None, &p)
                .iter()
                .all(|r| r.is_none())
        );
        let tiny = LkParams { window: 1, ..p };
        assert!(
            track(&pp, &np, &near, None, &tiny)
                .iter()
                .all(|r| r.is_none())
        );
    }

    fn euroc_frames(n: usize) -> Option<Vec<GrayImage>> {
        let dir = icd_data::dataset::shared_data_dir()?
            .join("euroc/V1_01_easy_first5s_images/mav0/cam0/data");
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .ok()?
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        let imgs = files
            .iter()
            .take(n)
            .map(|p| icd_data::image::read_png_gray(p).unwrap().image)
            .collect();
        Some(imgs)
    }

    fn crop(img: &GrayImage, x0: usize, y0: usize, w: usize, h: usize) -> GrayImage {
        let mut d = Vec::with_capacity(w * h);
        for y in y0..y0 + h {
            d.extend_from_slice(&img.row(y)[x0..x0 + w]);
        }
        GrayImage::from_vec(w, h, d).unwrap()
    }

    #[test]
    fn euroc_frame_exact_integer_shifts() {
        let Some(frames) = euroc_frames(1) else {
            println!(
                "skipping: the shared EuRoC frames (euroc/V1_01_easy_first5s_images) are absent"
            );
            return;
        };
        let img = &frames[0];
        let (w, h) = (640, 400);
        // Crops of one real frame at different offsets: the content moves by exactly -offset.
        let prev = crop(img, 40, 40, w, h);
        let pp = build(&prev, 3);
        let pts = grid(w, h, 30, 28);
        for (ox, oy) in [(1usize, 0usize), (3, 2), (17, 9), (0, 19)] {
            let next = crop(img, 40 + ox, 40 + oy, w, h);
            let got = track(&pp, &build(&next, 3), &pts, None, &LkParams::default());
            let truth = |p: [f32; 2]| [p[0] as f64 - ox as f64, p[1] as f64 - oy as f64];
            // Real frames have flat patches (lost by the eigenvalue test) and a few ambiguous ones.
            let (med, max) = errors(&got, &pts, truth, 100);
            let tracked = got.iter().flatten().count();
            println!(
                "EuRoC shift ({ox},{oy}): {tracked}/{} tracked, median {med:.4} max {max:.3}",
                pts.len()
            );
            assert!(med < 0.05, "median {med}");
        }
    }

    #[test]
    fn euroc_stationary_pair_forward_backward() {
        let Some(frames) = euroc_frames(2) else {
            println!(
                "skipping: the shared EuRoC frames (euroc/V1_01_easy_first5s_images) are absent"
            );
            return;
        };
        let (a, b) = (build(&frames[0], 3), build(&frames[1], 3));
        let (w, h) = (frames[0].width, frames[0].height);
        let pts = grid(w, h, 12, 24);
        let fwd = track(&a, &b, &pts, None, &LkParams::default());
        let fw_in: Vec<_> = fwd.iter().zip(&pts).map(|(f, p)| f.unwrap_or(*p)).collect();
        let bp = LkParams {
            max_level: 1,
            ..LkParams::default()
        };
        let bwd = track(&b, &a, &fw_in, Some(&pts), &bp);
        let mut flow = Vec::new();
        let (mut ok, mut n) = (0, 0);
        for ((f, b), p) in fwd.iter().zip(&bwd).zip(&pts) {
            if let (Some(f), Some(b)) = (f, b) {
                n += 1;
                flow.push((f[0] - p[0]).hypot(f[1] - p[1]));
                if (b[0] - p[0]).hypot(b[1] - p[1]) <= 0.5 {
                    ok += 1;
                }
            }
        }
        flow.sort_by(|x, y| x.partial_cmp(y).unwrap());
        let med = flow[flow.len() / 2];
        println!(
            "EuRoC frames 0->1: {n}/{} tracked both ways, median |flow| {med:.4} px, fb <= 0.5 px {ok}/{n}",
            pts.len()
        );
        assert!(n >= 300);
        assert!(med < 0.3, "median flow {med}");
        assert!(ok as f64 >= 0.95 * n as f64, "{ok}/{n}");
    }

    /// Bits of the results, so that equal means bit-identical (and `None` matches `None`).
    fn bits(v: &[Option<[f32; 2]>]) -> Vec<Option<[u32; 2]>> {
        v.iter().map(|o| o.map(|p| p.map(f32::to_bits))).collect()
    }

    #[test]
    fn simd_and_portable_kernels_give_the_same_bits() {
        // The AVX2 kernels (used when the CPU has them) and the portable loops must agree bit
        // for bit: on a moving texture, with points at and past the borders (gathered windows)
        // and a window width that is not 21, and on a real frame pair when present. On a CPU
        // without AVX2 both runs take the portable loops and the test is trivially true.
        let tex = Texture::new(5);
        let (w, h) = (320, 240);
        let prev = tex.render(w, h, |x, y| (x, y));
        let next = tex.render(w, h, |x, y| (x - 3.7, y + 1.2));
        let (pp, np) = (build(&prev, 3), build(&next, 3));
        let mut pts = grid(w, h, 4, 13);
        pts.extend([
            [0.0, 0.0],
            [-3.5, 10.2],
            [w as f32 - 0.5, h as f32 + 2.0],
            [160.3, -8.0],
        ]);
        for window in [21, 15, 9] {
            let p = LkParams {
                window,
                ..LkParams::default()
            };
            let a = track_with_simd(&pp, &np, &pts, None, &p, true);
            let b = track_with_simd(&pp, &np, &pts, None, &p, false);
            assert_eq!(bits(&a), bits(&b), "window {window}");
            assert!(a.iter().flatten().count() > pts.len() / 2);
            assert_eq!(bits(&a), bits(&track(&pp, &np, &pts, None, &p)));
        }
        if let Some(frames) = euroc_frames(2) {
            let (a, b) = (build(&frames[0], 3), build(&frames[1], 3));
            let pts = grid(frames[0].width, frames[0].height, 0, 17);
            let p = LkParams::default();
            assert_eq!(
                bits(&track_with_simd(&a, &b, &pts, None, &p, true)),
                bits(&track_with_simd(&a, &b, &pts, None, &p, false))
            );
        }
    }

    #[test]
    fn high_contrast_window_sums_do_not_overflow() {
        // A checkerboard of 2-px cells (0/255): every pixel has |dx| = |dy| = 2550, so a 21 x 21
        // window's sum dx^2 is 441 * 2550^2 = 2.87e9, past i32 (summing it in i32 wrapped to a
        // negative gradient matrix and lost the point). Identical frames: the point stays put.
        let (w, h) = (96, 96);
        let data = (0..w * h)
            .map(|i| {
                if ((i % w) / 2 + (i / w) / 2) % 2 == 0 {
                    0
                } else {
                    255
                }
            })
            .collect();
        let img = GrayImage::from_vec(w, h, data).unwrap();
        let pyr = build(&img, 3);
        let pts = [[48.5f32, 47.5], [40.0, 52.0]];
        for max_level in [0, 3] {
            let p = LkParams {
                max_level,
                ..LkParams::default()
            };
            for simd in [true, false] {
                let got = track_with_simd(&pyr, &pyr, &pts, None, &p, simd);
                for (g, q) in got.iter().zip(&pts) {
                    let g = g.unwrap_or_else(|| panic!("lost {q:?} (maxLevel {max_level})"));
                    assert!(
                        (g[0] - q[0]).abs() < 1e-3 && (g[1] - q[1]).abs() < 1e-3,
                        "{g:?} vs {q:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn params_serde_defaults_and_unknown_fields() {
        let p = LkParams::default();
        let back: LkParams = serde_json::from_str(&serde_json::to_string(&p).unwrap()).unwrap();
        assert_eq!(back, p);
        // Missing fields take the VINS-Fusion defaults; unknown fields are rejected.
        let partial: LkParams = serde_json::from_str(r#"{"max_level": 1}"#).unwrap();
        assert_eq!(partial, LkParams { max_level: 1, ..p });
        assert!(serde_json::from_str::<LkParams>(r#"{"windw": 15}"#).is_err());
    }
}

mod pyramid {

    use icd_data::image::GrayImage;
    use icd_slam::frontend::pyramid::{build, pyr_down, scharr_derivatives};

    fn lcg_image(w: usize, h: usize, seed: u64) -> GrayImage {
        let mut s = seed;
        let data = (0..w * h)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (s >> 56) as u8
            })
            .collect();
        GrayImage::from_vec(w, h, data).unwrap()
    }

    /// Reflect-101 written independently: mirror about the first and last pixel.
    fn mirror(p: i64, n: i64) -> usize {
        let period = 2 * (n - 1);
        let mut q = p.rem_euclid(period.max(1));
        if q >= n {
            q = period - q;
        }
        q as usize
    }

    #[test]
    fn pyr_down_equals_direct_5x5_sum() {
        let k = [1u32, 4, 6, 4, 1];
        for (w, h) in [(37, 23), (40, 30), (5, 3), (2, 2), (1, 7)] {
            let img = lcg_image(w, h, (w * 31 + h) as u64);
            let d = pyr_down(&img);
            assert_eq!((d.width, d.height), (w.div_ceil(2), h.div_ceil(2)));
            for y in 0..d.height {
                for x in 0..d.width {
                    let mut s = 0u32;
                    for (j, kj) in k.iter().enumerate() {
                        for (i, ki) in k.iter().enumerate() {
                            let sx = mirror(2 * x as i64 + i as i64 - 2, w as i64);
                            let sy = mirror(2 * y as i64 + j as i64 - 2, h as i64);
                            s += ki * kj * img.get(sx, sy) as u32;
                        }
                    }
                    assert_eq!(d.get(x, y) as u32, (s + 128) >> 8, "({w}x{h}) at ({x},{y})");
                }
            }
        }
    }

    #[test]
    fn scharr_equals_direct_3x3_sum_and_ramp_slope() {
        let (w, h) = (29, 17);
        let img = lcg_image(w, h, 7);
        let (dx, dy) = scharr_derivatives(&img);
        let at = |x: i64, y: i64| img.get(mirror(x, w as i64), mirror(y, h as i64)) as i32;
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let gx = 3 * (at(x + 1, y - 1) - at(x - 1, y - 1))
                    + 10 * (at(x + 1, y) - at(x - 1, y))
                    + 3 * (at(x + 1, y + 1) - at(x - 1, y + 1));
                let gy = 3 * (at(x - 1, y + 1) - at(x - 1, y - 1))
                    + 10 * (at(x, y + 1) - at(x, y - 1))
                    + 3 * (at(x + 1, y + 1) - at(x + 1, y - 1));
                let i = y as usize * w + x as usize;
                assert_eq!((dx[i] as i32, dy[i] as i32), (gx, gy), "at ({x},{y})");
            }
        }
        // A ramp of slope 2 per column: 32 * 2 inside, 0 on the reflected edge columns.
        let ramp =
            GrayImage::from_vec(20, 5, (0..100).map(|i| (2 * (i % 20)) as u8).collect()).unwrap();
        let (dx, dy) = scharr_derivatives(&ramp);
        assert!(dy.iter().all(|&v| v == 0));
        assert_eq!(dx[2 * 20 + 7], 64);
        assert_eq!(dx[2 * 20], 0);
    }

    #[test]
    fn build_levels_sizes_and_constant_image() {
        let img = GrayImage::from_vec(752, 480, vec![77; 752 * 480]).unwrap();
        let p = build(&img, 3);
        let sizes: Vec<_> = p
            .levels
            .iter()
            .map(|l| (l.image.width, l.image.height))
            .collect();
        assert_eq!(sizes, vec![(752, 480), (376, 240), (188, 120), (94, 60)]);
        for l in &p.levels {
            assert!(l.image.data.iter().all(|&v| v == 77));
            assert!(l.dx.iter().chain(&l.dy).all(|&v| v == 0));
        }
        assert_eq!(p.levels[0].image, img);
        // Odd sizes round up; a 1-pixel image stops the pyramid; empty or malformed images give one
        // empty level instead of a panic.
        let p = build(&GrayImage::new(7, 5), 5);
        let sizes: Vec<_> = p
            .levels
            .iter()
            .map(|l| (l.image.width, l.image.height))
            .collect();
        assert_eq!(sizes, vec![(7, 5), (4, 3), (2, 2), (1, 1)]);
        assert_eq!(build(&GrayImage::new(0, 0), 3).levels.len(), 1);
        let bad = GrayImage {
            width: 4,
            height: 4,
            data: vec![0; 3],
        };
        assert_eq!(build(&bad, 3).levels[0].image.width, 0);
    }

    #[test]
    fn pyramid_width_height_are_level0() {
        let p = build(&GrayImage::new(37, 21), 3);
        assert_eq!((p.width(), p.height()), (37, 21));
        assert_eq!(
            (p.levels[1].image.width, p.levels[1].image.height),
            (19, 11)
        );
        let empty = icd_slam::frontend::pyramid::Pyramid { levels: vec![] };
        assert_eq!((empty.width(), empty.height()), (0, 0));
    }
}
