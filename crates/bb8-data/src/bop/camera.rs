//! `camera.json` at the dataset root: the sensor's nominal intrinsics and
//! image size.

use std::path::Path;

use bb8_core::Intrinsics;

use super::json::{self, At};
use crate::Result;

/// The dataset camera (BOP `camera.json`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraInfo {
    /// Focal lengths and principal point \[px\].
    pub intrinsics: Intrinsics,
    /// Image width \[px\].
    pub width_px: u32,
    /// Image height \[px\].
    pub height_px: u32,
    /// Depth unit: a depth-image value times this is millimetres (absent in
    /// some datasets).
    pub depth_scale: Option<f64>,
}

impl CameraInfo {
    /// Reads `camera.json` (keys `fx`, `fy`, `cx`, `cy`, `width`, `height`,
    /// optional `depth_scale`).
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let root = json::read(path)?;
        let at = At::new(path, "");
        let obj = json::object(at, &root)?;
        let fx = json::f64_field(at, obj, "fx")?;
        let fy = json::f64_field(at, obj, "fy")?;
        let cx = json::f64_field(at, obj, "cx")?;
        let cy = json::f64_field(at, obj, "cy")?;
        let intrinsics = Intrinsics::new(fx, fy, cx, cy).map_err(|e| at.geom("intrinsics", e))?;
        let width_px = json::u32_field(at, obj, "width")?;
        let height_px = json::u32_field(at, obj, "height")?;
        if width_px == 0 || height_px == 0 {
            return Err(at.err(format!("image size {width_px}x{height_px} is empty")));
        }
        let depth_scale = json::opt_f64_field(at, obj, "depth_scale")?;
        Ok(Self {
            intrinsics,
            width_px,
            height_px,
            depth_scale,
        })
    }
}
