//! `bb8 table1` end to end with weights trained for a few steps: a set with
//! a Direct head and refiners for the ape and the symmetric eggbox, and a set trained
//! with `--no-symmetry-handling` for the eggbox. The numbers of such weights
//! mean nothing; the test checks the tables' shape (5 px, 15 px, median
//! error, and the ablation likewise), that every frame is counted, that the
//! numbers parse and agree across the tables, and the error paths (the real
//! numbers come from long runs).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use bb8_candle::nets::{SegNetConfig, WindowNetConfig};
use bb8_candle::weights::{NetConfig, WeightsFile};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn bb8(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bb8"))
        .args(args)
        .current_dir(repo())
        .output()
        .unwrap()
}

fn ok(args: &[&str]) -> Output {
    let o = bb8(args);
    assert!(
        o.status.success(),
        "bb8 {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The cells of the markdown table row that starts with `| {name} `.
fn row(md: &str, name: &str) -> Vec<String> {
    let line = md
        .lines()
        .find(|l| l.starts_with(&format!("| {name} ")))
        .unwrap_or_else(|| panic!("no row {name} in\n{md}"));
    line.trim_matches('|')
        .split('|')
        .map(|c| c.trim().to_string())
        .collect()
}

/// The text of the markdown section whose heading starts with `## {title}`,
/// up to the next section.
fn section<'a>(md: &'a str, title: &str) -> &'a str {
    let start = md
        .find(&format!("\n## {title}"))
        .unwrap_or_else(|| panic!("no section {title} in\n{md}"));
    let body = &md[start + 1..];
    let end = body[3..].find("\n## ").map_or(body.len(), |e| e + 4);
    &body[..end]
}

/// A rate cell \[%\]: a number in 0..=100.
fn rate(cell: &str) -> f64 {
    let v: f64 = cell.parse().unwrap_or_else(|_| panic!("rate {cell:?}"));
    assert!((0.0..=100.0).contains(&v), "rate {cell:?}");
    v
}

/// A median cell \[px\]: a non-negative number or "inf".
fn median(cell: &str) -> f64 {
    let v: f64 = cell.parse().unwrap_or_else(|_| panic!("median {cell:?}"));
    assert!(
        v >= 0.0 && (v.is_finite() || cell == "inf"),
        "median {cell:?}"
    );
    v
}

const AT5: &str = "Poses within 5 px (the paper's Table 1)";
const AT15: &str = "Poses within 15 px";
const MEDIAN: &str = "Median 2D projection error";

#[test]
fn table1_writes_direct_bb_and_the_symmetry_ablation() {
    let dir = std::env::temp_dir().join(format!("bb8-table1-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (a, b) = (dir.join("a.safetensors"), dir.join("b.safetensors"));
    let common = [
        "--seg-steps",
        "1",
        "--corner-steps",
        "3",
        "--classifier-steps",
        "2",
        "--batch",
        "2",
        "--val-samples",
        "2",
    ];
    let mut args = vec![
        "train",
        "--objects",
        "1,10",
        "--direct-steps",
        "3",
        "--refiner-steps",
        "2",
        "--out",
        s(&a),
    ];
    args.extend(common);
    ok(&args);
    let mut args = vec![
        "train",
        "--objects",
        "10",
        "--no-symmetry-handling",
        "--coarse-net",
        "wide",
        "--corner-net",
        "wide",
        "--out",
        s(&b),
    ];
    args.extend(common);
    ok(&args);
    // A run that keeps every warm-started net as it is shows no loss for them (not NaN).
    let c = dir.join("c.safetensors");
    let o = ok(&[
        "train",
        "--objects",
        "10",
        "--warm-start",
        s(&b),
        "--no-symmetry-handling",
        "--coarse-net",
        "wide",
        "--corner-net",
        "wide",
        "--seg-steps",
        "0",
        "--corner-steps",
        "0",
        "--classifier-steps",
        "0",
        "--val-samples",
        "2",
        "--out",
        s(&c),
    ]);
    let summary = String::from_utf8_lossy(&o.stdout);
    assert!(!summary.contains("NaN"), "{summary}");
    assert!(
        summary
            .lines()
            .any(|l| l.starts_with("corners ") && l.trim_end().ends_with(" -")),
        "{summary}"
    );
    // `--coarse-net` and `--corner-net` pick the presets; the file records them and
    // loads with them.
    for (w, coarse, corners) in [
        (
            &a,
            SegNetConfig::coarse_tiny(2),
            WindowNetConfig::corners_tiny(2),
        ),
        (
            &b,
            SegNetConfig::coarse_wide(1),
            WindowNetConfig::corners_wide(1),
        ),
    ] {
        let file = WeightsFile::read(w).unwrap();
        assert_eq!(file.meta.nets.get("coarse"), Some(&NetConfig::Seg(coarse)));
        assert_eq!(
            file.meta.nets.get("corners"),
            Some(&NetConfig::Window(corners))
        );
    }

    let md_path = dir.join("table1.md");
    let o = ok(&[
        "table1",
        "--weights",
        s(&a),
        "--weights-nosym",
        s(&b),
        "--samples",
        "3",
        "--out",
        s(&md_path),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    let progress = stdout
        .lines()
        .find(|l| l.starts_with("object 10 (eggbox): "))
        .unwrap_or_else(|| panic!("{stdout}"));
    for method in [
        "Direct",
        "BB",
        "Mask Ref.",
        "RGB Ref.",
        "BB without symmetry handling",
    ] {
        assert!(progress.contains(&format!("; {method} ")), "{progress}");
    }
    assert!(
        progress.contains(" % @5px, ") && progress.contains(" % @15px, median "),
        "{progress}"
    );
    let md = std::fs::read_to_string(&md_path).unwrap();
    assert!(md.contains("bb8 table1 --weights"), "{md}");
    assert!(
        md.contains("with seed 2058477569 (training seed: 0)"),
        "{md}"
    );
    let objects = ["ape (1)", "eggbox (10)"];
    let mut frames = 0;
    for name in objects {
        let n: usize = row(&md, name)[1].parse().unwrap();
        assert!(n <= 3);
        frames += n;
    }
    assert!(frames >= 4, "too many frames left out: {md}");
    // The three tables: per object and pooled, Direct, BB, and BB refined
    // with a mask and a colour rendering.
    let mut cells = Vec::new();
    for title in [AT5, AT15, MEDIAN] {
        let t = section(&md, title);
        assert_eq!(
            row(t, "object"),
            ["object", "frames", "Direct", "BB", "Mask Ref.", "RGB Ref."],
            "{t}"
        );
        let mut rows = Vec::new();
        for name in objects.iter().chain(&["all (pooled)"]) {
            let r = row(t, name);
            assert_eq!(r.len(), 6, "{r:?}");
            assert_eq!(r[1], row(&md, name)[1], "{title}: frames of {name}");
            let v: Vec<f64> = r[2..]
                .iter()
                .map(|c| if title == MEDIAN { median(c) } else { rate(c) })
                .collect();
            rows.push(v);
        }
        cells.push(rows);
    }
    assert_eq!(
        row(section(&md, AT5), "all (pooled)")[1],
        frames.to_string()
    );
    // Within 15 px is a looser test than within 5 px, cell by cell.
    for (r5, r15) in cells[0].iter().zip(&cells[1]) {
        for (a5, a15) in r5.iter().zip(r15) {
            assert!(a15 >= a5, "{r5:?} @5px, {r15:?} @15px");
        }
    }
    // The ablation: BB with and without symmetry handling at 5 px, 15 px and
    // the median; its 'with' cells are the main tables' BB cells.
    let abl = section(&md, "Symmetric objects");
    assert_eq!(
        row(abl, "object"),
        [
            "object",
            "frames",
            "with, 5 px",
            "without, 5 px",
            "with, 15 px",
            "without, 15 px",
            "with, median px",
            "without, median px"
        ],
        "{abl}"
    );
    for name in ["eggbox (10)", "all (pooled)"] {
        let r = row(abl, name);
        assert_eq!(r.len(), 8, "{r:?}");
        assert_eq!(r[1], row(&md, "eggbox (10)")[1]);
        rate(&r[2]);
        rate(&r[3]);
        rate(&r[4]);
        rate(&r[5]);
        median(&r[6]);
        median(&r[7]);
        for (i, title) in [AT5, AT15, MEDIAN].iter().enumerate() {
            assert_eq!(r[2 + 2 * i], row(section(&md, title), "eggbox (10)")[3]);
        }
    }
    assert!(!abl.contains("ape (1)"), "{abl}");

    // A set without a Direct head or refiners: those columns are '-' in
    // every table, and there is no ablation.
    let md2 = dir.join("t2.md");
    ok(&[
        "table1",
        "--weights",
        s(&b),
        "--samples",
        "2",
        "--out",
        s(&md2),
    ]);
    let md2 = std::fs::read_to_string(&md2).unwrap();
    for title in [AT5, AT15, MEDIAN] {
        for name in ["eggbox (10)", "all (pooled)"] {
            let r = row(section(&md2, title), name);
            assert_eq!(
                (r[2].as_str(), r[4].as_str(), r[5].as_str()),
                ("-", "-", "-"),
                "{title}: {r:?}"
            );
            assert_ne!(r[3], "-", "{title}: {r:?}");
        }
    }
    assert!(md2.contains("no Direct head"), "{md2}");
    assert!(
        md2.contains("Not measured: give `--weights-nosym`"),
        "{md2}"
    );

    // The training seed (0) is refused: the frames would not be held out.
    let bad = dir.join("bad.md");
    let o = bb8(&[
        "table1",
        "--weights",
        s(&a),
        "--seed",
        "0",
        "--samples",
        "2",
        "--out",
        s(&bad),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.starts_with("error: ") && err.contains("--seed must differ"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1);
    assert!(!bad.exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
