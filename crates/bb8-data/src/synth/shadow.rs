//! Soft contact shadows on the background photo.
//!
//! A real object standing on a table darkens the surface just below and
//! beside it; a render pasted on a photo does not, so the segmentation nets
//! never see an object's edge next to its own shadow. With
//! [`ShadowConfig::prob`] above 0 a sample may get one light direction for
//! all its objects: each object's silhouette, shifted along it and blurred,
//! darkens the photo's pixels (never a rendered surface) by up to the drawn
//! opacity. Not in the paper (§3.5 pastes silhouettes on photos); 0, the
//! default, draws nothing, so samples are as they were.

use super::background::PixelRect;
use super::rng::Pcg32;

/// Largest [`ShadowConfig::opacity`]: a shadow keeps at least 10 % of the
/// photo's brightness.
pub const MAX_SHADOW_OPACITY: f64 = 0.9;
/// Largest sideways shift of a shadow, as a fraction of its object's box
/// width (either way).
const MAX_SIDE_SHIFT: f64 = 0.2;
/// Range of the downward shift of a shadow, as a fraction of its object's
/// box height.
const DOWN_SHIFT: (f64, f64) = (0.02, 0.15);
/// Range of the blur radius, as a fraction of the object's longer box side.
const BLUR: (f64, f64) = (0.04, 0.12);

/// How often samples have shadows, and how dark they are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShadowConfig {
    /// Probability that a sample has shadows (0–1; 0, the default, draws
    /// nothing).
    pub prob: f64,
    /// Range of a shadow's peak darkening: the photo under the middle of a
    /// shadow is scaled by 1 − opacity (within 0–[`MAX_SHADOW_OPACITY`]).
    pub opacity: (f64, f64),
}

impl Default for ShadowConfig {
    fn default() -> Self {
        Self {
            prob: 0.0,
            opacity: (0.3, 0.7),
        }
    }
}

impl ShadowConfig {
    /// Checks that `prob` is a probability and `opacity` an ordered range
    /// in 0–[`MAX_SHADOW_OPACITY`].
    ///
    /// Errors: a message naming the value that is out of range.
    pub fn validate(&self) -> Result<(), String> {
        if !(0.0..=1.0).contains(&self.prob) {
            return Err(format!("shadow probability {} is not in 0-1", self.prob));
        }
        let (lo, hi) = self.opacity;
        if !(0.0..=MAX_SHADOW_OPACITY).contains(&lo)
            || !(0.0..=MAX_SHADOW_OPACITY).contains(&hi)
            || lo > hi
        {
            return Err(format!(
                "shadow opacity {lo},{hi}: needs lo <= hi within 0-{MAX_SHADOW_OPACITY}"
            ));
        }
        Ok(())
    }

    /// Whether samples can have shadows at all.
    pub fn enabled(&self) -> bool {
        self.prob > 0.0
    }

    /// The light of one sample: `None` (drawing nothing when shadows are
    /// off) or the direction and darkness every shadow of the sample shares.
    pub fn draw(&self, rng: &mut Pcg32) -> Option<ShadowLight> {
        if !self.enabled() || !rng.chance(self.prob) {
            return None;
        }
        Some(ShadowLight {
            side: rng.uniform(-MAX_SIDE_SHIFT, MAX_SIDE_SHIFT),
            down: rng.uniform(DOWN_SHIFT.0, DOWN_SHIFT.1),
            blur: rng.uniform(BLUR.0, BLUR.1),
            opacity: rng.uniform(self.opacity.0, self.opacity.1),
        })
    }
}

/// One sample's shadow light: shifts and blur relative to each object's box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShadowLight {
    /// Sideways shift, as a fraction of the object's box width.
    pub side: f64,
    /// Downward shift, as a fraction of the object's box height.
    pub down: f64,
    /// Blur radius, as a fraction of the object's longer box side.
    pub blur: f64,
    /// Peak darkening (the photo is scaled by 1 − opacity × coverage).
    pub opacity: f64,
}

/// A label image: each thing drawn has its own value (where things overlap,
/// the last one drawn keeps the pixel), 0 where nothing is.
#[derive(Clone, Copy, Debug)]
pub struct LabelImage<'a> {
    /// One label per pixel, row-major.
    pub labels: &'a [u8],
    /// Width \[px\].
    pub w: usize,
    /// Height \[px\].
    pub h: usize,
}

/// A pixel box `(x0, y0, x1, y1)`, ends exclusive.
type PixelBox = (usize, usize, usize, usize);

/// The next label after `last`, or `None` once all 255 are taken (the
/// things beyond cast no shadow).
pub fn next_label(last: &mut u8) -> Option<u8> {
    let next = last.checked_add(1)?;
    *last = next;
    Some(next)
}

impl ShadowLight {
    /// Darkens `rgb` (the `canvas` part of the label image, its first column
    /// and row and its size in label-image pixels; 3 bytes per pixel) under
    /// the shadow of each labelled thing, in label order, only at the pixels
    /// `photo(x, y)` says are the photo (coordinates in the label image).
    /// `scratch` is reused between calls. An image with no labels casts
    /// nothing.
    pub fn cast(
        &self,
        img: LabelImage<'_>,
        canvas: PixelRect,
        rgb: &mut [u8],
        photo: impl Fn(usize, usize) -> bool,
        scratch: &mut Vec<f32>,
    ) {
        let mut line = Vec::new();
        for (label, b) in label_bounds(img).into_iter().enumerate().skip(1) {
            if let Some(b) = b {
                let thing = (label as u8, b);
                self.cast_one(img, thing, canvas, rgb, &photo, (scratch, &mut line));
            }
        }
    }

    /// [`cast`](Self::cast) for one thing: its label and its box.
    fn cast_one(
        &self,
        img: LabelImage<'_>,
        (label, (bx0, by0, bx1, by1)): (u8, PixelBox),
        canvas: PixelRect,
        rgb: &mut [u8],
        photo: &impl Fn(usize, usize) -> bool,
        (scratch, line): (&mut Vec<f32>, &mut Vec<f32>),
    ) {
        let (bw, bh) = ((bx1 - bx0) as f64, (by1 - by0) as f64);
        let dx = (self.side * bw).round() as isize;
        let dy = (self.down * bh).round() as isize;
        let r = ((self.blur * bw.max(bh)).round() as usize).max(1);
        // The shadow's reach: the shifted box grown by two blurs, clipped to
        // the label image (not to the canvas, so that a canvas gets
        // the same shadow as the whole image would).
        let reach = 2 * r as isize + 1;
        let clip = |lo: isize, hi: isize, n: usize| {
            let lo = lo.clamp(0, n as isize) as usize;
            let hi = hi.clamp(0, n as isize) as usize;
            (lo, hi.max(lo))
        };
        let (x0, x1) = clip(bx0 as isize + dx - reach, bx1 as isize + dx + reach, img.w);
        let (y0, y1) = clip(by0 as isize + dy - reach, by1 as isize + dy + reach, img.h);
        let (w, h) = (x1 - x0, y1 - y0);
        if w == 0 || h == 0 {
            return;
        }
        scratch.clear();
        scratch.resize(w * h, 0.0);
        for y in 0..h {
            for x in 0..w {
                let sx = (x0 + x) as isize - dx;
                let sy = (y0 + y) as isize - dy;
                if sx >= 0
                    && sy >= 0
                    && (sx as usize) < img.w
                    && (sy as usize) < img.h
                    && img.labels.get(sy as usize * img.w + sx as usize) == Some(&label)
                {
                    scratch[y * w + x] = 1.0;
                }
            }
        }
        // Two box blurs per axis: close to a Gaussian, in linear time.
        for _ in 0..2 {
            for y in 0..h {
                box_blur(scratch, y * w, 1, w, r, line);
            }
            for x in 0..w {
                box_blur(scratch, x, w, h, r, line);
            }
        }
        for y in 0..h {
            for x in 0..w {
                let (ix, iy) = (x0 + x, y0 + y);
                let c = scratch[y * w + x];
                let on_canvas = (canvas.x0..canvas.x0 + canvas.w).contains(&ix)
                    && (canvas.y0..canvas.y0 + canvas.h).contains(&iy);
                if c <= 0.0 || !on_canvas || !photo(ix, iy) {
                    continue;
                }
                let k = 1.0 - self.opacity as f32 * c.min(1.0);
                let o = ((iy - canvas.y0) * canvas.w + (ix - canvas.x0)) * 3;
                if let Some(px) = rgb.get_mut(o..o + 3) {
                    for v in px {
                        *v = (f32::from(*v) * k).round().clamp(0.0, 255.0) as u8;
                    }
                }
            }
        }
    }
}

/// Each label's pixel box, in one pass over the image (`None` for a label
/// no pixel has; label 0 is nothing and never gets one).
fn label_bounds(img: LabelImage<'_>) -> [Option<PixelBox>; 256] {
    let mut boxes = [None; 256];
    for (i, &l) in img.labels.iter().enumerate() {
        if l == 0 {
            continue;
        }
        let (x, y) = (i % img.w, i / img.w);
        let b: &mut Option<PixelBox> = &mut boxes[usize::from(l)];
        *b = Some(match *b {
            None => (x, y, x + 1, y + 1),
            Some((x0, y0, x1, y1)) => (x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1)),
        });
    }
    boxes
}

/// Box blur of radius `r` (mean over 2r + 1 samples, the border clamped)
/// of the `n` values of `v` at `start`, `start + stride`, ...
fn box_blur(v: &mut [f32], start: usize, stride: usize, n: usize, r: usize, line: &mut Vec<f32>) {
    line.clear();
    line.extend((0..n).map(|i| v[start + i * stride]));
    let at = |i: isize| line[i.clamp(0, n as isize - 1) as usize];
    let r = r as isize;
    let norm = 1.0 / (2 * r + 1) as f32;
    let mut sum: f32 = (-r..=r).map(at).sum();
    for i in 0..n as isize {
        v[start + i as usize * stride] = sum * norm;
        sum += at(i + r + 1) - at(i - r);
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn square(w: usize, h: usize, x0: usize, y0: usize, side: usize) -> Vec<u8> {
        (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                u8::from((x0..x0 + side).contains(&x) && (y0..y0 + side).contains(&y))
            })
            .collect()
    }

    fn image(labels: &[u8], w: usize, h: usize) -> LabelImage<'_> {
        LabelImage { labels, w, h }
    }

    /// A light from `[side, down, blur, opacity]`.
    fn shadow_light([side, down, blur, opacity]: [f64; 4]) -> ShadowLight {
        ShadowLight {
            side,
            down,
            blur,
            opacity,
        }
    }

    fn whole(w: usize, h: usize) -> PixelRect {
        PixelRect { x0: 0, y0: 0, w, h }
    }

    #[test]
    fn labels_run_out_after_255() {
        let mut last = 0;
        assert_eq!(next_label(&mut last), Some(1));
        last = 254;
        assert_eq!(next_label(&mut last), Some(255));
        assert_eq!(next_label(&mut last), None);
        assert_eq!(last, 255);
    }

    #[test]
    fn off_draws_nothing_and_bad_settings_are_refused() {
        let mut rng = Pcg32::new(7, 1);
        let mut before = rng.clone();
        assert_eq!(ShadowConfig::default().draw(&mut rng), None);
        assert_eq!(
            rng.uniform(0.0, 1.0),
            before.uniform(0.0, 1.0),
            "shadows off must not touch the stream"
        );
        for bad in [
            ShadowConfig {
                prob: 1.5,
                ..Default::default()
            },
            ShadowConfig {
                prob: f64::NAN,
                ..Default::default()
            },
            ShadowConfig {
                prob: 0.5,
                opacity: (0.6, 0.2),
            },
            ShadowConfig {
                prob: 0.5,
                opacity: (0.2, 0.95),
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
        assert!(ShadowConfig {
            prob: 1.0,
            opacity: (0.9, 0.9)
        }
        .validate()
        .is_ok());
    }

    #[test]
    fn a_shadow_darkens_the_photo_below_the_object_and_nothing_else() {
        let (w, h) = (64, 64);
        let inside = square(w, h, 20, 20, 16);
        let light = shadow_light([0.0, 0.15, 0.1, 0.5]);
        let mut rgb = vec![200u8; w * h * 3];
        let photo = |x: usize, y: usize| inside[y * w + x] == 0;
        let sil = image(&inside, w, h);
        light.cast(sil, whole(w, h), &mut rgb, photo, &mut Vec::new());
        let at = |x: usize, y: usize| rgb[(y * w + x) * 3];
        // The object's own pixels are never touched.
        assert!(inside
            .iter()
            .enumerate()
            .filter(|(_, &m)| m == 1)
            .all(|(i, _)| rgb[i * 3] == 200));
        // Just below the object it is dark, above it and far away untouched.
        assert!(at(28, 37) < 150, "below: {}", at(28, 37));
        assert_eq!(at(28, 10), 200);
        assert_eq!(at(60, 60), 200);
        // No pixel darker than the opacity allows.
        assert!(rgb.iter().all(|&v| v >= 100));
    }

    #[test]
    fn a_canvas_window_darkens_the_same_pixels_as_the_whole_image() {
        let (w, h) = (48, 40);
        let inside = square(w, h, 10, 8, 12);
        let light = shadow_light([0.2, 0.1, 0.08, 0.6]);
        let photo = |x: usize, y: usize| inside[y * w + x] == 0;
        let sil = image(&inside, w, h);
        let mut full = vec![180u8; w * h * 3];
        light.cast(sil, whole(w, h), &mut full, photo, &mut Vec::new());
        let part = PixelRect {
            x0: 5,
            y0: 12,
            w: 30,
            h: 20,
        };
        let mut crop = vec![180u8; part.w * part.h * 3];
        light.cast(sil, part, &mut crop, photo, &mut Vec::new());
        for y in 0..part.h {
            for x in 0..part.w {
                let a = full[((y + part.y0) * w + x + part.x0) * 3];
                let b = crop[(y * part.w + x) * 3];
                assert_eq!(a, b, "({x}, {y})");
            }
        }
        // An image without labels casts nothing.
        let mut rgb = vec![180u8; w * h * 3];
        let none = vec![0u8; w * h];
        light.cast(
            image(&none, w, h),
            whole(w, h),
            &mut rgb,
            photo,
            &mut Vec::new(),
        );
        assert!(rgb.iter().all(|&v| v == 180));
    }
}
