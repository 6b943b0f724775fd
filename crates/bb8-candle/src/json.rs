//! The JSON records of pose estimates that `bb8 predict` and the demo write,
//! one [`ImageRecord`] per image. Lengths are in mm, image points in pixels of
//! the input image (pixel centres at integer coordinates), times in ms; a
//! pose maps object to camera (`x_cam = R x_obj + t`, BOP's convention).
//!
//! ```text
//! {"image": "a.png", "width": 640, "height": 480, "estimate_ms": 41.2, "overlay": null,
//!  "estimates": [{"obj_id": 1, "name": "ape", "R": [9 numbers, row-major], "t_mm": [x, y, z],
//!                 "score": 0.93, "corners_px": [[u, v] × 8], "reprojection_rmse_px": 1.1,
//!                 "center_px": [u, v], "box_px": [u_min, v_min, u_max, v_max], "range": "r2",
//!                 "candidate": 0, "verification": null,
//!                 "time_ms": {"resize": …, "coarse": …, "fine": …, "classifier": …,
//!                             "corners": …, "pnp": …, "verify": …, "refine": …,
//!                             "total": …}}]}
//! ```

use serde::{Deserialize, Serialize};

use crate::pipeline::{Estimate, StageTimings};

/// Milliseconds per second.
const MS_PER_S: f64 = 1e3;

/// Per-stage wall times of one estimate \[ms\] (see [`StageTimings`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StageTimesMs {
    /// Resize and normalisation of the frame (shared by all objects).
    pub resize: f64,
    /// Coarse segmentation (shared).
    pub coarse: f64,
    /// Fine segmentation and components of this object.
    pub fine: f64,
    /// Range classifier (symmetric objects).
    pub classifier: f64,
    /// Window resampling and the corner net.
    pub corners: f64,
    /// EPnP with refinement, the depth step and the contour alignment
    /// ([`crate::StageTimings::pnp_s`]).
    pub pnp: f64,
    /// Rendering and scoring candidate poses (several candidates only).
    #[serde(default)]
    pub verify: f64,
    /// Refinement, all iterations together (0 without `--refine`).
    #[serde(default)]
    pub refine: f64,
    /// Sum of the stages (refinement iterations included).
    pub total: f64,
}

impl From<&StageTimings> for StageTimesMs {
    fn from(t: &StageTimings) -> Self {
        Self {
            resize: t.resize_s * MS_PER_S,
            coarse: t.coarse_s * MS_PER_S,
            fine: t.fine_s * MS_PER_S,
            classifier: t.classifier_s * MS_PER_S,
            corners: t.corners_s * MS_PER_S,
            pnp: t.pnp_s * MS_PER_S,
            verify: t.verify_s * MS_PER_S,
            refine: t.refine_s() * MS_PER_S,
            total: t.total_s() * MS_PER_S,
        }
    }
}

/// One object's pose in one image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimateRecord {
    /// BOP object id.
    pub obj_id: u32,
    /// The object's name in the weights file.
    pub name: String,
    /// Rotation object → camera, row-major 3×3.
    #[serde(rename = "R")]
    pub r_row_major: [f64; 9],
    /// Translation object → camera \[mm\].
    pub t_mm: [f64; 3],
    /// Detection confidence (0–1).
    pub score: f32,
    /// The 8 box corners the pose was solved from \[px\], bb8-core's corner order.
    pub corners_px: [[f64; 2]; 8],
    /// Reprojection RMSE of the corners under the pose \[px\].
    pub reprojection_rmse_px: f64,
    /// The 2D centre the window was centred on \[px\].
    pub center_px: [f64; 2],
    /// The segmented 2D box `[u_min, v_min, u_max, v_max]` \[px\].
    pub box_px: [f64; 4],
    /// The pose range the classifier chose (`"r1"`–`"r4"`), for symmetric objects.
    pub range: Option<String>,
    /// Which candidate location it came from (0: the largest segmented component).
    #[serde(default)]
    pub candidate: usize,
    /// The candidate verifier's probability that this is the object (0–1),
    /// when several candidate locations were asked.
    #[serde(default)]
    pub verification: Option<f32>,
    /// Per-stage times \[ms\].
    pub time_ms: StageTimesMs,
}

impl EstimateRecord {
    /// The record of `e`, naming the object `name`.
    pub fn new(e: &Estimate, name: &str) -> Self {
        let t = e.pose.cam_t_obj;
        let b = e.box_px;
        Self {
            obj_id: e.obj_id,
            name: name.to_string(),
            r_row_major: e.pose.r_row_major(),
            t_mm: [t.x, t.y, t.z],
            score: e.score,
            corners_px: e.corners_px.map(|p| [p.x, p.y]),
            reprojection_rmse_px: e.reprojection_rmse_px,
            center_px: [e.center_px.x, e.center_px.y],
            box_px: [b.u_min, b.v_min, b.u_max, b.v_max],
            range: e.range.map(|r| format!("r{}", r.index() + 1)),
            candidate: e.candidate,
            verification: e.verification,
            time_ms: StageTimesMs::from(&e.timings),
        }
    }
}

/// The estimates of one image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageRecord {
    /// The image file as given.
    pub image: String,
    /// Width \[px\].
    pub width: usize,
    /// Height \[px\].
    pub height: usize,
    /// Wall time of the whole [`crate::Bb8::estimate`] call \[ms\].
    pub estimate_ms: f64,
    /// The overlay picture written for this image, if any.
    pub overlay: Option<String>,
    /// One record per object found.
    pub estimates: Vec<EstimateRecord>,
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use bb8_core::nalgebra::{Point2, Rotation3, Vector3};
    use bb8_core::{Box2, ObjToCam, PoseRange};

    #[test]
    fn record_carries_the_estimate_in_the_documented_units() {
        let r = Rotation3::from_euler_angles(0.1, -0.2, 0.3);
        let e = Estimate {
            obj_id: 5,
            pose: ObjToCam::new(r, Vector3::new(1.0, -2.0, 700.0)),
            corners_px: core::array::from_fn(|i| Point2::new(i as f64, 2.0 * i as f64)),
            reprojection_rmse_px: 0.25,
            score: 0.5,
            center_px: Point2::new(10.0, 20.0),
            box_px: Box2 {
                u_min: 1.0,
                v_min: 2.0,
                u_max: 3.0,
                v_max: 4.0,
            },
            range: Some(PoseRange::R2),
            refine_updates: 0,
            candidate: 2,
            verification: Some(0.75),
            timings: StageTimings {
                resize_s: 0.001,
                coarse_s: 0.002,
                fine_s: 0.003,
                classifier_s: 0.0,
                corners_s: 0.004,
                pnp_s: 0.0005,
                verify_s: 0.001,
                refine_iterations: 1,
                refine: {
                    let mut r = [crate::refine::RefineTiming::default();
                        crate::refine::MAX_REFINE_ITERATIONS];
                    r[0].net_s = 0.002;
                    r
                },
            },
        };
        let rec = EstimateRecord::new(&e, "can");
        let v = serde_json::to_value(&rec).unwrap();
        assert_eq!(v["obj_id"], 5);
        assert_eq!(v["name"], "can");
        assert_eq!(v["t_mm"][2], 700.0);
        assert_eq!(v["R"][1], r.matrix()[(0, 1)]);
        assert_eq!(v["R"][3], r.matrix()[(1, 0)]);
        assert_eq!(v["corners_px"][7][1], 14.0);
        assert_eq!(v["range"], "r2");
        assert!((v["time_ms"]["pnp"].as_f64().unwrap() - 0.5).abs() < 1e-12);
        assert_eq!(v["candidate"], 2);
        assert_eq!(v["verification"], 0.75);
        assert!((v["time_ms"]["verify"].as_f64().unwrap() - 1.0).abs() < 1e-12);
        assert!((v["time_ms"]["refine"].as_f64().unwrap() - 2.0).abs() < 1e-12);
        assert!((v["time_ms"]["total"].as_f64().unwrap() - 13.5).abs() < 1e-9);
        let back: EstimateRecord = serde_json::from_value(v).unwrap();
        assert_eq!(back, rec);
    }
}
