//! Training jitter of the pose-net window (paper §3.5: "we scale the
//! segmented objects by a factor s ∈ [0.8, 1.2] … the object is shifted by
//! some pixels from the center of the image window"). The window itself and
//! its run-time rule are `bb8_core::window`.

use bb8_core::nalgebra::Point2;
use bb8_core::window::{window_for_box, Window};
use bb8_core::{Box2, GeomError};

use super::rng::Pcg32;

/// The window rule and its training jitter.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct WindowRule {
    /// Window side / largest side of the object's 2D box.
    pub margin: f64,
    /// Side of the resampled window \[px\].
    pub size_px: usize,
    /// Scale jitter range: the box is scaled by s ∈ [lo, hi] (paper: 0.8–1.2).
    pub scale_jitter: (f64, f64),
    /// Largest shift of the window centre, as a fraction of the box side (±).
    pub shift_fraction: f64,
}

impl Default for WindowRule {
    fn default() -> Self {
        Self {
            margin: 1.4,
            size_px: 64,
            scale_jitter: (0.8, 1.2),
            shift_fraction: 0.1,
        }
    }
}

impl WindowRule {
    /// Sets the net window side \[px\].
    #[must_use]
    pub fn size_px(mut self, size_px: usize) -> Self {
        self.size_px = size_px;
        self
    }

    /// Sets the margin (window side / box side).
    #[must_use]
    pub fn margin(mut self, margin: f64) -> Self {
        self.margin = margin;
        self
    }

    /// The run-time window for a 2D box (no jitter).
    pub fn window(&self, bbox: &Box2) -> Result<Window, GeomError> {
        window_for_box(bbox, self.margin, self.size_px)
    }

    /// Draws the scale jitter s ∈ `scale_jitter`.
    pub fn draw_scale(&self, rng: &mut Pcg32) -> f64 {
        rng.uniform(self.scale_jitter.0, self.scale_jitter.1)
    }

    /// A training window centred near `center_px` (the visible centroid, as
    /// the segmentation gives at run time) with the side of `bbox`: scale
    /// and shift jitter.
    pub fn jittered_at(
        &self,
        center_px: &Point2<f64>,
        bbox: &Box2,
        rng: &mut Pcg32,
    ) -> Result<Window, GeomError> {
        let s = self.draw_scale(rng);
        self.jittered_at_scale(center_px, bbox, s, rng)
    }

    /// [`jittered_at`](Self::jittered_at) with the scale jitter `scale`
    /// drawn beforehand (by [`draw_scale`](Self::draw_scale)): only the
    /// shift is drawn here.
    pub fn jittered_at_scale(
        &self,
        center_px: &Point2<f64>,
        bbox: &Box2,
        scale: f64,
        rng: &mut Pcg32,
    ) -> Result<Window, GeomError> {
        let side_box = bbox.width().max(bbox.height()).max(1.0);
        let dx = rng.uniform(-self.shift_fraction, self.shift_fraction) * side_box;
        let dy = rng.uniform(-self.shift_fraction, self.shift_fraction) * side_box;
        Window::centered(
            &Point2::new(center_px.x + dx, center_px.y + dy),
            self.margin * side_box * scale,
            self.size_px,
        )
    }

    /// A training window for a 2D box: scale and shift jitter about its centre.
    pub fn jittered(&self, bbox: &Box2, rng: &mut Pcg32) -> Result<Window, GeomError> {
        self.jittered_at(&bbox.center(), bbox, rng)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jitter_stays_in_its_ranges() {
        let rule = WindowRule::default();
        let bbox = Box2 {
            u_min: 100.0,
            v_min: 100.0,
            u_max: 180.0,
            v_max: 140.0,
        };
        let mut rng = Pcg32::new(1, 9);
        for _ in 0..500 {
            let w = rule.jittered(&bbox, &mut rng).unwrap();
            let side = rule.size_px as f64 / w.scale;
            assert!((0.8 * 1.4 * 80.0 - 1e-9..=1.2 * 1.4 * 80.0 + 1e-9).contains(&side));
            let c = w.to_image(&Point2::new(31.5, 31.5));
            assert!((c.x - 140.0).abs() <= 8.0 + 1e-9 && (c.y - 120.0).abs() <= 8.0 + 1e-9);
        }
    }
}
