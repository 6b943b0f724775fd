//! `test_targets_bop19.json`: the BOP19 estimation targets — which objects,
//! and how many instances of each, must be localised in which image.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use super::json::{self, At};
use crate::Result;

/// File name of the BOP19 targets at the dataset root.
pub const TARGETS_BOP19_FILE: &str = "test_targets_bop19.json";

/// `<dataset_root>/test_targets_bop19.json`.
pub fn targets_bop19_path_in(dataset_root: &Path) -> PathBuf {
    dataset_root.join(TARGETS_BOP19_FILE)
}

/// One BOP19 target: `inst_count` instances of `obj_id` in one image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Target {
    /// Scene id.
    pub scene_id: u32,
    /// Image id within the scene.
    pub im_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Number of instances to localise (≥ 1).
    pub inst_count: u32,
}

/// Reads a targets file: a JSON array of `{scene_id, im_id, obj_id,
/// inst_count}` objects, in file order. A repeated (scene, image, object)
/// triple or an `inst_count` of 0 is an error.
pub fn read_targets(path: impl AsRef<Path>) -> Result<Vec<Target>> {
    let path = path.as_ref();
    let root = json::read(path)?;
    let items = json::array(At::new(path, ""), &root)?;
    let mut seen = BTreeSet::new();
    let mut out = Vec::with_capacity(items.len());
    for (i, item) in items.iter().enumerate() {
        let what = format!("target {i}");
        let at = At::new(path, &what);
        let obj = json::object(at, item)?;
        let t = Target {
            scene_id: json::u32_field(at, obj, "scene_id")?,
            im_id: json::u32_field(at, obj, "im_id")?,
            obj_id: json::u32_field(at, obj, "obj_id")?,
            inst_count: json::u32_field(at, obj, "inst_count")?,
        };
        if t.inst_count == 0 {
            return Err(at.err("inst_count is 0"));
        }
        if !seen.insert((t.scene_id, t.im_id, t.obj_id)) {
            return Err(at.err(format!(
                "repeats scene {} image {} object {}",
                t.scene_id, t.im_id, t.obj_id
            )));
        }
        out.push(t);
    }
    Ok(out)
}
