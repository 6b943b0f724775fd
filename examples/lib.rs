//! Helpers of the bb8 demo (`cargo run --release --example demo`): the LM-O
//! development images bundled in `assets/lmo-dev` with their camera and
//! ground truth, the pose error against the ground truth up to the object's
//! symmetries, and atomic file writes.
#![forbid(unsafe_code)]
#![warn(missing_docs)]

use std::collections::BTreeMap;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use bb8_core::{rotation_error_deg, translation_error_mm, ObjToCam};
use bb8_data::bop::{
    discrete_symmetry_transform, read_models_info, read_scene_camera, read_scene_gt, GtInstance,
    ImageCamera, ModelInfo,
};
use bb8_data::DataError;

/// The repository root (this package lives in `examples/`).
pub fn repo_dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    dir.canonicalize().unwrap_or(dir)
}

/// The weights the demo loads by default (trained on synthetic LM-O renders).
pub const SHIPPED_WEIGHTS: &str = "assets/weights/bb8-lmo.safetensors";

/// The bundled LM-O development images (see its README for the licence).
pub const LMO_DEV_DIR: &str = "assets/lmo-dev";

/// The LM-O models' `models_info.json` (boxes, symmetries).
pub const LMO_MODELS_INFO: &str = "assets/lmo/models/models_info.json";

/// One bundled image: its file, camera and ground-truth instances.
#[derive(Debug, Clone)]
pub struct DevImage {
    /// BOP image id.
    pub im_id: u32,
    /// The PNG file.
    pub rgb_path: PathBuf,
    /// Its `cam_K`.
    pub camera: ImageCamera,
    /// Its ground-truth poses (BOP `scene_gt.json`).
    pub gt: Vec<GtInstance>,
}

/// The bundled images, in id order, and the models' info.
#[derive(Debug, Clone)]
pub struct DevSet {
    /// The images.
    pub images: Vec<DevImage>,
    /// `models_info.json` by object id.
    pub models: BTreeMap<u32, ModelInfo>,
}

impl DevSet {
    /// Reads `dir` (laid out as `assets/lmo-dev`: `rgb/XXXXXX.png`,
    /// `scene_camera.json`, `scene_gt.json`) and `models_info`.
    pub fn open(dir: &Path, models_info: &Path) -> Result<Self, DataError> {
        let cameras = read_scene_camera(dir.join("scene_camera.json"))?;
        let mut gt = read_scene_gt(dir.join("scene_gt.json"))?;
        let mut images = Vec::with_capacity(cameras.len());
        for (&im_id, camera) in &cameras {
            let rgb_path = dir.join("rgb").join(format!("{im_id:06}.png"));
            if !rgb_path.is_file() {
                return Err(DataError::format(
                    &rgb_path,
                    "image listed in scene_camera.json is missing",
                ));
            }
            images.push(DevImage {
                im_id,
                rgb_path,
                camera: *camera,
                gt: gt.remove(&im_id).unwrap_or_default(),
            });
        }
        Ok(Self {
            images,
            models: read_models_info(models_info)?,
        })
    }
}

/// Rotation \[deg\] and translation \[mm\] error of `est` against `gt`, up to
/// the object's discrete symmetries (`models_info.json`): the symmetric
/// ground-truth pose `gt ∘ S` with the smallest rotation error is the one
/// compared, as an eggbox turned by 180° is the same eggbox.
pub fn pose_error(est: &ObjToCam, gt: &ObjToCam, model: Option<&ModelInfo>) -> (f64, f64) {
    let mut candidates = vec![*gt];
    if let Some(m) = model {
        candidates.extend(
            m.symmetries_discrete
                .iter()
                .map(|s| gt.compose(&discrete_symmetry_transform(s))),
        );
    }
    candidates
        .iter()
        .map(|g| {
            (
                rotation_error_deg(&est.cam_r_obj, &g.cam_r_obj),
                translation_error_mm(&est.cam_t_obj, &g.cam_t_obj),
            )
        })
        .fold((f64::INFINITY, f64::INFINITY), |best, e| {
            if e.0 < best.0 {
                e
            } else {
                best
            }
        })
}

/// Writes `bytes` to a temporary file beside `path` and renames it over
/// `path`, so a failure never leaves a partial file.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let written = fs::File::create(&tmp)
        .and_then(|mut f| f.write_all(bytes).and_then(|()| f.sync_all()))
        .and_then(|()| fs::rename(&tmp, path));
    if written.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    written
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use bb8_core::nalgebra::{Rotation3, Vector3};

    #[test]
    fn the_bundled_set_reads_with_its_ground_truth() {
        let repo = repo_dir();
        let set = DevSet::open(&repo.join(LMO_DEV_DIR), &repo.join(LMO_MODELS_INFO)).unwrap();
        let ids: Vec<u32> = set.images.iter().map(|i| i.im_id).collect();
        assert_eq!(ids, [102, 438, 770]);
        assert_eq!(set.images[0].gt.len(), 8);
        assert_eq!(set.images[2].gt.len(), 7);
        assert_eq!(set.models.len(), 8);
        assert!((set.images[1].camera.intrinsics.fx - 572.4114).abs() < 1e-12);
    }

    #[test]
    fn pose_error_is_taken_up_to_the_symmetries() {
        let repo = repo_dir();
        let models = read_models_info(repo.join(LMO_MODELS_INFO)).unwrap();
        let gt = ObjToCam::new(
            Rotation3::from_euler_angles(0.3, 0.2, 0.1),
            Vector3::new(10.0, 20.0, 900.0),
        );
        // The eggbox (10) turned by its stored symmetry is the same eggbox.
        let egg = &models[&10];
        let turned = gt.compose(&discrete_symmetry_transform(&egg.symmetries_discrete[0]));
        let (re, te) = pose_error(&turned, &gt, Some(egg));
        assert!(re < 1e-6 && te < 1e-6, "{re} {te}");
        // Without the symmetry it is 180° off (the stored symmetry is a
        // measured one: a 179.8° turn).
        let (re, _) = pose_error(&turned, &gt, None);
        assert!((re - 180.0).abs() < 0.5, "{re}");
        // A plain offset is measured as it is.
        let moved = ObjToCam::new(gt.cam_r_obj, gt.cam_t_obj + Vector3::new(3.0, 4.0, 0.0));
        let (re, te) = pose_error(&moved, &gt, models.get(&1));
        assert!(re < 1e-9 && (te - 5.0).abs() < 1e-9);
    }

    #[test]
    fn atomic_writes_leave_no_temporary_file() {
        let dir = std::env::temp_dir().join(format!("bb8-examples-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        write_atomically(&dir.join("a.txt"), b"hello").unwrap();
        assert_eq!(fs::read(dir.join("a.txt")).unwrap(), b"hello");
        assert!(write_atomically(&dir.join("missing/a.txt"), b"x").is_err());
        let names: Vec<_> = fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["a.txt"]);
        fs::remove_dir_all(&dir).unwrap();
    }
}
