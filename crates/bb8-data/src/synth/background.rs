//! Random crops of real photos as backgrounds (paper §3.5: "the background is
//! random to make sure that the network cannot exploit the context").

use std::path::{Path, PathBuf};

use super::rng::Pcg32;
use crate::{DataError, Result};

/// Smallest crop side, as a fraction of the photo's shorter side.
pub const MIN_CROP_FRACTION: f64 = 0.25;

/// Decoded background photos, kept in memory as RGB8.
#[derive(Debug, Clone, Default)]
pub struct BackgroundBank {
    images: Vec<Photo>,
}

#[derive(Debug, Clone)]
struct Photo {
    width: usize,
    height: usize,
    rgb: Vec<u8>,
}

impl BackgroundBank {
    /// Loads every `.png`, `.jpg` and `.jpeg` file under `dir` (recursively,
    /// sorted by path so the bank's order is deterministic).
    ///
    /// Errors: the folder cannot be read, a file cannot be decoded, or no image
    /// is found.
    pub fn load_dir(dir: &Path) -> Result<Self> {
        let mut paths = Vec::new();
        collect_images(dir, &mut paths)?;
        paths.sort();
        if paths.is_empty() {
            return Err(DataError::format(
                dir,
                "no .png or .jpg background images found",
            ));
        }
        let mut bank = Self::default();
        for p in &paths {
            let img = image::open(p)
                .map_err(|e| DataError::format(p, format!("cannot decode background image: {e}")))?
                .to_rgb8();
            bank.push_rgb(img.width() as usize, img.height() as usize, img.into_raw())
                .map_err(|what| DataError::format(p, what))?;
        }
        Ok(bank)
    }

    /// Adds a photo from an interleaved RGB8 buffer (w × h × 3, both ≥ 2).
    pub fn push_rgb(
        &mut self,
        width: usize,
        height: usize,
        rgb: Vec<u8>,
    ) -> std::result::Result<(), &'static str> {
        if width < 2 || height < 2 {
            return Err("background image is smaller than 2x2 pixels");
        }
        if rgb.len() != width * height * 3 {
            return Err("background buffer length is not width * height * 3");
        }
        self.images.push(Photo { width, height, rgb });
        Ok(())
    }

    /// Number of photos.
    pub fn len(&self) -> usize {
        self.images.len()
    }

    /// Whether the bank holds no photo.
    pub fn is_empty(&self) -> bool {
        self.images.is_empty()
    }

    /// Fills `out` (out_w × out_h × 3) with a random crop of a random photo:
    /// random scale (crop side from [`MIN_CROP_FRACTION`] to all of the shorter
    /// side), random position, random left-right flip, bilinear resampling.
    /// Does nothing if the bank is empty or the buffer has the wrong size.
    pub fn sample_into(&self, rng: &mut Pcg32, out: &mut [u8], out_w: usize, out_h: usize) {
        if out.len() != out_w * out_h * 3 {
            return;
        }
        if let Some(crop) = self.draw(rng, out_w, out_h) {
            let all = PixelRect {
                x0: 0,
                y0: 0,
                w: out_w,
                h: out_h,
            };
            self.paint(&crop, &all, out, |_| true);
        }
    }

    /// Draws the crop that [`sample_into`](Self::sample_into) would paint on
    /// an `out_w × out_h` image (the same random draws), to paint only part
    /// of it later with [`paint`](Self::paint). `None` if the bank is empty
    /// or a size is zero.
    pub fn draw(&self, rng: &mut Pcg32, out_w: usize, out_h: usize) -> Option<BackgroundCrop> {
        if self.images.is_empty() || out_w == 0 || out_h == 0 {
            return None;
        }
        let index = rng.below(self.images.len());
        let photo = &self.images[index];
        let aspect = out_w as f64 / out_h as f64;
        // Largest crop of the output's aspect that fits in the photo.
        let (max_w, max_h) = if photo.width as f64 / photo.height as f64 > aspect {
            (photo.height as f64 * aspect, photo.height as f64)
        } else {
            (photo.width as f64, photo.width as f64 / aspect)
        };
        let f = rng.uniform(MIN_CROP_FRACTION, 1.0);
        let (cw, ch) = (max_w * f, max_h * f);
        let x0 = rng.uniform(0.0, (photo.width as f64 - cw).max(0.0));
        let y0 = rng.uniform(0.0, (photo.height as f64 - ch).max(0.0));
        let flip = rng.chance(0.5);
        Some(BackgroundCrop {
            photo: index,
            x0,
            y0,
            sx: cw / out_w as f64,
            sy: ch / out_h as f64,
            flip,
            out_w,
        })
    }

    /// Paints the pixels of `rect` (of the image `crop` was drawn for) where
    /// `paint_px(i)` holds, `i` being the row-major index of the pixel in
    /// that image, into `out` (`rect.w × rect.h × 3`, row-major). Each
    /// painted pixel gets the bytes [`sample_into`](Self::sample_into) gives
    /// it. Does nothing if `out` has the wrong size or `crop` is not of this
    /// bank.
    pub fn paint(
        &self,
        crop: &BackgroundCrop,
        rect: &PixelRect,
        out: &mut [u8],
        paint_px: impl Fn(usize) -> bool,
    ) {
        let Some(photo) = self.images.get(crop.photo) else {
            return;
        };
        if out.len() != rect.w * rect.h * 3 || rect.x0 + rect.w > crop.out_w {
            return;
        }
        let max_x = (photo.width - 1) as f64;
        let max_y = (photo.height - 1) as f64;
        // Per-column source index and weight, computed once.
        let cols: Vec<(usize, f32)> = (rect.x0..rect.x0 + rect.w)
            .map(|x| {
                let xd = if crop.flip { crop.out_w - 1 - x } else { x };
                let u = (crop.x0 + (xd as f64 + 0.5) * crop.sx - 0.5).clamp(0.0, max_x);
                let i = (u.floor() as usize).min(photo.width - 2);
                (i, (u - i as f64) as f32)
            })
            .collect();
        let row_px = photo.width * 3;
        for (y, orow) in (rect.y0..).zip(out.chunks_exact_mut(rect.w * 3)) {
            let v = (crop.y0 + (y as f64 + 0.5) * crop.sy - 0.5).clamp(0.0, max_y);
            let j = (v.floor() as usize).min(photo.height - 2);
            let wy = (v - j as f64) as f32;
            let r0 = &photo.rgb[j * row_px..(j + 1) * row_px];
            let r1 = &photo.rgb[(j + 1) * row_px..(j + 2) * row_px];
            let first = y * crop.out_w + rect.x0;
            for (x, (&(i, wx), px)) in cols.iter().zip(orow.chunks_exact_mut(3)).enumerate() {
                if !paint_px(first + x) {
                    continue;
                }
                for (c, o) in px.iter_mut().enumerate() {
                    let a = f32::from(r0[i * 3 + c]);
                    let b = f32::from(r0[i * 3 + 3 + c]);
                    let cc = f32::from(r1[i * 3 + c]);
                    let d = f32::from(r1[i * 3 + 3 + c]);
                    let top = a + (b - a) * wx;
                    let bot = cc + (d - cc) * wx;
                    *o = (top + (bot - top) * wy + 0.5) as u8;
                }
            }
        }
    }
}

/// A crop of one photo of a [`BackgroundBank`] mapped onto an image (from
/// [`BackgroundBank::draw`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BackgroundCrop {
    photo: usize,
    x0: f64,
    y0: f64,
    sx: f64,
    sy: f64,
    flip: bool,
    out_w: usize,
}

/// A rectangle of image pixels: columns `x0..x0 + w`, rows `y0..y0 + h`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelRect {
    /// First column \[px\].
    pub x0: usize,
    /// First row \[px\].
    pub y0: usize,
    /// Width \[px\].
    pub w: usize,
    /// Height \[px\].
    pub h: usize,
}

fn collect_images(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    let entries = std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))?;
    for entry in entries {
        let entry = entry.map_err(|e| DataError::io(dir, e))?;
        let path = entry.path();
        if path.is_dir() {
            collect_images(&path, out)?;
        } else {
            let ext = path
                .extension()
                .and_then(|e| e.to_str())
                .map(str::to_ascii_lowercase);
            if matches!(ext.as_deref(), Some("png" | "jpg" | "jpeg")) {
                out.push(path);
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_photo_gives_constant_crop() {
        let mut bank = BackgroundBank::default();
        bank.push_rgb(50, 40, vec![90; 50 * 40 * 3]).unwrap();
        let mut out = vec![0u8; 16 * 12 * 3];
        bank.sample_into(&mut Pcg32::new(1, 0), &mut out, 16, 12);
        assert!(out.iter().all(|&v| v == 90));
    }

    #[test]
    fn crops_come_from_the_photo_and_vary() {
        let (w, h) = (64usize, 48usize);
        let mut rgb = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            for x in 0..w {
                rgb.extend_from_slice(&[(x * 4) as u8, (y * 5) as u8, 7]);
            }
        }
        let mut bank = BackgroundBank::default();
        bank.push_rgb(w, h, rgb).unwrap();
        let mut rng = Pcg32::new(4, 0);
        let mut a = vec![0u8; 20 * 20 * 3];
        let mut b = a.clone();
        bank.sample_into(&mut rng, &mut a, 20, 20);
        bank.sample_into(&mut rng, &mut b, 20, 20);
        assert_ne!(a, b);
        assert!(a
            .chunks_exact(3)
            .all(|p| p[2] == 7 && p[0] <= 252 && p[1] <= 235));
    }

    #[test]
    fn painting_a_rect_gives_the_bytes_of_the_whole_crop() {
        let (w, h) = (61usize, 47usize);
        let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i * 7 % 251) as u8).collect();
        let mut bank = BackgroundBank::default();
        bank.push_rgb(w, h, rgb).unwrap();
        for seed in 0..8 {
            let (ow, oh) = (40usize, 30usize);
            let mut whole = vec![0u8; ow * oh * 3];
            bank.sample_into(&mut Pcg32::new(seed, 1), &mut whole, ow, oh);
            let crop = bank.draw(&mut Pcg32::new(seed, 1), ow, oh).unwrap();
            let rect = PixelRect {
                x0: 5,
                y0: 9,
                w: 21,
                h: 13,
            };
            // Every other pixel painted, the rest left at 1.
            let mut part = vec![1u8; rect.w * rect.h * 3];
            bank.paint(&crop, &rect, &mut part, |i| i.is_multiple_of(2));
            for y in 0..rect.h {
                for x in 0..rect.w {
                    let i = (rect.y0 + y) * ow + rect.x0 + x;
                    let got = &part[(y * rect.w + x) * 3..][..3];
                    if i.is_multiple_of(2) {
                        assert_eq!(got, &whole[i * 3..i * 3 + 3], "seed {seed} px {x},{y}");
                    } else {
                        assert_eq!(got, &[1, 1, 1]);
                    }
                }
            }
        }
        assert!(BackgroundBank::default()
            .draw(&mut Pcg32::new(0, 0), 4, 4)
            .is_none());
    }

    #[test]
    fn rejects_bad_buffers_and_missing_dirs() {
        let mut bank = BackgroundBank::default();
        assert!(bank.push_rgb(1, 10, vec![0; 30]).is_err());
        assert!(bank.push_rgb(4, 4, vec![0; 10]).is_err());
        let err = BackgroundBank::load_dir(Path::new("/nonexistent/bb8-backgrounds")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/bb8-backgrounds"));
    }

    #[test]
    fn loads_the_bundled_backgrounds() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/backgrounds");
        let bank = BackgroundBank::load_dir(&dir).unwrap();
        assert_eq!(bank.len(), 42);
    }
}
