//! Pyramidal Lucas–Kanade sparse optical flow with the semantics of OpenCV's
//! `calcOpticalFlowPyrLK` (its `LKTrackerInvoker`), on pyramids from [`super::pyramid::build`].
//!
//! Per point and level, coarse to fine: the window around the previous point is sampled
//! bilinearly in the previous image and its Scharr derivatives (fixed point, 14-bit weights,
//! intensities kept with 5 fractional bits), giving the spatial gradient matrix `G`; points
//! whose minimum eigenvalue of `G / window area` is below the threshold are dropped. Then
//! Gauss–Newton steps `delta = G^-1 b`, `b = sum (J - I) grad I`, until `|delta| <= epsilon`,
//! the iteration cap, or an oscillation (a step nearly opposite the previous one: OpenCV then
//! takes back half of it and stops). Windows may reach past the image into OpenCV's border
//! (`BORDER_REFLECT_101` for the images, zero derivatives), and a point is lost only when its
//! window lies wholly outside it at level 0, as in OpenCV.

use super::pyramid::{Pyramid, PyramidLevel, reflect101};

/// Parameters of [`track`]; `Default` is VINS-Fusion's call of `calcOpticalFlowPyrLK`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LkParams {
    /// Window side in pixels (odd; at least 3).
    pub window: usize,
    /// Coarsest level used (0 = no pyramid); capped by the pyramids' depth and, as in
    /// `buildOpticalFlowPyramid`, to levels larger than the window.
    pub max_level: usize,
    /// Iteration cap per level (`TermCriteria::COUNT`, clamped to 0..=100 as OpenCV does).
    pub max_iterations: usize,
    /// Stop when a step is at most this long in pixels (`TermCriteria::EPS`).
    pub epsilon: f32,
    /// Minimum eigenvalue of the spatial gradient matrix divided by the window area, in
    /// OpenCV's units (derivatives as Scharr sums / 32, products scaled by 2^-20 then).
    pub min_eig_threshold: f32,
}

impl Default for LkParams {
    fn default() -> Self {
        LkParams {
            window: 21,
            max_level: 3,
            max_iterations: 30,
            epsilon: 0.01,
            min_eig_threshold: 1e-4,
        }
    }
}

/// Bilinear weights with `W_BITS` fractional bits, as `LKTrackerInvoker` computes them.
const W_BITS: u32 = 14;
/// Scale from the integer sums of derivative products to OpenCV's float `A` and `b`.
const FLT_SCALE: f32 = 1.0 / (1u32 << 20) as f32;
/// [`mismatch`] sums carry the weights' `2^W_BITS` where OpenCV's carry `2^5`.
const B_SCALE: f32 = FLT_SCALE / (1u32 << (W_BITS - 5)) as f32;

/// Tracks `points` (pixel coordinates in `prev`'s level 0) into `next`.
///
/// `initial`: guesses for the positions in `next` (OpenCV's `OPTFLOW_USE_INITIAL_FLOW`),
/// used at the coarsest level; a point without a guess (shorter slice) starts at itself.
/// Returns, per point, the tracked position or `None` (window wholly outside the image at
/// level 0, too little texture, or a non-finite input). A returned position may lie slightly
/// outside the image; the caller applies its own border check, as VINS-Fusion's `inBorder`.
pub fn track(
    prev: &Pyramid,
    next: &Pyramid,
    points: &[[f32; 2]],
    initial: Option<&[[f32; 2]]>,
    p: &LkParams,
) -> Vec<Option<[f32; 2]>> {
    let win = p.window;
    let n_levels = prev.levels.len().min(next.levels.len());
    if win < 3 || n_levels == 0 || !same_sizes(prev, next, n_levels) {
        return vec![None; points.len()];
    }
    let base = &prev.levels[0].image;
    if base.width == 0 || base.height == 0 {
        return vec![None; points.len()];
    }
    // Levels used: as buildOpticalFlowPyramid, a level is kept only if larger than the window.
    let mut max_level = p.max_level.min(n_levels - 1);
    while max_level > 0 {
        let im = &prev.levels[max_level].image;
        if im.width > win && im.height > win {
            break;
        }
        max_level -= 1;
    }
    let criteria = Criteria {
        max_iterations: p.max_iterations.min(100),
        epsilon_sq: {
            let e = if p.epsilon.is_finite() {
                p.epsilon.clamp(0.0, 10.0)
            } else {
                0.01
            };
            e * e
        },
        min_eig_threshold: p.min_eig_threshold,
    };
    let mut ws = Workspace::new(win);
    points
        .iter()
        .enumerate()
        .map(|(i, &pt)| {
            let guess = initial.and_then(|g| g.get(i).copied());
            track_point(prev, next, pt, guess, max_level, &criteria, &mut ws)
        })
        .collect()
}

fn same_sizes(a: &Pyramid, b: &Pyramid, n: usize) -> bool {
    (0..n).all(|l| {
        let (x, y) = (&a.levels[l].image, &b.levels[l].image);
        x.width == y.width && x.height == y.height
    })
}

struct Criteria {
    max_iterations: usize,
    epsilon_sq: f32,
    min_eig_threshold: f32,
}

/// Per-call scratch buffers. Window rows are stored with a stride rounded up to a multiple of
/// 8 so row loops run on whole vectors; the padding columns of the derivative windows are zero,
/// so they add nothing to the sums.
struct Workspace {
    win: usize,
    stride: usize,
    /// Previous-image window, intensities x 32 (5 fractional bits).
    i_win: Vec<i16>,
    dx_win: Vec<i16>,
    dy_win: Vec<i16>,
    /// Border case: `(win + 1)` rows of `stride + 1` pixels gathered with OpenCV's border.
    patch_u8: Vec<u8>,
    patch_dx: Vec<i16>,
    patch_dy: Vec<i16>,
    /// The next-image window widened to i16, at offsets 0 and 1 (see [`mismatch`]).
    j_row: Vec<i16>,
}

impl Workspace {
    fn new(win: usize) -> Self {
        let stride = win.div_ceil(8) * 8;
        let patch = (win + 1) * (stride + 1);
        Workspace {
            win,
            stride,
            i_win: vec![0; win * stride],
            dx_win: vec![0; win * stride],
            dy_win: vec![0; win * stride],
            patch_u8: vec![0; patch],
            patch_dx: vec![0; patch],
            patch_dy: vec![0; patch],
            j_row: vec![0; 2 * (win + 1) * stride],
        }
    }
}

/// Bilinear weights `[w00, w01, w10, w11]` summing to `2^W_BITS`, rounded as OpenCV's
/// `cvRound` (ties to even).
fn weights(a: f32, b: f32) -> [i32; 4] {
    let s = (1 << W_BITS) as f32;
    let w00 = round_ties_even_i32((1.0 - a) * (1.0 - b) * s);
    let w01 = round_ties_even_i32(a * (1.0 - b) * s);
    let w10 = round_ties_even_i32((1.0 - a) * b * s);
    [w00, w01, w10, (1 << W_BITS) - w00 - w01 - w10]
}

fn track_point(
    prev: &Pyramid,
    next: &Pyramid,
    pt: [f32; 2],
    guess: Option<[f32; 2]>,
    max_level: usize,
    c: &Criteria,
    ws: &mut Workspace,
) -> Option<[f32; 2]> {
    if !(pt[0].is_finite() && pt[1].is_finite()) {
        return None;
    }
    let guess = match guess {
        Some(g) if !(g[0].is_finite() && g[1].is_finite()) => return None,
        g => g,
    };
    let half = (ws.win as f32 - 1.0) * 0.5;
    // Current estimate in the current level's coordinates (OpenCV's nextPts[ptidx]).
    let mut est = [0.0f32; 2];
    for level in (0..=max_level).rev() {
        let scale = 1.0 / (1u32 << level) as f32;
        let prev_pt = [pt[0] * scale, pt[1] * scale];
        est = if level == max_level {
            match guess {
                Some(g) => [g[0] * scale, g[1] * scale],
                None => prev_pt,
            }
        } else {
            [est[0] * 2.0, est[1] * 2.0]
        };
        match track_level(
            &prev.levels[level],
            &next.levels[level],
            prev_pt,
            est,
            half,
            c,
            ws,
        ) {
            LevelResult::Tracked(e) => est = e,
            // Coarser levels that fail leave the estimate for the next finer level, as OpenCV.
            LevelResult::Lost(e) => {
                if level == 0 {
                    return None;
                }
                est = e;
            }
        }
    }
    Some(est)
}

enum LevelResult {
    Tracked([f32; 2]),
    Lost([f32; 2]),
}

/// Integer top-left corner of a window, or `None` when OpenCV would reject it: the corner must
/// lie in `[-win, size)` on both axes, i.e. the window (plus the bilinear neighbour) touches
/// the image.
fn corner(p: [f32; 2], win: usize, w: usize, h: usize) -> Option<(isize, isize)> {
    let lo = -(win as f32);
    if !(p[0] >= lo && p[0] < w as f32 && p[1] >= lo && p[1] < h as f32) {
        return None;
    }
    // floor() of an in-range value without the library call baseline x86-64 needs for it:
    // truncate, then step down for negative non-integers.
    let floor = |v: f32| {
        let t = v as isize;
        if (t as f32) > v { t - 1 } else { t }
    };
    Some((floor(p[0]), floor(p[1])))
}

/// The previous image's window around `prev_pt` (intensities and derivatives into `ws`) and
/// its gradient matrix; `None` when the window misses the image or the matrix is too weak
/// (OpenCV's `minEigThreshold` test).
fn previous_window(
    pl: &PyramidLevel,
    prev_pt: [f32; 2],
    half: f32,
    c: &Criteria,
    ws: &mut Workspace,
) -> Option<Gradient> {
    let win = ws.win;
    let stride = ws.stride;
    let (w, h) = (pl.image.width, pl.image.height);
    let p0 = [prev_pt[0] - half, prev_pt[1] - half];
    let (ix, iy) = corner(p0, win, w, h)?;
    let wt = weights(p0[0] - ix as f32, p0[1] - iy as f32);

    // Previous window: intensities and derivatives, and the gradient matrix sums.
    let inside = ix >= 0 && iy >= 0 && ix as usize + stride < w && iy as usize + win < h;
    {
        let Workspace {
            i_win,
            dx_win,
            dy_win,
            patch_u8,
            patch_dx,
            patch_dy,
            ..
        } = ws;
        // Rows of the source region: either straight from the level or from the gathered patch.
        let (img, dxs, dys, row_step, off) = if inside {
            let off = iy as usize * w + ix as usize;
            (&pl.image.data[..], &pl.dx[..], &pl.dy[..], w, off)
        } else {
            gather_u8(&pl.image.data, w, h, ix, iy, win + 1, stride + 1, patch_u8);
            gather_i16(&pl.dx, w, h, ix, iy, win + 1, stride + 1, patch_dx);
            gather_i16(&pl.dy, w, h, ix, iy, win + 1, stride + 1, patch_dy);
            (&patch_u8[..], &patch_dx[..], &patch_dy[..], stride + 1, 0)
        };
        for y in 0..win {
            let r0 = off + y * row_step;
            let r1 = r0 + row_step;
            let out = y * stride..(y + 1) * stride;
            interp_u8_row(
                &img[r0..r0 + stride + 1],
                &img[r1..r1 + stride + 1],
                wt,
                &mut i_win[out.clone()],
            );
            let dxr = &mut dx_win[out.clone()];
            interp_i16_row(
                &dxs[r0..r0 + stride + 1],
                &dxs[r1..r1 + stride + 1],
                wt,
                dxr,
            );
            dxr[win..].fill(0);
            let dyr = &mut dy_win[out];
            interp_i16_row(
                &dys[r0..r0 + stride + 1],
                &dys[r1..r1 + stride + 1],
                wt,
                dyr,
            );
            dyr[win..].fill(0);
        }
    }
    // The window's padding columns are zero in dx and dy, so whole-window dot products are the
    // window sums.
    let (a11, a12, a22) = (
        dot_blocked(&ws.dx_win, &ws.dx_win, WIDE_BLOCK),
        dot_blocked(&ws.dx_win, &ws.dy_win, WIDE_BLOCK),
        dot_blocked(&ws.dy_win, &ws.dy_win, WIDE_BLOCK),
    );
    let (a11, a12, a22) = (
        a11 as f32 * FLT_SCALE,
        a12 as f32 * FLT_SCALE,
        a22 as f32 * FLT_SCALE,
    );
    let det = a11 * a22 - a12 * a12;
    let min_eig =
        (a22 + a11 - ((a11 - a22) * (a11 - a22) + 4.0 * a12 * a12).sqrt()) / (2 * win * win) as f32;
    if min_eig.is_nan() || min_eig < c.min_eig_threshold || det < f32::EPSILON {
        return None;
    }
    Some(Gradient { a11, a12, a22, det })
}

/// The spatial gradient matrix `[[a11, a12], [a12, a22]]` of a window and its determinant.
struct Gradient {
    a11: f32,
    a12: f32,
    a22: f32,
    det: f32,
}

fn track_level(
    pl: &PyramidLevel,
    nl: &PyramidLevel,
    prev_pt: [f32; 2],
    est: [f32; 2],
    half: f32,
    c: &Criteria,
    ws: &mut Workspace,
) -> LevelResult {
    let Some(Gradient { a11, a12, a22, det }) = previous_window(pl, prev_pt, half, c, ws) else {
        return LevelResult::Lost(est);
    };
    let (win, stride) = (ws.win, ws.stride);
    let inv_det = 1.0 / det;
    // `sum I dx`, `sum I dy` of the fixed previous window, in the scale of [`mismatch`]'s sums.
    let (cx, cy) = (
        dot_blocked(&ws.i_win, &ws.dx_win, WIDE_BLOCK),
        dot_blocked(&ws.i_win, &ws.dy_win, WIDE_BLOCK),
    );
    let (cx, cy) = (cx << (W_BITS - 5), cy << (W_BITS - 5));

    let (nw, nh) = (nl.image.width, nl.image.height);
    let mut np = [est[0] - half, est[1] - half];
    let mut out = est;
    let mut prev_delta = [0.0f32; 2];
    // The split sums of [`mismatch`] depend only on the window's integer corner, not on the
    // bilinear weights: once the steps are sub-pixel the corner repeats, and the sums are
    // re-used (the result is the same as recomputing them).
    let mut cached: Option<((isize, isize), SplitSums)> = None;
    for j in 0..c.max_iterations {
        let Some((jx, jy)) = corner(np, win, nw, nh) else {
            return LevelResult::Lost(out);
        };
        let wt = weights(np[0] - jx as f32, np[1] - jy as f32);
        let sums = match cached {
            Some((at, sums)) if at == (jx, jy) => sums,
            _ => {
                let inside =
                    jx >= 0 && jy >= 0 && jx as usize + stride < nw && jy as usize + win < nh;
                let (img, row_step, off) = if inside {
                    (&nl.image.data[..], nw, jy as usize * nw + jx as usize)
                } else {
                    gather_u8(
                        &nl.image.data,
                        nw,
                        nh,
                        jx,
                        jy,
                        win + 1,
                        stride + 1,
                        &mut ws.patch_u8,
                    );
                    (&ws.patch_u8[..], stride + 1, 0)
                };
                let rows = WindowRows {
                    img,
                    off,
                    step: row_step,
                };
                let sums = mismatch(&rows, win, &ws.dx_win, &ws.dy_win, &mut ws.j_row);
                cached = Some(((jx, jy), sums));
                sums
            }
        };
        let (b1, b2) = sums.weighted(wt);
        let (b1, b2) = ((b1 - cx) as f32 * B_SCALE, (b2 - cy) as f32 * B_SCALE);
        let delta = [
            (a12 * b2 - a22 * b1) * inv_det,
            (a12 * b1 - a11 * b2) * inv_det,
        ];
        np = [np[0] + delta[0], np[1] + delta[1]];
        out = [np[0] + half, np[1] + half];
        if delta[0] * delta[0] + delta[1] * delta[1] <= c.epsilon_sq {
            break;
        }
        if j > 0
            && (delta[0] + prev_delta[0]).abs() < 0.01
            && (delta[1] + prev_delta[1]).abs() < 0.01
        {
            // Oscillating around the optimum: back up half a step and stop, as OpenCV.
            out = [out[0] - delta[0] * 0.5, out[1] - delta[1] * 0.5];
            break;
        }
        prev_delta = delta;
    }
    LevelResult::Tracked(out)
}

/// Rounds to the nearest integer (ties to even) by adding `1.5 * 2^23`, which leaves the
/// integer in the low mantissa bits; valid for `|s| < 2^22`. Unlike `round()` and `as`, this is
/// plain vector arithmetic on baseline x86-64.
#[inline(always)]
fn round_to_i16(s: f32) -> i16 {
    const MAGIC: f32 = 12_582_912.0;
    ((s + MAGIC).to_bits() as i32 - 0x4B40_0000) as i16
}

/// `round_ties_even()` of `|s| < 2^22` without the library call baseline x86-64 needs for it
/// (same magic-number rounding as [`round_to_i16`]).
#[inline(always)]
fn round_ties_even_i32(s: f32) -> i32 {
    const MAGIC: f32 = 12_582_912.0;
    (s + MAGIC).to_bits() as i32 - 0x4B40_0000
}

/// Integer weights `wt` (sum `2^W_BITS`) as floats that also apply the output scale `2^-shift`.
fn float_weights(wt: [i32; 4], shift: u32) -> [f32; 4] {
    wt.map(|w| w as f32 / (1u32 << shift) as f32)
}

/// `out[x] = bilinear(r0, r1)` with 5 fractional bits kept (OpenCV's `W_BITS1 - 5` descale).
/// Computed in f32, which baseline x86-64 vectorises (it has no 32-bit integer multiply); the
/// products are exact or within 2^-24 relative, so results equal OpenCV's fixed point up to
/// one unit on exact rounding ties.
fn interp_u8_row(r0: &[u8], r1: &[u8], wt: [i32; 4], out: &mut [i16]) {
    let n = out.len();
    let (a, a1, b, b1) = (&r0[..n], &r0[1..n + 1], &r1[..n], &r1[1..n + 1]);
    let [w00, w01, w10, w11] = float_weights(wt, W_BITS - 5);
    for ((((o, &p00), &p01), &p10), &p11) in out.iter_mut().zip(a).zip(a1).zip(b).zip(b1) {
        let s = p00 as f32 * w00 + p01 as f32 * w01 + p10 as f32 * w10 + p11 as f32 * w11;
        *o = round_to_i16(s);
    }
}

/// Bilinear interpolation of a derivative row, rounded back to derivative units.
fn interp_i16_row(r0: &[i16], r1: &[i16], wt: [i32; 4], out: &mut [i16]) {
    let n = out.len();
    let (a, a1, b, b1) = (&r0[..n], &r0[1..n + 1], &r1[..n], &r1[1..n + 1]);
    let [w00, w01, w10, w11] = float_weights(wt, W_BITS);
    for ((((o, &p00), &p01), &p10), &p11) in out.iter_mut().zip(a).zip(a1).zip(b).zip(b1) {
        let s = p00 as f32 * w00 + p01 as f32 * w01 + p10 as f32 * w10 + p11 as f32 * w11;
        *o = round_to_i16(s);
    }
}

/// Rows of a window: row `r` starts at `img[off + r * step]`.
struct WindowRows<'a> {
    img: &'a [u8],
    off: usize,
    step: usize,
}

/// The split sums `S_ab` (see below) of the next image over the window whose top-left pixel is
/// `img[off]` (rows `row_step` apart); [`SplitSums::weighted`] turns them into
/// `sum_window dx * J~` and `sum_window dy * J~` for bilinear weights `wt` (scaled by
/// `2^W_BITS`), `J~` the next image sampled at the window's sub-pixel position.
///
/// Instead of interpolating every pixel and rounding it (OpenCV's `CV_DESCALE` per pixel), the
/// sum is split by weight: `sum dx J~ = w00 S00 + w01 S01 + w10 S10 + w11 S11` with
/// `S_ab = sum_(y,x) dx(y, x) J(y + a, x + b)`. Each `S` is an i16 dot product that maps onto
/// the SIMD multiply-add of even baseline x86-64, every next-image row is widened once, and the
/// result is the exact bilinear sum (no per-pixel rounding).
fn mismatch(
    rows: &WindowRows,
    win: usize,
    dx_win: &[i16],
    dy_win: &[i16],
    jb: &mut [i16],
) -> SplitSums {
    // jb holds the next-image window twice, widened to i16 with the window's stride:
    // columns 0..stride (offset 0) then columns 1..=stride (offset 1), win + 1 rows each, so
    // that every S is one flat dot product (rows r of J against rows r or r - 1 of dx).
    let stride = dx_win.len() / win.max(1);
    let plane = (win + 1) * stride;
    let (j0, j1) = jb.split_at_mut(plane);
    for r in 0..=win {
        let start = rows.off + r * rows.step;
        let src = &rows.img[start..start + stride + 1];
        for (d, &s) in j0[r * stride..(r + 1) * stride].iter_mut().zip(src) {
            *d = s as i16;
        }
        for (d, &s) in j1[r * stride..(r + 1) * stride].iter_mut().zip(&src[1..]) {
            *d = s as i16;
        }
    }
    let n = win * stride;
    let (top0, bot0) = (&j0[..n], &j0[stride..stride + n]);
    let (top1, bot1) = (&j1[..n], &j1[stride..stride + n]);
    SplitSums {
        x: [
            dot(top0, dx_win),
            dot(top1, dx_win),
            dot(bot0, dx_win),
            dot(bot1, dx_win),
        ],
        y: [
            dot(top0, dy_win),
            dot(top1, dy_win),
            dot(bot0, dy_win),
            dot(bot1, dy_win),
        ],
    }
}

/// `S_ab` of [`mismatch`] for dx (`x`) and dy (`y`), in the order `00, 01, 10, 11`.
#[derive(Debug, Clone, Copy)]
struct SplitSums {
    x: [i64; 4],
    y: [i64; 4],
}

impl SplitSums {
    /// `(sum dx J~, sum dy J~)` for the bilinear weights `wt`.
    fn weighted(&self, wt: [i32; 4]) -> (i64, i64) {
        let w = wt.map(|w| w as i64);
        let combine = |s: &[i64; 4]| w[0] * s[0] + w[1] * s[1] + w[2] * s[2] + w[3] * s[3];
        (combine(&self.x), combine(&self.y))
    }
}

/// `sum a b` of next-image pixels (0..=255) and derivatives (|d| <= 4080): products below
/// 2^20, so blocks of 2^13 elements (512 per i32 lane) cannot overflow.
fn dot(a: &[i16], b: &[i16]) -> i64 {
    dot_blocked(a, b, 1 << 13)
}

/// Blocks for products below 2^25 in magnitude (derivative × derivative, |d| <= 4080, and
/// previous intensity × 32 × derivative, <= 8160 × 4080): 32 products per i32 lane.
const WIDE_BLOCK: usize = 512;

/// `sum a b` of i16 vectors in blocks of `block` elements, each summed in 16 i32 lanes (the
/// plain reduction the compiler maps onto SIMD multiply-adds).
fn dot_blocked(a: &[i16], b: &[i16], block: usize) -> i64 {
    let mut t = 0i64;
    for (ca, cb) in a.chunks(block).zip(b.chunks(block)) {
        let mut lanes = [0i32; 16];
        let mut ia = ca.chunks_exact(16);
        let mut ib = cb.chunks_exact(16);
        for (x, y) in (&mut ia).zip(&mut ib) {
            for k in 0..16 {
                lanes[k] += x[k] as i32 * y[k] as i32;
            }
        }
        let tail: i32 = ia
            .remainder()
            .iter()
            .zip(ib.remainder())
            .map(|(&x, &y)| x as i32 * y as i32)
            .sum();
        t += lanes.iter().sum::<i32>() as i64 + tail as i64;
    }
    t
}

/// Copies `rows x cols` pixels with top-left `(x0, y0)` into `out`, reflecting coordinates
/// outside the image (`BORDER_REFLECT_101`, OpenCV's pyramid border).
#[allow(clippy::too_many_arguments)]
fn gather_u8(
    src: &[u8],
    w: usize,
    h: usize,
    x0: isize,
    y0: isize,
    rows: usize,
    cols: usize,
    out: &mut [u8],
) {
    for (r, orow) in out.chunks_exact_mut(cols).take(rows).enumerate() {
        let sy = reflect101(y0 + r as isize, h);
        let srow = &src[sy * w..(sy + 1) * w];
        // The in-image span is one copy; only the columns past the edges are reflected.
        let lo = (-x0).clamp(0, cols as isize) as usize;
        let hi = (w as isize - x0).clamp(lo as isize, cols as isize) as usize;
        if hi > lo {
            let s0 = (x0 + lo as isize) as usize;
            orow[lo..hi].copy_from_slice(&srow[s0..s0 + hi - lo]);
        }
        for c in (0..lo).chain(hi..cols) {
            orow[c] = srow[reflect101(x0 + c as isize, w)];
        }
    }
}

/// As [`gather_u8`] for derivatives, with zeros outside the image (OpenCV pads the derivative
/// planes with `BORDER_CONSTANT`).
#[allow(clippy::too_many_arguments)]
fn gather_i16(
    src: &[i16],
    w: usize,
    h: usize,
    x0: isize,
    y0: isize,
    rows: usize,
    cols: usize,
    out: &mut [i16],
) {
    for (r, orow) in out.chunks_exact_mut(cols).take(rows).enumerate() {
        let sy = y0 + r as isize;
        if sy < 0 || sy >= h as isize {
            orow.fill(0);
            continue;
        }
        let srow = &src[sy as usize * w..(sy as usize + 1) * w];
        for (c, o) in orow.iter_mut().enumerate() {
            let sx = x0 + c as isize;
            *o = if sx >= 0 && sx < w as isize {
                srow[sx as usize]
            } else {
                0
            };
        }
    }
}
