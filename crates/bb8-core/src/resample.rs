//! Resampling an RGB8 image region into a smaller or larger buffer: the
//! 512×384 segmentation input and the pose-net window W. Training and run
//! time both use this function so the nets see the same kind of pixels.
//!
//! Output pixel `(x, y)` is centred on image position
//! `origin + (x + 0.5, y + 0.5) / scale` (pixel-centre coordinates, pixel `u`
//! covers `[u − 0.5, u + 0.5]`). When the output is smaller than the region
//! (`scale < 1`) each output pixel averages an n × n grid of bilinear samples,
//! `n = ⌈1 / scale⌉` (at most [`MAX_SUPERSAMPLES`]), so downscaling does not
//! alias. Positions outside the image read [`OUTSIDE_RGB`].

use nalgebra::Point2;

use crate::{math, GeomError};

/// Colour of samples outside the image: mid grey, which the nets' input
/// normalisation maps to about zero.
pub const OUTSIDE_RGB: [u8; 3] = [128, 128, 128];

/// Largest supersampling grid side for downscaling.
pub const MAX_SUPERSAMPLES: usize = 4;

/// Where to read and how large to write.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResampleSpec {
    /// Image position of the region's top-left edge \[px\] (pixel-centre coordinates).
    pub origin_px: Point2<f64>,
    /// Output pixels per image pixel along u.
    pub scale_u: f64,
    /// Output pixels per image pixel along v.
    pub scale_v: f64,
    /// Output width \[px\].
    pub out_w: usize,
    /// Output height \[px\].
    pub out_h: usize,
    /// Mirror left-right: output column `x` reads the position of column `out_w − 1 − x`.
    pub mirror: bool,
}

/// Resamples `src` (`src_w × src_h × 3`, row-major RGB8) into `out`
/// (`out_w × out_h × 3`) as described in the module docs.
///
/// Errors: buffer sizes that do not match ([`GeomError::BufferTooSmall`]),
/// zero sizes, non-positive or non-finite scales ([`GeomError::OutOfRange`],
/// [`GeomError::NonFinite`]).
pub fn resample_rgb8(
    src: &[u8],
    src_w: usize,
    src_h: usize,
    spec: &ResampleSpec,
    out: &mut [u8],
) -> Result<(), GeomError> {
    if src_w == 0 || src_h == 0 || spec.out_w == 0 || spec.out_h == 0 {
        return Err(GeomError::OutOfRange);
    }
    if src.len() != src_w * src_h * 3 {
        return Err(GeomError::BufferTooSmall {
            needed: src_w * src_h * 3,
            got: src.len(),
        });
    }
    if out.len() != spec.out_w * spec.out_h * 3 {
        return Err(GeomError::BufferTooSmall {
            needed: spec.out_w * spec.out_h * 3,
            got: out.len(),
        });
    }
    let finite = spec.origin_px.x.is_finite()
        && spec.origin_px.y.is_finite()
        && spec.scale_u.is_finite()
        && spec.scale_v.is_finite();
    if !finite {
        return Err(GeomError::NonFinite);
    }
    if spec.scale_u <= 0.0 || spec.scale_v <= 0.0 {
        return Err(GeomError::OutOfRange);
    }
    let n_u = supersamples(spec.scale_u);
    let n_v = supersamples(spec.scale_v);
    let inv = 1.0 / (n_u * n_v) as f32;
    for y in 0..spec.out_h {
        for x in 0..spec.out_w {
            let xs = if spec.mirror { spec.out_w - 1 - x } else { x };
            let mut acc = [0.0f32; 3];
            for j in 0..n_v {
                let v =
                    spec.origin_px.y + (y as f64 + (j as f64 + 0.5) / n_v as f64) / spec.scale_v;
                for i in 0..n_u {
                    let u = spec.origin_px.x
                        + (xs as f64 + (i as f64 + 0.5) / n_u as f64) / spec.scale_u;
                    let s = bilinear(src, src_w, src_h, u, v);
                    acc[0] += s[0];
                    acc[1] += s[1];
                    acc[2] += s[2];
                }
            }
            let o = (y * spec.out_w + x) * 3;
            for c in 0..3 {
                out[o + c] = (acc[c] * inv + 0.5).clamp(0.0, 255.0) as u8;
            }
        }
    }
    Ok(())
}

fn supersamples(scale: f64) -> usize {
    if scale >= 1.0 {
        1
    } else {
        (math::ceil(1.0 / scale) as usize).clamp(1, MAX_SUPERSAMPLES)
    }
}

/// Bilinear sample at pixel-centre position (u, v); positions more than half
/// a pixel outside the image read [`OUTSIDE_RGB`], the half-pixel border is
/// clamped to the edge pixels.
#[inline]
fn bilinear(src: &[u8], w: usize, h: usize, u: f64, v: f64) -> [f32; 3] {
    if u < -0.5 || v < -0.5 || u > w as f64 - 0.5 || v > h as f64 - 0.5 {
        return OUTSIDE_RGB.map(f32::from);
    }
    let uc = u.clamp(0.0, (w - 1) as f64);
    let vc = v.clamp(0.0, (h - 1) as f64);
    let i0 = math::floor(uc) as usize;
    let j0 = math::floor(vc) as usize;
    let i1 = (i0 + 1).min(w - 1);
    let j1 = (j0 + 1).min(h - 1);
    let fu = (uc - i0 as f64) as f32;
    let fv = (vc - j0 as f64) as f32;
    let px = |i: usize, j: usize, c: usize| f32::from(src[(j * w + i) * 3 + c]);
    let mut s = [0.0; 3];
    for (c, sc) in s.iter_mut().enumerate() {
        let top = px(i0, j0, c) + (px(i1, j0, c) - px(i0, j0, c)) * fu;
        let bot = px(i0, j1, c) + (px(i1, j1, c) - px(i0, j1, c)) * fu;
        *sc = top + (bot - top) * fv;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(w: usize, h: usize) -> [u8; 48] {
        let mut a = [0u8; 48];
        for y in 0..h {
            for x in 0..w {
                let o = (y * w + x) * 3;
                a[o] = (x * 50) as u8;
                a[o + 1] = (y * 60) as u8;
                a[o + 2] = 9;
            }
        }
        a
    }

    #[test]
    fn identity_resample_copies() {
        let src = ramp(4, 4);
        let mut out = [0u8; 48];
        let spec = ResampleSpec {
            origin_px: Point2::new(-0.5, -0.5),
            scale_u: 1.0,
            scale_v: 1.0,
            out_w: 4,
            out_h: 4,
            mirror: false,
        };
        resample_rgb8(&src, 4, 4, &spec, &mut out).unwrap();
        assert_eq!(src, out);
        let spec = ResampleSpec {
            mirror: true,
            ..spec
        };
        resample_rgb8(&src, 4, 4, &spec, &mut out).unwrap();
        for y in 0..4 {
            for x in 0..4 {
                assert_eq!(out[(y * 4 + x) * 3], src[(y * 4 + 3 - x) * 3]);
            }
        }
    }

    #[test]
    fn halving_averages_blocks_and_outside_is_grey() {
        let src = ramp(4, 4);
        let mut out = [0u8; 12];
        let spec = ResampleSpec {
            origin_px: Point2::new(-0.5, -0.5),
            scale_u: 0.5,
            scale_v: 0.5,
            out_w: 2,
            out_h: 2,
            mirror: false,
        };
        resample_rgb8(&src, 4, 4, &spec, &mut out).unwrap();
        // Output pixel 0 averages image pixels 0 and 1 along u: (0 + 50) / 2.
        assert_eq!(out[0], 25);
        let mut far = [0u8; 3];
        let spec = ResampleSpec {
            origin_px: Point2::new(100.0, 100.0),
            out_w: 1,
            out_h: 1,
            ..spec
        };
        resample_rgb8(&src, 4, 4, &spec, &mut far).unwrap();
        assert_eq!(far, OUTSIDE_RGB);
    }

    #[test]
    fn bad_arguments_are_errors() {
        let src = ramp(4, 4);
        let mut out = [0u8; 12];
        let spec = ResampleSpec {
            origin_px: Point2::new(0.0, 0.0),
            scale_u: 1.0,
            scale_v: 1.0,
            out_w: 2,
            out_h: 2,
            mirror: false,
        };
        assert!(matches!(
            resample_rgb8(&src[..40], 4, 4, &spec, &mut out),
            Err(GeomError::BufferTooSmall { .. })
        ));
        assert!(matches!(
            resample_rgb8(&src, 4, 4, &spec, &mut out[..6]),
            Err(GeomError::BufferTooSmall { .. })
        ));
        let bad = ResampleSpec {
            scale_u: 0.0,
            ..spec
        };
        assert_eq!(
            resample_rgb8(&src, 4, 4, &bad, &mut out),
            Err(GeomError::OutOfRange)
        );
        let bad = ResampleSpec {
            scale_v: f64::NAN,
            ..spec
        };
        assert_eq!(
            resample_rgb8(&src, 4, 4, &bad, &mut out),
            Err(GeomError::NonFinite)
        );
    }
}
