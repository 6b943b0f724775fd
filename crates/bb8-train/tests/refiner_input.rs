//! Training and run time agree on the refiner (paper §3.4): a refiner batch
//! row equals, bit for bit, the input the pipeline builds for the same
//! window and pose from the weights file the recipe writes (mesh included),
//! and the batch target, applied with the pipeline's Eq. 6 update to the
//! pipeline's own corner projections, gives the true corners. The render
//! meshes are small and keep the object's silhouette.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::Path;

use bb8_candle::nets::{SegNetConfig, WindowNetConfig};
use bb8_candle::refine::apply_offsets;
use bb8_candle::weights::{build_net, write_weights, StoreDtype};
use bb8_candle::{Bb8, RefineKind};
use bb8_core::render::{render, MeshRef, RenderConfig, RenderTarget};
use bb8_core::{project_points, Bbox3};
use bb8_data::bop::read_models_info;
use bb8_data::synth::{
    load_bop_objects, BackgroundBank, Perturbation, SceneConfig, SceneGenerator,
};
use bb8_train::batches;
use bb8_train::init::kaiming_init;
use bb8_train::meshes::{render_meshes, MAX_RENDER_TRIANGLES};
use bb8_train::recipe::meta_for;
use candle_nn::VarMap;

/// Smallest silhouette IoU between the full and the render mesh at a
/// training pose in a 64 px window (one pixel of boundary on a ~40 px
/// object is about 0.05).
const MIN_SILHOUETTE_IOU: f64 = 0.9;

fn generator() -> (SceneGenerator, BTreeMap<u32, Vec<[f64; 16]>>) {
    let assets = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets");
    let models = assets.join("lmo/models");
    // The ape (no symmetry) and the glue (symmetric: its windows are never mirrored here).
    let objects = load_bop_objects(&models, Some(&[1, 11])).unwrap();
    let backgrounds = BackgroundBank::load_dir(&assets.join("backgrounds")).unwrap();
    let gen = SceneGenerator::new(objects, vec![], backgrounds, SceneConfig::lmo()).unwrap();
    let infos = read_models_info(models.join("models_info.json")).unwrap();
    let discrete = infos
        .iter()
        .map(|(k, v)| (*k, v.symmetries_discrete.clone()))
        .collect();
    (gen, discrete)
}

#[test]
fn a_refiner_batch_is_what_the_pipeline_feeds_its_refiner() {
    let (gen, discrete) = generator();
    let meta = meta_for(
        &gen,
        &discrete,
        (SegNetConfig::coarse_tiny(2), SegNetConfig::fine_tiny(2)),
        WindowNetConfig::corners_tiny(2),
        &[RefineKind::Mask, RefineKind::Color],
    );
    let meshes = render_meshes(&gen).unwrap();
    let mut nets = BTreeMap::new();
    for (key, cfg) in &meta.nets {
        let vm = VarMap::new();
        build_net(&vm, cfg).unwrap();
        kaiming_init(&vm, 3).unwrap();
        nets.insert(key.clone(), vm);
    }
    let path = std::env::temp_dir().join(format!(
        "bb8-refiner-input-{}.safetensors",
        std::process::id()
    ));
    write_weights(&path, &meta, &nets, &meshes, StoreDtype::F16).unwrap();
    let bb8 = Bb8::from_file(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    assert_eq!(bb8.meshes(), &meshes);

    let (seed, step, batch) = (5u64, 3u64, 2usize);
    let p = Perturbation::default();
    let k = gen.config().k;
    let mut rows = 0;
    for (oi, obj) in gen.objects().iter().enumerate() {
        for (kind, color) in [(RefineKind::Mask, false), (RefineKind::Color, true)] {
            let b = batches::refiner(&gen, seed, step, batch, oi, color, &p, &meshes, &meta.input)
                .unwrap();
            let ch = kind.in_channels();
            let s = meta.window_rule.size_px;
            assert_eq!(b.input.dims(), &[batch, ch, s, s]);
            let input = b.input.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let target = b.target.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let info = meta.object(obj.obj_id).unwrap();
            let bbox = Bbox3::from_extents(info.bbox_min_mm, info.bbox_size_mm).unwrap();
            for row in 0..batch {
                // The sample of this row (the first draw: no re-draw was needed).
                let r = gen
                    .refiner(seed, step * batch as u64 + row as u64, oi, &p)
                    .unwrap();
                let x = bb8
                    .refiner_input(
                        obj.obj_id,
                        kind,
                        &r.base.rgb,
                        &r.base.window,
                        &k,
                        &r.perturbed,
                    )
                    .unwrap();
                let x = x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
                let n = ch * s * s;
                let train = &input[row * n..(row + 1) * n];
                assert!(
                    train
                        .iter()
                        .zip(&x)
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "object {} {kind:?} row {row}: train and run-time inputs differ",
                    obj.obj_id
                );
                // The rendering is not empty: the perturbed object is in view.
                let render = &x[3 * s * s..];
                assert!(render.iter().any(|&v| v != render[0]), "empty rendering");
                // Eq. 6 with the pipeline's corners of the perturbed pose
                // gives the true corners.
                let kw = r.base.window.intrinsics(&k).unwrap();
                let current = project_points(&bbox.corners(), &r.perturbed, &kw).unwrap();
                let moved = apply_offsets(&current, &target[row * 16..(row + 1) * 16], s).unwrap();
                for (m, t) in moved.iter().zip(&r.base.corners_win) {
                    assert!((m - t).norm() < 1e-3, "{m} vs {t}");
                }
                rows += 1;
            }
        }
    }
    assert_eq!(rows, 2 * 2 * batch);
}

#[test]
fn render_meshes_are_small_and_keep_the_silhouette() {
    let (gen, _) = generator();
    let meshes = render_meshes(&gen).unwrap();
    let k = gen.config().k;
    for (oi, obj) in gen.objects().iter().enumerate() {
        let m = &meshes[&obj.obj_id];
        assert!(
            m.faces().len() <= MAX_RENDER_TRIANGLES,
            "{}",
            m.faces().len()
        );
        assert!(
            m.faces().len() * 2 > MAX_RENDER_TRIANGLES,
            "over-simplified: {}",
            m.faces().len()
        );
        assert!(obj.mesh.faces.len() > m.faces().len());
        assert_eq!(m.colors_rgb().map(<[_]>::len), Some(m.vertices_mm().len()));
        for i in 0..4 {
            let r = gen.refiner(21, i, oi, &Perturbation::default()).unwrap();
            let s = r.base.window.size_px;
            let kw = r.base.window.intrinsics(&k).unwrap();
            let sil = |mesh: MeshRef<'_>| {
                let (mut mask, mut depth) = (vec![0u8; s * s], vec![0f32; s * s]);
                let mut t = RenderTarget::new(s, s)
                    .with_mask(&mut mask)
                    .with_depth(&mut depth);
                render(&mesh, &r.perturbed, &kw, &mut t, &RenderConfig::default()).unwrap();
                mask
            };
            let full = sil(MeshRef::new(&obj.mesh.positions_mm, &obj.mesh.faces).unwrap());
            let simple = sil(m.mesh_ref().unwrap());
            let inter = full
                .iter()
                .zip(&simple)
                .filter(|(a, b)| **a > 0 && **b > 0)
                .count();
            let union = full
                .iter()
                .zip(&simple)
                .filter(|(a, b)| **a > 0 || **b > 0)
                .count();
            let iou = inter as f64 / union.max(1) as f64;
            assert!(union > 100, "object too small in the window: {union} px");
            assert!(
                iou >= MIN_SILHOUETTE_IOU,
                "object {} sample {i}: IoU {iou:.3}",
                obj.obj_id
            );
        }
    }
}
