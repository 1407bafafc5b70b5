//! Contrast-limited adaptive histogram equalisation (CLAHE) with the semantics of OpenCV's
//! `createCLAHE(clipLimit, tileGridSize)->apply`, which VINS-Fusion's `FeatureTracker` runs on
//! every frame before corner detection (`equalize`: clip 3.0, 8x8 tiles).
//!
//! The algorithm, as OpenCV's `CLAHE_Impl::apply`:
//! 1. When the image size is not a multiple of the tile grid, the image is padded at the right
//!    and bottom with `BORDER_REFLECT_101` by `tiles - size % tiles` in *both* directions (so a
//!    direction that already divides evenly still gains a full `tiles` of pixels — OpenCV's
//!    arithmetic, kept so the tile size and thus the output match).
//! 2. Each tile's 256-bin histogram is clipped at `max(trunc(clipLimit * tileArea / 256), 1)`;
//!    the clipped excess is spread uniformly (`excess / 256` per bin) and the remainder one by one
//!    every `max(256 / remainder, 1)` bins from bin 0, as `CLAHE_CalcLut_Body`.
//! 3. The tile's LUT is the cumulative histogram scaled by `255 / tileArea` (f32), rounded.
//! 4. Every pixel of the *unpadded* image is mapped through the four nearest tile LUTs and
//!    bilinearly blended with tile centres at `(t + 0.5) * tileSize`, clamped at the outer half
//!    tiles, as `CLAHE_Interpolation_Body` (same f32 operation order, so the result matches bit
//!    for bit).

use super::border::reflect101;
use icd_data::image::GrayImage;

const HIST_SIZE: usize = 256;

/// CLAHE parameters in OpenCV's vocabulary (`clipLimit`, `tileGridSize`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Clahe {
    /// Contrast limit relative to a flat histogram; `<= 0` disables clipping (plain adaptive
    /// equalisation), as OpenCV.
    pub clip_limit: f64,
    /// Number of tile columns.
    pub tiles_x: usize,
    /// Number of tile rows.
    pub tiles_y: usize,
}

impl Default for Clahe {
    /// VINS-Fusion's `cv::createCLAHE(3.0, cv::Size(8, 8))`.
    fn default() -> Self {
        Self {
            clip_limit: 3.0,
            tiles_x: 8,
            tiles_y: 8,
        }
    }
}

impl Clahe {
    /// Equalises `img`; returns a copy when the image is empty, inconsistent
    /// (`data.len() != width * height`) or the tile grid is zero.
    pub fn apply(&self, img: &GrayImage) -> GrayImage {
        let (w, h) = (img.width, img.height);
        if w == 0 || h == 0 || img.data.len() != w * h || self.tiles_x == 0 || self.tiles_y == 0 {
            return img.clone();
        }

        let (tx_n, ty_n) = (self.tiles_x, self.tiles_y);
        let TileLuts {
            tile_w,
            tile_h,
            luts,
        } = self.tile_luts(img);

        // Step 4: bilinear blend of the four neighbouring tile LUTs. Columns come in segments
        // sharing the same left/right tile (between two tile centres), so each segment reads
        // four fixed 256-entry LUTs: a scalar gather into row buffers, then a blend loop the
        // compiler vectorises.
        let inv_tw = 1.0f32 / tile_w as f32;
        let inv_th = 1.0f32 / tile_h as f32;
        let mut xa = vec![0f32; w];
        let mut segments: Vec<(usize, usize, usize, usize)> = Vec::new(); // (x0, x1, tx1, tx2)
        for (x, xa_x) in xa.iter_mut().enumerate() {
            let txf = x as f32 * inv_tw - 0.5;
            let t1 = txf.floor();
            *xa_x = txf - t1;
            let t1 = t1 as isize;
            let tx1 = t1.max(0) as usize;
            let tx2 = (t1 + 1).min(tx_n as isize - 1) as usize;
            match segments.last_mut() {
                Some(seg) if seg.2 == tx1 && seg.3 == tx2 => seg.1 = x + 1,
                _ => segments.push((x, x + 1, tx1, tx2)),
            }
        }
        let xa1: Vec<f32> = xa.iter().map(|&a| 1.0 - a).collect();
        let lut_of = |t: usize| -> &[u8; HIST_SIZE] {
            luts[t * HIST_SIZE..(t + 1) * HIST_SIZE]
                .try_into()
                .expect("LUT slice has HIST_SIZE entries")
        };
        let mut g = [vec![0u8; w], vec![0u8; w], vec![0u8; w], vec![0u8; w]];
        let mut out = vec![0u8; w * h];
        for (y, (src_row, dst_row)) in img
            .data
            .chunks_exact(w)
            .zip(out.chunks_exact_mut(w))
            .enumerate()
        {
            let tyf = y as f32 * inv_th - 0.5;
            let t1 = tyf.floor();
            let ya = tyf - t1;
            let ya1 = 1.0 - ya;
            let t1 = t1 as isize;
            let ty1 = t1.max(0) as usize;
            let ty2 = (t1 + 1).min(ty_n as isize - 1) as usize;
            let [g11, g12, g21, g22] = &mut g;
            for &(x0, x1, tx1, tx2) in &segments {
                let (l11, l12) = (lut_of(ty1 * tx_n + tx1), lut_of(ty1 * tx_n + tx2));
                let (l21, l22) = (lut_of(ty2 * tx_n + tx1), lut_of(ty2 * tx_n + tx2));
                for ((((&v, a), b), c), d) in src_row[x0..x1]
                    .iter()
                    .zip(&mut g11[x0..x1])
                    .zip(&mut g12[x0..x1])
                    .zip(&mut g21[x0..x1])
                    .zip(&mut g22[x0..x1])
                {
                    let v = v as usize;
                    (*a, *b, *c, *d) = (l11[v], l12[v], l21[v], l22[v]);
                }
            }
            // Same operation order as CLAHE_Interpolation_Body, so f32 rounding matches.
            for (((((dst, &a), &b), &c), &d), (&wa, &wa1)) in dst_row
                .iter_mut()
                .zip(g11.iter())
                .zip(g12.iter())
                .zip(g21.iter())
                .zip(g22.iter())
                .zip(xa.iter().zip(&xa1))
            {
                let res =
                    (a as f32 * wa1 + b as f32 * wa) * ya1 + (c as f32 * wa1 + d as f32 * wa) * ya;
                *dst = saturate_u8(res);
            }
        }
        GrayImage {
            width: w,
            height: h,
            data: out,
        }
    }

    /// Steps 1–3: tile size and the per-tile LUTs (row-major tiles, 256 entries each).
    /// Callers guarantee a non-empty image and a non-zero grid.
    fn tile_luts(&self, img: &GrayImage) -> TileLuts {
        let (w, h) = (img.width, img.height);
        let (tx_n, ty_n) = (self.tiles_x, self.tiles_y);
        // Step 1: tile size, from a padded copy when the grid does not divide the image.
        let padded;
        let (src, src_w) = if w % tx_n == 0 && h % ty_n == 0 {
            (&img.data[..], w)
        } else {
            let pw = w + tx_n - w % tx_n;
            let ph = h + ty_n - h % ty_n;
            padded = pad_reflect101(img, pw, ph);
            (&padded[..], pw)
        };
        let src_h = src.len() / src_w;
        let tile_w = src_w / tx_n;
        let tile_h = src_h / ty_n;
        let tile_area = tile_w * tile_h;

        // Step 2–3: one LUT per tile, tiles in row-major order.
        let clip = if self.clip_limit > 0.0 {
            // `static_cast<int>` truncates, then at least one count per bin.
            ((self.clip_limit * tile_area as f64 / HIST_SIZE as f64) as usize).clamp(1, tile_area)
        } else {
            0
        };
        let lut_scale = (HIST_SIZE - 1) as f32 / tile_area as f32;
        let mut luts = vec![0u8; tx_n * ty_n * HIST_SIZE];
        let mut hists = vec![[[0u32; HIST_SIZE]; 4]; tx_n];
        for ty in 0..ty_n {
            for hist in hists.iter_mut() {
                *hist = [[0; HIST_SIZE]; 4];
            }
            for row in src[ty * tile_h * src_w..(ty + 1) * tile_h * src_w].chunks_exact(src_w) {
                for (tile_row, hist) in row[..tx_n * tile_w].chunks_exact(tile_w).zip(&mut hists) {
                    count_into(tile_row, hist);
                }
            }
            for (tx, sub) in hists.iter().enumerate() {
                let mut hist = [0u32; HIST_SIZE];
                for (i, c) in hist.iter_mut().enumerate() {
                    *c = sub[0][i] + sub[1][i] + sub[2][i] + sub[3][i];
                }
                let hist = &mut hist;
                if clip > 0 {
                    clip_and_redistribute(hist, clip as u32);
                }
                let lut = &mut luts[(ty * tx_n + tx) * HIST_SIZE..][..HIST_SIZE];
                let mut sum = 0u32;
                for (l, &c) in lut.iter_mut().zip(hist.iter()) {
                    sum += c;
                    *l = saturate_u8(sum as f32 * lut_scale);
                }
            }
        }
        TileLuts {
            tile_w,
            tile_h,
            luts,
        }
    }
}

/// Tile size (of the possibly padded image) and the tiles' LUTs.
struct TileLuts {
    tile_w: usize,
    tile_h: usize,
    luts: Vec<u8>,
}

/// Histogram of one tile row into four sub-histograms (summed later): consecutive equal pixels,
/// common in flat regions, then increment different counters instead of waiting on each
/// other's store.
fn count_into(pixels: &[u8], hist: &mut [[u32; HIST_SIZE]; 4]) {
    let [h0, h1, h2, h3] = hist;
    let mut quads = pixels.chunks_exact(4);
    for q in &mut quads {
        h0[q[0] as usize] += 1;
        h1[q[1] as usize] += 1;
        h2[q[2] as usize] += 1;
        h3[q[3] as usize] += 1;
    }
    for &p in quads.remainder() {
        h0[p as usize] += 1;
    }
}

/// Clips `hist` at `clip` and spreads the excess, as OpenCV's `CLAHE_CalcLut_Body`.
fn clip_and_redistribute(hist: &mut [u32; HIST_SIZE], clip: u32) {
    let mut clipped = 0u32;
    for c in hist.iter_mut() {
        if *c > clip {
            clipped += *c - clip;
            *c = clip;
        }
    }
    let batch = clipped / HIST_SIZE as u32;
    let mut residual = clipped as usize - batch as usize * HIST_SIZE;
    for c in hist.iter_mut() {
        *c += batch;
    }
    if let Some(step) = HIST_SIZE.checked_div(residual) {
        let step = step.max(1);
        let mut i = 0;
        while i < HIST_SIZE && residual > 0 {
            hist[i] += 1;
            i += step;
            residual -= 1;
        }
    }
}

/// `cv::saturate_cast<uchar>(float)` for `v` in `[0, 2^22)`: round half to even (`cvRound`),
/// then clamp to 255. Adding `1.5 * 2^23` leaves the rounded integer in the low mantissa bits
/// (IEEE round-to-nearest-even does the rounding); unlike `round_ties_even`, which is a libm call
/// on baseline x86-64, this stays inline and vectorises. Every caller passes a non-negative
/// value: LUT entries are cumulative counts and blend weights are convex.
fn saturate_u8(v: f32) -> u8 {
    const MAGIC: f32 = 12_582_912.0;
    let rounded = ((v + MAGIC).to_bits() as i32 - MAGIC.to_bits() as i32).clamp(0, 255);
    rounded as u8
}

/// Copies `img` into a `pw x ph` buffer, extending right and bottom with `BORDER_REFLECT_101`
/// (OpenCV's `copyMakeBorder` with top = left = 0).
fn pad_reflect101(img: &GrayImage, pw: usize, ph: usize) -> Vec<u8> {
    let (w, h) = (img.width, img.height);
    let mut out = vec![0u8; pw * ph];
    for (y, dst) in out.chunks_exact_mut(pw).enumerate() {
        let src = img.row(reflect101(y as isize, h));
        dst[..w].copy_from_slice(src);
        for (x, d) in dst.iter_mut().enumerate().skip(w) {
            *d = src[reflect101(x as isize, w)];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A gradient plus hashed texture; `fixtures_cv.py` builds the same image for OpenCV.
    fn synthetic(w: usize, h: usize) -> GrayImage {
        let mut img = GrayImage::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let noise = ((x as u64 * 73_856_093) ^ (y as u64 * 19_349_663)) % 61;
                img.data[y * w + x] = ((x as u64 * 2 + y as u64 * 3 + noise) % 256) as u8;
            }
        }
        img
    }

    fn fnv1a64(data: &[u8]) -> u64 {
        data.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
            (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
        })
    }

    #[test]
    fn constant_image_maps_to_hand_computed_value() {
        // 64x64 of value 100, 8x8 tiles of 64 px: clip = max(trunc(3 * 64 / 256), 1) = 1, so 63
        // counts are clipped from bin 100; 63 / 256 = 0 per bin, and the 63 residual counts go
        // to bins 0, 4, ..., 248 (step 256 / 63 = 4). Bins <= 100 then hold 26 residual counts
        // plus bin 100's own 1: LUT[100] = round(27 * 255 / 64) = round(107.58) = 108.
        let img = GrayImage::from_vec(64, 64, vec![100; 64 * 64]).unwrap();
        let out = Clahe::default().apply(&img);
        assert!(out.data.iter().all(|&v| v == 108), "{:?}", &out.data[..8]);
        // Without clipping the whole tile is at or below 100: plain equalisation gives 255.
        let unclipped = Clahe {
            clip_limit: 0.0,
            ..Clahe::default()
        };
        assert!(unclipped.apply(&img).data.iter().all(|&v| v == 255));
    }

    #[test]
    fn one_unclipped_tile_on_a_ramp_is_global_equalisation() {
        // Every value 0..=255 appears 4 times: cdf(v) = 4 (v + 1), LUT = round((v + 1) 255 / 256).
        let w = 256;
        let data: Vec<u8> = (0..4 * w).map(|i| (i % w) as u8).collect();
        let img = GrayImage::from_vec(w, 4, data).unwrap();
        let clahe = Clahe {
            clip_limit: 0.0,
            tiles_x: 1,
            tiles_y: 1,
        };
        let out = clahe.apply(&img);
        for y in 0..4 {
            for x in 0..w {
                let want = ((x + 1) as f64 * 255.0 / 256.0).round_ties_even() as u8;
                assert_eq!(out.get(x, y), want, "x {x} y {y}");
            }
        }
    }

    #[test]
    fn ramp_with_tiles_keeps_rows_identical_and_spans_the_range() {
        // A horizontal ramp: every row is the same, so every output row must be the same, and
        // each tile column's values stretch over most of 0..=255.
        let (w, h) = (256, 48);
        let data: Vec<u8> = (0..w * h).map(|i| (i % w) as u8).collect();
        let out = Clahe::default().apply(&GrayImage::from_vec(w, h, data).unwrap());
        for y in 1..h {
            assert_eq!(out.row(y), out.row(0), "row {y}");
        }
        assert!(out.row(0)[..16].iter().any(|&v| v < 40));
        assert!(out.row(0)[w - 16..].iter().any(|&v| v > 215));
    }

    #[test]
    fn tile_luts_are_monotone_full_range_and_clip_limited() {
        // Mostly flat with a little texture: every tile has a spike that clipping must tame.
        let (w, h) = (160, 96);
        let mut img = synthetic(w, h);
        for (i, v) in img.data.iter_mut().enumerate() {
            if i % 7 != 0 {
                *v = 120;
            }
        }
        let clahe = Clahe::default();
        let grid = clahe.tile_luts(&img);
        let area = grid.tile_w * grid.tile_h;
        let clip = ((3.0 * area as f64 / 256.0) as usize).max(1);
        // After clipping a bin holds <= clip + (redistributed share <= area / 256) + 1
        // residual count, so one LUT step is at most that many counts (+1 for rounding).
        let max_step = ((clip + area / 256 + 1) as f64 * 255.0 / area as f64).ceil() as i32 + 1;
        let unclipped = Clahe {
            clip_limit: 0.0,
            ..clahe
        }
        .tile_luts(&img);
        for (t, (lut, raw)) in grid
            .luts
            .chunks_exact(256)
            .zip(unclipped.luts.chunks_exact(256))
            .enumerate()
        {
            assert!(
                lut.windows(2).all(|p| p[0] <= p[1]),
                "tile {t} not monotone"
            );
            assert_eq!(lut[255], 255, "tile {t}");
            let steepest = |l: &[u8]| l.windows(2).map(|p| p[1] as i32 - p[0] as i32).max();
            assert!(steepest(lut).unwrap() <= max_step, "tile {t}: {lut:?}");
            // The same tile without the limit jumps far more at the spike: the bound bites.
            assert!(steepest(raw).unwrap() > 4 * max_step, "tile {t}");
        }
    }

    #[test]
    fn matches_opencv_fixtures() {
        // (w, h, clipLimit, tilesX, tilesY, FNV-1a 64 of the output, first row, last row) of
        // `cv2.createCLAHE(clipLimit, (tilesX, tilesY)).apply(synthetic(w, h))`, printed by
        // `python3 fixtures_cv.py` (opencv-python-headless 5.1.0). Covers an image that the grid
        // does not divide, one that it divides in one direction only (OpenCV still pads that
        // one by a whole grid), clipping off, a large clip, and images smaller than the grid.
        #[allow(clippy::type_complexity)]
        let cases: &[(usize, usize, f64, usize, usize, u64, &[u8], &[u8])] = &[
            (
                101,
                37,
                3.0,
                8,
                8,
                0x7d3ee095f7af379d,
                &[
                    8, 90, 31, 145, 82, 27, 141, 73, 181, 119, 53, 164, 98, 38, 145, 74, 180, 121,
                    55, 167, 104, 33, 148, 83, 186, 126, 62, 169, 106, 45, 150, 85, 189, 134, 66,
                    163, 108, 51, 140, 86, 191, 117, 62, 172, 95, 42, 154, 73, 194, 127, 59, 172,
                    106, 47, 152, 84, 199, 127, 62, 181, 107, 49, 158, 90, 196, 136, 73, 175, 115,
                    215, 154, 96, 201, 134, 78, 177, 113, 224, 158, 96, 206, 138, 78, 187, 120,
                    227, 169, 108, 212, 153, 100, 200, 143, 248, 189, 131, 237, 178, 122, 231, 169,
                ],
                &[
                    85, 72, 141, 189, 220, 97, 171, 147, 211, 105, 212, 171, 207, 190, 163, 188,
                    151, 220, 139, 117, 222, 138, 234, 188, 147, 170, 198, 232, 153, 214, 235, 247,
                    250, 241, 233, 178, 246, 168, 144, 178, 227, 146, 157, 234, 168, 216, 193, 241,
                    13, 8, 156, 180, 245, 250, 219, 179, 241, 24, 236, 220, 28, 243, 16, 216, 40,
                    85, 47, 23, 239, 236, 17, 51, 46, 120, 75, 71, 60, 116, 112, 35, 139, 153, 151,
                    49, 52, 147, 167, 149, 61, 52, 165, 92, 169, 117, 161, 75, 64, 81, 71, 141, 77,
                ],
            ),
            (
                96,
                37,
                2.0,
                4,
                3,
                0x38d97f71f6003594,
                &[
                    2, 56, 22, 100, 51, 19, 95, 46, 140, 90, 43, 135, 86, 38, 126, 77, 162, 114,
                    68, 149, 102, 60, 136, 91, 170, 122, 80, 156, 109, 70, 142, 96, 178, 130, 82,
                    166, 118, 69, 154, 106, 191, 142, 99, 178, 131, 91, 165, 121, 197, 153, 112,
                    186, 140, 103, 172, 127, 196, 158, 117, 185, 145, 106, 174, 134, 199, 166, 131,
                    190, 160, 212, 181, 154, 203, 173, 148, 194, 165, 215, 185, 157, 206, 175, 150,
                    197, 167, 220, 187, 157, 213, 182, 153, 210, 179, 239, 207, 176,
                ],
                &[
                    131, 116, 177, 207, 226, 142, 194, 183, 225, 152, 232, 209, 234, 224, 209, 224,
                    201, 236, 195, 185, 232, 192, 238, 216, 195, 208, 219, 238, 196, 227, 238, 241,
                    242, 239, 234, 205, 244, 200, 190, 207, 236, 193, 199, 242, 209, 232, 223, 245,
                    13, 3, 204, 218, 248, 252, 235, 216, 247, 14, 244, 234, 20, 247, 9, 229, 31,
                    76, 35, 15, 245, 244, 12, 38, 34, 99, 62, 60, 51, 103, 101, 35, 127, 138, 137,
                    56, 57, 140, 157, 150, 78, 74, 177, 120, 187, 144, 184, 118,
                ],
            ),
            (
                64,
                48,
                0.0,
                8,
                8,
                0x7994a3d0049f8515,
                &[
                    5, 117, 42, 212, 101, 28, 179, 63, 228, 123, 39, 195, 74, 18, 157, 48, 224,
                    132, 29, 190, 112, 10, 156, 71, 218, 126, 34, 187, 90, 10, 148, 64, 210, 128,
                    40, 182, 106, 14, 150, 68, 226, 118, 32, 207, 85, 10, 180, 51, 212, 136, 20,
                    188, 85, 4, 146, 48, 210, 104, 29, 177, 69, 11, 154, 58,
                ],
                &[
                    175, 212, 228, 255, 128, 123, 228, 56, 165, 133, 189, 251, 53, 225, 84, 122,
                    72, 50, 231, 213, 138, 146, 128, 253, 160, 45, 250, 58, 159, 89, 255, 5, 239,
                    250, 143, 148, 90, 47, 193, 174, 122, 9, 178, 210, 133, 244, 252, 50, 212, 106,
                    37, 50, 228, 109, 176, 124, 172, 129, 197, 166, 234, 175, 64, 117,
                ],
            ),
            (
                64,
                48,
                40.0,
                2,
                2,
                0xd7cba0dd1193ad5d,
                &[
                    0, 12, 3, 38, 10, 2, 34, 8, 74, 31, 8, 70, 28, 6, 65, 24, 117, 60, 21, 101, 52,
                    17, 88, 41, 123, 74, 33, 105, 60, 26, 86, 49, 116, 72, 37, 96, 58, 27, 77, 43,
                    105, 59, 30, 88, 42, 17, 68, 25, 102, 53, 18, 95, 48, 16, 92, 42, 148, 85, 39,
                    142, 80, 36, 138, 75,
                ],
                &[
                    183, 196, 203, 222, 146, 146, 209, 98, 188, 165, 198, 241, 123, 235, 161, 191,
                    167, 158, 239, 235, 213, 214, 208, 252, 215, 165, 246, 172, 225, 189, 254, 2,
                    245, 252, 201, 203, 169, 20, 226, 214, 182, 7, 218, 242, 190, 250, 252, 29,
                    236, 42, 16, 24, 239, 39, 53, 42, 52, 44, 54, 51, 56, 52, 35, 44,
                ],
            ),
            (
                3,
                2,
                3.0,
                8,
                8,
                0xa04ca8f46b7c3dd5,
                &[255, 255, 128],
                &[255, 255, 64],
            ),
            (1, 1, 3.0, 8, 8, 0xaf64724c8602eb6e, &[255], &[255]),
        ];
        for &(w, h, clip_limit, tiles_x, tiles_y, hash, first, last) in cases {
            let clahe = Clahe {
                clip_limit,
                tiles_x,
                tiles_y,
            };
            let out = clahe.apply(&synthetic(w, h));
            assert_eq!(out.row(0), first, "{w}x{h} first row");
            assert_eq!(out.row(h - 1), last, "{w}x{h} last row");
            assert_eq!(fnv1a64(&out.data), hash, "{w}x{h} hash");
        }
    }

    #[test]
    fn degenerate_inputs_do_not_panic() {
        let empty = GrayImage::new(0, 0);
        assert_eq!(Clahe::default().apply(&empty), empty);
        let img = synthetic(10, 5);
        let no_grid = Clahe {
            tiles_x: 0,
            ..Clahe::default()
        };
        assert_eq!(no_grid.apply(&img), img);
        let huge_clip = Clahe {
            clip_limit: 1e300,
            ..Clahe::default()
        };
        assert_eq!(huge_clip.apply(&img).data.len(), 50);
        let inconsistent = GrayImage {
            width: 10,
            height: 9,
            data: vec![3; 20],
        };
        assert_eq!(Clahe::default().apply(&inconsistent), inconsistent);
    }
}
