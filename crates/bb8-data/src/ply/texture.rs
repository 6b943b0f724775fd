//! Texture images sampled into per-vertex colours.
//!
//! The rasteriser of `bb8-core` interpolates per-vertex colours only, so a
//! textured mesh is baked once at load: each vertex takes the bilinear sample
//! of the texture at its texture coordinate.

use std::path::Path;

use image::RgbImage;

use crate::{DataError, Mesh, Result};

/// Decodes a PNG or JPEG texture to 8-bit RGB (alpha dropped).
pub fn load_texture(path: &Path) -> Result<RgbImage> {
    let reader = image::ImageReader::open(path)
        .map_err(|e| DataError::io(path, e))?
        .with_guessed_format()
        .map_err(|e| DataError::io(path, e))?;
    let img = reader
        .decode()
        .map_err(|e| DataError::format(path, format!("cannot decode texture: {e}")))?;
    if img.width() == 0 || img.height() == 0 {
        return Err(DataError::format(path, "texture has no pixels"));
    }
    Ok(img.to_rgb8())
}

/// Bilinear sample of `img` at texture coordinate `uv` (OpenGL convention:
/// u right, v up, (0, 0) the bottom-left corner of the image, pixel centres
/// at half-integers). Coordinates outside [0, 1] repeat; the edge texels
/// are clamped. `img` must have at least one pixel.
pub fn sample_bilinear(img: &RgbImage, uv: [f32; 2]) -> [u8; 3] {
    let (w, h) = (img.width(), img.height());
    if w == 0 || h == 0 {
        return [0; 3];
    }
    let wrap = |t: f32| {
        let t = t as f64;
        if (0.0..=1.0).contains(&t) {
            t
        } else {
            t.rem_euclid(1.0)
        }
    };
    // Continuous pixel coordinates with the centre of pixel (0, 0) at (0, 0).
    let x = (wrap(uv[0]) * w as f64 - 0.5).clamp(0.0, (w - 1) as f64);
    let y = ((1.0 - wrap(uv[1])) * h as f64 - 0.5).clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (x.floor() as u32, y.floor() as u32);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let p = |xx: u32, yy: u32| img.get_pixel(xx, yy).0;
    let (a, b, c, d) = (p(x0, y0), p(x1, y0), p(x0, y1), p(x1, y1));
    let mut out = [0u8; 3];
    for k in 0..3 {
        let top = a[k] as f64 * (1.0 - fx) + b[k] as f64 * fx;
        let bottom = c[k] as f64 * (1.0 - fx) + d[k] as f64 * fx;
        out[k] = (top * (1.0 - fy) + bottom * fy).round().clamp(0.0, 255.0) as u8;
    }
    out
}

/// Replaces `mesh.colors_rgb` by texture samples: at each vertex's `uvs`
/// entry, or, for per-face `face_uvs`, the mean of the samples at the
/// corners where the vertex is used (a vertex on a texture seam gets the
/// mean of both sides; a vertex used by no face gets black).
///
/// Errors (naming `path`, the texture) when the mesh has no texture
/// coordinates.
pub fn bake_texture_colors(mesh: &mut Mesh, img: &RgbImage, path: &Path) -> Result<()> {
    if let Some(uvs) = &mesh.uvs {
        mesh.colors_rgb = Some(uvs.iter().map(|&uv| sample_bilinear(img, uv)).collect());
        return Ok(());
    }
    let Some(face_uvs) = &mesh.face_uvs else {
        return Err(DataError::format(
            path,
            "the mesh names this texture but has no texture coordinates",
        ));
    };
    let n = mesh.positions_mm.len();
    let mut sum = vec![[0u32; 4]; n];
    for (tri, uvs) in mesh.faces.iter().zip(face_uvs) {
        for (&v, &uv) in tri.iter().zip(uvs) {
            let Some(acc) = sum.get_mut(v as usize) else {
                return Err(DataError::format(path, "a face indexes past the vertices"));
            };
            let c = sample_bilinear(img, uv);
            for k in 0..3 {
                acc[k] += c[k] as u32;
            }
            acc[3] += 1;
        }
    }
    mesh.colors_rgb = Some(
        sum.iter()
            .map(|acc| {
                let n = acc[3].max(1);
                let mean = |k: usize| ((acc[k] + n / 2) / n).min(255) as u8;
                [mean(0), mean(1), mean(2)]
            })
            .collect(),
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_hits_texel_centres_and_interpolates() {
        // 2×2 image: top row red, green; bottom row blue, white.
        let mut img = RgbImage::new(2, 2);
        img.put_pixel(0, 0, image::Rgb([255, 0, 0]));
        img.put_pixel(1, 0, image::Rgb([0, 255, 0]));
        img.put_pixel(0, 1, image::Rgb([0, 0, 255]));
        img.put_pixel(1, 1, image::Rgb([255, 255, 255]));
        // v = 0.75 is the centre of the top row (v up), u = 0.25 the left column.
        assert_eq!(sample_bilinear(&img, [0.25, 0.75]), [255, 0, 0]);
        assert_eq!(sample_bilinear(&img, [0.75, 0.25]), [255, 255, 255]);
        assert_eq!(sample_bilinear(&img, [0.25, 0.25]), [0, 0, 255]);
        // Halfway between red and green.
        assert_eq!(sample_bilinear(&img, [0.5, 0.75]), [128, 128, 0]);
        // Edges clamp, and 1.25 repeats to 0.25.
        assert_eq!(sample_bilinear(&img, [0.0, 1.0]), [255, 0, 0]);
        assert_eq!(sample_bilinear(&img, [1.25, 0.75]), [255, 0, 0]);
    }
}
