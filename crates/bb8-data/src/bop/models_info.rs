//! `models_info.json`: per-object diameter, bounding box and symmetries.

use std::collections::BTreeMap;
use std::path::Path;

use bb8_core::nalgebra::{Matrix3, Rotation3, Vector3};
use bb8_core::{Bbox3, ObjToCam};

use super::json::{self, At};
use super::FILE_ROTATION_TOL;
use crate::Result;

/// A discrete symmetry: a row-major 4×4 rigid transform of the object frame
/// onto itself (rotation, translation in mm, last row `0 0 0 1`).
pub type DiscreteSymmetry = [f64; 16];

/// A continuous rotational symmetry about an axis through `offset_mm`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContinuousSymmetry {
    /// Axis direction, object frame (non-zero, as stored; not normalised).
    pub axis: [f64; 3],
    /// A point of the axis, object frame \[mm\].
    pub offset_mm: [f64; 3],
}

/// One object's entry of `models_info.json`.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelInfo {
    /// Largest distance between two vertices \[mm\].
    pub diameter_mm: f64,
    /// Bounding box from `min_x, min_y, min_z, size_x, size_y, size_z` \[mm\].
    pub bbox: Bbox3,
    /// `symmetries_discrete`, as stored (empty when absent).
    pub symmetries_discrete: Vec<DiscreteSymmetry>,
    /// `symmetries_continuous` (empty when absent).
    pub symmetries_continuous: Vec<ContinuousSymmetry>,
}

impl ModelInfo {
    /// Whether the object has any symmetry.
    pub fn is_symmetric(&self) -> bool {
        !(self.symmetries_discrete.is_empty() && self.symmetries_continuous.is_empty())
    }
}

/// The rotation and translation of a discrete symmetry, exactly as stored
/// (the file's matrix is not re-orthonormalised, as in `bop_toolkit`).
pub fn discrete_symmetry_transform(sym: &DiscreteSymmetry) -> ObjToCam {
    let r = Matrix3::new(
        sym[0], sym[1], sym[2], sym[4], sym[5], sym[6], sym[8], sym[9], sym[10],
    );
    ObjToCam::new(
        Rotation3::from_matrix_unchecked(r),
        Vector3::new(sym[3], sym[7], sym[11]),
    )
}

/// Tolerance on the last row `0 0 0 1` of a 4×4 symmetry.
const LAST_ROW_TOL: f64 = 1e-9;

/// Reads `models_info.json`: an object keyed by object id.
pub fn read_models_info(path: impl AsRef<Path>) -> Result<BTreeMap<u32, ModelInfo>> {
    let path = path.as_ref();
    let root = json::read(path)?;
    let objs = json::object(At::new(path, ""), &root)?;
    let mut out = BTreeMap::new();
    for (key, v) in objs {
        let what = format!("object {key}");
        let at = At::new(path, &what);
        let obj_id = json::id_key(at, key)?;
        out.insert(obj_id, read_one(at, v)?);
    }
    Ok(out)
}

fn read_one(at: At<'_>, v: &serde_json::Value) -> Result<ModelInfo> {
    let obj = json::object(at, v)?;
    let diameter_mm = json::f64_field(at, obj, "diameter")?;
    if diameter_mm <= 0.0 {
        return Err(at.err(format!("diameter {diameter_mm} is not positive")));
    }
    let min = ["min_x", "min_y", "min_z"].map(|k| json::f64_field(at, obj, k));
    let size = ["size_x", "size_y", "size_z"].map(|k| json::f64_field(at, obj, k));
    let [mx, my, mz] = min;
    let [sx, sy, sz] = size;
    let bbox = Bbox3::from_extents([mx?, my?, mz?], [sx?, sy?, sz?])
        .map_err(|e| at.geom("bounding box", e))?;

    let mut symmetries_discrete = Vec::new();
    if let Some(list) = obj.get("symmetries_discrete") {
        for (i, s) in json::array(at, list)?.iter().enumerate() {
            let key = format!("symmetries_discrete[{i}]");
            let m: [f64; 16] = json::f64_array(at, &key, s)?;
            if (m[12].abs() + m[13].abs() + m[14].abs() + (m[15] - 1.0).abs()) > LAST_ROW_TOL {
                return Err(at.err(format!("{key}: last row is not 0 0 0 1")));
            }
            let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
            bb8_core::rotation_from_matrix(&r, FILE_ROTATION_TOL)
                .map_err(|e| at.geom(&format!("{key} is not a rigid transform"), e))?;
            symmetries_discrete.push(m);
        }
    }
    let mut symmetries_continuous = Vec::new();
    if let Some(list) = obj.get("symmetries_continuous") {
        for (i, s) in json::array(at, list)?.iter().enumerate() {
            let what = format!("{}: symmetries_continuous[{i}]", at.what);
            let at_s = At::new(at.path, &what);
            let sym = json::object(at_s, s)?;
            let axis: [f64; 3] = json::f64_array_field(at_s, sym, "axis")?;
            let offset_mm: [f64; 3] = json::f64_array_field(at_s, sym, "offset")?;
            if axis.iter().all(|a| *a == 0.0) {
                return Err(at_s.err("axis is zero"));
            }
            symmetries_continuous.push(ContinuousSymmetry { axis, offset_mm });
        }
    }
    Ok(ModelInfo {
        diameter_mm,
        bbox,
        symmetries_discrete,
        symmetries_continuous,
    })
}
