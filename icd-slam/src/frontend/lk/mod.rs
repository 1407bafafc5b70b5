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
//!
//! The window loops (bilinear sampling of the previous window, the gradient sums and the
//! next-window split sums of `kernels::mismatch`) run on AVX2 when the CPU has it, selected at run
//! time through `pulp` (its `V3` token proves the CPU features, so no `unsafe` here; the
//! workspace forbids it); other CPUs and targets run the portable loops. Both give the same
//! bits: the sums are exact integer arithmetic in any order, and the sampling does the same f32
//! operations in the same order per pixel (multiplies and adds, never fused).

use super::pyramid::{Pyramid, PyramidLevel};

#[cfg(target_arch = "x86_64")]
mod avx2;
mod kernels;

use kernels::{
    NARROW_BLOCK, PrevRows, PrevWindow, SplitSums, WIDE_BLOCK, WindowRows, float_weights,
    gather_i16, gather_u8, round_ties_even_i32,
};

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
/// `kernels::mismatch` sums carry the weights' `2^W_BITS` where OpenCV's carry `2^5`.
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
    track_with_simd(prev, next, points, initial, p, true)
}

/// [`track`] with the choice of kernels: `simd = false` runs the portable loops even on a CPU
/// with AVX2 (the results are the same bits either way; this exists to test that).
pub fn track_with_simd(
    prev: &Pyramid,
    next: &Pyramid,
    points: &[[f32; 2]],
    initial: Option<&[[f32; 2]]>,
    p: &LkParams,
    simd: bool,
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
    let mut ws = Workspace::new(win, simd);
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
/// 8 so row loops run on whole vectors, and the flat windows are padded to a multiple of 16
/// elements (one AVX2 vector of i16); the padding of the derivative windows is zero, so it adds
/// nothing to the sums.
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
    /// Reflected column indices of a border gather (`stride + 1`).
    col_map: Vec<usize>,
    /// The next-image window widened to i16, at offsets 0 and 1 (see `kernels::mismatch`), two planes
    /// of `stride + len` elements (`len` that of the flat windows).
    j_row: Vec<i16>,
    kernels: Kernels,
}

impl Workspace {
    fn new(win: usize, simd: bool) -> Self {
        let stride = win.div_ceil(8) * 8;
        // The flat windows' length: `win * stride` rounded up to whole AVX2 vectors.
        let len = (win * stride).div_ceil(16) * 16;
        let patch = (win + 1) * (stride + 1);
        Workspace {
            win,
            stride,
            i_win: vec![0; len],
            dx_win: vec![0; len],
            dy_win: vec![0; len],
            patch_u8: vec![0; patch],
            patch_dx: vec![0; patch],
            patch_dy: vec![0; patch],
            col_map: vec![0; stride + 1],
            j_row: vec![0; 2 * (stride + len)],
            kernels: Kernels::new(simd),
        }
    }
}

/// The window kernels in use: AVX2 (through `pulp`'s `V3` token) or the portable loops.
#[derive(Clone, Copy)]
struct Kernels {
    #[cfg(target_arch = "x86_64")]
    v3: Option<pulp::x86::V3>,
}

impl Kernels {
    fn new(simd: bool) -> Self {
        let _ = simd;
        Kernels {
            #[cfg(target_arch = "x86_64")]
            v3: if simd { pulp::x86::V3::try_new() } else { None },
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
    let Workspace {
        i_win,
        dx_win,
        dy_win,
        patch_u8,
        patch_dx,
        patch_dy,
        col_map,
        kernels,
        ..
    } = ws;
    // Rows of the source region: either straight from the level or from the gathered patch.
    let src = if inside {
        let off = iy as usize * w + ix as usize;
        PrevRows {
            img: &pl.image.data,
            dx: &pl.dx,
            dy: &pl.dy,
            off,
            step: w,
        }
    } else {
        gather_u8(
            &pl.image.data,
            w,
            h,
            ix,
            iy,
            win + 1,
            stride + 1,
            patch_u8,
            col_map,
        );
        gather_i16(&pl.dx, w, h, ix, iy, win + 1, stride + 1, patch_dx);
        gather_i16(&pl.dy, w, h, ix, iy, win + 1, stride + 1, patch_dy);
        PrevRows {
            img: patch_u8,
            dx: patch_dx,
            dy: patch_dy,
            off: 0,
            step: stride + 1,
        }
    };
    let out = PrevWindow {
        i: i_win,
        dx: dx_win,
        dy: dy_win,
    };
    let [a11, a12, a22, cx, cy] = kernels.previous_window(&src, wt, win, stride, out);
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
    Some(Gradient {
        a11,
        a12,
        a22,
        det,
        cx,
        cy,
    })
}

/// The spatial gradient matrix `[[a11, a12], [a12, a22]]` of a window and its determinant,
/// with the window's `sum I dx`, `sum I dy` (integer sums, intensities x 32).
struct Gradient {
    a11: f32,
    a12: f32,
    a22: f32,
    det: f32,
    cx: i64,
    cy: i64,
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
    let Some(Gradient {
        a11,
        a12,
        a22,
        det,
        cx,
        cy,
    }) = previous_window(pl, prev_pt, half, c, ws)
    else {
        return LevelResult::Lost(est);
    };
    let (win, stride) = (ws.win, ws.stride);
    let inv_det = 1.0 / det;
    // `sum I dx`, `sum I dy` of the fixed previous window, in the scale of `kernels::mismatch`'s sums.
    let (cx, cy) = (cx << (W_BITS - 5), cy << (W_BITS - 5));

    let (nw, nh) = (nl.image.width, nl.image.height);
    let mut np = [est[0] - half, est[1] - half];
    let mut out = est;
    let mut prev_delta = [0.0f32; 2];
    // The split sums of `kernels::mismatch` depend only on the window's integer corner, not on the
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
                        &mut ws.col_map,
                    );
                    (&ws.patch_u8[..], stride + 1, 0)
                };
                let rows = WindowRows {
                    img,
                    off,
                    step: row_step,
                };
                let sums =
                    ws.kernels
                        .mismatch(&rows, win, stride, &ws.dx_win, &ws.dy_win, &mut ws.j_row);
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
