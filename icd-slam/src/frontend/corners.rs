//! Shi–Tomasi corners with the semantics of OpenCV's `goodFeaturesToTrack` (`useHarrisDetector =
//! false`, `gradientSize = 3`), as VINS-Fusion's `FeatureTracker` calls it to top up features.
//!
//! The pipeline, as OpenCV:
//! 1. `cornerMinEigenVal`: 3x3 Sobel derivatives scaled by `1 / (4 * blockSize * 255)`, the
//!    structure tensor summed over a `blockSize` box (`boxFilter`, unnormalised), every
//!    neighbourhood read with `BORDER_REFLECT_101`, and its smaller eigenvalue
//!    `(a + c) - sqrt((a - c)^2 + b^2)` with `a = Sxx / 2`, `b = Sxy`, `c = Syy / 2`.
//! 2. Threshold at `qualityLevel * max` (the max taken inside the mask), keep the local maxima of
//!    a 3x3 dilation, never on the 1-px image border.
//! 3. Sort by response, strongest first; equal responses keep OpenCV's deterministic order (the
//!    later pixel in raster order first, as its `greaterThanPtr` compares addresses).
//! 4. Greedily accept corners at least `minDistance` from every accepted one, using a grid of
//!    `cvRound(minDistance)` cells, until `maxCorners` are accepted.
//!
//! Gradients and structure-tensor sums are computed in integers/exact f32 (every product and
//! 3x3 sum of 8-bit Sobel responses is an integer below 2^24), so the response map differs from
//! OpenCV's only by the rounding of its pre-scaled float Sobel.

use super::border::reflect101;
use icd_data::image::GrayImage;

/// Parameters of [`good_features_to_track`], in OpenCV's vocabulary.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CornerParams {
    /// `maxCorners`: at most this many corners are returned; 0 means no limit, as OpenCV.
    pub max_corners: usize,
    /// `qualityLevel`: responses below `quality_level * max response` are rejected.
    pub quality_level: f64,
    /// `minDistance` in pixels between returned corners; below 1 disables the check.
    pub min_distance_px: f64,
    /// `blockSize`: side of the structure-tensor summation window (pixels, >= 1).
    pub block_size: usize,
}

impl Default for CornerParams {
    /// VINS-Fusion's `cv::goodFeaturesToTrack(img, pts, 150, 0.01, 30, mask)` (`blockSize` 3).
    fn default() -> Self {
        Self {
            max_corners: 150,
            quality_level: 0.01,
            min_distance_px: 30.0,
            block_size: 3,
        }
    }
}

/// Per-pixel minimal eigenvalue of the structure tensor, as OpenCV's
/// `cornerMinEigenVal(src, dst, blockSize, ksize = 3, BORDER_REFLECT_101)` on an 8-bit image
/// (same scale: gradients divided by `4 * blockSize * 255`). Row-major, `width * height` values;
/// empty for an empty image or `block_size == 0`.
pub fn corner_min_eigen_val(img: &GrayImage, block_size: usize) -> Vec<f32> {
    let mut eig = Vec::new();
    min_eigen_map(img, block_size, None, &mut eig);
    eig
}

/// Shi–Tomasi corners as OpenCV's `goodFeaturesToTrack` (see the module notes), strongest first,
/// at integer pixel positions `[x, y]`. `mask`: when given, only pixels where it is nonzero can
/// be corners (and the quality threshold is relative to the strongest response inside it); a
/// mask of another size than `img` allows nothing, so no corners are returned.
pub fn good_features_to_track(
    img: &GrayImage,
    p: &CornerParams,
    mask: Option<&GrayImage>,
) -> Vec<[f32; 2]> {
    let (w, h) = (img.width, img.height);
    if let Some(m) = mask
        && (m.width != w || m.height != h || m.data.len() != w * h)
    {
        return Vec::new();
    }
    // Corners are never taken on the 1-px border, so smaller images have none.
    if w < 3 || h < 3 || p.block_size == 0 || img.data.len() != w * h {
        return Vec::new();
    }
    let mut eig = Vec::new();
    let max_val = min_eigen_map(img, p.block_size, mask, &mut eig);
    // `threshold(eig, eig, maxVal * qualityLevel, 0, THRESH_TOZERO)`: only values above survive.
    // With a non-positive maximum nothing is above zero, so no local maximum is nonzero.
    if max_val.is_nan() || max_val <= 0.0 {
        return Vec::new();
    }
    let thresh = (max_val as f64 * p.quality_level) as f32;
    let thresh = thresh.max(0.0);

    let candidates = local_maxima(&eig, w, h, thresh, mask);
    select_with_min_distance(&candidates, &eig, w, h, p)
}

/// Fills `eig` with the min-eigenvalue map and returns its maximum (inside `mask` if given).
fn min_eigen_map(
    img: &GrayImage,
    block_size: usize,
    mask: Option<&GrayImage>,
    eig: &mut Vec<f32>,
) -> f32 {
    let (w, h) = (img.width, img.height);
    eig.clear();
    if w == 0 || h == 0 || block_size == 0 || img.data.len() != w * h {
        return 0.0;
    }
    eig.resize(w * h, 0.0);
    // As cornerEigenValsVecs: scale = 1 / (2^(ksize-1) * blockSize * 255) on the gradients, so
    // `scale^2` on the tensor; the 1/2 of a and c folded in.
    let scale = 1.0 / ((1u32 << 2) as f64 * block_size as f64 * 255.0);
    let half_s2 = (0.5 * scale * scale) as f32;
    let s2 = (scale * scale) as f32;

    let b = block_size;
    let anchor = (b / 2) as isize;
    // Ring of horizontally box-summed tensor rows, slot `r % b` holds row `tags[slot]`.
    let mut ring: Vec<TensorRow> = (0..b).map(|_| TensorRow::new(w)).collect();
    let mut tags = vec![usize::MAX; b];
    let mut scratch = Scratch::new(w, b);
    let mut sxx = vec![0f32; w];
    let mut sxy = vec![0f32; w];
    let mut syy = vec![0f32; w];
    let mut max_val = f32::NEG_INFINITY;

    for (y, eig_row) in eig.chunks_exact_mut(w).enumerate() {
        for k in 0..b {
            let r = reflect101(y as isize - anchor + k as isize, h);
            if tags[r % b] != r {
                tensor_row(img, r, b, &mut scratch, &mut ring[r % b]);
                tags[r % b] = r;
            }
        }
        // Vertical box sum over the block's rows (in window order, as a box filter adds them),
        // then calcMinEigenVal. blockSize 3 (VINS) sums its three rows inline.
        let eigen = |e: &mut f32, xx: f32, xy: f32, yy: f32| {
            let a = xx * half_s2;
            let bb = xy * s2;
            let c = yy * half_s2;
            *e = (a + c) - ((a - c) * (a - c) + bb * bb).sqrt();
        };
        let row_at = |k: usize| &ring[reflect101(y as isize - anchor + k as isize, h) % b];
        if b == 3 {
            let (r0, r1, r2) = (row_at(0), row_at(1), row_at(2));
            for (((e, (&xx0, (&xx1, &xx2))), (&xy0, (&xy1, &xy2))), (&yy0, (&yy1, &yy2))) in eig_row
                .iter_mut()
                .zip(r0.xx.iter().zip(r1.xx.iter().zip(&r2.xx)))
                .zip(r0.xy.iter().zip(r1.xy.iter().zip(&r2.xy)))
                .zip(r0.yy.iter().zip(r1.yy.iter().zip(&r2.yy)))
            {
                eigen(e, xx0 + xx1 + xx2, xy0 + xy1 + xy2, yy0 + yy1 + yy2);
            }
        } else {
            for k in 0..b {
                let t = row_at(k);
                if k == 0 {
                    sxx.copy_from_slice(&t.xx);
                    sxy.copy_from_slice(&t.xy);
                    syy.copy_from_slice(&t.yy);
                } else {
                    add_assign(&mut sxx, &t.xx);
                    add_assign(&mut sxy, &t.xy);
                    add_assign(&mut syy, &t.yy);
                }
            }
            for (((e, &xx), &xy), &yy) in eig_row.iter_mut().zip(&sxx).zip(&sxy).zip(&syy) {
                eigen(e, xx, xy, yy);
            }
        }
        match mask {
            None => max_val = eig_row.iter().fold(max_val, |m, &v| m.max(v)),
            Some(m) => {
                for (&v, &mk) in eig_row.iter().zip(m.row(y)) {
                    if mk != 0 && v > max_val {
                        max_val = v;
                    }
                }
            }
        }
    }
    max_val
}

/// Structure-tensor products of one row, box-summed horizontally.
struct TensorRow {
    xx: Vec<f32>,
    xy: Vec<f32>,
    yy: Vec<f32>,
}

impl TensorRow {
    fn new(w: usize) -> Self {
        Self {
            xx: vec![0.0; w],
            xy: vec![0.0; w],
            yy: vec![0.0; w],
        }
    }
}

/// Per-row work buffers of [`tensor_row`].
struct Scratch {
    /// Vertical Sobel passes: `[1 2 1]^T` smoothing and `[-1 0 1]^T` difference per column.
    vsmooth: Vec<i16>,
    vdiff: Vec<i16>,
    /// Products on a row padded by the box filter's reflected border (`w + b - 1`).
    pxx: Vec<f32>,
    pxy: Vec<f32>,
    pyy: Vec<f32>,
}

impl Scratch {
    fn new(w: usize, b: usize) -> Self {
        Self {
            vsmooth: vec![0; w],
            vdiff: vec![0; w],
            pxx: vec![0.0; w + b - 1],
            pxy: vec![0.0; w + b - 1],
            pyy: vec![0.0; w + b - 1],
        }
    }
}

/// Sobel gradients of row `r`, their products, and the horizontal `b`-box sum into `out`.
fn tensor_row(img: &GrayImage, r: usize, b: usize, s: &mut Scratch, out: &mut TensorRow) {
    let (w, h) = (img.width, img.height);
    let up = img.row(reflect101(r as isize - 1, h));
    let mid = img.row(r);
    let down = img.row(reflect101(r as isize + 1, h));
    // Separable 3x3 Sobel: vertical pass per column (exact in i16: |values| <= 1020).
    for ((((vs, vd), &u), &m), &d) in s
        .vsmooth
        .iter_mut()
        .zip(s.vdiff.iter_mut())
        .zip(up)
        .zip(mid)
        .zip(down)
    {
        *vs = u as i16 + 2 * m as i16 + d as i16;
        *vd = d as i16 - u as i16;
    }
    // Horizontal pass, written into the padded product row at offset `anchor`.
    let anchor = b / 2;
    let (vs, vd) = (&s.vsmooth, &s.vdiff);
    {
        let pxx = &mut s.pxx[anchor..anchor + w];
        let pxy = &mut s.pxy[anchor..anchor + w];
        let pyy = &mut s.pyy[anchor..anchor + w];
        let product = |x_left: usize, x: usize, x_right: usize| {
            let dx = (vs[x_right] - vs[x_left]) as i32;
            let dy = (vd[x_left] + 2 * vd[x] + vd[x_right]) as i32;
            ((dx * dx) as f32, (dx * dy) as f32, (dy * dy) as f32)
        };
        // Borders (BORDER_REFLECT_101 columns), then the interior without index arithmetic.
        for x in [0, w - 1] {
            let l = reflect101(x as isize - 1, w);
            let rr = reflect101(x as isize + 1, w);
            (pxx[x], pxy[x], pyy[x]) = product(l, x, rr);
        }
        if w >= 3 {
            let inner = w - 2;
            for (((((xx, xy), yy), (&sl, &sr)), (&dl, &dm)), &dr) in pxx[1..w - 1]
                .iter_mut()
                .zip(pxy[1..w - 1].iter_mut())
                .zip(pyy[1..w - 1].iter_mut())
                .zip(vs[..inner].iter().zip(&vs[2..]))
                .zip(vd[..inner].iter().zip(&vd[1..w - 1]))
                .zip(&vd[2..])
            {
                let dx = (sr - sl) as i32;
                let dy = (dl + 2 * dm + dr) as i32;
                *xx = (dx * dx) as f32;
                *xy = (dx * dy) as f32;
                *yy = (dy * dy) as f32;
            }
        }
    }
    // Reflected border of the box filter on the product row (boxFilter, BORDER_REFLECT_101).
    for buf in [&mut s.pxx, &mut s.pxy, &mut s.pyy] {
        for i in (0..anchor).chain(anchor + w..w + b - 1) {
            buf[i] = buf[anchor + reflect101(i as isize - anchor as isize, w)];
        }
    }
    for (dst, src) in [
        (&mut out.xx, &s.pxx),
        (&mut out.xy, &s.pxy),
        (&mut out.yy, &s.pyy),
    ] {
        if b == 3 {
            for (((d, &a), &m), &c) in dst.iter_mut().zip(src).zip(&src[1..]).zip(&src[2..]) {
                *d = a + m + c;
            }
        } else {
            dst.copy_from_slice(&src[..w]);
            for k in 1..b {
                add_assign(dst, &src[k..k + w]);
            }
        }
    }
}

fn add_assign(dst: &mut [f32], src: &[f32]) {
    for (d, &s) in dst.iter_mut().zip(src) {
        *d += s;
    }
}

/// Raster indices of pixels (off the 1-px border, inside the mask) whose response is above
/// `thresh` and equal to the 3x3 dilation of the thresholded map. For `thresh >= 0` that is
/// `v > thresh` and `v` equal to the raw 3x3 maximum (a neighbour zeroed by the threshold is
/// below `v` anyway). The dilation is separable (row max of 3, then column max of 3) and runs
/// as branch-free row loops; only the rare flagged pixels are visited one by one.
fn local_maxima(
    eig: &[f32],
    w: usize,
    h: usize,
    thresh: f32,
    mask: Option<&GrayImage>,
) -> Vec<u32> {
    let mut out = Vec::new();
    let inner = w - 2;
    // Row maxima of rows y-1, y, y+1 (entry i is the max around column i + 1).
    let mut hmax = [vec![0f32; inner], vec![0f32; inner], vec![0f32; inner]];
    let row_max = |y: usize, dst: &mut [f32]| {
        let r = &eig[y * w..(y + 1) * w];
        for (((d, &a), &b), &c) in dst.iter_mut().zip(r).zip(&r[1..]).zip(&r[2..]) {
            *d = max_f32(max_f32(a, b), c);
        }
    };
    row_max(0, &mut hmax[0]);
    row_max(1, &mut hmax[1]);
    let mut flags = vec![0u8; inner];
    for y in 1..h - 1 {
        row_max(y + 1, &mut hmax[(y + 1) % 3]);
        let (up, mid, down) = (&hmax[(y - 1) % 3], &hmax[y % 3], &hmax[(y + 1) % 3]);
        let v_row = &eig[y * w + 1..y * w + 1 + inner];
        for ((((f, &v), &u), &m), &d) in flags.iter_mut().zip(v_row).zip(up).zip(mid).zip(down) {
            let dil = max_f32(max_f32(u, m), d);
            *f = ((v > thresh) & (v >= dil)) as u8;
        }
        if let Some(m) = mask {
            for (f, &mk) in flags.iter_mut().zip(&m.row(y)[1..w - 1]) {
                *f &= (mk != 0) as u8;
            }
        }
        for (c, chunk) in flags.chunks(8).enumerate() {
            if chunk.iter().fold(0u8, |acc, &f| acc | f) == 0 {
                continue;
            }
            for (k, &f) in chunk.iter().enumerate() {
                if f != 0 {
                    out.push((y * w + 1 + c * 8 + k) as u32);
                }
            }
        }
    }
    out
}

/// `max` that compiles to a plain vector max (no NaN handling; responses are never NaN).
fn max_f32(a: f32, b: f32) -> f32 {
    if a > b { a } else { b }
}

/// Sorts candidates strongest first and applies `maxCorners` / `minDistance` as OpenCV.
fn select_with_min_distance(
    candidates: &[u32],
    eig: &[f32],
    w: usize,
    h: usize,
    p: &CornerParams,
) -> Vec<[f32; 2]> {
    let mut order: Vec<(f32, u32)> = candidates.iter().map(|&i| (eig[i as usize], i)).collect();
    // greaterThanPtr: larger response first; on ties the larger address (later pixel) first.
    order.sort_unstable_by(|a, b| b.0.total_cmp(&a.0).then(b.1.cmp(&a.1)));
    let limit = if p.max_corners == 0 {
        usize::MAX
    } else {
        p.max_corners
    };
    let to_xy = |i: u32| [(i as usize % w) as f32, (i as usize / w) as f32];

    let mut corners = Vec::new();
    // OpenCV's `minDistance >= 1` test; a NaN distance also takes this branch.
    if p.min_distance_px.is_nan() || p.min_distance_px < 1.0 {
        corners.extend(order.iter().take(limit).map(|&(_, i)| to_xy(i)));
        return corners;
    }
    // `cvRound(minDistance)` cells; a neighbour closer than minDistance lies in the 3x3 cells.
    let cell = (p.min_distance_px.round_ties_even() as usize).max(1);
    let (gw, gh) = (w.div_ceil(cell), h.div_ceil(cell));
    let mut grid: Vec<Vec<[f32; 2]>> = vec![Vec::new(); gw * gh];
    let min_d2 = p.min_distance_px * p.min_distance_px;
    for &(_, i) in &order {
        let [x, y] = to_xy(i);
        let (cx, cy) = (i as usize % w / cell, i as usize / w / cell);
        let (x1, x2) = (cx.saturating_sub(1), (cx + 1).min(gw - 1));
        let (y1, y2) = (cy.saturating_sub(1), (cy + 1).min(gh - 1));
        let too_close = (y1..=y2).any(|yy| {
            grid[yy * gw + x1..=yy * gw + x2].iter().any(|c| {
                c.iter().any(|q| {
                    let (dx, dy) = (x - q[0], y - q[1]);
                    ((dx * dx + dy * dy) as f64) < min_d2
                })
            })
        });
        if !too_close {
            grid[cy * gw + cx].push([x, y]);
            corners.push([x, y]);
            if corners.len() == limit {
                break;
            }
        }
    }
    corners
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Anti-aliased checkerboard: squares of `side` px, a square corner at (`ox`, `oy`); grey
    /// 40 and 210, each pixel the mean of 8x8 samples over its footprint (pixel centres at
    /// integers).
    fn checkerboard(w: usize, h: usize, side: f64, ox: f64, oy: f64) -> GrayImage {
        const S: usize = 8;
        let mut img = GrayImage::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let mut white = 0;
                for sy in 0..S {
                    for sx in 0..S {
                        let u = x as f64 - 0.5 + (sx as f64 + 0.5) / S as f64;
                        let v = y as f64 - 0.5 + (sy as f64 + 0.5) / S as f64;
                        let parity = ((u - ox) / side).floor() + ((v - oy) / side).floor();
                        white += (parity.rem_euclid(2.0) == 0.0) as usize;
                    }
                }
                img.data[y * w + x] = (40.0 + 170.0 * white as f64 / (S * S) as f64).round() as u8;
            }
        }
        img
    }

    /// Smooth blobs plus hashed texture, a stand-in for a natural image.
    fn textured(w: usize, h: usize) -> GrayImage {
        let mut img = GrayImage::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let (fx, fy) = (x as f64, y as f64);
                let smooth =
                    60.0 * ((fx / 9.0).sin() * (fy / 13.0).cos() + (fx * fy / 900.0).sin());
                let noise = ((x as u64 * 73_856_093) ^ (y as u64 * 19_349_663)) % 23;
                img.data[y * w + x] = (128.0 + smooth + noise as f64).clamp(0.0, 255.0) as u8;
            }
        }
        img
    }

    /// Straightforward goodFeaturesToTrack from its definition: every interior pixel checked
    /// against its thresholded 3x3 neighbourhood, a full sort, and an O(n^2) distance check.
    fn reference(img: &GrayImage, p: &CornerParams, mask: Option<&GrayImage>) -> Vec<[f32; 2]> {
        let (w, h) = (img.width, img.height);
        let eig = corner_min_eigen_val(img, p.block_size);
        let allowed = |x: usize, y: usize| mask.is_none_or(|m| m.get(x, y) != 0);
        let max = (0..w * h)
            .filter(|&i| allowed(i % w, i / w))
            .map(|i| eig[i])
            .fold(f32::NEG_INFINITY, f32::max);
        let thresh = (max as f64 * p.quality_level) as f32;
        let t = |i: usize| if eig[i] > thresh { eig[i] } else { 0.0 };
        let mut cands = Vec::new();
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                let v = t(y * w + x);
                let dil = (0..9)
                    .map(|k| t((y + k / 3 - 1) * w + x + k % 3 - 1))
                    .fold(0.0f32, f32::max);
                if v != 0.0 && v == dil && allowed(x, y) {
                    cands.push((v, y * w + x));
                }
            }
        }
        cands.sort_by(|a, b| b.0.total_cmp(&a.0).then(b.1.cmp(&a.1)));
        let mut out: Vec<[f32; 2]> = Vec::new();
        for (_, i) in cands {
            let q = [(i % w) as f32, (i / w) as f32];
            let far = out.iter().all(|o| {
                let d2 = (q[0] - o[0]).powi(2) + (q[1] - o[1]).powi(2);
                d2 as f64 >= p.min_distance_px * p.min_distance_px
            });
            if far {
                out.push(q);
                if out.len() == p.max_corners {
                    break;
                }
            }
        }
        out
    }

    #[test]
    fn checkerboard_inner_corners_found_within_one_pixel() {
        let (w, h, side, ox, oy) = (240, 190, 24.0, 5.3, 7.6);
        let img = checkerboard(w, h, side, ox, oy);
        let p = CornerParams {
            max_corners: 0,
            min_distance_px: 10.0,
            ..CornerParams::default()
        };
        let found = good_features_to_track(&img, &p, None);
        let mut truth = Vec::new();
        for j in 0..8 {
            for i in 0..10 {
                let (x, y) = (ox + i as f64 * side, oy + j as f64 * side);
                if x >= 3.0 && y >= 3.0 && x <= (w - 4) as f64 && y <= (h - 4) as f64 {
                    truth.push([x, y]);
                }
            }
        }
        assert_eq!(truth.len(), 80);
        let dist = |a: [f64; 2], b: [f32; 2]| (a[0] - b[0] as f64).hypot(a[1] - b[1] as f64);
        for t in &truth {
            let best = found
                .iter()
                .map(|&f| dist(*t, f))
                .fold(f64::INFINITY, f64::min);
            assert!(best <= 1.0, "corner {t:?} missed (nearest {best:.2} px)");
        }
        for f in &found {
            let best = truth
                .iter()
                .map(|&t| dist(t, *f))
                .fold(f64::INFINITY, f64::min);
            assert!(
                best <= 1.0,
                "spurious corner {f:?} ({best:.2} px from the grid)"
            );
        }
        assert_eq!(found.len(), truth.len());
    }

    #[test]
    fn equal_responses_come_in_opencv_order() {
        // Six identical bright squares: by mirror symmetry all 24 square corners have exactly
        // the same response, so the order is OpenCV's tie rule alone (later raster position
        // first); the list is what cv2.goodFeaturesToTrack(img, 100, 0.01, 3) returns.
        let mut img = GrayImage::from_vec(90, 60, vec![50; 90 * 60]).unwrap();
        for (sx, sy) in [(10, 10), (40, 10), (70, 10), (10, 40), (40, 40), (70, 40)] {
            for y in sy..sy + 10 {
                img.data[y * 90 + sx..y * 90 + sx + 10].fill(200);
            }
        }
        let p = CornerParams {
            max_corners: 100,
            min_distance_px: 3.0,
            ..CornerParams::default()
        };
        let got = good_features_to_track(&img, &p, None);
        let mut want = Vec::new();
        for y in [49.0, 40.0, 19.0, 10.0] {
            for x in [79.0, 70.0, 49.0, 40.0, 19.0, 10.0] {
                want.push([x, y]);
            }
        }
        assert_eq!(got, want);
    }

    #[test]
    fn min_distance_max_corners_and_order_match_the_definition() {
        let img = textured(200, 150);
        let eig = corner_min_eigen_val(&img, 3);
        for (max_corners, min_distance_px) in [(40, 12.0), (0, 7.5), (500, 0.0), (5, 30.0)] {
            let p = CornerParams {
                max_corners,
                min_distance_px,
                ..CornerParams::default()
            };
            let got = good_features_to_track(&img, &p, None);
            assert_eq!(got, reference(&img, &p, None), "{p:?}");
            assert!(!got.is_empty());
            if max_corners > 0 {
                assert!(got.len() <= max_corners);
            }
            let resp: Vec<f32> = got
                .iter()
                .map(|c| eig[c[1] as usize * 200 + c[0] as usize])
                .collect();
            assert!(resp.windows(2).all(|r| r[0] >= r[1]), "not strongest first");
            for (i, a) in got.iter().enumerate() {
                for b in &got[..i] {
                    let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt() as f64;
                    assert!(
                        min_distance_px < 1.0 || d >= min_distance_px,
                        "{a:?} {b:?} {d}"
                    );
                }
            }
        }
        // The cap binds: 40 requested, far more available at that spacing.
        let p = CornerParams {
            max_corners: 40,
            min_distance_px: 12.0,
            ..CornerParams::default()
        };
        assert_eq!(good_features_to_track(&img, &p, None).len(), 40);
    }

    #[test]
    fn mask_restricts_corners_and_the_quality_reference() {
        let (w, h) = (200, 150);
        let img = textured(w, h);
        let mut mask = GrayImage::new(w, h);
        for y in 20..130 {
            mask.data[y * w + 110..y * w + 190].fill(255);
        }
        let p = CornerParams {
            max_corners: 0,
            min_distance_px: 8.0,
            ..CornerParams::default()
        };
        let got = good_features_to_track(&img, &p, Some(&mask));
        assert!(got.len() > 10);
        assert!(
            got.iter()
                .all(|c| mask.get(c[0] as usize, c[1] as usize) != 0)
        );
        assert_eq!(got, reference(&img, &p, Some(&mask)));
        // A mask of the wrong size allows nothing.
        assert!(good_features_to_track(&img, &p, Some(&GrayImage::new(w, h - 1))).is_empty());
    }

    #[test]
    fn min_eigen_val_matches_the_formula_with_reflected_borders() {
        let img = textured(37, 23);
        let (w, h) = (img.width, img.height);
        let px = |x: isize, y: isize| img.get(reflect101(x, w), reflect101(y, h)) as f64;
        for b in [3usize, 5, 2, 1] {
            let eig = corner_min_eigen_val(&img, b);
            let scale = 1.0 / (4.0 * b as f64 * 255.0);
            // Sobel at any pixel, its border read through BORDER_REFLECT_101.
            let sobel = |x: isize, y: isize| {
                let dx = px(x + 1, y - 1) + 2.0 * px(x + 1, y) + px(x + 1, y + 1)
                    - px(x - 1, y - 1)
                    - 2.0 * px(x - 1, y)
                    - px(x - 1, y + 1);
                let dy = px(x - 1, y + 1) + 2.0 * px(x, y + 1) + px(x + 1, y + 1)
                    - px(x - 1, y - 1)
                    - 2.0 * px(x, y - 1)
                    - px(x + 1, y - 1);
                (dx * scale, dy * scale)
            };
            let a0 = (b / 2) as isize;
            for y in 0..h as isize {
                for x in 0..w as isize {
                    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
                    for j in 0..b as isize {
                        for i in 0..b as isize {
                            // boxFilter reflects the tensor image, not the source.
                            let (qx, qy) = (reflect101(x - a0 + i, w), reflect101(y - a0 + j, h));
                            let (dx, dy) = sobel(qx as isize, qy as isize);
                            sxx += dx * dx;
                            sxy += dx * dy;
                            syy += dy * dy;
                        }
                    }
                    let (a, c) = (sxx / 2.0, syy / 2.0);
                    let want = (a + c) - ((a - c).powi(2) + sxy * sxy).sqrt();
                    let got = eig[y as usize * w + x as usize] as f64;
                    // f32 cancellation in `(a + c) - sqrt(..)` is relative to the trace.
                    let tol = 1e-6 * (a + c) + 1e-12;
                    assert!(
                        (got - want).abs() <= tol,
                        "b {b} ({x},{y}): {got} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn degenerate_inputs_give_no_corners() {
        let p = CornerParams::default();
        let flat = GrayImage::from_vec(50, 40, vec![77; 2000]).unwrap();
        assert!(good_features_to_track(&flat, &p, None).is_empty());
        assert!(good_features_to_track(&GrayImage::new(2, 9), &p, None).is_empty());
        assert!(good_features_to_track(&GrayImage::new(0, 0), &p, None).is_empty());
        let zero_block = CornerParams { block_size: 0, ..p };
        assert!(good_features_to_track(&textured(30, 30), &zero_block, None).is_empty());
        assert!(corner_min_eigen_val(&GrayImage::new(0, 5), 3).is_empty());
        assert_eq!(corner_min_eigen_val(&textured(1, 1), 3), vec![0.0]);
    }
}
