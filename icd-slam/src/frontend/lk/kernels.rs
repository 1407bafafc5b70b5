//! The window kernels of [`super`]: the portable loops, the run-time choice between them and
//! the AVX2 ones ([`super::avx2`]), and the border gathers.

#[cfg(target_arch = "x86_64")]
use super::avx2;
use super::{Kernels, W_BITS};
use crate::frontend::border::reflect101;

/// Rounds to the nearest integer (ties to even) by adding `1.5 * 2^23`, which leaves the
/// integer in the low mantissa bits; valid for `|s| < 2^22`. Unlike `round()` and `as`, this is
/// plain vector arithmetic on baseline x86-64.
#[inline(always)]
pub(super) fn round_to_i16(s: f32) -> i16 {
    const MAGIC: f32 = 12_582_912.0;
    ((s + MAGIC).to_bits() as i32 - 0x4B40_0000) as i16
}

/// `round_ties_even()` of `|s| < 2^22` without the library call baseline x86-64 needs for it
/// (same magic-number rounding as [`round_to_i16`]).
#[inline(always)]
pub(super) fn round_ties_even_i32(s: f32) -> i32 {
    const MAGIC: f32 = 12_582_912.0;
    (s + MAGIC).to_bits() as i32 - 0x4B40_0000
}

/// Integer weights `wt` (sum `2^W_BITS`) as floats that also apply the output scale `2^-shift`.
pub(super) fn float_weights(wt: [i32; 4], shift: u32) -> [f32; 4] {
    wt.map(|w| w as f32 / (1u32 << shift) as f32)
}

/// Source rows of the previous window: row `r` of the image and of its derivatives starts at
/// `off + r * step` (the level itself, or the gathered border patch); every row has at least
/// `stride + 1` pixels from there.
pub(super) struct PrevRows<'a> {
    pub(super) img: &'a [u8],
    pub(super) dx: &'a [i16],
    pub(super) dy: &'a [i16],
    pub(super) off: usize,
    pub(super) step: usize,
}

/// The sampled previous window, flat with `stride` per row (see [`Workspace`]).
pub(super) struct PrevWindow<'a> {
    pub(super) i: &'a mut [i16],
    pub(super) dx: &'a mut [i16],
    pub(super) dy: &'a mut [i16],
}

impl Kernels {
    /// Samples the previous window (bilinear weights `wt`) into `out` and returns its sums
    /// `[sum dx dx, sum dx dy, sum dy dy, sum I dx, sum I dy]`.
    pub(super) fn previous_window(
        &self,
        src: &PrevRows,
        wt: [i32; 4],
        win: usize,
        stride: usize,
        out: PrevWindow,
    ) -> [i64; 5] {
        #[cfg(target_arch = "x86_64")]
        if let Some(v3) = self.v3 {
            return v3.vectorize(avx2::PreviousWindow {
                v3,
                src,
                wt,
                win,
                stride,
                out,
            });
        }
        previous_window_portable(src, wt, win, stride, out)
    }

    /// [`mismatch`] on the selected kernels.
    pub(super) fn mismatch(
        &self,
        rows: &WindowRows,
        win: usize,
        stride: usize,
        dx_win: &[i16],
        dy_win: &[i16],
        jb: &mut [i16],
    ) -> SplitSums {
        #[cfg(target_arch = "x86_64")]
        if let Some(v3) = self.v3 {
            return v3.vectorize(avx2::Mismatch {
                v3,
                rows,
                win,
                stride,
                dx_win,
                dy_win,
                jb,
            });
        }
        mismatch(rows, win, stride, dx_win, dy_win, jb)
    }
}

/// [`Kernels::previous_window`] in plain Rust (baseline x86-64 vectorises the row loops).
pub(super) fn previous_window_portable(
    src: &PrevRows,
    wt: [i32; 4],
    win: usize,
    stride: usize,
    out: PrevWindow,
) -> [i64; 5] {
    let PrevRows {
        img,
        dx: dxs,
        dy: dys,
        off,
        step,
    } = *src;
    for y in 0..win {
        let r0 = off + y * step;
        let r1 = r0 + step;
        let o = y * stride..(y + 1) * stride;
        interp_u8_row(
            &img[r0..r0 + stride + 1],
            &img[r1..r1 + stride + 1],
            wt,
            &mut out.i[o.clone()],
        );
        let dxr = &mut out.dx[o.clone()];
        interp_i16_row(
            &dxs[r0..r0 + stride + 1],
            &dxs[r1..r1 + stride + 1],
            wt,
            dxr,
        );
        dxr[win..].fill(0);
        let dyr = &mut out.dy[o];
        interp_i16_row(
            &dys[r0..r0 + stride + 1],
            &dys[r1..r1 + stride + 1],
            wt,
            dyr,
        );
        dyr[win..].fill(0);
    }
    // The window's padding is zero in dx and dy, so whole-window dot products are the window
    // sums.
    let (i, dx, dy) = (&*out.i, &*out.dx, &*out.dy);
    let sum = |a: &[i16], b: &[i16]| dot_blocked(a, b, WIDE_BLOCK);
    [
        sum(dx, dx),
        sum(dx, dy),
        sum(dy, dy),
        sum(i, dx),
        sum(i, dy),
    ]
}

/// `out[x] = bilinear(r0, r1)` with 5 fractional bits kept (OpenCV's `W_BITS1 - 5` descale).
/// Computed in f32, which baseline x86-64 vectorises (it has no 32-bit integer multiply); the
/// products are exact or within 2^-24 relative, so results equal OpenCV's fixed point up to
/// one unit on exact rounding ties.
pub(super) fn interp_u8_row(r0: &[u8], r1: &[u8], wt: [i32; 4], out: &mut [i16]) {
    let n = out.len();
    let (a, a1, b, b1) = (&r0[..n], &r0[1..n + 1], &r1[..n], &r1[1..n + 1]);
    let [w00, w01, w10, w11] = float_weights(wt, W_BITS - 5);
    for ((((o, &p00), &p01), &p10), &p11) in out.iter_mut().zip(a).zip(a1).zip(b).zip(b1) {
        let s = p00 as f32 * w00 + p01 as f32 * w01 + p10 as f32 * w10 + p11 as f32 * w11;
        *o = round_to_i16(s);
    }
}

/// Bilinear interpolation of a derivative row, rounded back to derivative units.
pub(super) fn interp_i16_row(r0: &[i16], r1: &[i16], wt: [i32; 4], out: &mut [i16]) {
    let n = out.len();
    let (a, a1, b, b1) = (&r0[..n], &r0[1..n + 1], &r1[..n], &r1[1..n + 1]);
    let [w00, w01, w10, w11] = float_weights(wt, W_BITS);
    for ((((o, &p00), &p01), &p10), &p11) in out.iter_mut().zip(a).zip(a1).zip(b).zip(b1) {
        let s = p00 as f32 * w00 + p01 as f32 * w01 + p10 as f32 * w10 + p11 as f32 * w11;
        *o = round_to_i16(s);
    }
}

/// Rows of a window: row `r` starts at `img[off + r * step]`.
pub(super) struct WindowRows<'a> {
    pub(super) img: &'a [u8],
    pub(super) off: usize,
    pub(super) step: usize,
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
pub(super) fn mismatch(
    rows: &WindowRows,
    win: usize,
    stride: usize,
    dx_win: &[i16],
    dy_win: &[i16],
    jb: &mut [i16],
) -> SplitSums {
    // jb holds the next-image window twice, widened to i16 with the window's stride:
    // columns 0..stride (offset 0) then columns 1..=stride (offset 1), win + 1 rows each (planes
    // of `stride + len` elements), so that every S is one flat dot product (rows r of J
    // against rows r or r - 1 of dx).
    let n = dx_win.len();
    let (j0, j1) = jb.split_at_mut(stride + n);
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
pub(super) struct SplitSums {
    pub(super) x: [i64; 4],
    pub(super) y: [i64; 4],
}

impl SplitSums {
    /// `(sum dx J~, sum dy J~)` for the bilinear weights `wt`.
    pub(super) fn weighted(&self, wt: [i32; 4]) -> (i64, i64) {
        let w = wt.map(|w| w as i64);
        let combine = |s: &[i64; 4]| w[0] * s[0] + w[1] * s[1] + w[2] * s[2] + w[3] * s[3];
        (combine(&self.x), combine(&self.y))
    }
}

/// Elements per i32 block of the next-image sums: products of pixels (0..=255) and
/// derivatives (|d| <= 4080) are below 2^20, so 2^13 elements (512 per i32 lane of the
/// portable loop, 1024 per lane of AVX2's pairwise multiply-add) cannot overflow.
pub(super) const NARROW_BLOCK: usize = 1 << 13;

/// `sum a b` of next-image pixels and derivatives.
pub(super) fn dot(a: &[i16], b: &[i16]) -> i64 {
    dot_blocked(a, b, NARROW_BLOCK)
}

/// Blocks for products below 2^25 in magnitude (derivative × derivative, |d| <= 4080, and
/// previous intensity × 32 × derivative, <= 8160 × 4080 = 33,292,800): at most 64 products
/// per i32 lane (2,130,739,200 < 2^31), both in the portable loop's 16 lanes and in AVX2's 8
/// lanes of pairwise multiply-adds.
pub(super) const WIDE_BLOCK: usize = 512;

/// `sum a b` of i16 vectors in blocks of `block` elements, each summed in 16 i32 lanes (the
/// plain reduction the compiler maps onto SIMD multiply-adds); lanes are added up in i64, as
/// a whole block can exceed i32 (e.g. a 21 x 21 window of `|dx| = 4080`).
pub(super) fn dot_blocked(a: &[i16], b: &[i16], block: usize) -> i64 {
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
        let tail: i64 = ia
            .remainder()
            .iter()
            .zip(ib.remainder())
            .map(|(&x, &y)| x as i64 * y as i64)
            .sum();
        t += lanes.iter().map(|&l| l as i64).sum::<i64>() + tail;
    }
    t
}

/// Copies `rows x cols` pixels with top-left `(x0, y0)` into `out`, reflecting coordinates
/// outside the image (`BORDER_REFLECT_101`, OpenCV's pyramid border). `col_map` (at least
/// `cols` long) is scratch for the reflected column indices.
#[allow(clippy::too_many_arguments)]
pub(super) fn gather_u8(
    src: &[u8],
    w: usize,
    h: usize,
    x0: isize,
    y0: isize,
    rows: usize,
    cols: usize,
    out: &mut [u8],
    col_map: &mut [usize],
) {
    // The in-image span is one copy per row; the columns past the edges are the same for
    // every row, so they are reflected once.
    let lo = (-x0).clamp(0, cols as isize) as usize;
    let hi = (w as isize - x0).clamp(lo as isize, cols as isize) as usize;
    for c in (0..lo).chain(hi..cols) {
        col_map[c] = reflect101(x0 + c as isize, w);
    }
    let s0 = (x0 + lo as isize).max(0) as usize;
    for (r, orow) in out.chunks_exact_mut(cols).take(rows).enumerate() {
        let sy = reflect101(y0 + r as isize, h);
        let srow = &src[sy * w..(sy + 1) * w];
        orow[lo..hi].copy_from_slice(&srow[s0..s0 + hi - lo]);
        for (o, &m) in orow[..lo].iter_mut().zip(&col_map[..lo]) {
            *o = srow[m];
        }
        for (o, &m) in orow[hi..].iter_mut().zip(&col_map[hi..cols]) {
            *o = srow[m];
        }
    }
}

/// As [`gather_u8`] for derivatives, with zeros outside the image (OpenCV pads the derivative
/// planes with `BORDER_CONSTANT`).
#[allow(clippy::too_many_arguments)]
pub(super) fn gather_i16(
    src: &[i16],
    w: usize,
    h: usize,
    x0: isize,
    y0: isize,
    rows: usize,
    cols: usize,
    out: &mut [i16],
) {
    let lo = (-x0).clamp(0, cols as isize) as usize;
    let hi = (w as isize - x0).clamp(lo as isize, cols as isize) as usize;
    let s0 = (x0 + lo as isize).max(0) as usize;
    for (r, orow) in out.chunks_exact_mut(cols).take(rows).enumerate() {
        let sy = y0 + r as isize;
        if sy < 0 || sy >= h as isize {
            orow.fill(0);
            continue;
        }
        let srow = &src[sy as usize * w..(sy as usize + 1) * w];
        orow[..lo].fill(0);
        orow[lo..hi].copy_from_slice(&srow[s0..s0 + hi - lo]);
        orow[hi..].fill(0);
    }
}
