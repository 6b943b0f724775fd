//! Photometric augmentation of synthetic images: brightness, contrast,
//! saturation, hue, blur, sensor noise and real JPEG compression artefacts.
//!
//! All operations work in place on interleaved RGB8 buffers and draw their
//! parameters from a [`Pcg32`], so an augmented set is reproducible.

use image::codecs::jpeg::JpegDecoder;
use image::ImageDecoder;

use super::rng::{Pcg32, NORMAL_FAST_MAX_SUM};

/// Ranges of the random photometric changes. Each factor is drawn uniformly
/// in its range; a probability of 0 disables an operation.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct AugmentConfig {
    /// Added to every channel, as a fraction of 255 (±).
    pub brightness: f64,
    /// Contrast factor range about the image mean (1 ± contrast).
    pub contrast: f64,
    /// Saturation factor range (1 ± saturation); 0 leaves colours alone.
    pub saturation: f64,
    /// Largest hue rotation \[deg\] (±).
    pub hue_deg: f64,
    /// Probability of a Gaussian blur.
    pub blur_prob: f64,
    /// Largest blur standard deviation \[px\].
    pub blur_sigma_px: f64,
    /// Largest standard deviation of additive Gaussian sensor noise, in 8-bit levels.
    pub noise_sigma: f64,
    /// Probability of a JPEG encode/decode round trip.
    pub jpeg_prob: f64,
    /// JPEG quality range (1–100).
    pub jpeg_quality: (u8, u8),
}

impl Default for AugmentConfig {
    /// Moderate ranges, like common detection-training colour jitter.
    fn default() -> Self {
        Self {
            brightness: 0.15,
            contrast: 0.3,
            saturation: 0.3,
            hue_deg: 8.0,
            blur_prob: 0.3,
            blur_sigma_px: 1.2,
            noise_sigma: 6.0,
            jpeg_prob: 0.3,
            jpeg_quality: (40, 95),
        }
    }
}

impl AugmentConfig {
    /// No change at all.
    pub fn none() -> Self {
        Self {
            brightness: 0.0,
            contrast: 0.0,
            saturation: 0.0,
            hue_deg: 0.0,
            blur_prob: 0.0,
            blur_sigma_px: 0.0,
            noise_sigma: 0.0,
            jpeg_prob: 0.0,
            jpeg_quality: (95, 95),
        }
    }
}

/// Applies a random augmentation drawn from `cfg` to `rgb` (w × h × 3).
///
/// `scratch` is reused between calls (blur and JPEG buffers).
pub fn augment(
    rgb: &mut [u8],
    width: usize,
    height: usize,
    cfg: &AugmentConfig,
    rng: &mut Pcg32,
    scratch: &mut Vec<u8>,
) {
    if rgb.len() != width * height * 3 || width == 0 || height == 0 {
        return;
    }
    let b = rng.uniform(-cfg.brightness, cfg.brightness) * 255.0;
    let c = 1.0 + rng.uniform(-cfg.contrast, cfg.contrast);
    let s = 1.0 + rng.uniform(-cfg.saturation, cfg.saturation);
    let h = rng.uniform(-cfg.hue_deg, cfg.hue_deg);
    color_jitter(rgb, b, c, s, h);
    if rng.chance(cfg.blur_prob) {
        let sigma = rng.uniform(0.3, cfg.blur_sigma_px.max(0.3));
        gaussian_blur(rgb, width, height, sigma, scratch);
    }
    if cfg.noise_sigma > 0.0 {
        let sigma = rng.uniform(0.0, cfg.noise_sigma);
        add_noise(rgb, sigma, rng);
    }
    if rng.chance(cfg.jpeg_prob) {
        let (lo, hi) = cfg.jpeg_quality;
        let (lo, hi) = (lo.clamp(1, 100), hi.clamp(1, 100).max(lo.clamp(1, 100)));
        let q = lo + rng.below(usize::from(hi - lo) + 1) as u8;
        jpeg_round_trip(rgb, width, height, q, scratch);
    }
}

/// Brightness offset `b` (levels), contrast `c` about the mean luma,
/// saturation `s` (blend with luma), hue rotation `hue_deg` (YIQ rotation).
pub fn color_jitter(rgb: &mut [u8], b: f64, c: f64, s: f64, hue_deg: f64) {
    let n = rgb.len() / 3;
    if n == 0 {
        return;
    }
    // Mean luma = luma of the channel means (it is linear); the channel sums
    // are exact in integers.
    let mut sums = [0u64; 3];
    for p in rgb.chunks_exact(3) {
        for (s, &v) in sums.iter_mut().zip(p) {
            *s += u64::from(v);
        }
    }
    let mean = sums.map(|v| v as f64 / n as f64);
    let mean_luma = luma(mean[0], mean[1], mean[2]) as f32;
    let (sin_h, cos_h) = hue_deg.to_radians().sin_cos();
    let (sin_h, cos_h, s, c, b) = (sin_h as f32, cos_h as f32, s as f32, c as f32, b as f32);
    // The whole YIQ round trip as one 3×3 matrix M = T⁻¹ · diag(c, s·R(h)) · T
    // plus an offset, applied per pixel in f32.
    const T: [[f32; 3]; 3] = [
        [0.299, 0.587, 0.114],
        [0.596, -0.274, -0.322],
        [0.211, -0.523, 0.312],
    ];
    const T_INV: [[f32; 3]; 3] = [
        [1.0, 0.956, 0.621],
        [1.0, -0.272, -0.647],
        [1.0, -1.106, 1.703],
    ];
    let mid = [
        [c, 0.0, 0.0],
        [0.0, s * cos_h, -s * sin_h],
        [0.0, s * sin_h, s * cos_h],
    ];
    let mut m = [[0.0f32; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = (0..3)
                .map(|k| T_INV[i][k] * (0..3).map(|l| mid[k][l] * T[l][j]).sum::<f32>())
                .sum();
        }
    }
    // Luma offset (1 − c)·mean + b enters every channel through T⁻¹'s first column (all 1).
    let off = (1.0 - c) * mean_luma + b + 0.5;
    for p in rgb.chunks_exact_mut(3) {
        let v = [f32::from(p[0]), f32::from(p[1]), f32::from(p[2])];
        for (i, o) in p.iter_mut().enumerate() {
            *o = (m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2] + off).clamp(0.0, 255.0) as u8;
        }
    }
}

/// Rec. 601 luma.
#[inline]
fn luma(r: f64, g: f64, b: f64) -> f64 {
    0.299 * r + 0.587 * g + 0.114 * b
}

/// Separable Gaussian blur with standard deviation `sigma_px`, kernel radius
/// ⌈3σ⌉, edges clamped.
pub fn gaussian_blur(
    rgb: &mut [u8],
    width: usize,
    height: usize,
    sigma_px: f64,
    scratch: &mut Vec<u8>,
) {
    if sigma_px <= 0.0 || !sigma_px.is_finite() || rgb.len() != width * height * 3 {
        return;
    }
    const MAX_RADIUS: usize = 16;
    let radius = ((3.0 * sigma_px).ceil() as usize).clamp(1, MAX_RADIUS);
    let mut kernel = [0.0f32; 2 * MAX_RADIUS + 1];
    let mut sum = 0.0;
    for (j, w) in kernel.iter_mut().enumerate().take(2 * radius + 1) {
        let d = j as f64 - radius as f64;
        *w = (-0.5 * d * d / (sigma_px * sigma_px)).exp() as f32;
        sum += f64::from(*w);
    }
    for w in kernel.iter_mut() {
        *w /= sum as f32;
    }
    let kernel = &kernel[..2 * radius + 1];
    scratch.clear();
    scratch.resize(rgb.len(), 0);
    // Each output sample is Σⱼ wⱼ·inputⱼ summed in tap order j = 0..2r (as a per-pixel loop
    // would), but the loops run tap-outer, sample-inner over whole rows in f32, so the
    // compiler vectorises them; clamped edges come from a padded row.
    let row_len = width * 3;
    let mut acc = vec![0.0f32; row_len];
    // Horizontal: rgb -> scratch, through a row padded by `radius` edge pixels on each side.
    let mut padded = vec![0.0f32; (width + 2 * radius) * 3];
    for y in 0..height {
        let row = &rgb[y * row_len..(y + 1) * row_len];
        for (px, p) in padded.chunks_exact_mut(3).enumerate() {
            let xx = px.saturating_sub(radius).min(width - 1);
            for ch in 0..3 {
                p[ch] = f32::from(row[xx * 3 + ch]);
            }
        }
        acc.fill(0.0);
        for (j, &w) in kernel.iter().enumerate() {
            for (a, &v) in acc.iter_mut().zip(&padded[j * 3..j * 3 + row_len]) {
                *a += w * v;
            }
        }
        let out = &mut scratch[y * row_len..(y + 1) * row_len];
        for (o, &a) in out.iter_mut().zip(&acc) {
            *o = (a + 0.5).clamp(0.0, 255.0) as u8;
        }
    }
    // Vertical: scratch -> rgb, tap j of output row y reading row clamp(y + j − radius).
    let mut src_row = vec![0.0f32; row_len];
    for y in 0..height {
        acc.fill(0.0);
        for (j, &w) in kernel.iter().enumerate() {
            let yy = (y + j).saturating_sub(radius).min(height - 1);
            for (d, &v) in src_row
                .iter_mut()
                .zip(&scratch[yy * row_len..(yy + 1) * row_len])
            {
                *d = f32::from(v);
            }
            for (a, &v) in acc.iter_mut().zip(&src_row) {
                *a += w * v;
            }
        }
        for (o, &a) in rgb[y * row_len..(y + 1) * row_len].iter_mut().zip(&acc) {
            *o = (a + 0.5).clamp(0.0, 255.0) as u8;
        }
    }
}

/// Adds zero-mean Gaussian noise of standard deviation `sigma` (8-bit levels).
pub fn add_noise(rgb: &mut [u8], sigma: f64, rng: &mut Pcg32) {
    if sigma <= 0.0 || !sigma.is_finite() {
        return;
    }
    let sigma = sigma as f32;
    // `normal_fast` takes one of 1021 values: look them up (as f32, exactly as converted).
    let table: Vec<f32> = (0..=NORMAL_FAST_MAX_SUM)
        .map(|s| Pcg32::normal_fast_of_sum(s) as f32)
        .collect();
    for v in rgb.iter_mut() {
        let n = table[Pcg32::byte_sum(rng.next_u32()) as usize];
        *v = (f32::from(*v) + sigma * n + 0.5).clamp(0.0, 255.0) as u8;
    }
}

/// Encodes the image as JPEG at `quality` and decodes it back, in place: real
/// block and ringing artefacts. Leaves the image unchanged if the codec fails.
pub fn jpeg_round_trip(
    rgb: &mut [u8],
    width: usize,
    height: usize,
    quality: u8,
    scratch: &mut Vec<u8>,
) {
    // The jpeg-encoder crate (baseline JPEG, 4:2:0 below quality 90), scalar
    // code on every CPU so that a seed gives the same bytes everywhere.
    let (Ok(w), Ok(h)) = (u16::try_from(width), u16::try_from(height)) else {
        return;
    };
    scratch.clear();
    let enc = jpeg_encoder::Encoder::new(&mut *scratch, quality.clamp(1, 100));
    if enc.encode(rgb, w, h, jpeg_encoder::ColorType::Rgb).is_err() {
        return;
    }
    let (w, h) = (u32::from(w), u32::from(h));
    let Ok(dec) = JpegDecoder::new(std::io::Cursor::new(&scratch[..])) else {
        return;
    };
    if dec.dimensions() != (w, h) || dec.total_bytes() != rgb.len() as u64 {
        return;
    }
    let mut out = vec![0u8; rgb.len()];
    if dec.read_image(&mut out).is_ok() {
        rgb.copy_from_slice(&out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient(w: usize, h: usize) -> Vec<u8> {
        let mut v = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            for x in 0..w {
                v.extend_from_slice(&[(x * 255 / w) as u8, (y * 255 / h) as u8, 128]);
            }
        }
        v
    }

    #[test]
    fn neutral_jitter_is_identity() {
        let mut img = gradient(32, 16);
        let orig = img.clone();
        color_jitter(&mut img, 0.0, 1.0, 1.0, 0.0);
        let max_diff = img
            .iter()
            .zip(&orig)
            .map(|(a, b)| a.abs_diff(*b))
            .max()
            .unwrap();
        assert!(max_diff <= 1, "YIQ round trip drifted by {max_diff}");
    }

    #[test]
    fn zero_saturation_gives_gray() {
        let mut img = gradient(16, 16);
        color_jitter(&mut img, 0.0, 1.0, 0.0, 0.0);
        for p in img.chunks_exact(3) {
            assert!(p[0].abs_diff(p[1]) <= 1 && p[1].abs_diff(p[2]) <= 1);
        }
    }

    /// The blur as a per-pixel loop with clamped taps: the definition the fast one must match.
    fn blur_reference(rgb: &mut [u8], width: usize, height: usize, sigma_px: f64) {
        let radius = ((3.0 * sigma_px).ceil() as usize).clamp(1, 16);
        let mut k: Vec<f32> = (0..=2 * radius)
            .map(|j| {
                let d = j as f64 - radius as f64;
                (-0.5 * d * d / (sigma_px * sigma_px)).exp() as f32
            })
            .collect();
        let sum: f64 = k.iter().map(|&w| f64::from(w)).sum();
        k.iter_mut().for_each(|w| *w /= sum as f32);
        let mut tmp = vec![0u8; rgb.len()];
        for y in 0..height {
            for x in 0..width {
                for ch in 0..3 {
                    let mut acc = 0.0f32;
                    for (j, w) in k.iter().enumerate() {
                        let xx = (x + j).saturating_sub(radius).min(width - 1);
                        acc += w * f32::from(rgb[(y * width + xx) * 3 + ch]);
                    }
                    tmp[(y * width + x) * 3 + ch] = (acc + 0.5).clamp(0.0, 255.0) as u8;
                }
            }
        }
        for y in 0..height {
            for x in 0..width {
                for ch in 0..3 {
                    let mut acc = 0.0f32;
                    for (j, w) in k.iter().enumerate() {
                        let yy = (y + j).saturating_sub(radius).min(height - 1);
                        acc += w * f32::from(tmp[(yy * width + x) * 3 + ch]);
                    }
                    rgb[(y * width + x) * 3 + ch] = (acc + 0.5).clamp(0.0, 255.0) as u8;
                }
            }
        }
    }

    #[test]
    fn blur_is_bitwise_the_per_pixel_definition() {
        let mut rng = Pcg32::new(5, 5);
        for (w, h, sigma) in [
            (37, 23, 0.4),
            (64, 48, 1.2),
            (5, 90, 2.0),
            (1, 1, 1.0),
            (3, 2, 6.0),
        ] {
            let img: Vec<u8> = (0..w * h * 3).map(|_| rng.below(256) as u8).collect();
            let (mut fast, mut want) = (img.clone(), img);
            gaussian_blur(&mut fast, w, h, sigma, &mut Vec::new());
            blur_reference(&mut want, w, h, sigma);
            assert_eq!(fast, want, "{w}x{h} sigma {sigma}");
        }
    }

    #[test]
    fn noise_is_bitwise_normal_fast_per_sample() {
        let img: Vec<u8> = (0..3000).map(|i| (i * 7 % 256) as u8).collect();
        let mut fast = img.clone();
        add_noise(&mut fast, 4.5, &mut Pcg32::new(2, 3));
        let mut rng = Pcg32::new(2, 3);
        let want: Vec<u8> = img
            .iter()
            .map(|&v| {
                (f32::from(v) + 4.5f32 * rng.normal_fast() as f32 + 0.5).clamp(0.0, 255.0) as u8
            })
            .collect();
        assert_eq!(fast, want);
    }

    #[test]
    fn blur_keeps_constant_images_and_smooths_edges() {
        let mut flat = vec![77u8; 20 * 10 * 3];
        let mut scratch = Vec::new();
        gaussian_blur(&mut flat, 20, 10, 1.5, &mut scratch);
        assert!(flat.iter().all(|&v| v == 77));
        let mut edge = vec![0u8; 20 * 3];
        for v in &mut edge[30..] {
            *v = 255;
        }
        gaussian_blur(&mut edge, 20, 1, 1.0, &mut scratch);
        assert!(edge[9 * 3] > 0 && edge[9 * 3] < 255);
    }

    #[test]
    fn jpeg_round_trip_changes_little_but_something() {
        let mut img = gradient(64, 48);
        let orig = img.clone();
        let mut scratch = Vec::new();
        jpeg_round_trip(&mut img, 64, 48, 30, &mut scratch);
        let diff: u64 = img
            .iter()
            .zip(&orig)
            .map(|(a, b)| u64::from(a.abs_diff(*b)))
            .sum();
        let mean = diff as f64 / img.len() as f64;
        assert!(mean > 0.1 && mean < 12.0, "mean abs change {mean}");
    }

    #[test]
    fn augment_is_deterministic_for_a_seed() {
        let cfg = AugmentConfig::default();
        let mut a = gradient(40, 30);
        let mut b = a.clone();
        let mut s = Vec::new();
        augment(&mut a, 40, 30, &cfg, &mut Pcg32::new(8, 1), &mut s);
        augment(&mut b, 40, 30, &cfg, &mut Pcg32::new(8, 1), &mut s);
        assert_eq!(a, b);
    }

    #[test]
    fn noise_has_the_requested_spread() {
        let mut img = vec![128u8; 100_000];
        add_noise(&mut img, 5.0, &mut Pcg32::new(1, 0));
        let var = img
            .iter()
            .map(|&v| (f64::from(v) - 128.0).powi(2))
            .sum::<f64>()
            / 1e5;
        assert!((var.sqrt() - 5.0).abs() < 0.2);
    }
}
