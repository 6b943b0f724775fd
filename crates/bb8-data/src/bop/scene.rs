//! The per-scene files of a BOP split: `scene_camera.json`, `scene_gt.json`
//! and `scene_gt_info.json`, each keyed by image id.

use std::collections::BTreeMap;
use std::path::Path;

use bb8_core::nalgebra::{Matrix3, Rotation3, Vector3};
use bb8_core::{Intrinsics, ObjToCam};

use super::json::{self, At};
use super::FILE_ROTATION_TOL;
use crate::Result;

/// One image's camera (`scene_camera.json`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageCamera {
    /// `cam_K`, row-major 3×3, as stored \[px\].
    pub cam_k: [f64; 9],
    /// The same, as validated pinhole intrinsics (zero skew).
    pub intrinsics: Intrinsics,
    /// Depth unit: depth-image value × this = mm (optional in BOP).
    pub depth_scale: Option<f64>,
}

/// One annotated object instance (`scene_gt.json`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GtInstance {
    /// Object id.
    pub obj_id: u32,
    /// `cam_R_m2c`: model-to-camera rotation, row-major, as stored.
    pub cam_r_m2c: [f64; 9],
    /// `cam_t_m2c`: model-to-camera translation \[mm\].
    pub cam_t_m2c_mm: [f64; 3],
}

impl GtInstance {
    /// The pose with the file's rotation matrix kept exactly (checked to be a
    /// rotation within [`FILE_ROTATION_TOL`] when read, not
    /// re-orthonormalised), as `bop_toolkit` uses it.
    pub fn pose(&self) -> ObjToCam {
        ObjToCam::new(
            Rotation3::from_matrix_unchecked(Matrix3::from_row_slice(&self.cam_r_m2c)),
            Vector3::from(self.cam_t_m2c_mm),
        )
    }
}

/// Visibility of one annotated instance (`scene_gt_info.json`), in the same
/// order as the image's [`GtInstance`]s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GtInfo {
    /// Box of the whole projected object `[x, y, w, h]` \[px\] (−1 when empty).
    pub bbox_obj: [i64; 4],
    /// Box of the visible part `[x, y, w, h]` \[px\] (−1 when empty).
    pub bbox_visib: [i64; 4],
    /// Pixels of the object's silhouette.
    pub px_count_all: i64,
    /// Silhouette pixels with a valid depth measurement.
    pub px_count_valid: i64,
    /// Visible silhouette pixels.
    pub px_count_visib: i64,
    /// Visible fraction of the silhouette, in [0, 1].
    pub visib_fract: f64,
}

/// Reads `scene_camera.json`.
pub fn read_scene_camera(path: impl AsRef<Path>) -> Result<BTreeMap<u32, ImageCamera>> {
    let path = path.as_ref();
    read_per_image(path, |at, v| {
        let obj = json::object(at, v)?;
        let cam_k: [f64; 9] = json::f64_array_field(at, obj, "cam_K")?;
        let intrinsics = Intrinsics::from_k_row_major(&cam_k).map_err(|e| at.geom("cam_K", e))?;
        let depth_scale = json::opt_f64_field(at, obj, "depth_scale")?;
        Ok(ImageCamera {
            cam_k,
            intrinsics,
            depth_scale,
        })
    })
}

/// Reads `scene_gt.json`: per image, the list of annotated instances.
pub fn read_scene_gt(path: impl AsRef<Path>) -> Result<BTreeMap<u32, Vec<GtInstance>>> {
    let path = path.as_ref();
    read_per_image(path, |at, v| {
        let list = json::array(at, v)?;
        let mut out = Vec::with_capacity(list.len());
        for (i, item) in list.iter().enumerate() {
            let what = format!("{}, instance {i}", at.what);
            let at_i = At::new(at.path, &what);
            let obj = json::object(at_i, item)?;
            let cam_r_m2c: [f64; 9] = json::f64_array_field(at_i, obj, "cam_R_m2c")?;
            bb8_core::rotation_from_matrix(&Matrix3::from_row_slice(&cam_r_m2c), FILE_ROTATION_TOL)
                .map_err(|e| at_i.geom("cam_R_m2c is not a rotation", e))?;
            out.push(GtInstance {
                obj_id: json::u32_field(at_i, obj, "obj_id")?,
                cam_r_m2c,
                cam_t_m2c_mm: json::f64_array_field(at_i, obj, "cam_t_m2c")?,
            });
        }
        Ok(out)
    })
}

/// Reads `scene_gt_info.json`: per image, one entry per annotated instance.
pub fn read_scene_gt_info(path: impl AsRef<Path>) -> Result<BTreeMap<u32, Vec<GtInfo>>> {
    let path = path.as_ref();
    read_per_image(path, |at, v| {
        let list = json::array(at, v)?;
        let mut out = Vec::with_capacity(list.len());
        for (i, item) in list.iter().enumerate() {
            let what = format!("{}, instance {i}", at.what);
            let at_i = At::new(at.path, &what);
            let obj = json::object(at_i, item)?;
            let visib_fract = json::f64_field(at_i, obj, "visib_fract")?;
            if !(0.0..=1.0).contains(&visib_fract) {
                return Err(at_i.err(format!("visib_fract {visib_fract} is outside [0, 1]")));
            }
            out.push(GtInfo {
                bbox_obj: json::i64_array_field(at_i, obj, "bbox_obj")?,
                bbox_visib: json::i64_array_field(at_i, obj, "bbox_visib")?,
                px_count_all: json::i64_field(at_i, obj, "px_count_all")?,
                px_count_valid: json::i64_field(at_i, obj, "px_count_valid")?,
                px_count_visib: json::i64_field(at_i, obj, "px_count_visib")?,
                visib_fract,
            });
        }
        Ok(out)
    })
}

/// Reads a JSON object keyed by image id, parsing each value with `one`.
fn read_per_image<T>(
    path: &Path,
    one: impl Fn(At<'_>, &serde_json::Value) -> Result<T>,
) -> Result<BTreeMap<u32, T>> {
    let root = json::read(path)?;
    let images = json::object(At::new(path, ""), &root)?;
    let mut out = BTreeMap::new();
    for (key, v) in images {
        let what = format!("image {key}");
        let at = At::new(path, &what);
        let im_id = json::id_key(at, key)?;
        if out.insert(im_id, one(at, v)?).is_some() {
            return Err(at.err(format!("image id {im_id} appears twice")));
        }
    }
    Ok(out)
}
