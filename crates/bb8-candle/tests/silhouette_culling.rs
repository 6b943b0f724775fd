//! Contour alignment (`bb8_candle::align`) renders silhouettes with back
//! faces culled, which is exact for a closed mesh: every line of sight into
//! it crosses a front face (and a back one, whichever way it is wound). The
//! shipped set's meshes are simplified by vertex clustering, which can open
//! small holes; checked here to change at most a few pixels of the
//! silhouette, at poses all round each object. The alignment takes the
//! culled silhouette from its contour alone (`render_silhouette`, with the
//! mesh's face-neighbour table): checked here to give the same pixels.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use bb8_candle::bb8_core::nalgebra::{Rotation3, Vector3};
use bb8_candle::bb8_core::window::window_for_box;
use bb8_candle::bb8_core::{
    render, render_silhouette, Box2, Culling, Intrinsics, ObjToCam, RenderConfig, RenderTarget,
    SilhouetteTarget,
};
use bb8_candle::Bb8;

#[test]
fn culled_full_and_contour_silhouettes_of_the_shipped_meshes_agree() {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/weights/bb8-lmo.safetensors");
    let net = Bb8::from_file(&path).unwrap();
    assert_eq!(net.meshes().len(), 8);
    let k = Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899).unwrap();
    let size = 128;
    for (id, m) in net.meshes() {
        let mesh = m.mesh_ref().unwrap();
        let mut worst = 0.0f64;
        for i in 0..24 {
            let a = f64::from(i);
            let pose = ObjToCam::new(
                Rotation3::from_euler_angles(0.9 * a, 0.5 * a - 2.0, 1.3 * a),
                Vector3::new(-40.0 + 7.0 * a, 30.0 - 5.0 * a, 700.0 + 20.0 * a),
            );
            let uv: Vec<_> = m
                .positions_mm()
                .iter()
                .map(|p| k.project(&pose.transform_point(p)).unwrap())
                .collect();
            let window = window_for_box(&Box2::from_points(&uv).unwrap(), 1.6, size).unwrap();
            let kw = window.intrinsics(&k).unwrap();
            let mask = |culling| {
                let mut out = vec![0u8; size * size];
                let mut t = RenderTarget::new(size, size).with_mask(&mut out);
                let cfg = RenderConfig::default().culling(culling);
                render(&mesh, &pose, &kw, &mut t, &cfg).unwrap();
                out
            };
            let (full, culled) = (mask(Culling::None), mask(Culling::Back));
            let mut contour = vec![9u8; size * size];
            let mut screen = vec![[0; 2]; m.positions_mm().len()];
            let mut front = vec![false; m.faces().len()];
            let mut winding = vec![0; size * size];
            let mut t = SilhouetteTarget::new(
                size,
                size,
                &mut contour,
                &mut screen,
                &mut front,
                &mut winding,
            );
            let cfg = RenderConfig::default();
            let stats =
                render_silhouette(&mesh, m.face_neighbours(), &pose, &kw, &mut t, &cfg).unwrap();
            assert_eq!(contour, culled, "object {id} pose {i}");
            // Most shared edges pair up: the front faces have three edges
            // each, of which the contour is a small part (at most 15 % when
            // this test was written).
            let share = f64::from(stats.contour_edges) / f64::from(3 * stats.front_faces);
            assert!(share < 0.2, "object {id} pose {i}: {stats:?}");
            let covered = full.iter().filter(|&&x| x > 0).count();
            assert!(covered > 1000, "object {id} pose {i}: {covered} px");
            let differ = full
                .iter()
                .zip(&culled)
                .filter(|(a, b)| (**a > 0) != (**b > 0))
                .count();
            worst = worst.max(differ as f64 / covered as f64);
        }
        // 0.27 % at worst (the holepuncher's) when this test was written.
        assert!(
            worst < 0.005,
            "object {id}: {worst:.4} of the silhouette differs"
        );
    }
}
