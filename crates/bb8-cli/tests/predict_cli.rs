//! `bb8 predict` end to end on the bundled LM-O development images with the
//! random-weight fixture (it may or may not find its object: the JSON schema
//! and the overlays are checked, not the poses), and every error path: one
//! `error:` line, a non-zero exit code and no output file.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

const CAMERA: &str = "572.4114,573.57043,325.2611,242.04899";

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn weights() -> String {
    repo()
        .join("weights_format/fixtures/valid.safetensors")
        .display()
        .to_string()
}

fn dev_image(name: &str) -> String {
    repo()
        .join("assets/lmo-dev/rgb")
        .join(name)
        .display()
        .to_string()
}

fn dev_dir() -> String {
    repo().join("assets/lmo-dev/rgb").display().to_string()
}

fn bb8(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bb8"))
        .args(args)
        .output()
        .unwrap()
}

/// A fresh, empty folder for one test.
fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bb8-predict-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn one_error_line(o: &Output) -> String {
    assert!(
        !o.status.success(),
        "expected a failure; stdout: {}",
        String::from_utf8_lossy(&o.stdout)
    );
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("error: "), "{err}");
    err
}

/// The names in a folder, sorted (hidden files included).
fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn check_record_schema(rec: &Value, image: &str) {
    assert_eq!(rec["image"], image);
    assert_eq!(rec["width"], 640);
    assert_eq!(rec["height"], 480);
    assert!(rec["estimate_ms"].as_f64().unwrap() > 0.0);
    for e in rec["estimates"].as_array().unwrap() {
        assert_eq!(e["obj_id"], 7);
        assert_eq!(e["name"], "fixture-box");
        let r: Vec<f64> = serde_json::from_value(e["R"].clone()).unwrap();
        assert_eq!(r.len(), 9);
        // A rotation: R Rᵀ = I.
        for i in 0..3 {
            for j in 0..3 {
                let dot: f64 = (0..3).map(|k| r[3 * i + k] * r[3 * j + k]).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((dot - want).abs() < 1e-9, "R {r:?}");
            }
        }
        assert_eq!(e["t_mm"].as_array().unwrap().len(), 3);
        assert!(e["t_mm"][2].as_f64().unwrap() > 0.0);
        let score = e["score"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&score));
        let corners = e["corners_px"].as_array().unwrap();
        assert_eq!(corners.len(), 8);
        assert!(corners.iter().all(|c| c.as_array().unwrap().len() == 2));
        assert!(e["reprojection_rmse_px"].as_f64().unwrap() >= 0.0);
        assert_eq!(e["center_px"].as_array().unwrap().len(), 2);
        assert_eq!(e["box_px"].as_array().unwrap().len(), 4);
        // The fixture's object is symmetric: a classifier chose a range.
        assert!(e["range"].as_str().unwrap().starts_with('r'));
        let t = &e["time_ms"];
        let stages = [
            "resize",
            "coarse",
            "fine",
            "classifier",
            "corners",
            "pnp",
            "verify",
            "refine",
        ];
        let sum: f64 = stages.iter().map(|k| t[*k].as_f64().unwrap()).sum();
        assert!((sum - t["total"].as_f64().unwrap()).abs() < 1e-6);
    }
}

/// `--weights W --image IMG --camera` with the LM-O camera.
fn inputs<'a>(weights: &'a str, image: &'a str) -> [&'a str; 6] {
    ["--weights", weights, "--image", image, "--camera", CAMERA]
}

#[test]
fn refinement_moves_the_pose_and_is_timed() {
    let run = |extra: &[&str]| -> Value {
        let w = weights();
        let img = dev_image("000102.png");
        let a = [&["predict"][..], &inputs(&w, &img), extra, &["--json", "-"]].concat();
        let o = bb8(&a);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: Value = serde_json::from_slice(&o.stdout).unwrap();
        check_record_schema(&v["images"][0], &img);
        v["images"][0]["estimates"][0].clone()
    };
    let plain = run(&[]);
    assert_eq!(plain["time_ms"]["refine"].as_f64().unwrap(), 0.0);
    for kind in ["mask", "color"] {
        let refined = run(&["--refine", "2", "--refine-kind", kind]);
        assert!(
            refined["time_ms"]["refine"].as_f64().unwrap() > 0.0,
            "{kind}"
        );
        assert_ne!(refined["t_mm"], plain["t_mm"], "{kind}");
    }
}

#[test]
fn the_depth_step_moves_estimates_only_nearer_along_their_line_of_sight() {
    // The shipped set on a real image: its estimates are often too far.
    let shipped = repo().join("assets/weights/bb8-lmo.safetensors");
    let run = |extra: &[&str]| -> Vec<(Value, Vec<f64>)> {
        let img = dev_image("000102.png");
        let a = [
            &["predict"][..],
            &inputs(s(&shipped), &img),
            extra,
            &["--json", "-"],
        ]
        .concat();
        let o = bb8(&a);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: Value = serde_json::from_slice(&o.stdout).unwrap();
        v["images"][0]["estimates"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| {
                let t = e["t_mm"].as_array().unwrap();
                (
                    e["R"].clone(),
                    t.iter().map(|x| x.as_f64().unwrap()).collect(),
                )
            })
            .collect()
    };
    // The depth step alone: no contour alignment after it.
    let (off, cover) = (
        run(&["--box-depth", "off", "--align-rounds", "0"]),
        run(&["--box-depth", "cover", "--align-rounds", "0"]),
    );
    // A set with its meshes gets the depth step by default, and with its
    // verifier the verifier's range choice.
    assert_eq!(run(&["--align-rounds", "0"]), cover);
    assert_eq!(
        run(&["--range-choice", "verifier", "--align-rounds", "0"]),
        cover
    );
    // And 24 rounds of contour alignment after it, of three hypotheses of
    // each place, which move the poses.
    let aligned = run(&[]);
    assert_eq!(
        aligned,
        run(&[
            "--box-depth",
            "cover",
            "--align-rounds",
            "24",
            "--aligned-hypotheses",
            "3"
        ])
    );
    // The colour channels' gradient by default; the grey levels' moves the
    // aligned poses elsewhere, and not the depth step's.
    assert_eq!(run(&["--align-gradient", "colour"]), aligned);
    let grey = run(&["--align-gradient", "grey"]);
    assert_eq!(grey.len(), aligned.len());
    assert_ne!(grey, aligned);
    assert_eq!(
        run(&["--align-gradient", "grey", "--align-rounds", "0"]),
        cover
    );
    // Two fine alignment passes by default; none leaves the first pass's
    // poses elsewhere.
    assert_eq!(run(&["--fine-align-passes", "2"]), aligned);
    let coarse = run(&["--fine-align-passes", "0"]);
    assert_eq!(coarse.len(), aligned.len());
    assert_ne!(coarse, aligned);
    // No colour grades by default; with them the set's verifier also
    // chooses among the graded frames' candidates.
    assert_eq!(run(&["--colour-grades", "none"]), aligned);
    assert!(!run(&["--colour-grades", "1,0.9,1;1,1.1,1"]).is_empty());
    let one_aligned = run(&["--aligned-hypotheses", "1"]);
    assert_eq!(one_aligned.len(), aligned.len());
    assert_eq!(aligned.len(), cover.len());
    assert_ne!(aligned, cover);
    assert!(!off.is_empty());
    assert_eq!(off.len(), cover.len());
    let mut moved = 0;
    for ((ra, ta), (rb, tb)) in off.iter().zip(&cover) {
        assert_eq!(ra, rb);
        let s = ta[2] / tb[2];
        assert!(s >= 1.0, "moved away: {ta:?} -> {tb:?}");
        for i in 0..3 {
            assert!((ta[i] - s * tb[i]).abs() < 1e-6 * ta[2], "{ta:?} -> {tb:?}");
        }
        moved += usize::from(s > 1.0);
    }
    assert!(moved > 0, "no estimate moved");
}

#[test]
fn one_image_writes_json_and_an_overlay() {
    let dir = tmp("one");
    let (json, png) = (dir.join("poses.json"), dir.join("overlay.png"));
    let image = dev_image("000102.png");
    let o = bb8(&[
        "predict",
        "--weights",
        &weights(),
        "--image",
        &image,
        "--camera",
        CAMERA,
        "--out",
        s(&png),
        "--json",
        s(&json),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("000102.png (640x480)"), "{stdout}");
    assert!(stdout.contains("poses written to"), "{stdout}");
    let v: Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(v["camera"]["fx"], 572.4114);
    assert_eq!(v["camera"]["cy"], 242.04899);
    assert_eq!(v["weights"], weights());
    let images = v["images"].as_array().unwrap();
    assert_eq!(images.len(), 1);
    check_record_schema(&images[0], &image);
    assert_eq!(images[0]["overlay"], s(&png));
    // The overlay is the input picture with blue drawn on it (when found).
    let over = image::open(&png).unwrap().to_rgb8();
    let input = image::open(&image).unwrap().to_rgb8();
    assert_eq!(over.dimensions(), input.dimensions());
    let changed = over
        .pixels()
        .zip(input.pixels())
        .filter(|(a, b)| a != b)
        .count();
    let found = !images[0]["estimates"].as_array().unwrap().is_empty();
    assert_eq!(changed > 0, found, "{changed} pixels changed");
    // No temporary file is left behind.
    assert_eq!(listing(&dir), ["overlay.png", "poses.json"]);
}

#[test]
fn a_folder_gives_one_record_and_one_overlay_per_image() {
    let dir = tmp("folder");
    let out = dir.join("overlays");
    let o = bb8(&[
        "predict",
        "--weights",
        &weights(),
        "--images",
        &dev_dir(),
        "--camera",
        CAMERA,
        "--objects",
        "7",
        "--out-dir",
        s(&out),
        "--json",
        "-",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // `--json -`: the standard output is the JSON alone.
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let images = v["images"].as_array().unwrap();
    let names = ["000102.png", "000438.png", "000770.png"];
    assert_eq!(images.len(), 3);
    for (rec, name) in images.iter().zip(names) {
        check_record_schema(rec, &dev_image(name));
        assert_eq!(rec["overlay"], s(&out.join(name)));
    }
    assert_eq!(listing(&out), names);
    assert_eq!(listing(&dir), ["overlays"]);
    // The same images listed one by one give the same poses.
    let list: Vec<String> = names.iter().map(|n| dev_image(n)).collect();
    let w = weights();
    let mut args = vec![
        "predict",
        "--weights",
        &w,
        "--camera",
        CAMERA,
        "--json",
        "-",
        "--image",
    ];
    args.extend(list.iter().map(String::as_str));
    let o2 = bb8(&args);
    assert!(
        o2.status.success(),
        "{}",
        String::from_utf8_lossy(&o2.stderr)
    );
    let v2: Value = serde_json::from_slice(&o2.stdout).unwrap();
    for (a, b) in images.iter().zip(v2["images"].as_array().unwrap()) {
        let (ea, eb) = (&a["estimates"], &b["estimates"]);
        assert_eq!(ea.as_array().unwrap().len(), eb.as_array().unwrap().len());
        for (x, y) in ea.as_array().unwrap().iter().zip(eb.as_array().unwrap()) {
            assert_eq!(x["R"], y["R"]);
            assert_eq!(x["t_mm"], y["t_mm"]);
        }
    }
}

#[test]
fn help_lists_the_options_and_an_example() {
    let o = bb8(&["predict", "--help"]);
    assert!(o.status.success());
    let help = String::from_utf8_lossy(&o.stdout);
    for opt in [
        "--weights",
        "--image",
        "--images",
        "--camera",
        "--objects",
        "--out",
        "--out-dir",
        "--json",
        "Example",
    ] {
        assert!(help.contains(opt), "{opt} missing from: {help}");
    }
}

/// Runs `bb8 predict` with `args` (after the subcommand), expects one error
/// line containing `needle`, and checks that `dir` holds only `keep`.
fn fails(dir: &Path, args: &[&str], needle: &str, keep: &[&str]) {
    let mut all = vec!["predict"];
    all.extend_from_slice(args);
    let o = bb8(&all);
    let err = one_error_line(&o);
    assert!(err.contains(needle), "expected `{needle}` in: {err}");
    assert_eq!(listing(dir), keep, "after: {err}");
}

#[test]
fn bad_inputs_are_one_line_errors() {
    let dir = tmp("bad-inputs");
    let w = weights();
    let img = dev_image("000102.png");
    let json = dir.join("p.json");
    let j = s(&json);
    std::fs::write(dir.join("notes.png"), b"this is not a picture").unwrap();
    std::fs::write(dir.join("notes.txt"), b"text").unwrap();
    std::fs::create_dir(dir.join("empty")).unwrap();
    image::RgbImage::new(1, 1)
        .save(dir.join("dot.png"))
        .unwrap();
    let keep = ["dot.png", "empty", "notes.png", "notes.txt"];
    let missing = dir.join("missing.png");
    let not_png = dir.join("notes.png");
    let txt = dir.join("notes.txt");
    let empty = dir.join("empty");
    let dot = dir.join("dot.png");
    let fixtures = repo().join("weights_format/fixtures");
    let garbage = fixtures.join("garbage.safetensors");
    let no_weights = dir.join("none.safetensors");
    // The fixture set (with refiners) on a good image and camera, then
    // refinement options; the shipped set has no refiners.
    let good = inputs(&w, &img);
    let shipped = repo().join("assets/weights/bb8-lmo.safetensors");
    let no_refiners = inputs(s(&shipped), &img);
    let old_format = fixtures.join("valid_v1_0_no_mesh.safetensors");
    let no_mesh = inputs(s(&old_format), &img);
    for (args, needle) in [
        (
            vec![
                "--weights",
                s(&no_weights),
                "--image",
                &img,
                "--camera",
                CAMERA,
                "--json",
                j,
            ],
            "none.safetensors",
        ),
        (
            vec![
                "--weights",
                s(&garbage),
                "--image",
                &img,
                "--camera",
                CAMERA,
                "--json",
                j,
            ],
            "garbage.safetensors",
        ),
        (
            vec![
                "--weights",
                s(&fixtures),
                "--image",
                &img,
                "--camera",
                CAMERA,
                "--json",
                j,
            ],
            "fixtures",
        ),
        (
            vec![
                "--weights",
                &w,
                "--image",
                s(&missing),
                "--camera",
                CAMERA,
                "--json",
                j,
            ],
            "missing.png: no such file",
        ),
        (
            vec![
                "--weights",
                &w,
                "--image",
                s(&empty),
                "--camera",
                CAMERA,
                "--json",
                j,
            ],
            "empty: not a file",
        ),
        (
            vec![
                "--weights",
                &w,
                "--image",
                s(&not_png),
                "--camera",
                CAMERA,
                "--json",
                j,
            ],
            "notes.png: not a readable PNG or JPEG",
        ),
        (
            vec![
                "--weights",
                &w,
                "--image",
                s(&txt),
                "--camera",
                CAMERA,
                "--json",
                j,
            ],
            "notes.txt: not a readable PNG or JPEG",
        ),
        (
            vec![
                "--weights",
                &w,
                "--image",
                s(&dot),
                "--camera",
                CAMERA,
                "--json",
                j,
            ],
            "at least 2x2",
        ),
        (
            vec![
                "--weights",
                &w,
                "--images",
                s(&empty),
                "--camera",
                CAMERA,
                "--json",
                j,
            ],
            "no .png, .jpg or .jpeg file",
        ),
        (
            vec![
                "--weights",
                &w,
                "--images",
                s(&missing),
                "--camera",
                CAMERA,
                "--json",
                j,
            ],
            "missing.png",
        ),
        (
            vec![
                "--weights",
                &w,
                "--image",
                &img,
                "--camera",
                CAMERA,
                "--objects",
                "1,7",
                "--json",
                j,
            ],
            "no object 1 (they have 7)",
        ),
        (
            vec![
                "--weights",
                &w,
                "--image",
                &img,
                "--camera",
                CAMERA,
                "--objects",
                "ape",
            ],
            "invalid value 'ape'",
        ),
        (
            vec!["--weights", &w, "--camera", CAMERA, "--json", j],
            "--image",
        ),
        (
            vec![
                "--weights",
                &w,
                "--image",
                &img,
                "--images",
                &dev_dir(),
                "--camera",
                CAMERA,
            ],
            "cannot be used with",
        ),
        (
            vec!["--weights", &w, "--image", &img, "--json", j],
            "--camera",
        ),
        (
            vec!["--image", &img, "--camera", CAMERA, "--json", j],
            "--weights",
        ),
        ([&good[..], &["--refine", "9"]].concat(), "--refine"),
        (
            [&no_refiners[..], &["--refine", "2", "--json", j]].concat(),
            "no mask refiner for object 1",
        ),
        (
            [&good[..], &["--refine-kind", "depth"]].concat(),
            "--refine-kind",
        ),
        (
            [&good[..], &["--box-depth", "sideways"]].concat(),
            "--box-depth",
        ),
        (
            [&good[..], &["--align-gradient", "gray"]].concat(),
            "--align-gradient",
        ),
        (
            [&no_mesh[..], &["--box-depth", "cover", "--json", j]].concat(),
            "no mesh for object 7",
        ),
        (
            [&good[..], &["--range-choice", "coin"]].concat(),
            "--range-choice",
        ),
        (
            [&good[..], &["--range-choice", "verifier", "--json", j]].concat(),
            "no candidate verifier",
        ),
        (
            [&good[..], &["--window-scales", "0.9,wide"]].concat(),
            "--window-scales",
        ),
        (
            [&good[..], &["--window-scales", "0.9,1,1.1", "--json", j]].concat(),
            "several window scales asked, but this weights set has no candidate verifier",
        ),
        (
            [&no_refiners[..], &["--window-scales", "1,3", "--json", j]].concat(),
            "window scale 3 is outside 0.5 to 2",
        ),
        (
            [&good[..], &["--colour-grades", "1,0.9"]].concat(),
            "`1,0.9` has 2 gain(s); a grade is R,G,B",
        ),
        (
            [&good[..], &["--colour-grades", "1,0.9,1;1,x,1"]].concat(),
            "`1,x,1` is not three numbers R,G,B",
        ),
        (
            [&good[..], &["--colour-grades", "1,3,1"]].concat(),
            "gain 3 is outside 0.5 to 2",
        ),
        (
            [
                &good[..],
                &["--colour-grades", "1,1,1;1,1,1;1,1,1;1,1,1;1,1,1"],
            ]
            .concat(),
            "5 colour grades asked; at most 4",
        ),
        (
            [&good[..], &["--colour-grades", "1,0.9,1", "--json", j]].concat(),
            "colour grades asked, but this weights set has no candidate verifier",
        ),
        ([&good[..], &["--recentre", "5"]].concat(), "--recentre"),
        (
            [&good[..], &["--coarse-threshold", "1.5"]].concat(),
            "`1.5` is outside 0 to 1",
        ),
        (
            [&good[..], &["--split-levels", "5"]].concat(),
            "--split-levels",
        ),
        (
            [&good[..], &["--split-levels", "two"]].concat(),
            "--split-levels",
        ),
        (
            [&no_mesh[..], &["--recentre", "1", "--json", j]].concat(),
            "re-centring projects",
        ),
        (
            [&good[..], &["--aligned-hypotheses", "0"]].concat(),
            "--aligned-hypotheses",
        ),
        (
            [&good[..], &["--aligned-hypotheses", "11"]].concat(),
            "--aligned-hypotheses",
        ),
        (
            [
                &no_refiners[..],
                &[
                    "--aligned-hypotheses",
                    "3",
                    "--align-rounds",
                    "0",
                    "--json",
                    j,
                ],
            ]
            .concat(),
            "3 aligned hypotheses asked without alignment rounds",
        ),
        (
            [&good[..], &["--fine-align-passes", "5"]].concat(),
            "--fine-align-passes",
        ),
        (
            [
                &no_refiners[..],
                &[
                    "--fine-align-passes",
                    "2",
                    "--align-rounds",
                    "0",
                    "--json",
                    j,
                ],
            ]
            .concat(),
            "2 fine alignment passes asked without alignment rounds",
        ),
    ] {
        fails(&dir, &args, needle, &keep);
    }
}

#[test]
fn bad_cameras_are_one_line_errors() {
    let dir = tmp("bad-camera");
    let (w, img) = (weights(), dev_image("000102.png"));
    let json = dir.join("p.json");
    for (camera, needle) in [
        ("572,573,325", "3 value(s) given"),
        ("572,573,325,242,1", "5 value(s) given"),
        ("572,573,x,242", "`x` is not a number"),
        ("572,NaN,325,242", "is not finite"),
        ("inf,573,325,242", "is not finite"),
        ("0,573,325,242", "must be > 0"),
        ("-572,573,325,242", "must be > 0"),
        ("572,-573,325,242", "must be > 0"),
    ] {
        fails(
            &dir,
            &[
                "--weights",
                &w,
                "--image",
                &img,
                "--camera",
                camera,
                "--json",
                s(&json),
            ],
            needle,
            &[],
        );
    }
}

#[test]
fn bad_outputs_are_one_line_errors_and_write_nothing() {
    let dir = tmp("bad-outputs");
    let (w, img, img2) = (weights(), dev_image("000102.png"), dev_image("000438.png"));
    std::fs::write(dir.join("file"), b"x").unwrap();
    std::fs::create_dir(dir.join("sub")).unwrap();
    let keep = ["file", "sub"];
    let in_missing = dir.join("no/such/folder/out.png");
    let json_missing = dir.join("no/such/folder/p.json");
    let file = dir.join("file");
    let sub = dir.join("sub");
    let json = dir.join("p.json");
    let j = s(&json);
    for (args, needle) in [
        (vec!["--out", s(&in_missing), "--json", j], "does not exist"),
        (vec!["--json", s(&json_missing)], "does not exist"),
        (vec!["--out", s(&sub), "--json", j], "sub: is a folder"),
        (vec!["--json", s(&sub)], "sub: is a folder"),
        (vec!["--out-dir", s(&file), "--json", j], "is not a folder"),
        (
            vec!["--out-dir", s(&dir.join("no/such/dir")), "--json", j],
            "does not exist",
        ),
        (
            vec!["--out", s(&dir.join("o.png")), "--out-dir", s(&sub)],
            "cannot be used with",
        ),
    ] {
        let mut all = vec!["--weights", w.as_str(), "--image", &img, "--camera", CAMERA];
        all.extend_from_slice(&args);
        fails(&dir, &all, needle, &keep);
    }
    // --out takes one image.
    fails(
        &dir,
        &[
            "--weights",
            &w,
            "--image",
            &img,
            &img2,
            "--camera",
            CAMERA,
            "--out",
            s(&dir.join("o.png")),
            "--json",
            j,
        ],
        "--out takes one image and 2 were given",
        &keep,
    );
    assert!(listing(&sub).is_empty());
}

#[test]
fn overlays_never_overwrite_inputs_or_each_other() {
    let dir = tmp("collide");
    let w = weights();
    for sub in ["a", "b"] {
        std::fs::create_dir(dir.join(sub)).unwrap();
        std::fs::copy(dev_image("000102.png"), dir.join(sub).join("000102.png")).unwrap();
    }
    let (a, b) = (dir.join("a/000102.png"), dir.join("b/000102.png"));
    let out = dir.join("out");
    fails(
        &dir,
        &[
            "--weights",
            &w,
            "--image",
            s(&a),
            s(&b),
            "--camera",
            CAMERA,
            "--out-dir",
            s(&out),
        ],
        "two input images would write the overlay 000102.png",
        &["a", "b"],
    );
    fails(
        &dir,
        &[
            "--weights",
            &w,
            "--images",
            s(&dir.join("a")),
            "--camera",
            CAMERA,
            "--out-dir",
            s(&dir.join("a")),
        ],
        "would overwrite its input image",
        &["a", "b"],
    );
    fails(
        &dir,
        &[
            "--weights",
            &w,
            "--image",
            s(&a),
            "--camera",
            CAMERA,
            "--out",
            s(&a),
        ],
        "would overwrite its input image",
        &["a", "b"],
    );
    assert_eq!(listing(&dir.join("a")), ["000102.png"]);
}

#[test]
fn a_failure_after_some_images_leaves_no_output() {
    // The second of three images is not a picture: the first has been
    // processed when it is found, and still nothing is written.
    let dir = tmp("midway");
    let inputs = dir.join("in");
    std::fs::create_dir(&inputs).unwrap();
    std::fs::copy(dev_image("000102.png"), inputs.join("a.png")).unwrap();
    std::fs::write(inputs.join("b.png"), b"\x89PNG\r\n\x1a\n truncated").unwrap();
    std::fs::copy(dev_image("000438.png"), inputs.join("c.png")).unwrap();
    let (out, json) = (dir.join("out"), dir.join("p.json"));
    fails(
        &dir,
        &[
            "--weights",
            &weights(),
            "--images",
            s(&inputs),
            "--camera",
            CAMERA,
            "--out-dir",
            s(&out),
            "--json",
            s(&json),
        ],
        "b.png: not a readable PNG or JPEG",
        &["in"],
    );
    // An existing --out-dir keeps exactly what it had.
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("keep.txt"), b"x").unwrap();
    fails(
        &dir,
        &[
            "--weights",
            &weights(),
            "--images",
            s(&inputs),
            "--camera",
            CAMERA,
            "--out-dir",
            s(&out),
            "--json",
            s(&json),
        ],
        "b.png",
        &["in", "out"],
    );
    assert_eq!(listing(&out), ["keep.txt"]);
}

/// JPEG overlays: `--out x.jpg` writes a JPEG (the name's extension decides),
/// `--overlay-format jpg` names and encodes the `--out-dir` pictures so;
/// the format without `--out-dir` is an error.
#[test]
fn overlays_may_be_jpeg() {
    let dir = tmp("jpeg");
    let (w, image) = (weights(), dev_image("000102.png"));
    let jpg = dir.join("overlay.jpg");
    let args = [
        "predict",
        "--weights",
        &w,
        "--image",
        &image,
        "--camera",
        CAMERA,
    ];
    let o = bb8(&[&args[..], &["--out", s(&jpg)]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bytes = std::fs::read(&jpg).unwrap();
    assert_eq!(&bytes[..3], &[0xFF, 0xD8, 0xFF], "not a JPEG");
    let pic = image::load_from_memory(&bytes).unwrap().to_rgb8();
    assert_eq!(pic.dimensions(), (640, 480));
    let out = dir.join("d");
    let o = bb8(&[
        "predict",
        "--weights",
        &w,
        "--images",
        &dev_dir(),
        "--camera",
        CAMERA,
        "--out-dir",
        s(&out),
        "--overlay-format",
        "jpg",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(listing(&out), ["000102.jpg", "000438.jpg", "000770.jpg"]);
    // The same picture as `--out x.jpg` gives.
    assert_eq!(std::fs::read(out.join("000102.jpg")).unwrap(), bytes);
    let o = bb8(&[&args[..], &["--overlay-format", "jpg"]].concat());
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--out-dir") && err.lines().count() == 1,
        "{err}"
    );
}
