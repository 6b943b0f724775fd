//! The rasteriser on a real object: LM-O obj_000001 (ape, 5841 vertices,
//! 11678 triangles, from `assets/lmo/models`) at a typical LM-O pose (about
//! 800 mm from the camera, LM-O intrinsics), rendered into the 128×128 pose
//! window around it, as the refiner does once per iteration. Each iteration
//! clears the buffers and renders, with a per-vertex scratch (each vertex
//! projected once); ids: `mask` (mask only), `mask_depth` (depth-tested
//! mask), `colour` (mask, depth and shaded vertex colours),
//! `colour_backcull` (the same with back faces culled),
//! `mask_no_scratch` (mask only, vertices projected per triangle),
//! `mask_backcull` (mask only, back faces culled) and `silhouette` (the same
//! pixels from the contour alone, `render_silhouette`, as the contour
//! alignment renders them).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::path::Path;

use bb8_core::nalgebra::{Rotation3, Vector3};
use bb8_core::window::window_for_box;
use bb8_core::{
    face_neighbours, render, render_silhouette, Box2, Culling, HalfEdge, Intrinsics, MeshRef,
    ObjToCam, RenderConfig, RenderTarget, SilhouetteTarget, VertexScratch,
};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};

/// The pose net's input side [px].
const WINDOW_PX: usize = 128;
/// Window side over the object's 2D box side (the synthetic-data rule's
/// nominal value).
const WINDOW_MARGIN: f64 = 1.4;

fn bench_render(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/lmo/models/obj_000001.ply");
    let mesh = bb8_data::read_ply(&path).unwrap();
    let colors = mesh.colors_rgb.clone().unwrap();
    let normals = mesh.normals.clone().unwrap();
    let mref = MeshRef::new(&mesh.positions_mm, &mesh.faces)
        .unwrap()
        .with_colors(&colors)
        .unwrap()
        .with_normals(&normals)
        .unwrap();
    // LM-O camera (camera.json) and a pose like scene 000002's ape.
    let k = Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899).unwrap();
    let pose = ObjToCam::new(
        Rotation3::from_euler_angles(2.1, -0.4, 0.7),
        Vector3::new(-60.0, 40.0, 800.0),
    );
    let uv: Vec<_> = mesh
        .positions_mm
        .iter()
        .map(|p| k.project(&pose.transform_point(p)).unwrap())
        .collect();
    let window =
        window_for_box(&Box2::from_points(&uv).unwrap(), WINDOW_MARGIN, WINDOW_PX).unwrap();
    let kw = window.intrinsics(&k).unwrap();

    let n = WINDOW_PX * WINDOW_PX;
    let (mut mask, mut depth, mut rgb) = (vec![0u8; n], vec![0f32; n], vec![0u8; 3 * n]);
    let mut group = c.benchmark_group(format!("render/obj_000001_{WINDOW_PX}x{WINDOW_PX}"));
    let mut scratch = vec![VertexScratch::default(); mesh.positions_mm.len()];
    let cases: [(&str, bool, bool, Culling, bool); 6] = [
        ("mask", false, false, Culling::None, true),
        ("mask_depth", true, false, Culling::None, true),
        ("colour", true, true, Culling::None, true),
        ("colour_backcull", true, true, Culling::Back, true),
        ("mask_no_scratch", false, false, Culling::None, false),
        ("mask_backcull", false, false, Culling::Back, true),
    ];
    for (name, with_depth, with_rgb, culling, with_scratch) in cases {
        let cfg = RenderConfig::default().culling(culling);
        group.bench_function(BenchmarkId::from_parameter(name), |b| {
            b.iter(|| {
                let mut t = RenderTarget::new(WINDOW_PX, WINDOW_PX).with_mask(&mut mask);
                if with_depth {
                    t = t.with_depth(&mut depth);
                }
                if with_rgb {
                    t = t.with_rgb(&mut rgb);
                }
                if with_scratch {
                    t = t.with_vertex_scratch(&mut scratch);
                }
                t.clear([0, 0, 0]);
                black_box(render(&mref, &pose, &kw, &mut t, &cfg).unwrap())
            })
        });
    }
    // The back-culled mask just rendered is what the contour gives.
    let culled = mask.clone();
    let mut neighbours = vec![[0; 3]; mesh.faces.len()];
    let mut half_edges = vec![HalfEdge::default(); 3 * mesh.faces.len()];
    face_neighbours(&mref, &mut half_edges, &mut neighbours).unwrap();
    let (mut screen, mut front) = (
        vec![[0; 2]; mesh.positions_mm.len()],
        vec![false; mesh.faces.len()],
    );
    let mut winding = vec![0; n];
    let cfg = RenderConfig::default();
    group.bench_function(BenchmarkId::from_parameter("silhouette"), |b| {
        b.iter(|| {
            let mut t = SilhouetteTarget::new(
                WINDOW_PX,
                WINDOW_PX,
                &mut mask,
                &mut screen,
                &mut front,
                &mut winding,
            );
            black_box(render_silhouette(&mref, &neighbours, &pose, &kw, &mut t, &cfg).unwrap())
        })
    });
    assert!(
        mask == culled,
        "the contour silhouette differs from the culled render"
    );
    group.finish();
    let covered = mask.iter().filter(|&&m| m != 0).count();
    println!(
        "obj_000001: {} vertices, {} triangles, window scale {:.3}, {covered} of {n} pixels covered",
        mesh.positions_mm.len(),
        mesh.faces.len(),
        window.scale
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(100).noise_threshold(0.03);
    targets = bench_render
}
criterion_main!(benches);
