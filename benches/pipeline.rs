//! The run-time pipeline (`Bb8::estimate`) on a 640×480 frame, with the
//! nets' compact presets (weights: `bench_weights.rs`, planted so that the
//! segmentation finds each object as an 88 px square and EPnP gets a pose).
//!
//! ```bash
//! RAYON_NUM_THREADS=1 cargo bench -p bb8-benches --bench pipeline -- /t1
//! RAYON_NUM_THREADS=2 cargo bench -p bb8-benches --bench pipeline -- lmo8
//! ```
//! Ids end in `/t<threads>` (the bb8 ops and candle's matmul thread by
//! `RAYON_NUM_THREADS`, read at each call); before each bench the median
//! per-stage times of 20 runs are printed (`StageTimings`):
//! - `pipeline/single_object_640x480`: the ape alone: resize, coarse and fine
//!   segmentation, window, corner net, EPnP;
//! - `pipeline/resize_640x480_to_512x384`, `pipeline/window_112px_to_64x64`:
//!   the frame's and one window's resampling alone (bb8-core `resample_rgb8`);
//! - `pipeline/resize_to_tensor_640x480_to_512x384`: the pipeline's resize stage
//!   (the resampling plus normalisation into the segmentation input tensor);
//! - `pipeline/window_to_planes_64x64_{asis,greyworld}`: one window into the
//!   corner net's input planes, as it is and with grey world
//!   (`--window-colour`);
//! - `pipeline/refine_iteration_{mask,color}`: one refinement iteration of the ape
//!   (render its 2825-triangle mesh at a pose, mask or colour refiner, corner
//!   update, EPnP), as `Bb8::refine` runs it;
//! - `pipeline/lmo8_640x480`: the 8 LM-O objects of one frame (8-object heads,
//!   range classifiers for the eggbox and the glue), without refinement;
//! - `pipeline/single_object_4_candidates_640x480`: the ape set with a
//!   candidate verifier on a frame of 4 ape squares, 4 candidates: 4 fine
//!   stages, windows and EPnP solves, 4 renders for the verifier features;
//! - `pipeline/single_object_recommended_640x480`: the same frame with every
//!   option the CLI defaults to for a set with a verifier and its meshes
//!   (`Bb8::recommended_*`: 4 candidates, 3 window scales, the depth step,
//!   24 alignment rounds and 2 fine passes of 3 hypotheses); the planted squares are not the
//!   ape's silhouette, so the alignment's path, not its cost per round, is
//!   unlike a real frame's.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod bench_weights;

use std::hint::black_box;

use bb8_candle::nets::WindowNetConfig;
use bb8_candle::preprocess::{resize_to_tensor, window_to_planes};
use bb8_candle::verify::{Verifier, FEATURE_COUNT, NET_LOGIT_INDEX};
use bb8_candle::weights::{
    build_net, with_net, write_with_metadata, InputSpec, NetConfig, StoreDtype, WindowColour,
};
use bb8_candle::{Bb8, EstimateOptions, ImageRgb8, RefineKind};
use bb8_core::nalgebra::Point2;
use bb8_core::nalgebra::{Rotation3, Vector3};
use bb8_core::resample::{resample_rgb8, ResampleSpec};
use bb8_core::window::{window_for_box, Window};
use bb8_core::{project_points, Bbox3, Box2, ObjToCam};
use bench_weights::{frame, frame_copies, lmo_k, write_set, FRAME_WH, LMO_IDS};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};

/// Runs for the per-stage medians printed before each bench.
const STAGE_RUNS: usize = 20;

fn median(v: impl Iterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = v.collect();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median per-stage times of `estimate` \[ms\], summed over the objects
/// (shared stages counted once).
fn print_stage_medians(net: &Bb8, img: &ImageRgb8<'_>, what: &str) {
    let k = lmo_k();
    let runs: Vec<Vec<bb8_candle::StageTimings>> = (0..STAGE_RUNS)
        .map(|_| {
            let e = net.estimate(img, &k, &EstimateOptions::default()).unwrap();
            e.iter().map(|e| e.timings).collect()
        })
        .collect();
    let per = |f: fn(&bb8_candle::StageTimings) -> f64, shared: bool| {
        1e3 * median(runs.iter().map(|r| {
            if shared {
                f(&r[0])
            } else {
                r.iter().map(f).sum()
            }
        }))
    };
    eprintln!(
        "{what} stage medians [ms]: resize {:.2} coarse {:.2} fine {:.2} classifier {:.2} corners {:.2} pnp {:.3}",
        per(|t| t.resize_s, true),
        per(|t| t.coarse_s, true),
        per(|t| t.fine_s, false),
        per(|t| t.classifier_s, false),
        per(|t| t.corners_s, false),
        per(|t| t.pnp_s, false),
    );
}

fn threads() -> String {
    format!("t{}", candle_core::utils::get_num_threads())
}

fn bench_pipeline(c: &mut Criterion) {
    let (w, h) = FRAME_WH;
    let k = lmo_k();
    let t = threads();
    let mut g = c.benchmark_group("pipeline");

    let (path, meta) = write_set("pipeline_ape.safetensors", &[1], true, true, &[]);
    let ape = Bb8::from_file(&path).unwrap();
    let rgb = frame(1);
    let img = ImageRgb8::new(&rgb, w, h).unwrap();
    let est = ape.estimate(&img, &k, &EstimateOptions::default()).unwrap();
    assert_eq!(est.len(), 1, "the planted set must find the ape");
    eprintln!(
        "single object: box {:.0}x{:.0} px",
        est[0].box_px.width(),
        est[0].box_px.height()
    );
    print_stage_medians(&ape, &img, "single object");
    g.bench_function(BenchmarkId::new("single_object_640x480", &t), |b| {
        b.iter(|| black_box(ape.estimate(&img, &k, &EstimateOptions::default()).unwrap()))
    });
    // The resampling stages alone: the frame to the segmentation input, and
    // one pose window (an 80 px box: a 112 px square into 64 px).
    let [sw, sh] = meta.input.seg_input_wh;
    let seg_spec = ResampleSpec::whole_image(w, h, sw, sh);
    let mut seg_rgb = vec![0u8; sw * sh * 3];
    g.bench_function(BenchmarkId::new("resize_640x480_to_512x384", &t), |b| {
        b.iter(|| resample_rgb8(&rgb, w, h, &seg_spec, black_box(&mut seg_rgb)).unwrap())
    });
    g.bench_function(
        BenchmarkId::new("resize_to_tensor_640x480_to_512x384", &t),
        |b| b.iter(|| black_box(resize_to_tensor(&img, sw, sh, &meta.input).unwrap())),
    );
    let s = meta.window_rule.size_px;
    let win = Window::centered(&Point2::new(320.0, 240.0), 112.0, s).unwrap();
    let mut win_rgb = vec![0u8; s * s * 3];
    g.bench_function(BenchmarkId::new("window_112px_to_64x64", &t), |b| {
        b.iter(|| {
            resample_rgb8(
                &rgb,
                w,
                h,
                &win.resample_spec(false),
                black_box(&mut win_rgb),
            )
            .unwrap()
        })
    });
    // That window into the corner net's input planes, as it is and with grey world.
    for colour in [WindowColour::AsIs, WindowColour::GreyWorld] {
        let spec = InputSpec {
            window_colour: colour,
            ..meta.input
        };
        let id = format!("window_to_planes_64x64_{colour:?}").to_lowercase();
        g.bench_function(BenchmarkId::new(id, &t), |b| {
            b.iter(|| black_box(window_to_planes(&win_rgb, s, &spec).unwrap()))
        });
    }

    // The ape about 800 mm away, tilted, in its 64 px window.
    let pose = ObjToCam::new(
        Rotation3::from_euler_angles(0.4, -0.3, 0.2),
        Vector3::new(-7.0, -3.0, 800.0),
    );
    let o = &meta.objects[0];
    let bbox = Bbox3::from_extents(o.bbox_min_mm, o.bbox_size_mm).unwrap();
    let uv = project_points(&bbox.corners(), &pose, &k).unwrap();
    let window = window_for_box(
        &Box2::from_points(&uv).unwrap(),
        meta.window_rule.margin,
        meta.window_rule.size_px,
    )
    .unwrap();
    for (name, kind) in [("mask", RefineKind::Mask), ("color", RefineKind::Color)] {
        let runs: Vec<_> = (0..STAGE_RUNS)
            .map(|_| {
                ape.refine(&img, &k, 1, &window, &pose, kind, 1)
                    .unwrap()
                    .timings[0]
            })
            .collect();
        eprintln!(
            "refine {name} medians [ms]: render+input {:.3}, net {:.3}, update {:.3}",
            1e3 * median(runs.iter().map(|r| r.render_s)),
            1e3 * median(runs.iter().map(|r| r.net_s)),
            1e3 * median(runs.iter().map(|r| r.update_s)),
        );
        g.bench_function(
            BenchmarkId::new(format!("refine_iteration_{name}"), &t),
            |b| b.iter(|| black_box(ape.refine(&img, &k, 1, &window, &pose, kind, 1).unwrap())),
        );
    }

    let (path8, _) = write_set("pipeline_lmo8.safetensors", &LMO_IDS, false, true, &[]);
    let lmo = Bb8::from_file(&path8).unwrap();
    let rgb8 = frame(LMO_IDS.len());
    let img8 = ImageRgb8::new(&rgb8, w, h).unwrap();
    let est8 = lmo
        .estimate(&img8, &k, &EstimateOptions::default())
        .unwrap();
    assert_eq!(
        est8.len(),
        LMO_IDS.len(),
        "the planted set must find all 8 objects"
    );
    print_stage_medians(&lmo, &img8, "8 objects");
    g.bench_function(BenchmarkId::new("lmo8_640x480", &t), |b| {
        b.iter(|| {
            black_box(
                lmo.estimate(&img8, &k, &EstimateOptions::default())
                    .unwrap(),
            )
        })
    });

    // The ape set with a verifier (its coefficients do not change the work),
    // without the verifier's net.
    let mut vmeta = ape.meta().clone();
    let mut v8 = Verifier::new([1.0; FEATURE_COUNT], 0.0, Default::default());
    v8.features.truncate(NET_LOGIT_INDEX);
    v8.weights.truncate(NET_LOGIT_INDEX);
    vmeta.verifier = Some(v8);
    let vpath = path.with_file_name("pipeline_ape_verifier.safetensors");
    write_with_metadata(&std::fs::read(&path).unwrap(), &vmeta, &vpath).unwrap();
    let ape_v = Bb8::from_file(&vpath).unwrap();
    let rgb4 = frame_copies(4);
    let img4 = ImageRgb8::new(&rgb4, w, h).unwrap();
    let four = EstimateOptions {
        candidates: 4,
        ..EstimateOptions::default()
    };
    let cands = ape_v.candidate_poses(&img4, &k, &four).unwrap();
    assert_eq!(cands.len(), 4, "the frame must give 4 posed candidates");
    g.bench_function(
        BenchmarkId::new("single_object_4_candidates_640x480", &t),
        |b| b.iter(|| black_box(ape_v.estimate(&img4, &k, &four).unwrap())),
    );
    // The same with the verifier's net (random weights) and a verifier over
    // its logit: one more small net per posed candidate.
    let mut nmeta = vmeta.clone();
    let ncfg = NetConfig::Window(WindowNetConfig::verifier_tiny());
    nmeta.nets.insert("verifier_net".into(), ncfg.clone());
    nmeta.verifier = Some(Verifier::new([1.0; FEATURE_COUNT], 0.0, Default::default()));
    let nvars = candle_nn::VarMap::new();
    build_net(&nvars, &ncfg).unwrap();
    let nbytes = with_net(
        &std::fs::read(&vpath).unwrap(),
        &nmeta,
        "verifier_net",
        &nvars,
        StoreDtype::F16,
    )
    .unwrap();
    let ape_n = Bb8::from_bytes(&nbytes).unwrap();
    g.bench_function(
        BenchmarkId::new("single_object_4_candidates_verifier_net_640x480", &t),
        |b| b.iter(|| black_box(ape_n.estimate(&img4, &k, &four).unwrap())),
    );
    let recommended = EstimateOptions {
        candidates: ape_v.recommended_candidates(),
        box_depth: ape_v.recommended_box_depth(),
        range_choice: ape_v.recommended_range_choice(),
        window_scales: ape_v.recommended_window_scales(),
        align_rounds: ape_v.recommended_align_rounds(),
        aligned_hypotheses: ape_v.recommended_aligned_hypotheses(),
        fine_align_passes: ape_v.recommended_fine_align_passes(),
        ..EstimateOptions::default()
    };
    assert_eq!(recommended.aligned_hypotheses, 3);
    let e = ape_v.estimate(&img4, &k, &recommended).unwrap();
    assert_eq!(e.len(), 1, "the recommended options must pose the ape");
    eprintln!(
        "recommended options: pnp stage (depth step, 3 alignments) {:.2} ms",
        e[0].timings.pnp_s * 1e3
    );
    g.bench_function(
        BenchmarkId::new("single_object_recommended_640x480", &t),
        |b| b.iter(|| black_box(ape_v.estimate(&img4, &k, &recommended).unwrap())),
    );
    g.finish();
}

criterion_group! {
    name = pipeline;
    config = Criterion::default().sample_size(30).noise_threshold(0.03);
    targets = bench_pipeline
}
criterion_main!(pipeline);
