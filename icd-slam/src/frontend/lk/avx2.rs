//! The AVX2 kernels of [`super`] through `pulp`'s `V3` token (safe SIMD: the token proves the
//! CPU features, so there is no `unsafe`). FMA is not used, so the sampling rounds as the
//! portable loops do. Structs rather than closures, because pulp needs the body inlined into
//! its `#[target_feature]` function (`#[inline(always)]` on `call`).

use core::arch::x86_64::{__m128i, __m256, __m256i};

use pulp::x86::V3;

use super::{
    NARROW_BLOCK, PrevRows, PrevWindow, SplitSums, W_BITS, WIDE_BLOCK, WindowRows, float_weights,
};

/// Eight pixels `s[at..at + 8]` in the low half of a vector.
#[inline(always)]
fn load8_u8(s: &[u8], at: usize) -> __m128i {
    let b: [u8; 8] = s[at..at + 8].try_into().unwrap();
    pulp::cast([u64::from_le_bytes(b), 0])
}

#[inline(always)]
fn load16_u8(s: &[u8], at: usize) -> __m128i {
    let b: [u8; 16] = s[at..at + 16].try_into().unwrap();
    pulp::cast(b)
}

#[inline(always)]
fn load8_i16(s: &[i16], at: usize) -> __m128i {
    let b: [i16; 8] = s[at..at + 8].try_into().unwrap();
    pulp::cast(b)
}

#[inline(always)]
fn load16_i16(s: &[i16], at: usize) -> __m256i {
    let b: [i16; 16] = s[at..at + 16].try_into().unwrap();
    pulp::cast(b)
}

#[inline(always)]
fn store8_i16(d: &mut [i16], at: usize, v: __m128i) {
    d[at..at + 8].copy_from_slice(&pulp::cast::<__m128i, [i16; 8]>(v));
}

#[inline(always)]
fn store16_i16(d: &mut [i16], at: usize, v: __m256i) {
    d[at..at + 16].copy_from_slice(&pulp::cast::<__m256i, [i16; 16]>(v));
}

/// The eight i32 lanes added up in i64.
#[inline(always)]
fn sum_lanes(v: __m256i) -> i64 {
    pulp::cast::<__m256i, [i32; 8]>(v)
        .iter()
        .map(|&l| l as i64)
        .sum()
}

#[inline(always)]
fn splat4(v3: V3, w: [f32; 4]) -> [__m256; 4] {
    w.map(|w| v3.avx._mm256_set1_ps(w))
}

/// `p00 w00 + p01 w01 + p10 w10 + p11 w11`, left to right, each product and sum rounded
/// once (as the portable loops' f32 expression).
#[inline(always)]
fn bilinear(v3: V3, w: [__m256; 4], p: [__m256; 4]) -> __m256 {
    let avx = v3.avx;
    let s = avx._mm256_add_ps(avx._mm256_mul_ps(p[0], w[0]), avx._mm256_mul_ps(p[1], w[1]));
    let s = avx._mm256_add_ps(s, avx._mm256_mul_ps(p[2], w[2]));
    avx._mm256_add_ps(s, avx._mm256_mul_ps(p[3], w[3]))
}

/// `round_to_i16` of eight lanes: the magic-number rounding (ties to even), then a
/// saturating pack, equal to the portable truncation as `|s| < 2^15` here.
#[inline(always)]
fn round_pack(v3: V3, s: __m256) -> __m128i {
    let t = v3.avx._mm256_add_ps(s, v3.avx._mm256_set1_ps(12_582_912.0));
    let i = v3.avx2._mm256_sub_epi32(
        v3.avx._mm256_castps_si256(t),
        v3.avx._mm256_set1_epi32(0x4B40_0000),
    );
    v3.sse2._mm_packs_epi32(
        v3.avx._mm256_castsi256_si128(i),
        v3.avx2._mm256_extracti128_si256::<1>(i),
    )
}

#[inline(always)]
fn u8_f32(v3: V3, s: &[u8], at: usize) -> __m256 {
    v3.avx
        ._mm256_cvtepi32_ps(v3.avx2._mm256_cvtepu8_epi32(load8_u8(s, at)))
}

#[inline(always)]
fn i16_f32(v3: V3, s: &[i16], at: usize) -> __m256 {
    v3.avx
        ._mm256_cvtepi32_ps(v3.avx2._mm256_cvtepi16_epi32(load8_i16(s, at)))
}

/// `super::Kernels::previous_window` on AVX2.
pub(super) struct PreviousWindow<'a, 'b> {
    pub v3: V3,
    pub src: &'a PrevRows<'b>,
    pub wt: [i32; 4],
    pub win: usize,
    pub stride: usize,
    pub out: PrevWindow<'a>,
}

impl pulp::NullaryFnOnce for PreviousWindow<'_, '_> {
    type Output = [i64; 5];

    #[inline(always)]
    fn call(self) -> [i64; 5] {
        let Self {
            v3,
            src,
            wt,
            win,
            stride,
            out,
        } = self;
        let PrevWindow {
            i: i_win,
            dx: dx_win,
            dy: dy_win,
        } = out;
        let wu = splat4(v3, float_weights(wt, W_BITS - 5));
        let wd = splat4(v3, float_weights(wt, W_BITS));
        for y in 0..win {
            let r0 = src.off + y * src.step;
            let r1 = r0 + src.step;
            let (a, b) = (&src.img[r0..r0 + stride + 1], &src.img[r1..r1 + stride + 1]);
            let (ax, bx) = (&src.dx[r0..r0 + stride + 1], &src.dx[r1..r1 + stride + 1]);
            let (ay, by) = (&src.dy[r0..r0 + stride + 1], &src.dy[r1..r1 + stride + 1]);
            let o = y * stride;
            for x in (0..stride).step_by(8) {
                let p = [
                    u8_f32(v3, a, x),
                    u8_f32(v3, a, x + 1),
                    u8_f32(v3, b, x),
                    u8_f32(v3, b, x + 1),
                ];
                store8_i16(i_win, o + x, round_pack(v3, bilinear(v3, wu, p)));
                let p = [
                    i16_f32(v3, ax, x),
                    i16_f32(v3, ax, x + 1),
                    i16_f32(v3, bx, x),
                    i16_f32(v3, bx, x + 1),
                ];
                store8_i16(dx_win, o + x, round_pack(v3, bilinear(v3, wd, p)));
                let p = [
                    i16_f32(v3, ay, x),
                    i16_f32(v3, ay, x + 1),
                    i16_f32(v3, by, x),
                    i16_f32(v3, by, x + 1),
                ];
                store8_i16(dy_win, o + x, round_pack(v3, bilinear(v3, wd, p)));
            }
            dx_win[o + win..o + stride].fill(0);
            dy_win[o + win..o + stride].fill(0);
        }
        // The five window sums in one pass: pairwise multiply-adds into i32 lanes, blocks
        // of WIDE_BLOCK elements added up in i64.
        let (iv, _) = pulp::as_arrays::<16, i16>(i_win);
        let (dxv, _) = pulp::as_arrays::<16, i16>(dx_win);
        let (dyv, _) = pulp::as_arrays::<16, i16>(dy_win);
        let avx2 = v3.avx2;
        let mut total = [0i64; 5];
        let blk = WIDE_BLOCK / 16;
        for ((ci, cx), cy) in iv.chunks(blk).zip(dxv.chunks(blk)).zip(dyv.chunks(blk)) {
            let mut acc = [v3.avx._mm256_setzero_si256(); 5];
            for ((&i, &dx), &dy) in ci.iter().zip(cx).zip(cy) {
                let (i, dx, dy): (__m256i, __m256i, __m256i) =
                    (pulp::cast(i), pulp::cast(dx), pulp::cast(dy));
                acc[0] = avx2._mm256_add_epi32(acc[0], avx2._mm256_madd_epi16(dx, dx));
                acc[1] = avx2._mm256_add_epi32(acc[1], avx2._mm256_madd_epi16(dx, dy));
                acc[2] = avx2._mm256_add_epi32(acc[2], avx2._mm256_madd_epi16(dy, dy));
                acc[3] = avx2._mm256_add_epi32(acc[3], avx2._mm256_madd_epi16(i, dx));
                acc[4] = avx2._mm256_add_epi32(acc[4], avx2._mm256_madd_epi16(i, dy));
            }
            for (t, a) in total.iter_mut().zip(acc) {
                *t += sum_lanes(a);
            }
        }
        total
    }
}

/// `super::mismatch` on AVX2: the same widened planes, then the eight sums in one pass.
pub(super) struct Mismatch<'a, 'b> {
    pub v3: V3,
    pub rows: &'a WindowRows<'b>,
    pub win: usize,
    pub stride: usize,
    pub dx_win: &'a [i16],
    pub dy_win: &'a [i16],
    pub jb: &'a mut [i16],
}

impl pulp::NullaryFnOnce for Mismatch<'_, '_> {
    type Output = SplitSums;

    #[inline(always)]
    fn call(self) -> SplitSums {
        let Self {
            v3,
            rows,
            win,
            stride,
            dx_win,
            dy_win,
            jb,
        } = self;
        let avx2 = v3.avx2;
        let n = dx_win.len();
        let (j0, j1) = jb.split_at_mut(stride + n);
        for r in 0..=win {
            let start = rows.off + r * rows.step;
            let src = &rows.img[start..start + stride + 1];
            let o = r * stride;
            let mut x = 0;
            while x + 16 <= stride {
                store16_i16(j0, o + x, avx2._mm256_cvtepu8_epi16(load16_u8(src, x)));
                store16_i16(j1, o + x, avx2._mm256_cvtepu8_epi16(load16_u8(src, x + 1)));
                x += 16;
            }
            if x < stride {
                // stride is a multiple of 8: one half vector is left.
                store8_i16(j0, o + x, v3.sse4_1._mm_cvtepu8_epi16(load8_u8(src, x)));
                store8_i16(j1, o + x, v3.sse4_1._mm_cvtepu8_epi16(load8_u8(src, x + 1)));
            }
        }
        let (j0, j1) = (&*j0, &*j1);
        let (dxv, _) = pulp::as_arrays::<16, i16>(dx_win);
        let (dyv, _) = pulp::as_arrays::<16, i16>(dy_win);
        let mut total = [0i64; 8];
        let blk = NARROW_BLOCK / 16;
        for (b, (cx, cy)) in dxv.chunks(blk).zip(dyv.chunks(blk)).enumerate() {
            let mut acc = [v3.avx._mm256_setzero_si256(); 8];
            for (k, (&dx, &dy)) in cx.iter().zip(cy).enumerate() {
                let at = (b * blk + k) * 16;
                let (dx, dy): (__m256i, __m256i) = (pulp::cast(dx), pulp::cast(dy));
                let j = [
                    load16_i16(j0, at),
                    load16_i16(j1, at),
                    load16_i16(j0, stride + at),
                    load16_i16(j1, stride + at),
                ];
                for (q, &jq) in j.iter().enumerate() {
                    acc[q] = avx2._mm256_add_epi32(acc[q], avx2._mm256_madd_epi16(jq, dx));
                    acc[4 + q] = avx2._mm256_add_epi32(acc[4 + q], avx2._mm256_madd_epi16(jq, dy));
                }
            }
            for (t, a) in total.iter_mut().zip(acc) {
                *t += sum_lanes(a);
            }
        }
        SplitSums {
            x: [total[0], total[1], total[2], total[3]],
            y: [total[4], total[5], total[6], total[7]],
        }
    }
}
