//! Gaussian image pyramid with per-level Scharr derivatives, as OpenCV's
//! `buildOpticalFlowPyramid` + `calcSharrDeriv` prepare it for `calcOpticalFlowPyrLK`.
//!
//! The tracker builds one pyramid per image and reuses it for the forward track, the backward
//! (consistency) track and stereo, instead of rebuilding pyramids inside every LK call as
//! OpenCV does when it is handed plain images.

use super::border::reflect101;
use icd_data::image::GrayImage;

/// One pyramid level: the image and its Scharr derivatives.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PyramidLevel {
    pub image: GrayImage,
    /// Horizontal Scharr derivative, row-major like `image`, unnormalised: the kernel
    /// `[-1 0 1]` horizontally times `[3 10 3]` vertically (32 x intensity per pixel for a unit
    /// ramp), as OpenCV's `calcSharrDeriv` (its interleaved dx,dy pair, split into two planes).
    pub dx: Vec<i16>,
    /// Vertical Scharr derivative: `[3 10 3]` horizontally times `[-1 0 1]` vertically.
    pub dy: Vec<i16>,
}

/// Level 0 is the input image; level `l` has size `((w_{l-1}+1)/2, (h_{l-1}+1)/2)`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pyramid {
    pub levels: Vec<PyramidLevel>,
}

impl Pyramid {
    /// Width of level 0 (the input image), 0 for an empty pyramid.
    pub fn width(&self) -> usize {
        self.levels.first().map_or(0, |l| l.image.width)
    }

    /// Height of level 0 (the input image), 0 for an empty pyramid.
    pub fn height(&self) -> usize {
        self.levels.first().map_or(0, |l| l.image.height)
    }
}

/// Builds levels `0..=max_level` (fewer when a level is already 1 pixel wide or high), each
/// with its Scharr derivatives.
///
/// Downsampling is OpenCV's `pyrDown`: the separable 5x5 Gaussian `[1 4 6 4 1]/16`,
/// `BORDER_REFLECT_101`, every second pixel, rounded to nearest (bit-exact integer arithmetic).
/// LK itself drops levels whose size does not exceed its window (as
/// `buildOpticalFlowPyramid` does), so deep pyramids of small images are harmless.
pub fn build(img: &GrayImage, max_level: usize) -> Pyramid {
    let mut levels = Vec::with_capacity(max_level + 1);
    // A malformed image (data length not width * height) is treated as empty.
    let base = if img.data.len() == img.width * img.height {
        img.clone()
    } else {
        GrayImage::new(0, 0)
    };
    levels.push(with_derivatives(base));
    for _ in 0..max_level {
        let prev = &levels[levels.len() - 1].image;
        if prev.width < 2 || prev.height < 2 {
            break;
        }
        let down = pyr_down(prev);
        levels.push(with_derivatives(down));
    }
    Pyramid { levels }
}

fn with_derivatives(image: GrayImage) -> PyramidLevel {
    let (dx, dy) = scharr_derivatives(&image);
    PyramidLevel { image, dx, dy }
}

/// OpenCV's `pyrDown` with its default border: output `((w+1)/2, (h+1)/2)`,
/// `dst(x, y) = sum k[i] k[j] src(2x+i-2, 2y+j-2) / 256` with `k = [1 4 6 4 1]`, reflected
/// borders, `(sum + 128) >> 8`.
pub fn pyr_down(src: &GrayImage) -> GrayImage {
    let (w, h) = (src.width, src.height);
    if w == 0 || h == 0 {
        return GrayImage::new(0, 0);
    }
    let (dw, dh) = (w.div_ceil(2), h.div_ceil(2));
    let mut dst = vec![0u8; dw * dh];
    // Vertical pass first on full rows (contiguous, vectorises), then the horizontal pass at
    // stride 2. Both sums fit u16: 16 * 255 after the first, 256 * 255 after the second.
    // `vrow` holds the vertically filtered row with two reflected columns on each side.
    let mut vrow = vec![0u16; w + 4];
    for (y, out) in dst.chunks_exact_mut(dw).enumerate() {
        let r = |d: isize| src.row(reflect101(2 * y as isize + d, h));
        let (r0, r1, r2, r3, r4) = (r(-2), r(-1), r(0), r(1), r(2));
        let inner = &mut vrow[2..w + 2];
        for (((((v, &a), &b), &c), &d), &e) in
            inner.iter_mut().zip(r0).zip(r1).zip(r2).zip(r3).zip(r4)
        {
            *v = a as u16 + e as u16 + 4 * (b as u16 + d as u16) + 6 * c as u16;
        }
        for k in [-2isize, -1, w as isize, w as isize + 1] {
            vrow[(k + 2) as usize] = vrow[reflect101(k, w) + 2];
        }
        // out[x] uses vrow columns 2x-2 ..= 2x+2, i.e. padded indices 2x ..= 2x+4.
        horizontal_pyr(&vrow, out);
    }
    GrayImage {
        width: dw,
        height: dh,
        data: dst,
    }
}

fn horizontal_pyr(vrow: &[u16], out: &mut [u8]) {
    for (x, o) in out.iter_mut().enumerate() {
        let t = &vrow[2 * x..2 * x + 5];
        let s = t[0] + t[4] + 4 * (t[1] + t[3]) + 6 * t[2];
        *o = ((s as u32 + 128) >> 8) as u8;
    }
}

/// Scharr derivatives with `BORDER_REFLECT_101`, as OpenCV's `calcSharrDeriv`: a vertical
/// pass gives `s = 3 (r[y-1] + r[y+1]) + 10 r[y]` and `d = r[y+1] - r[y-1]`, then
/// `dx = s[x+1] - s[x-1]` and `dy = 3 (d[x-1] + d[x+1]) + 10 d[x]`.
pub fn scharr_derivatives(img: &GrayImage) -> (Vec<i16>, Vec<i16>) {
    let (w, h) = (img.width, img.height);
    let mut dx = vec![0i16; w * h];
    let mut dy = vec![0i16; w * h];
    if w == 0 || h == 0 {
        return (dx, dy);
    }
    // Vertical results with one reflected column on each side.
    let mut srow = vec![0i16; w + 2];
    let mut drow = vec![0i16; w + 2];
    for y in 0..h {
        let up = img.row(reflect101(y as isize - 1, h));
        let mid = img.row(y);
        let down = img.row(reflect101(y as isize + 1, h));
        for ((((s, d), &a), &b), &c) in srow[1..w + 1]
            .iter_mut()
            .zip(drow[1..w + 1].iter_mut())
            .zip(up)
            .zip(mid)
            .zip(down)
        {
            *s = 3 * (a as i16 + c as i16) + 10 * b as i16;
            *d = c as i16 - a as i16;
        }
        let (l, r) = (reflect101(-1, w) + 1, reflect101(w as isize, w) + 1);
        srow[0] = srow[l];
        drow[0] = drow[l];
        srow[w + 1] = srow[r];
        drow[w + 1] = drow[r];
        let out_x = &mut dx[y * w..(y + 1) * w];
        for ((o, &a), &c) in out_x.iter_mut().zip(&srow[..w]).zip(&srow[2..]) {
            *o = c - a;
        }
        let out_y = &mut dy[y * w..(y + 1) * w];
        for (((o, &a), &b), &c) in out_y
            .iter_mut()
            .zip(&drow[..w])
            .zip(&drow[1..w + 1])
            .zip(&drow[2..])
        {
            *o = 3 * (a + c) + 10 * b;
        }
    }
    (dx, dy)
}
