//! The pipeline end to end on the tiny fixture weights (random nets): it
//! runs, is deterministic, respects the options, and rejects bad input.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::PathBuf;

use bb8_candle::bb8_core::nalgebra::{Point2, Rotation3, Vector3};
use bb8_candle::bb8_core::window::Window;
use bb8_candle::bb8_core::{Box2, Intrinsics, ObjToCam};
use bb8_candle::refine::MAX_REFINE_ITERATIONS;
use bb8_candle::{Bb8, EstimateOptions, ImageRgb8, RefineKind};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../weights_format/fixtures")
        .join(name)
}

fn bb8() -> Bb8 {
    Bb8::from_file(&fixture("valid.safetensors")).unwrap()
}

fn known_box() -> BTreeMap<u32, Box2> {
    [(
        7,
        Box2 {
            u_min: 300.0,
            v_min: 200.0,
            u_max: 360.0,
            v_max: 270.0,
        },
    )]
    .into()
}

/// [`known_box`] moved by `(du, dv)` px.
fn known_box_moved(du: f64, dv: f64) -> BTreeMap<u32, Box2> {
    let b = known_box()[&7];
    [(
        7,
        Box2 {
            u_min: b.u_min + du,
            v_min: b.v_min + dv,
            u_max: b.u_max + du,
            v_max: b.v_max + dv,
        },
    )]
    .into()
}

fn image() -> Vec<u8> {
    (0..640 * 480 * 3u64)
        .map(|i| ((i * 7919) % 251) as u8)
        .collect()
}

/// The candidate the verifier `v` finds most probable, the larger component
/// on a tie (as the pipeline picks).
fn most_probable<'a>(
    v: &bb8_candle::verify::Verifier,
    cands: &'a [bb8_candle::pipeline::CandidatePose],
) -> &'a bb8_candle::pipeline::CandidatePose {
    cands
        .iter()
        .max_by(|a, b| {
            v.probability(&a.features)
                .total_cmp(&v.probability(&b.features))
                .then(b.rank.cmp(&a.rank))
        })
        .unwrap()
}

fn k() -> Intrinsics {
    Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899).unwrap()
}

#[test]
fn known_box_gives_a_deterministic_estimate_or_none() {
    let net = bb8();
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let mut boxes = BTreeMap::new();
    boxes.insert(
        7,
        Box2 {
            u_min: 300.0,
            v_min: 200.0,
            u_max: 360.0,
            v_max: 270.0,
        },
    );
    let opts = EstimateOptions {
        objects: None,
        known_boxes: Some(boxes),
        ..Default::default()
    };
    let a = net.estimate(&img, &k(), &opts).unwrap();
    let b = net.estimate(&img, &k(), &opts).unwrap();
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.pose, y.pose);
        assert!(x.pose.is_finite());
        assert_eq!(x.obj_id, 7);
        // A symmetric object with a classifier gets a range.
        assert!(x.range.is_some());
    }
}

#[test]
fn segmentation_path_runs() {
    let net = bb8();
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let est = net
        .estimate(&img, &k(), &EstimateOptions::default())
        .unwrap();
    for e in &est {
        assert!(e.pose.is_finite() && (0.0..=1.0).contains(&e.score));
        assert!(e.timings.total_s() > 0.0);
    }
}

#[test]
fn bad_input_is_an_error() {
    let net = bb8();
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let bad_k = Intrinsics {
        fx: -1.0,
        fy: 500.0,
        cx: 320.0,
        cy: 240.0,
    };
    assert!(net
        .estimate(&img, &bad_k, &EstimateOptions::default())
        .is_err());
    let opts = EstimateOptions {
        objects: Some(vec![99]),
        known_boxes: None,
        ..Default::default()
    };
    let err = net.estimate(&img, &k(), &opts).unwrap_err();
    assert!(err.to_string().contains("99"), "{err}");
    assert!(ImageRgb8::new(&rgb[..100], 640, 480).is_err());
}

#[test]
fn refinement_runs_each_kind_and_is_deterministic() {
    let net = bb8();
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let plain = EstimateOptions {
        known_boxes: Some(known_box()),
        ..Default::default()
    };
    let base = net.estimate(&img, &k(), &plain).unwrap();
    // The fixture's random corner net still gives a pose for this box.
    assert_eq!(base.len(), 1);
    for kind in [RefineKind::Mask, RefineKind::Color] {
        assert!(net.can_refine(7, kind));
        let opts = EstimateOptions {
            refine_iterations: 2,
            refine_kind: kind,
            ..plain.clone()
        };
        let a = net.estimate(&img, &k(), &opts).unwrap();
        let b = net.estimate(&img, &k(), &opts).unwrap();
        assert_eq!(a.len(), base.len());
        for ((x, y), z) in a.iter().zip(&b).zip(&base) {
            assert_eq!(x.pose, y.pose);
            assert!(x.pose.is_finite());
            let t = &x.timings;
            assert!((1..=2).contains(&t.refine_iterations), "{kind:?}: {t:?}");
            assert!(x.refine_updates <= t.refine_iterations);
            assert!(t.refine[0].render_s > 0.0 && t.refine[0].net_s > 0.0);
            assert!(t.refine[2..].iter().all(|r| r.total_s() == 0.0));
            // Random refiner weights move the corners: an applied update changes the pose.
            if x.refine_updates > 0 {
                assert_ne!(x.pose, z.pose, "{kind:?}");
                assert_ne!(x.corners_px, z.corners_px);
            } else {
                assert_eq!(x.pose, z.pose);
            }
        }
    }
}

#[test]
fn refinement_without_a_mesh_or_beyond_the_limit_is_an_error() {
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let old = Bb8::from_file(&fixture("valid_v1_0_no_mesh.safetensors")).unwrap();
    assert!(!old.can_refine(7, RefineKind::Mask));
    // Without refinement the old file works as before.
    let plain = EstimateOptions {
        known_boxes: Some(known_box()),
        ..Default::default()
    };
    assert!(old.estimate(&img, &k(), &plain).is_ok());
    let opts = EstimateOptions {
        refine_iterations: 1,
        ..plain.clone()
    };
    let err = old.estimate(&img, &k(), &opts).unwrap_err().to_string();
    assert!(err.contains("no mesh for object 7"), "{err}");
    let too_many = EstimateOptions {
        refine_iterations: MAX_REFINE_ITERATIONS + 1,
        ..plain
    };
    let err = bb8()
        .estimate(&img, &k(), &too_many)
        .unwrap_err()
        .to_string();
    assert!(err.contains("at most"), "{err}");
}

#[test]
fn the_depth_step_needs_a_mesh_and_is_recommended_only_with_one() {
    use bb8_candle::bb8_core::box_depth::BoxDepth;
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let old = Bb8::from_file(&fixture("valid_v1_0_no_mesh.safetensors")).unwrap();
    assert_eq!(old.recommended_box_depth(), BoxDepth::Off);
    assert_eq!(bb8().recommended_box_depth(), BoxDepth::Cover);
    let opts = EstimateOptions {
        known_boxes: Some(known_box()),
        box_depth: BoxDepth::Cover,
        ..Default::default()
    };
    let err = old.estimate(&img, &k(), &opts).unwrap_err().to_string();
    assert!(
        err.contains("no mesh for object 7") && err.contains("the box depth step"),
        "{err}"
    );
    // With its mesh, the step keeps each estimate's rotation and moves it
    // only nearer, along its line of sight.
    let off = EstimateOptions {
        box_depth: BoxDepth::Off,
        ..opts.clone()
    };
    let (a, b) = (
        bb8().estimate(&img, &k(), &off).unwrap(),
        bb8().estimate(&img, &k(), &opts).unwrap(),
    );
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.pose.cam_r_obj, y.pose.cam_r_obj);
        let s = x.pose.cam_t_obj.z / y.pose.cam_t_obj.z;
        assert!(s >= 1.0);
        assert!((x.pose.cam_t_obj - y.pose.cam_t_obj * s).norm() < 1e-9 * x.pose.cam_t_obj.z);
    }
}

/// The fixture box (20 × 40 × 10 mm) 400 mm in front of the camera, its
/// −z face towards it, centred in a 16 px window: the mask channel must be
/// +1 on the near face's projection and −1 around it, and the colour
/// channels must show the mesh's colours on black.
#[test]
fn the_refiner_sees_the_mesh_rendered_at_the_pose() {
    let net = bb8();
    let k = k();
    let pose = ObjToCam::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 400.0));
    let center = Point2::new(k.cx, k.cy);
    // 80 image px across 16 window px: 5 image px per window px.
    let window = Window::centered(&center, 80.0, 16).unwrap();
    let win_rgb = vec![128u8; 16 * 16 * 3];
    let x = net
        .refiner_input(7, RefineKind::Mask, &win_rgb, &window, &k, &pose)
        .unwrap();
    assert_eq!(x.dims(), &[1, 4, 16, 16]);
    let v = x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let mask = &v[3 * 256..];
    assert!(mask.iter().all(|&m| m == 1.0 || m == -1.0));
    // Near face at z = 395 mm: 20 × 40 mm → 5.80 × 11.62 window px.
    let (w_px, h_px) = (20.0 * k.fx / 395.0 / 5.0, 40.0 * k.fy / 395.0 / 5.0);
    let inside = mask.iter().filter(|&&m| m > 0.0).count() as f64;
    assert!(
        (inside - w_px * h_px).abs() < 0.25 * w_px * h_px,
        "{inside} vs {}",
        w_px * h_px
    );
    // Symmetric about the window centre (7.5, 7.5) within a pixel.
    let mean_u = (0..256)
        .filter(|i| mask[*i] > 0.0)
        .map(|i| (i % 16) as f64)
        .sum::<f64>()
        / inside;
    let mean_v = (0..256)
        .filter(|i| mask[*i] > 0.0)
        .map(|i| (i / 16) as f64)
        .sum::<f64>()
        / inside;
    assert!(
        (mean_u - 7.5).abs() < 1.0 && (mean_v - 7.5).abs() < 1.0,
        "{mean_u} {mean_v}"
    );
    // The window channels are the given pixels, normalised.
    assert!(v[..3 * 256]
        .iter()
        .all(|&p| (p - (128.0 / 255.0 - 0.5) / 0.25).abs() < 1e-6));
    let c = net
        .refiner_input(7, RefineKind::Color, &win_rgb, &window, &k, &pose)
        .unwrap();
    assert_eq!(c.dims(), &[1, 6, 16, 16]);
    let cv = c.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let black = -0.5 / 0.25;
    for i in 0..256 {
        let lit = (0..3).any(|ch| cv[(3 + ch) * 256 + i] != black);
        assert_eq!(lit, mask[i] > 0.0, "pixel {i}");
    }
    // Refining from that pose runs through the public API too.
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let r = net
        .refine(&img, &k, 7, &window, &pose, RefineKind::Mask, 1)
        .unwrap();
    assert_eq!(r.iterations, 1);
    assert!(r.pose.is_finite());
}

/// The corner net runs once on the windows of all objects: each object's
/// pose is the one it gets alone (a two-object set, one of them symmetric).
#[test]
fn objects_estimated_together_match_each_alone() {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden/weights.safetensors");
    let net = Bb8::from_file(&p).unwrap();
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let b = |u: f64, v: f64| Box2 {
        u_min: u,
        v_min: v,
        u_max: u + 70.0,
        v_max: v + 50.0,
    };
    let boxes: BTreeMap<u32, Box2> = [(1, b(200.0, 150.0)), (10, b(380.0, 260.0))].into();
    let both = EstimateOptions {
        known_boxes: Some(boxes.clone()),
        ..Default::default()
    };
    let all = net.estimate(&img, &k(), &both).unwrap();
    let mut found = 0;
    for id in [1, 10] {
        let alone = EstimateOptions {
            objects: Some(vec![id]),
            ..both.clone()
        };
        let one = net.estimate(&img, &k(), &alone).unwrap();
        let joint: Vec<_> = all.iter().filter(|e| e.obj_id == id).collect();
        assert_eq!(one.len(), joint.len(), "object {id}");
        for (a, j) in one.iter().zip(joint) {
            found += 1;
            assert_eq!(a.range, j.range);
            for (p, q) in a.corners_px.iter().zip(&j.corners_px) {
                assert!((p - q).norm() < 1e-3, "object {id}: {p} vs {q}");
            }
        }
    }
    assert!(found >= 1, "no pose at all: the test would check nothing");
}

#[test]
fn candidate_counts_outside_the_range_or_without_a_verifier_are_errors() {
    let net = bb8();
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    for n in [0, bb8_candle::pipeline::MAX_CANDIDATES + 1] {
        let opts = EstimateOptions {
            candidates: n,
            ..Default::default()
        };
        let err = net.estimate(&img, &k(), &opts).unwrap_err().to_string();
        assert!(err.contains("candidate locations"), "{err}");
    }
    assert!(net.verifier().is_none());
    assert_eq!(net.recommended_candidates(), 1);
    let opts = EstimateOptions {
        candidates: 3,
        ..Default::default()
    };
    let err = net.estimate(&img, &k(), &opts).unwrap_err().to_string();
    assert!(err.contains("fit-verifier"), "{err}");
    // Known boxes need no verifier: there is one candidate per object.
    let known = EstimateOptions {
        known_boxes: Some(known_box()),
        candidates: 3,
        ..Default::default()
    };
    let est = net.estimate(&img, &k(), &known).unwrap();
    assert!(est
        .iter()
        .all(|e| e.candidate == 0 && e.verification.is_none()));
}

#[test]
fn the_verifier_keeps_the_most_probable_candidate() {
    let plain = bb8();
    let net = Bb8::from_file(&fixture("valid_verifier.safetensors")).unwrap();
    let v = net.verifier().unwrap().clone();
    assert_eq!(
        net.recommended_candidates(),
        bb8_candle::pipeline::RECOMMENDED_CANDIDATES
    );
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    // One candidate: the paper's pipeline, whatever the file holds.
    let one = net
        .estimate(&img, &k(), &EstimateOptions::default())
        .unwrap();
    let one_plain = plain
        .estimate(&img, &k(), &EstimateOptions::default())
        .unwrap();
    assert_eq!(one.len(), one_plain.len());
    for (a, b) in one.iter().zip(&one_plain) {
        assert_eq!((a.pose, a.candidate, a.verification), (b.pose, 0, None));
    }
    let opts = EstimateOptions {
        candidates: 4,
        ..Default::default()
    };
    let cands = net.candidate_poses(&img, &k(), &opts).unwrap();
    assert!(
        cands.len() > 1,
        "the fixture's random nets should give several candidates"
    );
    let mut ranks: Vec<usize> = cands.iter().map(|c| c.rank).collect();
    ranks.dedup();
    assert_eq!(ranks.len(), cands.len(), "one candidate per component");
    assert!(ranks.iter().all(|&r| r < 4));
    let best = most_probable(&v, &cands);
    let est = net.estimate(&img, &k(), &opts).unwrap();
    assert_eq!(est.len(), 1);
    let e = &est[0];
    assert_eq!(
        (e.candidate, e.center_px, e.pose),
        (best.rank, best.center_px, best.pose)
    );
    let p = e.verification.unwrap();
    assert!((f64::from(p) - v.probability(&best.features)).abs() < 1e-6);
    for c in &cands {
        let f = c.features;
        assert!((0.0..=1.0).contains(&f.coverage) && (0.0..=1.0).contains(&f.seg_score));
        assert!(f.color_agreement.abs() <= 1.0 && f.gray_agreement.abs() <= 1.0);
        assert!(f.reprojection_rmse_win_px >= 0.0);
    }
    assert!(e.timings.verify_s > 0.0);
    // Deterministic (timings aside).
    let again = net.estimate(&img, &k(), &opts).unwrap();
    let key = |e: &bb8_candle::Estimate| (e.pose, e.candidate, e.verification, e.center_px);
    assert_eq!(
        again.iter().map(key).collect::<Vec<_>>(),
        est.iter().map(key).collect::<Vec<_>>()
    );
}

/// The verifier's range choice poses a symmetric object's window and its
/// mirror image and keeps the pose the candidate verifier finds more
/// probable: never less probable than the classifier's pick, the same pose
/// when both pick the same range. It needs the verifier (which needs the
/// meshes).
#[test]
fn the_verifier_range_choice_keeps_the_more_probable_mirroring() {
    use bb8_candle::bb8_core::symmetry::PoseRange;
    use bb8_candle::range_choice::RangeChoice;
    let net = Bb8::from_file(&fixture("valid_verifier.safetensors")).unwrap();
    let v = net.verifier().unwrap().clone();
    assert_eq!(net.recommended_range_choice(), RangeChoice::Verifier);
    assert_eq!(bb8().recommended_range_choice(), RangeChoice::Classifier);
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let mut compared = 0;
    for (du, dv) in [(0.0, 0.0), (-150.0, -90.0), (120.0, 60.0), (-40.0, 150.0)] {
        let boxes = known_box_moved(du, dv);
        let cls = EstimateOptions {
            known_boxes: Some(boxes),
            ..Default::default()
        };
        let ver = EstimateOptions {
            range_choice: RangeChoice::Verifier,
            ..cls.clone()
        };
        let (c, w) = (
            net.candidate_poses(&img, &k(), &cls).unwrap(),
            net.candidate_poses(&img, &k(), &ver).unwrap(),
        );
        let e = net.estimate(&img, &k(), &ver).unwrap();
        assert_eq!(w.len(), e.len());
        for (w, e) in w.iter().zip(&e) {
            assert_eq!(w.pose, e.pose);
            assert!(matches!(e.range, Some(PoseRange::R1 | PoseRange::R2)));
            // The classifier does not run for a two-range object.
            assert_eq!(e.timings.classifier_s, 0.0);
        }
        let (Some(c), Some(w), Some(ce)) = (
            c.first(),
            w.first(),
            net.estimate(&img, &k(), &cls).unwrap().first().cloned(),
        ) else {
            continue;
        };
        compared += 1;
        assert!(v.probability(&w.features) >= v.probability(&c.features));
        if e[0].range == ce.range {
            assert_eq!(w.pose, c.pose);
        }
    }
    assert!(
        compared >= 1,
        "no pose at all: the test would check nothing"
    );
    let ver = EstimateOptions {
        known_boxes: Some(known_box()),
        range_choice: RangeChoice::Verifier,
        ..Default::default()
    };
    let err = bb8().estimate(&img, &k(), &ver).unwrap_err().to_string();
    assert!(err.contains("no candidate verifier"), "{err}");
}

/// Several window scales: each window is posed and the verifier keeps the
/// most probable, never less probable than the paper's window alone; `[1]`
/// is the default; bad lists and a set without a verifier are errors.
#[test]
fn window_scales_keep_the_most_probable_window() {
    use bb8_candle::pipeline::MAX_WINDOW_SCALES;
    let net = Bb8::from_file(&fixture("valid_verifier.safetensors")).unwrap();
    let v = net.verifier().unwrap().clone();
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let mut better = 0;
    for (du, dv) in [
        (0.0, 0.0),
        (-150.0, -90.0),
        (120.0, 60.0),
        (-40.0, 150.0),
        (60.0, -120.0),
    ] {
        let one = EstimateOptions {
            known_boxes: Some(known_box_moved(du, dv)),
            ..Default::default()
        };
        assert_eq!(one.window_scales, vec![1.0]);
        let three = EstimateOptions {
            window_scales: vec![0.9, 1.0, 1.1],
            ..one.clone()
        };
        let (a, b) = (
            net.candidate_poses(&img, &k(), &one).unwrap(),
            net.candidate_poses(&img, &k(), &three).unwrap(),
        );
        let (Some(a), Some(b)) = (a.first(), b.first()) else {
            continue;
        };
        let (pa, pb) = (v.probability(&a.features), v.probability(&b.features));
        assert!(pb >= pa);
        better += usize::from(pb > pa);
        let e = net.estimate(&img, &k(), &three).unwrap();
        assert_eq!(e[0].pose, b.pose);
    }
    assert!(
        better >= 1,
        "no window scale ever won: the test checks little"
    );
    let one = EstimateOptions {
        known_boxes: Some(known_box()),
        ..Default::default()
    };
    let three = EstimateOptions {
        window_scales: vec![0.9, 1.0, 1.1],
        ..one.clone()
    };
    for (scales, needle) in [
        (vec![], "0 window scales asked"),
        (
            vec![1.0; MAX_WINDOW_SCALES + 1],
            "window scales asked; 1 to",
        ),
        (vec![1.0, 0.3], "window scale 0.3 is outside"),
        (vec![f64::NAN], "window scale NaN is outside"),
    ] {
        let o = EstimateOptions {
            window_scales: scales,
            ..one.clone()
        };
        let err = net.estimate(&img, &k(), &o).unwrap_err().to_string();
        assert!(err.contains(needle), "{err}");
    }
    let err = bb8().estimate(&img, &k(), &three).unwrap_err().to_string();
    assert!(err.contains("several window scales asked"), "{err}");
}

/// A re-centring pass poses the chosen candidate again about its pose's
/// silhouette box: with the verifier the result is never less probable than
/// the first pass (and is the first pass's pose when not more probable);
/// without it the new pose replaces the old one. Zero passes is the default;
/// too many passes and a set without the meshes are errors.
#[test]
fn recentring_keeps_the_more_probable_pose() {
    use bb8_candle::bb8_core::box_depth::silhouette_box_px;
    use bb8_candle::pipeline::MAX_RECENTRE_PASSES;
    assert_eq!(EstimateOptions::default().recentre_passes, 0);
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let net = Bb8::from_file(&fixture("valid_verifier.safetensors")).unwrap();
    let first = EstimateOptions {
        candidates: 4,
        ..Default::default()
    };
    let again = EstimateOptions {
        recentre_passes: 1,
        ..first.clone()
    };
    let (a, b) = (
        net.estimate(&img, &k(), &first).unwrap(),
        net.estimate(&img, &k(), &again).unwrap(),
    );
    assert_eq!(a.len(), b.len());
    assert!(!a.is_empty(), "no estimate: the test would check nothing");
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(
            (x.obj_id, x.candidate, x.box_px),
            (y.obj_id, y.candidate, y.box_px)
        );
        let (px, py) = (x.verification.unwrap(), y.verification.unwrap());
        assert!(py >= px, "{py} < {px}");
        if py == px {
            assert_eq!((x.pose, x.center_px), (y.pose, y.center_px));
        } else {
            let mesh = &net.meshes()[&x.obj_id];
            let s = silhouette_box_px(mesh.positions_mm(), &x.pose, &k()).unwrap();
            assert_eq!(y.center_px, s.center());
        }
        assert!(y.timings.corners_s > 0.0);
    }
    // Without a verifier: the new pose, centred on the old pose's silhouette.
    let plain = bb8();
    let boxes = EstimateOptions {
        known_boxes: Some(known_box()),
        ..Default::default()
    };
    let boxes_again = EstimateOptions {
        recentre_passes: 1,
        ..boxes.clone()
    };
    let (a, b) = (
        plain.estimate(&img, &k(), &boxes).unwrap(),
        plain.estimate(&img, &k(), &boxes_again).unwrap(),
    );
    assert_eq!(a.len(), 1, "the fixture's known box should give a pose");
    let mesh = &plain.meshes()[&7];
    let s = silhouette_box_px(mesh.positions_mm(), &a[0].pose, &k()).unwrap();
    let y = &b[0];
    assert_eq!(y.center_px, s.center());
    assert_eq!(y.box_px, a[0].box_px);
    assert_ne!(y.pose, a[0].pose);
    let poses = |e: &[bb8_candle::Estimate]| e.iter().map(|e| e.pose).collect::<Vec<_>>();
    assert_eq!(
        poses(&plain.estimate(&img, &k(), &boxes_again).unwrap()),
        poses(&b),
        "re-centring is deterministic"
    );
    let too_many = EstimateOptions {
        recentre_passes: MAX_RECENTRE_PASSES + 1,
        ..boxes.clone()
    };
    let err = plain
        .estimate(&img, &k(), &too_many)
        .unwrap_err()
        .to_string();
    assert!(err.contains("re-centring passes asked; at most"), "{err}");
    let old = Bb8::from_file(&fixture("valid_v1_0_no_mesh.safetensors")).unwrap();
    let err = old
        .estimate(&img, &k(), &boxes_again)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("no mesh for object 7") && err.contains("re-centring"),
        "{err}"
    );
}

/// Contour alignment is the last step: it moves the pose the other stages
/// gave (same location, corners and candidate) to one whose outline the
/// image's edges support better, deterministically; 0 rounds is the
/// library's default, and the recommendation for a set without meshes; too
/// many rounds and a set without the meshes are errors.
#[test]
fn contour_alignment_moves_only_the_pose() {
    use bb8_candle::align::{align_contour, AlignGradient, AlignScratch, MAX_ALIGN_ROUNDS};
    assert_eq!(EstimateOptions::default().align_rounds, 0);
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let net = bb8();
    let boxes = EstimateOptions {
        known_boxes: Some(known_box()),
        ..Default::default()
    };
    let aligned = EstimateOptions {
        align_rounds: 8,
        ..boxes.clone()
    };
    let (a, b) = (
        net.estimate(&img, &k(), &boxes).unwrap(),
        net.estimate(&img, &k(), &aligned).unwrap(),
    );
    assert_eq!(a.len(), 1, "the fixture's known box should give a pose");
    let (x, y) = (&a[0], &b[0]);
    assert_eq!(
        (x.obj_id, x.candidate, x.box_px, x.center_px, x.corners_px),
        (y.obj_id, y.candidate, y.box_px, y.center_px, y.corners_px)
    );
    // The pipeline's step is `align_contour` on the unaligned pose.
    let mesh = &net.meshes()[&7];
    let direct = align_contour(
        mesh,
        &x.pose,
        &k(),
        &img,
        8,
        AlignGradient::default(),
        &mut AlignScratch::default(),
    )
    .unwrap()
    .expect("the fixture's pose has an outline in the image");
    assert_eq!(y.pose, direct.pose);
    assert!(direct.support_after > direct.support_before);
    assert_ne!(
        y.pose, x.pose,
        "no change raised the support: the test checks little"
    );
    assert_eq!(
        net.estimate(&img, &k(), &aligned).unwrap()[0].pose,
        y.pose,
        "alignment is deterministic"
    );
    // The colour channels' gradient is the default; the grey levels' is
    // asked for, and goes through to the step.
    assert_eq!(
        EstimateOptions::default().align_gradient,
        AlignGradient::Colour
    );
    let grey = EstimateOptions {
        align_gradient: AlignGradient::Grey,
        ..aligned.clone()
    };
    let direct_grey = align_contour(
        mesh,
        &x.pose,
        &k(),
        &img,
        8,
        AlignGradient::Grey,
        &mut AlignScratch::default(),
    )
    .unwrap()
    .expect("the fixture's pose has an outline in the image");
    assert_eq!(
        net.estimate(&img, &k(), &grey).unwrap()[0].pose,
        direct_grey.pose
    );
    assert_ne!(
        direct_grey.pose, direct.pose,
        "the gradients should differ here"
    );
    let too_many = EstimateOptions {
        align_rounds: MAX_ALIGN_ROUNDS + 1,
        ..boxes.clone()
    };
    let err = net.estimate(&img, &k(), &too_many).unwrap_err().to_string();
    assert!(err.contains("alignment rounds asked; at most"), "{err}");
    let old = Bb8::from_file(&fixture("valid_v1_0_no_mesh.safetensors")).unwrap();
    let err = old.estimate(&img, &k(), &aligned).unwrap_err().to_string();
    assert!(
        err.contains("no mesh for object 7") && err.contains("contour alignment"),
        "{err}"
    );
    // Recommended only for a set with its meshes.
    assert_eq!(
        net.recommended_align_rounds(),
        bb8_candle::pipeline::RECOMMENDED_ALIGN_ROUNDS
    );
    assert_eq!(old.recommended_align_rounds(), 0);
}

/// The fine alignment passes run from the first pass's aligned pose, pass
/// `i` with `AlignPass::fine(i)`; none by default; they need the first
/// pass, and too many are an error.
#[test]
fn the_fine_alignment_passes_follow_the_first() {
    use bb8_candle::align::{
        align_contour, align_contour_pass, AlignGradient, AlignPass, AlignScratch,
        MAX_FINE_ALIGN_PASSES,
    };
    assert_eq!(EstimateOptions::default().fine_align_passes, 0);
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let net = bb8();
    let first = EstimateOptions {
        known_boxes: Some(known_box()),
        align_rounds: 8,
        ..Default::default()
    };
    let fine = EstimateOptions {
        fine_align_passes: 2,
        ..first.clone()
    };
    let (a, b) = (
        net.estimate(&img, &k(), &first).unwrap(),
        net.estimate(&img, &k(), &fine).unwrap(),
    );
    assert_eq!((a.len(), b.len()), (1, 1));
    assert_eq!(
        (a[0].obj_id, a[0].corners_px, a[0].box_px),
        (b[0].obj_id, b[0].corners_px, b[0].box_px)
    );
    let mesh = &net.meshes()[&7];
    let mut scratch = AlignScratch::default();
    let unaligned = net
        .estimate(
            &img,
            &k(),
            &EstimateOptions {
                align_rounds: 0,
                ..first.clone()
            },
        )
        .unwrap()[0]
        .pose;
    let once = align_contour(
        mesh,
        &unaligned,
        &k(),
        &img,
        8,
        AlignGradient::default(),
        &mut scratch,
    )
    .unwrap()
    .unwrap();
    assert_eq!(a[0].pose, once.pose);
    let mut pose = once.pose;
    for level in [1, 2] {
        pose = align_contour_pass(
            mesh,
            &pose,
            &k(),
            &img,
            &AlignPass::fine(level),
            AlignGradient::default(),
            &mut scratch,
        )
        .unwrap()
        .unwrap()
        .pose;
    }
    assert_eq!(b[0].pose, pose);
    assert_ne!(b[0].pose, a[0].pose, "the fine pass moved nothing here");
    let without = EstimateOptions {
        align_rounds: 0,
        ..fine.clone()
    };
    let err = net.estimate(&img, &k(), &without).unwrap_err().to_string();
    assert!(
        err.contains("2 fine alignment passes asked without alignment rounds"),
        "{err}"
    );
    let too_many = EstimateOptions {
        fine_align_passes: MAX_FINE_ALIGN_PASSES + 1,
        ..first
    };
    let err = net.estimate(&img, &k(), &too_many).unwrap_err().to_string();
    assert!(
        err.contains("fine alignment passes asked; at most"),
        "{err}"
    );
    // Recommended only for a set with its meshes.
    assert_eq!(
        net.recommended_fine_align_passes(),
        bb8_candle::pipeline::RECOMMENDED_FINE_ALIGN_PASSES
    );
    let old = Bb8::from_file(&fixture("valid_v1_0_no_mesh.safetensors")).unwrap();
    assert_eq!(old.recommended_fine_align_passes(), 0);
}

/// Several aligned hypotheses: each window scale's pose is aligned and the
/// one whose aligned outline the image supports best is kept, which is
/// never less supported than the most probable one's alone; 1 is the
/// default and the recommendation without a verifier; 0, too many, and
/// several without alignment rounds are errors.
#[test]
fn aligned_hypotheses_keep_the_best_supported_outline() {
    use bb8_candle::align::{align_contour, AlignGradient, AlignScratch};
    use bb8_candle::pipeline::{MAX_ALIGNED_HYPOTHESES, RECOMMENDED_ALIGNED_HYPOTHESES};
    assert_eq!(EstimateOptions::default().aligned_hypotheses, 1);
    let net = Bb8::from_file(&fixture("valid_verifier.safetensors")).unwrap();
    let mesh = &net.meshes()[&7];
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let scales = [0.9, 1.0, 1.1];
    let mut changed = 0;
    for (du, dv) in [(0.0, 0.0), (-150.0, -90.0), (120.0, 60.0), (-40.0, 150.0)] {
        let one = EstimateOptions {
            known_boxes: Some(known_box_moved(du, dv)),
            window_scales: scales.to_vec(),
            align_rounds: 8,
            ..Default::default()
        };
        let three = EstimateOptions {
            aligned_hypotheses: 3,
            ..one.clone()
        };
        let (a, c) = (
            net.estimate(&img, &k(), &one).unwrap(),
            net.estimate(&img, &k(), &three).unwrap(),
        );
        let (Some(a), Some(c)) = (a.first(), c.first()) else {
            continue;
        };
        assert_eq!((a.center_px, a.box_px), (c.center_px, c.box_px));
        // Each scale's pose, aligned on its own.
        let aligned: Vec<_> = scales
            .iter()
            .filter_map(|&s| {
                let o = EstimateOptions {
                    window_scales: vec![s],
                    align_rounds: 0,
                    ..one.clone()
                };
                let e = net.estimate(&img, &k(), &o).unwrap();
                let pose = e.first()?.pose;
                align_contour(
                    mesh,
                    &pose,
                    &k(),
                    &img,
                    8,
                    AlignGradient::default(),
                    &mut AlignScratch::default(),
                )
                .unwrap()
            })
            .collect();
        let support_of = |pose: &ObjToCam| {
            aligned
                .iter()
                .find(|x| {
                    // The same pose up to rounding (`angle_to` is NaN
                    // for equal rotations).
                    (x.pose.cam_t_obj - pose.cam_t_obj).norm() < 1e-6
                        && (x.pose.cam_r_obj.matrix() - pose.cam_r_obj.matrix()).norm() < 1e-9
                })
                .map(|x| x.support_after)
        };
        let best = aligned
            .iter()
            .map(|x| x.support_after)
            .fold(f32::MIN, f32::max);
        let sc = support_of(&c.pose).expect("the kept pose is one scale's aligned pose");
        assert_eq!(sc, best, "the best supported aligned pose is kept");
        let sa = support_of(&a.pose).expect("the most probable scale's aligned pose");
        assert!(sc >= sa);
        changed += usize::from(c.pose != a.pose);
        assert_eq!(
            net.estimate(&img, &k(), &three).unwrap()[0].pose,
            c.pose,
            "deterministic"
        );
    }
    assert!(
        changed >= 1,
        "the most probable hypothesis always won: the test checks little"
    );
    let boxes = EstimateOptions {
        known_boxes: Some(known_box()),
        window_scales: scales.to_vec(),
        align_rounds: 8,
        ..Default::default()
    };
    for (n, rounds, needle) in [
        (0, 8, "0 aligned hypotheses asked; 1 to"),
        (
            MAX_ALIGNED_HYPOTHESES + 1,
            8,
            "aligned hypotheses asked; 1 to",
        ),
        (3, 0, "without alignment rounds"),
    ] {
        let o = EstimateOptions {
            aligned_hypotheses: n,
            align_rounds: rounds,
            ..boxes.clone()
        };
        let err = net.estimate(&img, &k(), &o).unwrap_err().to_string();
        assert!(err.contains(needle), "{err}");
    }
    assert_eq!(
        net.recommended_aligned_hypotheses(),
        RECOMMENDED_ALIGNED_HYPOTHESES
    );
    assert_eq!(bb8().recommended_aligned_hypotheses(), 1);
}

/// The coarse threshold: `None` is the set's own `tau_coarse`; another value
/// changes the components the candidates come from; 1 keeps no cell (the threshold is strict), so nothing is found;
/// values outside 0–1 are errors.
#[test]
fn the_coarse_threshold_overrides_the_sets() {
    let net = Bb8::from_file(&fixture("valid_verifier.safetensors")).unwrap();
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    assert_eq!(EstimateOptions::default().coarse_threshold, None);
    let at = |tau: Option<f32>| EstimateOptions {
        candidates: 4,
        coarse_threshold: tau,
        ..Default::default()
    };
    let key = |c: &bb8_candle::pipeline::CandidatePose| (c.rank, c.center_px, c.pose);
    let poses = |tau| {
        net.candidate_poses(&img, &k(), &at(tau))
            .unwrap()
            .iter()
            .map(key)
            .collect::<Vec<_>>()
    };
    assert_eq!(poses(None), poses(Some(0.5)));
    assert!(poses(Some(1.0)).is_empty());
    assert!(net.estimate(&img, &k(), &at(Some(1.0))).unwrap().is_empty());
    // Lower, components grow and merge: here the four at 0.5 become one.
    let (low, high) = (poses(Some(0.2)), poses(Some(0.5)));
    assert!(high.len() > 1 && low.len() == 1, "{low:?} {high:?}");
    // 0: every cell (a sigmoid is never 0), one component.
    assert!(poses(Some(0.0)).len() <= 1);
    for bad in [-0.1, 1.5, f32::NAN] {
        let err = net
            .estimate(&img, &k(), &at(Some(bad)))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("coarse threshold") && err.contains("outside 0 to 1"),
            "{err}"
        );
    }
}

/// Split levels: `None` is the set's own (0, none); at 0 every cell is on
/// (at most one component), and one split level (0.5) adds the fixture's
/// components at 0.5 (ranked within their level) after it; one of them may
/// be passed over as that one again; one candidate ignores them; more than
/// the most is an error.
#[test]
fn split_levels_add_the_components_a_higher_threshold_separates() {
    let net = Bb8::from_file(&fixture("valid_verifier.safetensors")).unwrap();
    assert_eq!(net.meta().thresholds.split_levels, 0);
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    assert_eq!(EstimateOptions::default().split_levels, None);
    let at = |tau: f32, levels: Option<u32>| EstimateOptions {
        candidates: 4,
        coarse_threshold: Some(tau),
        split_levels: levels,
        ..Default::default()
    };
    let key = |c: &bb8_candle::pipeline::CandidatePose| (c.rank, c.center_px, c.pose);
    let poses = |opts: &EstimateOptions| {
        net.candidate_poses(&img, &k(), opts)
            .unwrap()
            .iter()
            .map(key)
            .collect::<Vec<_>>()
    };
    let merged = poses(&at(0.0, None));
    assert_eq!(merged, poses(&at(0.0, Some(0))));
    assert!(merged.len() <= 1);
    let split = poses(&at(0.5, Some(0)));
    assert!(split.len() > 1, "{split:?}");
    let both = poses(&at(0.0, Some(1)));
    let m = merged.len();
    assert_eq!(both[..m], merged[..]);
    assert!(both[m..].iter().all(|c| split.contains(c)), "{both:?}");
    assert!(both.len() - m + 1 >= split.len(), "{both:?} {split:?}");
    // One candidate is the paper's rule: split levels are not used.
    let one = |levels| EstimateOptions {
        candidates: 1,
        ..at(0.0, levels)
    };
    assert_eq!(poses(&one(Some(1))), poses(&one(Some(0))));
    let err = net
        .estimate(&img, &k(), &at(0.2, Some(5)))
        .unwrap_err()
        .to_string();
    assert!(err.contains("5 split levels asked; at most 4"), "{err}");
}

/// Colour grades add the candidates of graded copies of the frame after the
/// frame's own, at places those have not taken, and the verifier chooses
/// among all of them; the unit grade adds nothing, known boxes ignore the
/// grades, and bad grades or a set without a verifier are errors.
#[test]
fn colour_grades_add_the_candidates_of_graded_frames() {
    let net = Bb8::from_file(&fixture("valid_verifier.safetensors")).unwrap();
    let v = net.verifier().unwrap().clone();
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    assert!(EstimateOptions::default().colour_grades.is_empty());
    let with = |grades: &[[f32; 3]]| EstimateOptions {
        candidates: 4,
        colour_grades: grades.to_vec(),
        ..Default::default()
    };
    let key = |c: &bb8_candle::pipeline::CandidatePose| (c.rank, c.center_px, c.pose);
    let poses = |grades: &[[f32; 3]]| net.candidate_poses(&img, &k(), &with(grades)).unwrap();
    let base: Vec<_> = poses(&[]).iter().map(key).collect();
    assert!(!base.is_empty());
    let unit: Vec<_> = poses(&[[1.0; 3]]).iter().map(key).collect();
    assert_eq!(unit, base, "the unit grade finds the frame's places again");
    let grades = [[0.5, 2.0, 0.5], [2.0, 0.5, 2.0]];
    let graded = poses(&grades);
    let all: Vec<_> = graded.iter().map(key).collect();
    assert!(all.len() > base.len(), "{all:?}");
    assert_eq!(all[..base.len()], base[..]);
    for (i, c) in all.iter().enumerate().skip(base.len()) {
        assert!(
            all[..i].iter().all(|e| (e.1 - c.1).norm() > 1.0),
            "a graded candidate at an earlier one's place: {c:?}"
        );
    }
    // The estimate is the most probable of them all.
    let best = most_probable(&v, &graded);
    let est = net.estimate(&img, &k(), &with(&grades)).unwrap();
    assert_eq!(est.len(), 1);
    assert_eq!((est[0].center_px, est[0].pose), (best.center_px, best.pose));
    // Known boxes: no segmentation, so the grades change nothing.
    let known = |grades: &[[f32; 3]]| EstimateOptions {
        known_boxes: Some(known_box()),
        ..with(grades)
    };
    let pose = |o: &EstimateOptions| {
        net.estimate(&img, &k(), o)
            .unwrap()
            .iter()
            .map(|e| e.pose)
            .collect::<Vec<_>>()
    };
    assert_eq!(pose(&known(&grades)), pose(&known(&[])));
    // Errors.
    let err = |n: &Bb8, grades: &[[f32; 3]]| {
        n.estimate(&img, &k(), &with(grades))
            .unwrap_err()
            .to_string()
    };
    assert!(err(&net, &[[1.0; 3]; 5]).contains("5 colour grades asked; at most 4"));
    assert!(err(&net, &[[1.0, 3.0, 1.0]]).contains("gain 3 is outside 0.5 to 2"));
    let one = EstimateOptions {
        candidates: 1,
        ..with(&[[1.0, 0.9, 1.0]])
    };
    let plain = bb8().estimate(&img, &k(), &one).unwrap_err().to_string();
    assert!(
        plain.contains("colour grades asked") && plain.contains("fit-verifier"),
        "{plain}"
    );
}

/// A set with a verifier net: every posed candidate gets the net's logit and
/// the net's input; the other features are those of the set without it, and
/// the estimate is the most probable candidate by a verifier that scores the
/// logit. A verifier over the logit needs the net.
#[test]
fn a_verifier_net_adds_its_logit_to_the_features() {
    use bb8_candle::nets::WindowNetConfig;
    use bb8_candle::verify::{FEATURE_NAMES, NET_LOGIT_INDEX, VERIFIER_NET_CHANNELS};
    use bb8_candle::weights::{build_net, with_net, NetConfig, StoreDtype, WeightsFile};
    let src = std::fs::read(fixture("valid_verifier.safetensors")).unwrap();
    let plain = Bb8::from_bytes(&src).unwrap();
    let mut meta = WeightsFile::from_bytes(&src).unwrap().meta;
    let size = meta.window_rule.size_px;
    let cfg = NetConfig::Window(WindowNetConfig {
        input_px: size,
        ..WindowNetConfig::verifier_tiny()
    });
    meta.nets.insert("verifier_net".into(), cfg.clone());
    let vars = candle_nn::VarMap::new();
    build_net(&vars, &cfg).unwrap();
    // The fixture's verifier predates the last features: they get weight 0,
    // the net's logit 1.5.
    let mut nine = meta.verifier.clone().unwrap();
    for name in &FEATURE_NAMES[nine.features.len()..] {
        nine.features.push((*name).into());
        nine.weights.push(0.0);
    }
    nine.weights[NET_LOGIT_INDEX] = 1.5;
    let mut meta9 = meta.clone();
    meta9.verifier = Some(nine.clone());
    let bytes = with_net(&src, &meta9, "verifier_net", &vars, StoreDtype::F32).unwrap();
    let net = Bb8::from_bytes(&bytes).unwrap();
    let rgb = image();
    let img = ImageRgb8::new(&rgb, 640, 480).unwrap();
    let opts = EstimateOptions {
        candidates: 4,
        ..Default::default()
    };
    let cands = net.candidate_poses(&img, &k(), &opts).unwrap();
    let before = plain.candidate_poses(&img, &k(), &opts).unwrap();
    assert!(cands.len() > 1);
    assert_eq!(cands.len(), before.len());
    for (c, b) in cands.iter().zip(&before) {
        assert!(c.features.net_logit.is_finite() && c.features.net_logit != 0.0);
        assert_eq!(b.features.net_logit, 0.0);
        let f = bb8_candle::verify::CandidateFeatures {
            net_logit: 0.0,
            ..c.features
        };
        assert_eq!((f, c.pose), (b.features, b.pose));
        assert_eq!(
            c.verifier_net_input.len(),
            VERIFIER_NET_CHANNELS * size * size
        );
        assert_eq!(c.verifier_net_input, b.verifier_net_input);
    }
    let best = most_probable(&nine, &cands);
    let est = net.estimate(&img, &k(), &opts).unwrap();
    assert_eq!((est[0].candidate, est[0].pose), (best.rank, best.pose));
    // The net's input is the window, the rendering and the silhouette.
    let sil = &best.verifier_net_input[6 * size * size..];
    assert!(sil.iter().all(|&m| m == 0 || m == 255));
    // A verifier over the logit without the net does not load.
    let mut no_net = meta9.clone();
    no_net.nets.remove("verifier_net");
    let err = no_net.validate().unwrap_err().to_string();
    assert!(err.contains("verifier_net"), "{err}");
    // The same net under a set without a verifier over it: its logit is
    // computed, and the old verifier scores as before.
    let bytes8 = with_net(&src, &meta, "verifier_net", &vars, StoreDtype::F32).unwrap();
    let net8 = Bb8::from_bytes(&bytes8).unwrap();
    let est8 = net8.estimate(&img, &k(), &opts).unwrap();
    let plain_est = plain.estimate(&img, &k(), &opts).unwrap();
    assert_eq!(
        (est8[0].candidate, est8[0].pose, est8[0].verification),
        (
            plain_est[0].candidate,
            plain_est[0].pose,
            plain_est[0].verification
        )
    );
}
