//! A smoke training of every net for one symmetric LM-O object (glue, 11):
//! a few steps each on tiny batches, the weights file written, loaded by the
//! pipeline and run on an image. CI runs this; real training is `bb8 train`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::Path;

use bb8_candle::nets::{SegNetConfig, WindowNetConfig};
use bb8_candle::weights::{WeightsFile, WindowColour};
use bb8_candle::{Bb8, EstimateOptions, ImageRgb8, RefineKind};
use bb8_data::bop::read_models_info;
use bb8_data::synth::{load_bop_objects, BackgroundBank, SceneConfig, SceneGenerator};
use bb8_train::recipe::{meta_for, train_all, NetSteps, TrainPlan};

#[test]
fn every_net_trains_and_the_file_loads() {
    let assets = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets");
    let models = assets.join("lmo/models");
    let objects = load_bop_objects(&models, Some(&[11])).unwrap();
    let backgrounds = BackgroundBank::load_dir(&assets.join("backgrounds")).unwrap();
    let gen = SceneGenerator::new(objects, vec![], backgrounds, SceneConfig::lmo()).unwrap();
    let infos = read_models_info(models.join("models_info.json")).unwrap();
    let discrete: BTreeMap<u32, Vec<[f64; 16]>> = infos
        .iter()
        .map(|(k, v)| (*k, v.symmetries_discrete.clone()))
        .collect();
    let mut meta = meta_for(
        &gen,
        &discrete,
        (SegNetConfig::coarse_tiny(1), SegNetConfig::fine_tiny(1)),
        WindowNetConfig::corners_tiny(1),
        &[RefineKind::Mask, RefineKind::Color],
    );
    let dir = std::env::temp_dir().join(format!("bb8-smoke-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let plan = TrainPlan {
        steps: NetSteps {
            coarse: 2,
            fine: 2,
            corners: 3,
            classifier: 2,
            refiner: 2,
            direct: 0,
        },
        batch: 2,
        lr: 1e-3,
        seed: 1,
        val_samples: 2,
        checkpoint_dir: Some(dir.join("ckpt")),
        only: Some(vec!["coarse".into(), "fine".into()]),
        warm_start: None,
    };
    let out = dir.join("glue.safetensors");
    // Part of the set first (as a second process would), no file written.
    let part = train_all(&gen, &mut meta, &plan, &out).unwrap();
    assert!(!part.wrote && !out.exists());
    assert_eq!(part.reports.keys().collect::<Vec<_>>(), ["coarse", "fine"]);
    let unknown = TrainPlan {
        only: Some(vec!["corner".into()]),
        ..plan.clone()
    };
    let e = train_all(&gen, &mut meta, &unknown, &out).unwrap_err();
    assert!(e.to_string().contains("no net `corner`"), "{e}");
    // The rest, then the file: the segmentation nets come from their checkpoints.
    let plan = TrainPlan { only: None, ..plan };
    let outcome = train_all(&gen, &mut meta, &plan, &out).unwrap();
    assert!(outcome.wrote);
    assert_eq!(outcome.reports["coarse"].steps_run, 0);
    assert_eq!(outcome.reports["corners"].steps_run, 3);
    let keys: Vec<&str> = outcome.reports.keys().map(String::as_str).collect();
    assert_eq!(
        keys,
        [
            "classifier.11",
            "coarse",
            "corners",
            "fine",
            "refiner_color.11",
            "refiner_mask.11"
        ]
    );
    assert!(outcome.reports.values().all(|r| r.final_loss.is_finite()));
    // The file loads and the pipeline runs on a synthetic frame.
    let net = Bb8::from_file(&out).unwrap();
    let f = gen.frame(9, 0, &[0]).unwrap();
    let img = ImageRgb8::new(&f.rgb, 640, 480).unwrap();
    let k = gen.config().k;
    let est = net.estimate(&img, &k, &EstimateOptions::default()).unwrap();
    assert!(est.iter().all(|e| e.pose.is_finite()));
    // Resuming from the checkpoints runs no further steps.
    let again = train_all(&gen, &mut meta, &plan, &out).unwrap();
    assert!(again.reports.values().all(|r| r.steps_run == 0));
    // ... and reports the time and loss the checkpoints recorded.
    for (k, r) in &again.reports {
        assert!(r.final_loss.is_finite(), "{k}: {r:?}");
        assert!(
            r.total_seconds >= outcome.reports[k].total_seconds,
            "{k}: {r:?}"
        );
    }
    // A longer run warm-started from those checkpoints: into a new folder, with its own steps.
    let warm = TrainPlan {
        seed: 2,
        checkpoint_dir: Some(dir.join("ckpt-warm")),
        warm_start: Some(dir.join("ckpt")),
        only: Some(vec!["corners".into()]),
        ..plan
    };
    let longer = train_all(&gen, &mut meta, &warm, &out).unwrap();
    assert_eq!(
        longer.warm_started.into_iter().collect::<Vec<_>>(),
        [("corners".to_string(), 3)]
    );
    assert_eq!(longer.reports["corners"].steps_run, 3);
    // Warm-started from the weights file itself (the nets' folded variables,
    // trained without norms): with no steps, the set written is the file's.
    let no_steps = NetSteps {
        coarse: 0,
        fine: 0,
        corners: 0,
        classifier: 0,
        refiner: 0,
        direct: 0,
    };
    let from_file = TrainPlan {
        steps: no_steps,
        checkpoint_dir: Some(dir.join("ckpt-file")),
        warm_start: Some(out.clone()),
        only: None,
        ..warm.clone()
    };
    let again_out = dir.join("again.safetensors");
    let copy = train_all(&gen, &mut meta, &from_file, &again_out).unwrap();
    assert_eq!(copy.warm_started["corners"], 3);
    assert_eq!(copy.warm_started.len(), 6);
    // The new set's provenance carries the one it started from.
    let first_meta = WeightsFile::read(&out).unwrap().meta;
    let again_meta = WeightsFile::read(&again_out).unwrap().meta;
    let occlusion = &first_meta.provenance["occlusion"];
    assert_eq!(occlusion["max_occlusion"], SceneConfig::lmo().max_occlusion);
    assert_eq!(occlusion["cluster_prob"], 0.0);
    // The default light has no highlights, so its record reads as before them.
    let light = &first_meta.provenance["light"];
    assert_eq!(light["ambient"][1], 0.6);
    assert!(light.get("specular").is_none(), "{light}");
    assert_eq!(
        again_meta.provenance["warm_start_provenance"],
        first_meta.provenance
    );
    let (a, b) = (
        WeightsFile::read(&out).unwrap(),
        WeightsFile::read(&again_out).unwrap(),
    );
    for (name, t) in a.tensors() {
        let d = (t - &b.tensors()[name]).unwrap().abs().unwrap();
        let d = d
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert_eq!(d, 0.0, "{name}");
    }
    // ... and trains from there, on its own schedule.
    let steps = NetSteps {
        corners: 2,
        ..no_steps
    };
    let more = TrainPlan {
        steps,
        checkpoint_dir: Some(dir.join("ckpt-file-more")),
        only: Some(vec!["corners".into()]),
        ..from_file.clone()
    };
    let trained = train_all(&gen, &mut meta, &more, &again_out).unwrap();
    assert_eq!(trained.reports["corners"].steps_run, 2);
    assert!(trained.reports["corners"].final_loss.is_finite());
    // Those checkpoints (a plain trunk, without norms) start a run of their own.
    let from_plain = TrainPlan {
        warm_start: Some(dir.join("ckpt-file-more")),
        checkpoint_dir: Some(dir.join("ckpt-plain-warm")),
        ..more.clone()
    };
    let chained = train_all(&gen, &mut meta, &from_plain, &again_out).unwrap();
    assert_eq!(
        chained.warm_started.into_iter().collect::<Vec<_>>(),
        [("corners".to_string(), 2)]
    );
    assert_eq!(chained.reports["corners"].steps_run, 2);
    // A file for other objects, or a path that is neither, is refused.
    let other = TrainPlan {
        warm_start: Some(dir.join("nowhere.safetensors")),
        ..from_file.clone()
    };
    let refused = |meta: &mut _, plan: &TrainPlan, why: &str| {
        let e = train_all(&gen, meta, plan, &again_out)
            .unwrap_err()
            .to_string();
        assert!(e.contains(why), "{e}");
    };
    refused(
        &mut meta,
        &other,
        "neither a checkpoint folder nor a weights file",
    );
    // 0 steps keep a warm-started net; without a warm start they would ship a random one.
    let untrained = TrainPlan {
        warm_start: None,
        checkpoint_dir: Some(dir.join("ckpt-untrained")),
        ..from_file.clone()
    };
    refused(&mut meta, &untrained, "would leave it untrained");
    let mut meta_other = meta.clone();
    meta_other.objects[0].obj_id = 5;
    refused(
        &mut meta_other,
        &from_file,
        "the weights set is for objects [11], this run trains [5]",
    );
    // Grey-world windows: a window net kept from the as-is file would see
    // windows it was not trained on, so 0 steps of one are refused ...
    let mut grey = meta.clone();
    grey.input.window_colour = WindowColour::GreyWorld;
    refused(
        &mut grey,
        &from_file,
        "on as-is windows, in a set whose windows are grey-world: give it steps",
    );
    // ... and the segmentation nets may be kept while the window nets train.
    let window_nets = TrainPlan {
        steps: NetSteps {
            corners: 2,
            classifier: 2,
            refiner: 2,
            ..no_steps
        },
        checkpoint_dir: Some(dir.join("ckpt-grey")),
        ..from_file.clone()
    };
    let grey_out = dir.join("grey.safetensors");
    let g = train_all(&gen, &mut grey, &window_nets, &grey_out).unwrap();
    assert_eq!(g.reports["coarse"].steps_run, 0);
    assert_eq!(g.reports["corners"].steps_run, 2);
    let grey_file = WeightsFile::read(&grey_out).unwrap();
    assert_eq!(grey_file.meta.input.window_colour, WindowColour::GreyWorld);
    let net = Bb8::from_file(&grey_out).unwrap();
    let est = net.estimate(&img, &k, &EstimateOptions::default()).unwrap();
    assert!(est.iter().all(|e| e.pose.is_finite()));
    std::fs::remove_dir_all(&dir).unwrap();
}
