//! Pins our conventions to the real LM-O data: projecting every model vertex
//! with its ground-truth pose and `cam_K` gives a 2D box that matches
//! `scene_gt_info.json`'s `bbox_obj` to within 2 px, for every instance of
//! the 20 development images (model-to-camera poses, mm, OpenCV pixels with
//! centres at integers).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use bb8_core::Intrinsics;
use bb8_data::{read_ply, BopDataset};

/// Allowed difference per box edge [px] (the tolerance: BOP renders
/// the mask, we project vertices).
const TOL_PX: f64 = 2.0;

#[test]
fn projected_models_match_bbox_obj() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../testdata/lmo");
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/lmo/models");
    let ds = BopDataset::open(&root, "test").unwrap();
    let scene = ds.scene(2).unwrap();
    let mut meshes = std::collections::BTreeMap::new();
    let (mut checked, mut worst) = (0usize, 0.0f64);
    for (im, gts) in &scene.gt {
        let k = Intrinsics::from_k_row_major(&scene.camera[im].cam_k).unwrap();
        for (n, g) in gts.iter().enumerate() {
            let info = &scene.gt_info[im][n];
            if info.bbox_obj[2] <= 0 {
                continue;
            }
            let mesh = meshes.entry(g.obj_id).or_insert_with(|| {
                read_ply(models.join(format!("obj_{:06}.ply", g.obj_id))).unwrap()
            });
            let pose = g.pose();
            let (mut u0, mut v0, mut u1, mut v1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
            for p in &mesh.positions_mm {
                let uv = k.project(&pose.transform_point(p)).unwrap();
                u0 = u0.min(uv.x);
                v0 = v0.min(uv.y);
                u1 = u1.max(uv.x);
                v1 = v1.max(uv.y);
            }
            // bop_toolkit's calc_2d_bbox writes [x_min, y_min, x_max − x_min,
            // y_max − y_min] of the mask's pixel centres (no +1: with +1 the
            // data are off by up to 2.01 px, without it by at most 1.6 px).
            let [x, y, w, h] = info.bbox_obj.map(|v| v as f64);
            let d = [
                (u0 - x).abs(),
                (v0 - y).abs(),
                (u1 - (x + w)).abs(),
                (v1 - (y + h)).abs(),
            ];
            let m = d.iter().copied().fold(0.0, f64::max);
            worst = worst.max(m);
            assert!(
                m <= TOL_PX,
                "image {im} instance {n} (obj {}): box off by {d:?} px",
                g.obj_id
            );
            checked += 1;
        }
    }
    assert!(checked >= 140, "only {checked} instances checked");
    println!("{checked} instances, worst edge difference {worst:.2} px");
}
