//! The image window W that the pose net sees (paper §3.2): a square of the
//! image around the object's 2D centre, resampled to the net's input size.
//!
//! # Window rule
//! The window is centred on the object's 2D centre and its side is
//! `margin × max(box width, box height)` of the object's 2D box in the image
//! (at run time: the box of the fine segmentation). The `margin` and the
//! resampled size are written in the weights metadata so that run time and
//! training agree.
//!
//! Coordinates are pixel-centre based in both the image and the window:
//! pixel `u` covers `[u − 0.5, u + 0.5]`.

use nalgebra::Point2;

use crate::{Box2, Corners2, GeomError, Intrinsics};

/// A square window of the image, resampled to `size_px × size_px`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// Image position of the window's top-left edge \[px\], in the image's
    /// pixel-centre coordinates (pixel u covers [u − 0.5, u + 0.5]).
    pub origin_px: Point2<f64>,
    /// Window pixels per image pixel.
    pub scale: f64,
    /// Side of the resampled window \[px\].
    pub size_px: usize,
}

impl Window {
    /// The window of side `side_img_px` (image pixels) centred at `center_px`,
    /// resampled to `size_px`.
    pub fn centered(
        center_px: &Point2<f64>,
        side_img_px: f64,
        size_px: usize,
    ) -> Result<Self, GeomError> {
        if !(center_px.x.is_finite() && center_px.y.is_finite() && side_img_px.is_finite()) {
            return Err(GeomError::NonFinite);
        }
        if side_img_px <= 0.0 || size_px == 0 {
            return Err(GeomError::OutOfRange);
        }
        Ok(Self {
            origin_px: Point2::new(
                center_px.x - 0.5 * side_img_px,
                center_px.y - 0.5 * side_img_px,
            ),
            scale: size_px as f64 / side_img_px,
            size_px,
        })
    }

    /// Image pixel (centre-based coordinates) → window pixel.
    pub fn to_window(&self, uv_img: &Point2<f64>) -> Point2<f64> {
        // Both images use pixel-centre coordinates: window pixel 0 covers
        // [−0.5, 0.5], i.e. the image span [o, o + 1/s].
        Point2::new(
            (uv_img.x - self.origin_px.x) * self.scale - 0.5,
            (uv_img.y - self.origin_px.y) * self.scale - 0.5,
        )
    }

    /// Window pixel → image pixel (inverse of [`Window::to_window`]).
    pub fn to_image(&self, uv_win: &Point2<f64>) -> Point2<f64> {
        Point2::new(
            (uv_win.x + 0.5) / self.scale + self.origin_px.x,
            (uv_win.y + 0.5) / self.scale + self.origin_px.y,
        )
    }

    /// The 8 corners mapped into window pixels.
    pub fn corners_to_window(&self, c: &Corners2) -> Corners2 {
        c.map(|p| self.to_window(&p))
    }

    /// The 8 corners mapped back into image pixels.
    pub fn corners_to_image(&self, c: &Corners2) -> Corners2 {
        c.map(|p| self.to_image(&p))
    }

    /// How to resample the image into this window (optionally mirrored
    /// left-right, paper §3.3).
    pub fn resample_spec(&self, mirror: bool) -> crate::resample::ResampleSpec {
        crate::resample::ResampleSpec {
            origin_px: self.origin_px,
            scale_u: self.scale,
            scale_v: self.scale,
            out_w: self.size_px,
            out_h: self.size_px,
            mirror,
        }
    }

    /// The intrinsics of the resampled window, so that rendering with them
    /// gives the window's pixels directly.
    pub fn intrinsics(&self, k: &Intrinsics) -> Result<Intrinsics, GeomError> {
        // to_window(u) = (u − o) s − 0.5, applied to u = fx x / z + cx.
        Intrinsics::new(
            k.fx * self.scale,
            k.fy * self.scale,
            (k.cx - self.origin_px.x) * self.scale - 0.5,
            (k.cy - self.origin_px.y) * self.scale - 0.5,
        )
    }
}

/// The run-time window for a 2D box: side `margin × max(w, h)` (at least
/// one pixel) centred on the box, resampled to `size_px`.
pub fn window_for_box(bbox: &Box2, margin: f64, size_px: usize) -> Result<Window, GeomError> {
    if !margin.is_finite() || margin <= 0.0 {
        return Err(GeomError::OutOfRange);
    }
    let side = margin * bbox.width().max(bbox.height()).max(1.0);
    Window::centered(&bbox.center(), side, size_px)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn window_maps_round_trip() {
        let w = Window::centered(&Point2::new(300.0, 200.0), 80.0, 64).unwrap();
        let p = Point2::new(311.3, 187.9);
        let q = w.to_image(&w.to_window(&p));
        assert!((p - q).norm() < 1e-12);
        // The centre of the window maps to the requested centre.
        let c = w.to_image(&Point2::new(31.5, 31.5));
        assert!((c.x - 300.0).abs() < 1e-12 && (c.y - 200.0).abs() < 1e-12);
    }

    #[test]
    fn window_intrinsics_project_like_the_mapping() {
        let k = Intrinsics::new(572.4, 573.6, 325.3, 242.0).unwrap();
        let w = Window::centered(&Point2::new(350.0, 220.0), 120.0, 96).unwrap();
        let kw = w.intrinsics(&k).unwrap();
        let p = Point3::new(20.0, -15.0, 700.0);
        let a = w.to_window(&k.project(&p).unwrap());
        let b = kw.project(&p).unwrap();
        assert!((a - b).norm() < 1e-9);
    }

    #[test]
    fn bad_windows_are_errors() {
        assert_eq!(
            Window::centered(&Point2::new(0.0, 0.0), 0.0, 64),
            Err(GeomError::OutOfRange)
        );
        assert_eq!(
            Window::centered(&Point2::new(f64::NAN, 0.0), 10.0, 64),
            Err(GeomError::NonFinite)
        );
        let b = Box2 {
            u_min: 0.0,
            v_min: 0.0,
            u_max: 10.0,
            v_max: 10.0,
        };
        assert_eq!(window_for_box(&b, -1.0, 64), Err(GeomError::OutOfRange));
        assert_eq!(window_for_box(&b, 1.5, 0), Err(GeomError::OutOfRange));
    }
}
