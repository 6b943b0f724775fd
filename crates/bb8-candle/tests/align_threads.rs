//! Contour alignment with `RAYON_NUM_THREADS` = 1 and 2 (a round's twelve
//! poses scored on rayon's pool) gives the same alignment to the bit: pose,
//! supports and evaluations. One test per binary, so setting the variable
//! cannot race another test.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use bb8_candle::align::{align_contour, align_fine_passes, AlignGradient, AlignScratch};
use bb8_candle::bb8_core::nalgebra::{Rotation3, Vector3};
use bb8_candle::bb8_core::render::{render, RenderConfig, RenderTarget};
use bb8_candle::bb8_core::{Intrinsics, ObjToCam};
use bb8_candle::{Bb8, ImageRgb8};

#[test]
fn one_and_two_threads_align_to_the_same_pose() {
    let p =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets/weights/bb8-lmo.safetensors");
    let net = Bb8::from_file(&p).unwrap();
    let mesh = &net.meshes()[&1];
    let k = Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899).unwrap();
    let truth = ObjToCam::new(
        Rotation3::from_euler_angles(2.1, -0.4, 0.7),
        Vector3::new(-60.0, 40.0, 800.0),
    );
    // The ape in its vertex colours over a textured ground.
    let mut rgb: Vec<u8> = (0..640 * 480 * 3u64)
        .map(|i| (((i / 3) % 640 / 16 + (i / 3) / 640 / 16) * 37 % 200 + i % 3 * 20) as u8)
        .collect();
    let mut depth = vec![0f32; 640 * 480];
    let mut t = RenderTarget::new(640, 480)
        .with_rgb(&mut rgb)
        .with_depth(&mut depth);
    let cfg = RenderConfig::default();
    render(&mesh.mesh_ref().unwrap(), &truth, &k, &mut t, &cfg).unwrap();
    let image = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let off = ObjToCam::new(
        Rotation3::new(Vector3::new(0.03, -0.03, 0.02)) * truth.cam_r_obj,
        Vector3::new(-54.0, 40.0, 824.0),
    );
    let runs: Vec<_> = [1, 2]
        .iter()
        .map(|threads| {
            std::env::set_var("RAYON_NUM_THREADS", threads.to_string());
            assert_eq!(candle_core::utils::get_num_threads(), *threads);
            let mut scratch = AlignScratch::default();
            let gradient = AlignGradient::Colour;
            let first = align_contour(mesh, &off, &k, &image, 24, gradient, &mut scratch)
                .unwrap()
                .unwrap();
            let fine = align_fine_passes(mesh, &first.pose, &k, &image, 2, gradient, &mut scratch)
                .unwrap()
                .unwrap();
            (first, fine)
        })
        .collect();
    assert_eq!(runs[0], runs[1]);
    let (first, fine) = runs[0];
    // The search moved the pose: the comparison is not of two copies of
    // the given one.
    assert!(first.support_after > first.support_before);
    assert!(first.evaluations > 100, "{} evaluations", first.evaluations);
    assert!(fine.support_after >= fine.support_before);
    assert_ne!(first.pose, off);
}
