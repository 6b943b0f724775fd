//! BOP datasets (Hodaň et al., "BOP: Benchmark for 6D Object Pose
//! Estimation", ECCV 2018; format in `bop_toolkit/docs/bop_datasets_format.md`).
//!
//! ```text
//! <root>/camera.json                      CameraInfo
//! <root>/test_targets_bop19.json          Target list
//! <root>/models/obj_XXXXXX.ply            meshes (+ models_info.json)
//! <root>/models_eval/obj_XXXXXX.ply       evaluation meshes (+ models_info.json)
//! <root>/<split>/<XXXXXX scene>/scene_camera.json   per-image cam_K
//!                              /scene_gt.json       per-image GT poses
//!                              /scene_gt_info.json  per-image visibility
//!                              /rgb/XXXXXX.png      images
//! ```
//!
//! Units are BOP's: millimetres, pixels; rotations are row-major
//! model-to-camera. Readers keep the files' numbers exactly as stored
//! (rotations are checked to be rotations within [`FILE_ROTATION_TOL`] but
//! not re-orthonormalised), so an evaluator sees what `bop_toolkit` sees.

mod camera;
mod json;
mod models_info;
mod scene;
mod targets;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub use camera::CameraInfo;
pub use models_info::{
    discrete_symmetry_transform, read_models_info, ContinuousSymmetry, DiscreteSymmetry, ModelInfo,
};
pub use scene::{
    read_scene_camera, read_scene_gt, read_scene_gt_info, GtInfo, GtInstance, ImageCamera,
};
pub use targets::{read_targets, targets_bop19_path_in, Target, TARGETS_BOP19_FILE};

use crate::{DataError, Result};

/// Tolerance for a stored 3×3 matrix to count as a rotation (max abs entry of
/// `RᵀR − I`, and |det R − 1|). Real annotations are far from exact: LM-O's
/// ground truth (the LINEMOD annotations) is off orthonormal by up to
/// 1.4e-2, so 0.1 accepts every real file while still rejecting what is not
/// a rotation at all (zero, scaled, a reflection with det −1, garbage).
pub const FILE_ROTATION_TOL: f64 = 0.1;

/// Smallest visible fraction of an instance that counts as a target when a
/// split has no targets file (BOP19 evaluates instances at least 10 % visible).
pub const MIN_TARGET_VISIB_FRACT: f64 = 0.1;

/// Which model folder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelSet {
    /// `models/`: the meshes (with colour / texture) for rendering and training.
    Models,
    /// `models_eval/`: uniformly resampled meshes used by the BOP metrics.
    ModelsEval,
}

impl ModelSet {
    /// The folder name under the dataset root.
    pub fn dir_name(self) -> &'static str {
        match self {
            Self::Models => "models",
            Self::ModelsEval => "models_eval",
        }
    }
}

/// The three annotation files of one scene, read and cross-checked.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Scene id.
    pub scene_id: u32,
    /// Per-image camera.
    pub camera: BTreeMap<u32, ImageCamera>,
    /// Per-image GT instances.
    pub gt: BTreeMap<u32, Vec<GtInstance>>,
    /// Per-image visibility, one entry per GT instance in the same order.
    pub gt_info: BTreeMap<u32, Vec<GtInfo>>,
}

/// A BOP dataset folder and one of its splits (`test`, `train_pbr`, …).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BopDataset {
    root: PathBuf,
    split: String,
    scene_ids: Vec<u32>,
}

/// Width of the zero-padded ids in BOP file and folder names.
const ID_DIGITS: usize = 6;

impl BopDataset {
    /// Opens `root/split` and lists its scenes (sub-folders with six-digit
    /// names). Errors when a folder is missing or the split has no scene.
    pub fn open(root: impl AsRef<Path>, split: &str) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        let split_dir = root.join(split);
        let entries = std::fs::read_dir(&split_dir).map_err(|e| DataError::io(&split_dir, e))?;
        let mut scene_ids = Vec::new();
        for entry in entries {
            let entry = entry.map_err(|e| DataError::io(&split_dir, e))?;
            let name = entry.file_name();
            let Some(name) = name.to_str() else { continue };
            let is_dir = entry.file_type().map(|t| t.is_dir()).unwrap_or(false);
            if is_dir && name.len() == ID_DIGITS && name.bytes().all(|b| b.is_ascii_digit()) {
                if let Ok(id) = name.parse::<u32>() {
                    scene_ids.push(id);
                }
            }
        }
        if scene_ids.is_empty() {
            return Err(DataError::format(
                &split_dir,
                "no scene folder (six-digit name) in the split",
            ));
        }
        scene_ids.sort_unstable();
        Ok(Self {
            root,
            split: split.to_string(),
            scene_ids,
        })
    }

    /// The dataset root folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The split name.
    pub fn split(&self) -> &str {
        &self.split
    }

    /// The scene ids of the split, ascending.
    pub fn scene_ids(&self) -> &[u32] {
        &self.scene_ids
    }

    /// `<root>/camera.json`.
    pub fn camera_path(&self) -> PathBuf {
        self.root.join("camera.json")
    }

    /// Reads `camera.json`.
    pub fn camera(&self) -> Result<CameraInfo> {
        CameraInfo::read(self.camera_path())
    }

    /// `<root>/<models|models_eval>/obj_XXXXXX.ply`.
    pub fn model_path(&self, set: ModelSet, obj_id: u32) -> PathBuf {
        self.root
            .join(set.dir_name())
            .join(format!("obj_{obj_id:06}.ply"))
    }

    /// `<root>/<models|models_eval>/models_info.json`.
    pub fn models_info_path(&self, set: ModelSet) -> PathBuf {
        self.root.join(set.dir_name()).join("models_info.json")
    }

    /// Reads the `models_info.json` of a model folder.
    pub fn models_info(&self, set: ModelSet) -> Result<BTreeMap<u32, ModelInfo>> {
        read_models_info(self.models_info_path(set))
    }

    /// `<root>/test_targets_bop19.json`.
    pub fn targets_bop19_path(&self) -> PathBuf {
        targets_bop19_path_in(&self.root)
    }

    /// Reads the BOP19 targets.
    pub fn targets_bop19(&self) -> Result<Vec<Target>> {
        read_targets(self.targets_bop19_path())
    }

    /// Whether the dataset has a `test_targets_bop19.json`.
    pub fn has_targets_file(&self) -> bool {
        self.targets_bop19_path().is_file()
    }

    /// The targets to evaluate: those of `test_targets_bop19.json` when the
    /// dataset has one ([`BopDataset::has_targets_file`]), else every object
    /// of every annotated image of the split with its instances visible at
    /// least [`MIN_TARGET_VISIB_FRACT`] (from `scene_gt.json` and
    /// `scene_gt_info.json`), so that a split written by `bb8 synth` is
    /// evaluated without one. An official targets file can hold fewer: LM-O's
    /// lists 144 of the 149 instances of its 20 development images that pass
    /// this rule.
    pub fn targets(&self) -> Result<Vec<Target>> {
        if self.has_targets_file() {
            return self.targets_bop19();
        }
        let mut out = Vec::new();
        for &scene_id in &self.scene_ids {
            let scene = self.scene(scene_id)?;
            for (&im_id, insts) in &scene.gt {
                let mut counts: BTreeMap<u32, u32> = BTreeMap::new();
                let infos = scene.gt_info.get(&im_id).map_or(&[][..], Vec::as_slice);
                for (g, info) in insts.iter().zip(infos) {
                    if info.visib_fract >= MIN_TARGET_VISIB_FRACT {
                        *counts.entry(g.obj_id).or_default() += 1;
                    }
                }
                out.extend(counts.into_iter().map(|(obj_id, inst_count)| Target {
                    scene_id,
                    im_id,
                    obj_id,
                    inst_count,
                }));
            }
        }
        Ok(out)
    }

    /// What [`BopDataset::targets`] reads: the targets file, or the split folder.
    pub fn targets_source(&self) -> PathBuf {
        if self.has_targets_file() {
            self.targets_bop19_path()
        } else {
            self.root.join(&self.split)
        }
    }

    /// `<root>/<split>/XXXXXX`.
    pub fn scene_dir(&self, scene_id: u32) -> PathBuf {
        self.root.join(&self.split).join(format!("{scene_id:06}"))
    }

    /// `<scene>/rgb/XXXXXX.png`.
    pub fn rgb_path(&self, scene_id: u32, im_id: u32) -> PathBuf {
        self.scene_dir(scene_id)
            .join("rgb")
            .join(format!("{im_id:06}.png"))
    }

    /// `<scene>/scene_camera.json`.
    pub fn scene_camera_path(&self, scene_id: u32) -> PathBuf {
        self.scene_dir(scene_id).join("scene_camera.json")
    }

    /// `<scene>/scene_gt.json`.
    pub fn scene_gt_path(&self, scene_id: u32) -> PathBuf {
        self.scene_dir(scene_id).join("scene_gt.json")
    }

    /// `<scene>/scene_gt_info.json`.
    pub fn scene_gt_info_path(&self, scene_id: u32) -> PathBuf {
        self.scene_dir(scene_id).join("scene_gt_info.json")
    }

    /// Reads a scene's three annotation files and checks that they agree:
    /// every GT image has a camera and a visibility entry per instance.
    pub fn scene(&self, scene_id: u32) -> Result<Scene> {
        let camera = read_scene_camera(self.scene_camera_path(scene_id))?;
        let gt = read_scene_gt(self.scene_gt_path(scene_id))?;
        let info_path = self.scene_gt_info_path(scene_id);
        let gt_info = read_scene_gt_info(&info_path)?;
        for (im_id, insts) in &gt {
            if !camera.contains_key(im_id) {
                return Err(DataError::format(
                    self.scene_camera_path(scene_id),
                    format!("image {im_id} of scene_gt.json has no camera"),
                ));
            }
            let n_info = gt_info.get(im_id).map(Vec::len);
            if n_info != Some(insts.len()) {
                return Err(DataError::format(
                    &info_path,
                    format!(
                        "image {im_id}: {} entries, but scene_gt.json has {} instances",
                        n_info.unwrap_or(0),
                        insts.len()
                    ),
                ));
            }
        }
        Ok(Scene {
            scene_id,
            camera,
            gt,
            gt_info,
        })
    }
}

#[cfg(test)]
pub(crate) mod test_support {
    //! Unique temporary folders for file tests (no extra dependency).

    use std::path::{Path, PathBuf};
    use std::sync::atomic::{AtomicUsize, Ordering};

    static COUNTER: AtomicUsize = AtomicUsize::new(0);

    /// A fresh, empty folder under the system temp dir, removed on drop.
    pub(crate) struct TempDir(PathBuf);

    impl TempDir {
        pub(crate) fn new(tag: &str) -> Self {
            let n = COUNTER.fetch_add(1, Ordering::Relaxed);
            let dir =
                std::env::temp_dir().join(format!("bb8-data-{tag}-{}-{n}", std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).unwrap();
            Self(dir)
        }

        pub(crate) fn path(&self) -> &Path {
            &self.0
        }

        /// Writes `text` to `rel` (creating folders) and returns its path.
        pub(crate) fn write(&self, rel: &str, text: &str) -> PathBuf {
            let p = self.0.join(rel);
            if let Some(parent) = p.parent() {
                std::fs::create_dir_all(parent).unwrap();
            }
            std::fs::write(&p, text).unwrap();
            p
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

#[cfg(test)]
mod tests;
