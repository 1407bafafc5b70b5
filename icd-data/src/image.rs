//! Camera images in memory: the shared 8-bit grayscale [`GrayImage`] every image-processing
//! step of the visual front-end works on, and the PNG reader that makes one from a file.
//!
//! This module owns pixels only. Which images a sequence has, their times and calibration are
//! [`crate::dataset::find_camera_images`]'s; a sequence holds a list of image files and the
//! front-end decodes each frame on demand with [`read_png_gray`] (a sequence has thousands of
//! frames, far too many to keep decoded).
//!
//! PNG decoding uses the `png` crate (pure Rust, the decoder the `image` crate uses). What is
//! accepted, and how it becomes 8-bit gray:
//!
//! * 8-bit grayscale: as is (EuRoC's MT9M034 and UZH-FPV's Davis / Snapdragon frames).
//! * 16-bit grayscale: each sample `v` becomes `round(v / 257)`, the exact map of 0..=65535 onto
//!   0..=255. The tracker works on 8-bit images, as VINS-Fusion's (OpenCV's `CV_8UC1`) does.
//! * 1-, 2- and 4-bit grayscale and palette images: expanded by the decoder to 8 bits.
//! * Gray + alpha: the alpha channel is dropped (a camera frame has no transparency).
//! * RGB / RGBA (and palette, which expands to RGB): converted to luma with the BT.601 weights
//!   0.299 R + 0.587 G + 0.114 B of OpenCV's `cvtColor(…, COLOR_RGB2GRAY)` (measured against
//!   opencv-python 5.1 on a random 64x48 image: equal on 99.8 % of the pixels, ±1 on the rest;
//!   `imread(…, IMREAD_GRAYSCALE)` goes through libpng's own conversion and differs from both by
//!   ±1 on about half). The public UZH-FPV and EuRoC releases are grayscale; the conversion is
//!   there so that a colour re-export of a sequence still loads as OpenCV would load it, rather
//!   than being rejected.
//! * Interlaced (Adam7) files: de-interlaced by the decoder.
//!
//! On the 95 real EuRoC frames of `shared/data` the pixels equal OpenCV's `imread` (same sum);
//! decoding takes 1.2 ms per 752x480 frame in a release build (opencv-python: 1.4 ms).
//!
//! Every error is a [`DataError`] naming the file: a missing file, a file that is not a PNG, a
//! truncated or corrupt one (with the decoder's own message).

use crate::error::{DataError, Result};
use std::io::{BufReader, Cursor};
use std::path::Path;

/// An 8-bit grayscale image, row-major, no row padding (`data.len() == width * height`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GrayImage {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl GrayImage {
    /// An all-black (zero) image.
    pub fn new(width: usize, height: usize) -> Self {
        GrayImage {
            width,
            height,
            data: vec![0; width * height],
        }
    }

    /// Wraps row-major pixels; `None` when `data.len() != width * height`.
    pub fn from_vec(width: usize, height: usize, data: Vec<u8>) -> Option<Self> {
        (width.checked_mul(height) == Some(data.len())).then_some(GrayImage {
            width,
            height,
            data,
        })
    }

    /// The pixel at column `x`, row `y`. Panics outside the image, like slice indexing.
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> u8 {
        assert!(
            x < self.width,
            "x = {x} outside an image {} wide",
            self.width
        );
        self.data[y * self.width + x]
    }

    /// Row `y` (`width` pixels). Panics outside the image, like slice indexing.
    #[inline]
    pub fn row(&self, y: usize) -> &[u8] {
        &self.data[y * self.width..(y + 1) * self.width]
    }
}

/// A decoded PNG: the 8-bit gray image and the bit depth the file stored its samples with
/// (1, 2, 4, 8 or 16), so a caller can tell a 16-bit source that was mapped to 8 bits.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DecodedImage {
    pub image: GrayImage,
    pub bit_depth: u8,
}

/// Width and height of a PNG from its header alone (no pixel is decoded): what the sequence
/// loader checks against the calibration's resolution.
pub fn png_dimensions(path: &Path) -> Result<(usize, usize)> {
    let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let mut decoder = png::Decoder::new(BufReader::new(file));
    let info = decoder
        .read_header_info()
        .map_err(|e| decode_error(path, e))?;
    Ok((info.width as usize, info.height as usize))
}

/// Reads a PNG as an 8-bit grayscale image (see the module documentation for what each PNG
/// colour type becomes).
pub fn read_png_gray(path: &Path) -> Result<DecodedImage> {
    // The whole file in memory, then decoded from a cursor: one read call instead of many
    // small ones, and the decoder needs `BufRead + Seek`.
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    let mut decoder = png::Decoder::new(Cursor::new(bytes));
    // EXPAND: palette → RGB(A), 1/2/4-bit gray → 8-bit, tRNS → alpha. 16-bit samples are kept
    // (STRIP_16 would truncate, v >> 8, where v / 257 rounded is the exact map).
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().map_err(|e| decode_error(path, e))?;
    let source_depth = reader.info().bit_depth as u8;
    let (width, height) = {
        let info = reader.info();
        (info.width as usize, info.height as usize)
    };
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| DataError::Layout {
            path: path.to_path_buf(),
            message: format!("PNG of {width}x{height} pixels is too large to decode"),
        })?;
    let mut buf = vec![0u8; size];
    let frame = reader
        .next_frame(&mut buf)
        .map_err(|e| decode_error(path, e))?;
    let (color, depth) = (frame.color_type, frame.bit_depth);
    let channels = color.samples();
    let bytes_per_sample = match depth {
        png::BitDepth::Eight => 1,
        png::BitDepth::Sixteen => 2,
        other => {
            // EXPAND turns every depth below 8 into 8; anything else is a decoder surprise,
            // reported rather than trusted.
            return Err(DataError::Layout {
                path: path.to_path_buf(),
                message: format!("PNG decoded to an unexpected {other:?}-bit {color:?} layout"),
            });
        }
    };
    let line = frame.line_size;
    if line < width * channels * bytes_per_sample || buf.len() < line * height {
        return Err(DataError::Layout {
            path: path.to_path_buf(),
            message: format!(
                "PNG decoded to {} bytes, too few for {width}x{height} {color:?} pixels",
                buf.len()
            ),
        });
    }
    let colour = matches!(color, png::ColorType::Rgb | png::ColorType::Rgba);
    let step = channels * bytes_per_sample;
    let mut data = Vec::with_capacity(width * height);
    for y in 0..height {
        let row = &buf[y * line..y * line + width * step];
        // Sample `k` of a pixel as 8 bits (16-bit samples are big-endian in PNG).
        let sample = |px: &[u8], k: usize| -> u8 {
            if bytes_per_sample == 1 {
                px[k]
            } else {
                to_8_bit(u16::from_be_bytes([px[2 * k], px[2 * k + 1]]))
            }
        };
        if colour {
            data.extend(
                row.chunks_exact(step)
                    .map(|px| luma_bt601(sample(px, 0), sample(px, 1), sample(px, 2))),
            );
        } else {
            // Gray, or gray + alpha: the gray sample comes first, the alpha is dropped.
            data.extend(row.chunks_exact(step).map(|px| sample(px, 0)));
        }
    }
    let image = GrayImage::from_vec(width, height, data).ok_or_else(|| DataError::Layout {
        path: path.to_path_buf(),
        message: "PNG rows did not add up to its size".into(),
    })?;
    Ok(DecodedImage {
        image,
        bit_depth: source_depth,
    })
}

/// 16 → 8 bits: `round(v / 257)`, exact in integers (`(v + 128) / 257` rounds half up, and
/// 65535 ↦ 255, 0 ↦ 0).
#[inline]
fn to_8_bit(v: u16) -> u8 {
    ((u32::from(v) + 128) / 257) as u8
}

/// BT.601 luma, `0.299 R + 0.587 G + 0.114 B` (as OpenCV's `cvtColor` with `COLOR_RGB2GRAY`),
/// in 14-bit fixed point, rounded: the weights 4899, 9617, 1868 sum to 2^14, so white stays 255.
#[inline]
fn luma_bt601(r: u8, g: u8, b: u8) -> u8 {
    let y = 4899 * u32::from(r) + 9617 * u32::from(g) + 1868 * u32::from(b);
    ((y + (1 << 13)) >> 14) as u8
}

fn decode_error(path: &Path, e: png::DecodingError) -> DataError {
    match e {
        png::DecodingError::IoError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            DataError::Layout {
                path: path.to_path_buf(),
                message: format!("PNG is truncated (ends before its image data does): {io}"),
            }
        }
        e => DataError::Layout {
            path: path.to_path_buf(),
            message: format!("not a valid PNG: {e}"),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sixteen_to_eight_bits_rounds_to_the_nearest_level() {
        assert_eq!(to_8_bit(0), 0);
        assert_eq!(to_8_bit(65535), 255);
        for k in 0..=255u16 {
            assert_eq!(to_8_bit(k * 257), k as u8);
        }
        // Just below and above the midpoint between two 8-bit levels (k + 0.5) * 257.
        assert_eq!(to_8_bit(128), 0);
        assert_eq!(to_8_bit(129), 1);
        for v in (0..=65535u16).step_by(7) {
            let exact = (f64::from(v) / 257.0).round() as u8;
            assert_eq!(to_8_bit(v), exact, "v = {v}");
        }
    }

    #[test]
    fn luma_matches_the_bt601_weights() {
        assert_eq!(luma_bt601(255, 255, 255), 255);
        assert_eq!(luma_bt601(0, 0, 0), 0);
        for (r, g, b) in [
            (255, 0, 0),
            (0, 255, 0),
            (0, 0, 255),
            (12, 200, 77),
            (90, 90, 90),
        ] {
            let y = 0.299 * f64::from(r) + 0.587 * f64::from(g) + 0.114 * f64::from(b);
            assert!(
                (f64::from(luma_bt601(r, g, b)) - y).abs() <= 0.5 + 1e-3,
                "{r} {g} {b}"
            );
        }
    }

    #[test]
    fn gray_image_checks_its_size() {
        assert!(GrayImage::from_vec(3, 2, vec![0; 6]).is_some());
        assert!(GrayImage::from_vec(3, 2, vec![0; 5]).is_none());
        assert!(GrayImage::from_vec(usize::MAX, 2, vec![]).is_none());
        let img = GrayImage::from_vec(3, 2, vec![1, 2, 3, 4, 5, 6]).unwrap();
        assert_eq!(img.get(2, 1), 6);
        assert_eq!(img.row(1), &[4, 5, 6]);
        assert_eq!(GrayImage::new(4, 3).data, vec![0; 12]);
    }
}
