//! RGB8 images in, normalised NCHW f32 tensors out.

use bb8_core::resample::grid::GridPlan;
use bb8_core::resample::{resample_rgb8_inlined, ResampleSpec};
use std::sync::Mutex;

use candle_core::{Device, Tensor};

use crate::weights::{InputSpec, WindowColour, GREY_WORLD_GAIN_RANGE};
use crate::{simd, Error, Result};

/// A borrowed, row-major, interleaved RGB8 image.
#[derive(Debug, Clone, Copy)]
pub struct ImageRgb8<'a> {
    /// `width × height × 3` bytes.
    pub data: &'a [u8],
    /// Width \[px\].
    pub width: usize,
    /// Height \[px\].
    pub height: usize,
}

impl<'a> ImageRgb8<'a> {
    /// Wraps a buffer, checking that its length is `width × height × 3` and
    /// both sizes are at least 2.
    pub fn new(data: &'a [u8], width: usize, height: usize) -> Result<Self> {
        if width < 2 || height < 2 {
            return Err(Error::input(format!(
                "image is {width}x{height}; at least 2x2 is needed"
            )));
        }
        let needed = width
            .checked_mul(height)
            .and_then(|n| n.checked_mul(3))
            .ok_or_else(|| Error::input("image size overflows"))?;
        if data.len() != needed {
            return Err(Error::input(format!(
                "image buffer has {} bytes; {width}x{height} RGB8 needs {needed}",
                data.len()
            )));
        }
        Ok(Self {
            data,
            width,
            height,
        })
    }
}

/// Interleaved RGB8 (`w × h × 3`) → `[1, 3, h, w]` normalised as `spec` says.
pub fn rgb8_to_tensor(rgb: &[u8], w: usize, h: usize, spec: &InputSpec) -> Result<Tensor> {
    let planes = rgb8_to_planes(rgb, w, h, spec)?;
    Ok(Tensor::from_vec(planes, (1, 3, h, w), &Device::Cpu)?)
}

/// The whole image resampled to `w × h` (bb8-core's
/// [`ResampleSpec::whole_image`], the segmentation nets' input) as a `[1, 3,
/// h, w]` tensor normalised as `spec` says. The same values as
/// [`resample_rgb8`](bb8_core::resample::resample_rgb8) followed by
/// [`rgb8_to_tensor`], with both loops compiled for the best SIMD level the
/// CPU has (`simd.rs`).
pub fn resize_to_tensor(
    image: &ImageRgb8<'_>,
    w: usize,
    h: usize,
    spec: &InputSpec,
) -> Result<Tensor> {
    let planes = simd::dispatch(ResizeKernel { image, w, h, spec })?;
    Ok(Tensor::from_vec(planes, (1, 3, h, w), &Device::Cpu)?)
}

/// The loops of [`resize_to_tensor`].
struct ResizeKernel<'a> {
    image: &'a ImageRgb8<'a>,
    w: usize,
    h: usize,
    spec: &'a InputSpec,
}

impl simd::Kernel for ResizeKernel<'_> {
    type Output = Result<Vec<f32>>;

    #[inline(always)]
    fn run(self) -> Self::Output {
        let Self { image, w, h, spec } = self;
        let rs = ResampleSpec::whole_image(image.width, image.height, w, h);
        if let Some(plan) = frame_plan(&rs, image.width, image.height) {
            // The exact integer evaluation (a VGA frame): planar bytes.
            let n = w * h;
            let mut bytes = vec![0u8; 3 * n];
            let mut scratch = vec![0u16; plan.scratch_len()];
            let (r, rest) = bytes.split_at_mut(n);
            let (g, b) = rest.split_at_mut(n);
            plan.run_inlined(image.data, &mut scratch, [r, g, b])?;
            return Ok(planes_to_f32(&bytes, n, spec));
        }
        let mut rgb = vec![0u8; w * h * 3];
        resample_rgb8_inlined(image.data, image.width, image.height, &rs, &mut rgb)?;
        rgb8_to_planes_inlined(&rgb, w, h, spec)
    }
}

/// Interleaved RGB8 → planar normalised f32 (`3 × h × w`, channel-major).
pub fn rgb8_to_planes(rgb: &[u8], w: usize, h: usize, spec: &InputSpec) -> Result<Vec<f32>> {
    rgb8_to_planes_inlined(rgb, w, h, spec)
}

/// [`rgb8_to_planes`], forced inline so that [`resize_to_tensor`]'s dispatch
/// compiles it for its SIMD level.
#[inline(always)]
fn rgb8_to_planes_inlined(rgb: &[u8], w: usize, h: usize, spec: &InputSpec) -> Result<Vec<f32>> {
    planes_of(rgb, w, h, spec, |byte, _| f32::from(byte))
}

/// Interleaved RGB8 → planar normalised f32, each byte's level taken by
/// `level(byte, channel)` first (the byte itself, or a graded byte).
#[inline(always)]
fn planes_of(
    rgb: &[u8],
    w: usize,
    h: usize,
    spec: &InputSpec,
    level: impl Fn(u8, usize) -> f32,
) -> Result<Vec<f32>> {
    let n = w * h;
    if rgb.len() != n * 3 {
        return Err(Error::input(format!(
            "buffer has {} bytes, {w}x{h} RGB8 needs {}",
            rgb.len(),
            n * 3
        )));
    }
    let (a, b) = normalisation(spec);
    // One pass over the pixels into the three planes: about 0.6x the time of
    // three passes that each read every pixel for one channel (512x384,
    // zeroing the buffer included).
    let mut out = vec![0.0f32; 3 * n];
    let (r, rest) = out.split_at_mut(n);
    let (g, bl) = rest.split_at_mut(n);
    for (((px, r), g), bl) in rgb.chunks_exact(3).zip(r).zip(g).zip(bl) {
        *r = level(px[0], 0) * a[0] + b[0];
        *g = level(px[1], 1) * a[1] + b[1];
        *bl = level(px[2], 2) * a[2] + b[2];
    }
    Ok(out)
}

/// A window cut from the frame (interleaved RGB8, `s × s × 3`) → planar
/// normalised f32 (`3 × s × s`), its colours first evened out as
/// `spec.window_colour` says: the image channels of every window net, at
/// training and at run time. With [`WindowColour::AsIs`] exactly
/// [`rgb8_to_planes`].
pub fn window_to_planes(rgb: &[u8], s_px: usize, spec: &InputSpec) -> Result<Vec<f32>> {
    match spec.window_colour {
        WindowColour::AsIs => rgb8_to_planes(rgb, s_px, s_px, spec),
        WindowColour::GreyWorld => {
            let gain = grey_world_gains(rgb);
            planes_of(rgb, s_px, s_px, spec, |byte, c| {
                (f32::from(byte) * gain[c]).min(255.0)
            })
        }
    }
}

/// [`window_to_planes`] as a `[1, 3, s, s]` tensor.
pub fn window_to_tensor(rgb: &[u8], s_px: usize, spec: &InputSpec) -> Result<Tensor> {
    let planes = window_to_planes(rgb, s_px, spec)?;
    Ok(Tensor::from_vec(planes, (1, 3, s_px, s_px), &Device::Cpu)?)
}

/// The grey-world gains of interleaved RGB8 bytes ([`WindowColour::GreyWorld`]):
/// per channel `m / m_c`, held to [`GREY_WORLD_GAIN_RANGE`]; 1 for a channel
/// whose bytes are all 0.
pub fn grey_world_gains(rgb: &[u8]) -> [f32; 3] {
    let mut sum = [0u64; 3];
    for px in rgb.chunks_exact(3) {
        for (s, &v) in sum.iter_mut().zip(px) {
            *s += u64::from(v);
        }
    }
    // The sums' ratios are the means' ratios.
    let all = (sum[0] + sum[1] + sum[2]) as f64 / 3.0;
    let (lo, hi) = GREY_WORLD_GAIN_RANGE;
    sum.map(|s| {
        if s == 0 {
            1.0
        } else {
            ((all / s as f64) as f32).clamp(lo, hi)
        }
    })
}

/// The integer plan of the frame's resize (bb8-core's [`GridPlan`]), if the
/// frame size has one. Working it out evaluates the sample positions of every
/// output row and column, so the last one is kept for the next frame of the
/// same size (one plan for all threads; frames of another size replace it).
fn frame_plan(spec: &ResampleSpec, src_w: usize, src_h: usize) -> Option<GridPlan> {
    type Key = (usize, usize, usize, usize);
    static LAST: Mutex<Option<(Key, Option<GridPlan>)>> = Mutex::new(None);
    let key = (src_w, src_h, spec.out_w, spec.out_h);
    let mut last = LAST.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    match &*last {
        Some((k, plan)) if *k == key => plan.clone(),
        _ => {
            let plan = GridPlan::new(spec, src_w, src_h);
            *last = Some((key, plan.clone()));
            plan
        }
    }
}

/// Planar RGB8 (`3 × n` bytes, channel-major) → planar normalised f32, as
/// [`rgb8_to_planes`] normalises.
#[inline(always)]
fn planes_to_f32(bytes: &[u8], n: usize, spec: &InputSpec) -> Vec<f32> {
    let (a, b) = normalisation(spec);
    let mut out = vec![0.0f32; 3 * n];
    for ((o, px), (a, b)) in out
        .chunks_exact_mut(n)
        .zip(bytes.chunks_exact(n))
        .zip(a.into_iter().zip(b))
    {
        for (o, &p) in o.iter_mut().zip(px) {
            *o = f32::from(p) * a + b;
        }
    }
    out
}

/// The normalised planar tensor `x` of a frame (`(1, 3, h, w)`, as
/// [`resize_to_tensor`] gives it) graded per channel: each byte times its
/// channel's gain in `grade` (`[red, green, blue]`), capped at 255
/// ([`crate::grades`]).
pub fn graded_tensor(x: &Tensor, grade: [f32; 3], spec: &InputSpec) -> Result<Tensor> {
    let (a, b) = normalisation(spec);
    let dims = x.dims4()?;
    if dims.0 != 1 || dims.1 != 3 {
        return Err(Error::input(format!(
            "a graded frame needs a (1, 3, h, w) tensor, not {dims:?}"
        )));
    }
    let n = dims.2 * dims.3;
    let mut v = x.flatten_all()?.to_vec1::<f32>()?;
    for ((plane, gain), (a, b)) in v.chunks_exact_mut(n).zip(grade).zip(a.into_iter().zip(b)) {
        for o in plane {
            *o = ((*o - b) / a * gain).clamp(0.0, 255.0) * a + b;
        }
    }
    Ok(Tensor::from_vec(v, dims, &Device::Cpu)?)
}

/// Per channel `(a, b)` of the input normalisation `x = byte · a + b`
/// (`a = 1 / (255 σ)`, `b = −μ / σ`).
#[inline(always)]
fn normalisation(spec: &InputSpec) -> ([f32; 3], [f32; 3]) {
    (
        core::array::from_fn(|c| 1.0 / (255.0 * spec.std_rgb[c])),
        core::array::from_fn(|c| -spec.mean_rgb[c] / spec.std_rgb[c]),
    )
}

/// A single-channel u8 mask (0 or 255, or 0/1) → planar f32 in [-1, 1]
/// (0 → −1, non-zero → 1), the rendering channel of the mask refiner.
pub fn mask_to_plane(mask: &[u8]) -> Vec<f32> {
    mask.iter()
        .map(|&m| if m > 0 { 1.0 } else { -1.0 })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalisation_follows_the_spec() {
        let spec = InputSpec::default();
        let rgb = [0u8, 128, 255, 64, 64, 64];
        let t = rgb8_to_tensor(&rgb, 2, 1, &spec).unwrap();
        assert_eq!(t.dims(), &[1, 3, 1, 2]);
        let v = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        // Channel-major: R of both pixels, then G, then B.
        assert!((v[0] - (-2.0)).abs() < 1e-6);
        assert!((v[2] - (128.0 / 255.0 - 0.5) / 0.25).abs() < 1e-6);
        assert!((v[4] - 2.0).abs() < 1e-6);
    }

    /// A graded frame is the frame of the graded bytes, capped at 255, and
    /// the unit grade keeps it.
    #[test]
    fn graded_tensor_scales_the_bytes_per_channel() {
        let spec = InputSpec {
            mean_rgb: [0.4, 0.5, 0.6],
            std_rgb: [0.2, 0.25, 0.3],
            ..InputSpec::default()
        };
        let rgb = [100u8, 200, 40, 0, 255, 17];
        let x = rgb8_to_tensor(&rgb, 2, 1, &spec).unwrap();
        let g = graded_tensor(&x, [0.5, 1.5, 1.0], &spec).unwrap();
        let want = rgb8_to_tensor(&[50u8, 255, 40, 0, 255, 17], 2, 1, &spec).unwrap();
        let close = |a: &Tensor, b: &Tensor| {
            let (a, b) = (
                a.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
                b.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            );
            a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-5)
        };
        assert_eq!(g.dims(), x.dims());
        assert!(close(&g, &want));
        assert!(close(&graded_tensor(&x, [1.0; 3], &spec).unwrap(), &x));
        assert!(!close(
            &graded_tensor(&x, [1.0, 1.1, 1.0], &spec).unwrap(),
            &x
        ));
        let flat = x.flatten_all().unwrap();
        assert!(graded_tensor(&flat.reshape((1, 6, 1, 1)).unwrap(), [1.0; 3], &spec).is_err());
    }

    /// The dispatched resize (wider SIMD on this CPU where it has it) gives
    /// the bits of the two baseline steps it fuses, at the pipeline's scale
    /// and at one whose weights are not binary fractions.
    #[test]
    fn resize_to_tensor_is_resample_then_planes() {
        let (w, h) = (640, 480);
        let mut z = 0x2545_f491_4f6c_dd1du64;
        let rgb: Vec<u8> = (0..w * h * 3)
            .map(|_| {
                z ^= z << 13;
                z ^= z >> 7;
                z ^= z << 17;
                (z >> 24) as u8
            })
            .collect();
        let image = ImageRgb8::new(&rgb, w, h).unwrap();
        let spec = InputSpec {
            mean_rgb: [0.485, 0.456, 0.406],
            std_rgb: [0.229, 0.224, 0.225],
            ..InputSpec::default()
        };
        for (ow, oh) in [(512, 384), (301, 227)] {
            let got = resize_to_tensor(&image, ow, oh, &spec).unwrap();
            let mut small = vec![0u8; ow * oh * 3];
            let rs = ResampleSpec::whole_image(w, h, ow, oh);
            bb8_core::resample::resample_rgb8(&rgb, w, h, &rs, &mut small).unwrap();
            let want = rgb8_to_tensor(&small, ow, oh, &spec).unwrap();
            assert_eq!(got.dims(), want.dims());
            let bits = |t: &Tensor| -> Vec<u32> {
                let v = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
                v.iter().map(|x| x.to_bits()).collect()
            };
            assert!(bits(&got) == bits(&want), "{ow}x{oh}");
        }
    }

    /// Grey world evens out a window's colour cast: a scene and the same
    /// scene under a warm light (red × 1.2, blue × 0.8, no byte capped) give
    /// the same planes; as-is windows are exactly `rgb8_to_planes`.
    #[test]
    fn grey_world_windows_drop_the_cast() {
        let s = 8;
        let scene: Vec<u8> = (0..s * s * 3)
            .map(|i| (40 + (i * 37) % 160) as u8)
            .collect();
        let warm: Vec<u8> = scene
            .chunks_exact(3)
            .flat_map(|p| {
                let f = |v: u8, k: f32| (f32::from(v) * k).round() as u8;
                [f(p[0], 1.2), p[1], f(p[2], 0.8)]
            })
            .collect();
        let as_is = InputSpec::default();
        assert_eq!(
            window_to_planes(&scene, s, &as_is).unwrap(),
            rgb8_to_planes(&scene, s, s, &as_is).unwrap()
        );
        let grey = InputSpec {
            window_colour: WindowColour::GreyWorld,
            ..InputSpec::default()
        };
        let a = window_to_planes(&scene, s, &grey).unwrap();
        let b = window_to_planes(&warm, s, &grey).unwrap();
        // Rounding the warm bytes moves them by at most half a byte
        // (0.5 / 255 / 0.25 ≈ 0.008 after normalisation), the gains by less.
        let worst = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 0.02, "{worst}");
        // Without grey world the cast stays.
        let c = rgb8_to_planes(&warm, s, s, &grey).unwrap();
        let d = rgb8_to_planes(&scene, s, s, &grey).unwrap();
        assert!(c.iter().zip(&d).any(|(x, y)| (x - y).abs() > 0.1));
        let t = window_to_tensor(&warm, s, &grey).unwrap();
        assert_eq!(t.dims(), &[1, 3, s, s]);
        assert!(window_to_planes(&warm[..5], s, &grey).is_err());
        assert!(window_to_planes(&warm[..5], s, &as_is).is_err());
    }

    /// The gains: the grey mean over each channel's mean, capped; an all-0
    /// channel keeps 1, and a grey window gets 1 throughout.
    #[test]
    fn grey_world_gains_are_bounded() {
        let px = |r: u8, g: u8, b: u8, n: usize| -> Vec<u8> { [r, g, b].repeat(n) };
        assert_eq!(grey_world_gains(&px(90, 90, 90, 4)), [1.0; 3]);
        let g = grey_world_gains(&px(120, 60, 90, 4));
        assert!(
            (g[0] - 0.75).abs() < 1e-6 && (g[1] - 1.5).abs() < 1e-6 && (g[2] - 1.0).abs() < 1e-6
        );
        let g = grey_world_gains(&px(240, 0, 3, 4));
        assert!((g[0] - 81.0 / 240.0).abs() < 1e-6, "{g:?}");
        assert_eq!(g[1..], [1.0, 4.0]);
        assert_eq!(grey_world_gains(&px(0, 0, 0, 4)), [1.0; 3]);
        // A byte whose gain takes it past 255 is capped there: the blue of
        // the first pixel (250 × 2.24) enters the net as 255 does (2.0).
        let spec = InputSpec {
            window_colour: WindowColour::GreyWorld,
            ..InputSpec::default()
        };
        let w = [
            [200u8, 200, 250],
            [200, 200, 10],
            [200, 200, 10],
            [200, 200, 10],
        ]
        .concat();
        let g = grey_world_gains(&w);
        assert!(g[2] > 2.2 && g[2] < 2.3, "{g:?}");
        let planes = window_to_planes(&w, 2, &spec).unwrap();
        assert_eq!(planes[8], 2.0);
        assert!(planes.iter().all(|&x| (-2.0..=2.0).contains(&x)));
    }

    #[test]
    fn bad_images_are_errors() {
        assert!(ImageRgb8::new(&[0; 11], 2, 2).is_err());
        assert!(ImageRgb8::new(&[0; 3], 1, 1).is_err());
        assert!(ImageRgb8::new(&[0; 12], 2, 2).is_ok());
        assert!(rgb8_to_tensor(&[0; 5], 2, 1, &InputSpec::default()).is_err());
    }
}
