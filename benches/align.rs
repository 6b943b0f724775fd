//! Contour alignment (`bb8_candle::align::align_contour`) on a real object:
//! the ape (obj 1) as the shipped weights file holds it (simplified: 1406
//! vertices, 2825 triangles), rendered in colour over a bundled background
//! photo at a typical LM-O pose (about 800 mm away, LM-O intrinsics), and
//! aligned from that pose moved by 6 px, 3 % of depth and 3°. Ids:
//! `rounds/N`, N pattern-search rounds (the pipeline's `--align-rounds N`)
//! on each colour channel's gradient (the default), `rounds_grey/N` on the
//! grey levels' (`--align-gradient grey`); `fine/N`, the N fine passes
//! (`--fine-align-passes N`) from the 24 colour rounds' pose.
//! For scale, `render_mask_128/{all,back_culled}` is one of the renders each
//! round makes twelve of, with every face and with back faces culled.
//! `RAYON_NUM_THREADS=1` times one core; with more threads a round's twelve
//! poses are scored in parallel (the same alignment).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::path::Path;

use bb8_candle::align::{
    align_contour, align_fine_passes, AlignGradient, AlignScratch, ALIGN_WINDOW_PX,
};
use bb8_candle::mesh::ObjectMesh;
use bb8_candle::{Bb8, ImageRgb8};
use bb8_core::nalgebra::{Rotation3, Vector3};
use bb8_core::window::window_for_box;
use bb8_core::{
    render, Box2, Culling, Intrinsics, ObjToCam, RenderConfig, RenderTarget, VertexScratch,
};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};

fn bench_align(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let net = Bb8::from_file(&root.join("assets/weights/bb8-lmo.safetensors")).unwrap();
    let mesh: &ObjectMesh = &net.meshes()[&1];
    let photo = image::open(root.join("assets/backgrounds/opencv-samples/board.jpg"))
        .unwrap()
        .resize_exact(640, 480, image::imageops::FilterType::Triangle)
        .to_rgb8();
    let mut rgb = photo.into_raw();
    let k = Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899).unwrap();
    let truth = ObjToCam::new(
        Rotation3::from_euler_angles(2.1, -0.4, 0.7),
        Vector3::new(-60.0, 40.0, 800.0),
    );
    let (mut depth, mut mask) = (vec![0f32; 640 * 480], vec![0u8; 640 * 480]);
    let mut t = RenderTarget::new(640, 480)
        .with_rgb(&mut rgb)
        .with_depth(&mut depth)
        .with_mask(&mut mask);
    render(
        &mesh.mesh_ref().unwrap(),
        &truth,
        &k,
        &mut t,
        &RenderConfig::default(),
    )
    .unwrap();
    let image = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let off = ObjToCam::new(
        Rotation3::new(Vector3::new(0.03, -0.03, 0.02)) * truth.cam_r_obj,
        Vector3::new(-60.0 + 6.0 * 800.0 / k.fx, 40.0, 824.0),
    );

    let mut group = c.benchmark_group("align/obj_000001");
    let mut scratch = AlignScratch::default();
    for (name, gradient) in [
        ("rounds", AlignGradient::Colour),
        ("rounds_grey", AlignGradient::Grey),
    ] {
        for rounds in [8usize, 24] {
            group.bench_function(BenchmarkId::new(name, rounds), |b| {
                b.iter(|| {
                    black_box(
                        align_contour(mesh, &off, &k, &image, rounds, gradient, &mut scratch)
                            .unwrap(),
                    )
                })
            });
        }
    }
    let first = align_contour(
        mesh,
        &off,
        &k,
        &image,
        24,
        AlignGradient::Colour,
        &mut scratch,
    )
    .unwrap()
    .unwrap();
    for passes in [1usize, 2] {
        group.bench_function(BenchmarkId::new("fine", passes), |b| {
            b.iter(|| {
                black_box(
                    align_fine_passes(
                        mesh,
                        &first.pose,
                        &k,
                        &image,
                        passes,
                        AlignGradient::Colour,
                        &mut scratch,
                    )
                    .unwrap(),
                )
            })
        });
    }
    let uv: Vec<_> = mesh
        .positions_mm()
        .iter()
        .map(|p| k.project(&off.transform_point(p)).unwrap())
        .collect();
    let window = window_for_box(&Box2::from_points(&uv).unwrap(), 1.3, ALIGN_WINDOW_PX).unwrap();
    let kw = window.intrinsics(&k).unwrap();
    let n = ALIGN_WINDOW_PX * ALIGN_WINDOW_PX;
    let mut small = vec![0u8; n];
    let mut vertices = vec![VertexScratch::default(); mesh.positions_mm().len()];
    let mref = mesh.mesh_ref().unwrap();
    for (name, culling) in [("all", Culling::None), ("back_culled", Culling::Back)] {
        let cfg = RenderConfig::default().culling(culling);
        group.bench_function(BenchmarkId::new("render_mask_128", name), |b| {
            b.iter(|| {
                small.fill(0);
                let mut t = RenderTarget::new(ALIGN_WINDOW_PX, ALIGN_WINDOW_PX)
                    .with_mask(&mut small)
                    .with_vertex_scratch(&mut vertices);
                black_box(render(&mref, &off, &kw, &mut t, &cfg).unwrap())
            })
        });
    }
    group.finish();
    println!(
        "24 rounds: {} evaluations, support {:.2} -> {:.2}",
        first.evaluations, first.support_before, first.support_after
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).noise_threshold(0.03);
    targets = bench_align
}
criterion_main!(benches);
