//! Reader of `testdata/pnp/problems.csv`: PnP problems with OpenCV's answers
//! (columns in `testdata/pnp/README.md`). Shared, through `#[path]`, by the
//! EPnP golden test, the `pnp_table` example and the EPnP bench; std only.
#![allow(dead_code, clippy::panic, clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use bb8_core::nalgebra::{Matrix3, Point2, Point3, Rotation3, Vector3};
use bb8_core::{rotation_error_deg, Intrinsics, ObjToCam};

/// The file, relative to the workspace root.
pub const PROBLEMS_CSV: &str = "testdata/pnp/problems.csv";

/// The OpenCV solvers whose answers the file holds, in column order.
pub const OPENCV_METHODS: [&str; 3] = ["EPNP", "SQPNP", "ITERATIVE"];

/// The noise levels of the file [px].
pub const SIGMAS_PX: [f64; 5] = [0.0, 0.5, 1.0, 2.0, 5.0];

/// One problem: correspondences, ground truth and OpenCV's three answers.
#[derive(Debug, Clone)]
pub struct Problem {
    /// Row id.
    pub id: u32,
    /// `bboxN`, `cloudN` or `planar12`.
    pub set: String,
    /// Gaussian pixel noise added to the exact projections [px].
    pub sigma_px: f64,
    /// Object points [mm].
    pub p_obj: Vec<Point3<f64>>,
    /// Their noisy pixels [px].
    pub uv: Vec<Point2<f64>>,
    /// Ground-truth pose.
    pub gt: ObjToCam,
    /// OpenCV's poses in [`OPENCV_METHODS`] order; `None` where it failed.
    pub opencv: [Option<ObjToCam>; 3],
}

impl Problem {
    /// The set's group: the 8 `bboxN` sets pool into `bbox`, as the README
    /// table does.
    pub fn group(&self) -> &str {
        if self.set.starts_with("bbox") {
            "bbox"
        } else {
            &self.set
        }
    }

    /// Rotation error of `pose` against the ground truth [deg].
    pub fn rot_err_deg(&self, pose: &ObjToCam) -> f64 {
        rotation_error_deg(&pose.cam_r_obj, &self.gt.cam_r_obj)
    }
}

/// The LINEMOD intrinsics of every problem (README).
pub fn k_linemod() -> Intrinsics {
    Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899).expect("valid intrinsics")
}

fn numbers(field: &str) -> Vec<f64> {
    field
        .split_whitespace()
        .map(|s| s.parse::<f64>().expect("a number"))
        .collect()
}

fn pose(r: &str, t: &str) -> Option<ObjToCam> {
    let (r, t) = (numbers(r), numbers(t));
    assert_eq!((r.len(), t.len()), (9, 3));
    if r.iter().chain(t.iter()).any(|v| !v.is_finite()) {
        return None;
    }
    // 12 significant digits: orthonormal to ~1e-12, kept as printed.
    let m = Matrix3::from_row_slice(&r);
    Some(ObjToCam::new(
        Rotation3::from_matrix_unchecked(m),
        Vector3::from_row_slice(&t),
    ))
}

/// Reads every problem of the CSV at `path`.
pub fn load(path: &Path) -> Vec<Problem> {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let mut lines = text.lines();
    let header = lines.next().expect("a header");
    assert!(header.starts_with("id,set,sigma_px,n,object_points_mm,image_points_px,R_gt"));
    lines
        .map(|line| {
            let f: Vec<&str> = line.split(',').collect();
            assert_eq!(f.len(), 14, "row {line}");
            let n: usize = f[3].parse().expect("n");
            let p = numbers(f[4]);
            let m = numbers(f[5]);
            assert_eq!((p.len(), m.len()), (3 * n, 2 * n));
            Problem {
                id: f[0].parse().expect("id"),
                set: f[1].to_string(),
                sigma_px: f[2].parse().expect("sigma"),
                p_obj: p.chunks(3).map(|c| Point3::new(c[0], c[1], c[2])).collect(),
                uv: m.chunks(2).map(|c| Point2::new(c[0], c[1])).collect(),
                gt: pose(f[6], f[7]).expect("finite ground truth"),
                opencv: [pose(f[8], f[9]), pose(f[10], f[11]), pose(f[12], f[13])],
            }
        })
        .collect()
}

/// Median of a non-empty slice (mean of the two middle values when even).
pub fn median(v: &mut [f64]) -> f64 {
    assert!(!v.is_empty());
    v.sort_unstable_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}
