//! `bb8 table1` end to end with weights trained for a few steps: a set with
//! a Direct head and refiners for the ape and the symmetric eggbox, and a set trained
//! with `--no-symmetry-handling` for the eggbox. The numbers of such weights
//! mean nothing; the test checks the table's shape, that every frame is
//! counted, and the error paths (the real numbers come from long runs).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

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
        "--out",
        s(&b),
    ];
    args.extend(common);
    ok(&args);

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
    assert!(stdout.contains("object 10 (eggbox)"), "{stdout}");
    let md = std::fs::read_to_string(&md_path).unwrap();
    assert!(md.contains("bb8 table1 --weights"), "{md}");
    let header = row(&md, "object");
    assert_eq!(
        header,
        ["object", "frames", "Direct", "BB", "Mask Ref.", "RGB Ref."]
    );
    let mut frames = 0;
    for name in ["ape (1)", "eggbox (10)"] {
        let r = row(&md, name);
        let n: usize = r[1].parse().unwrap();
        assert!(n <= 3);
        frames += n;
        // Direct, BB, and BB refined with a mask and a colour rendering.
        for pct in &r[2..6] {
            let v: f64 = pct.parse().unwrap();
            assert!((0.0..=100.0).contains(&v), "{r:?}");
        }
    }
    assert_eq!(row(&md, "all")[1], frames.to_string());
    assert!(frames >= 4, "too many frames left out: {md}");
    let abl = row(&md, "eggbox (10)");
    assert_eq!(abl.len(), 6);
    assert!(
        md.contains("| object | frames | BB with | BB without |"),
        "{md}"
    );
    let ablation_row = md
        .lines()
        .filter(|l| l.starts_with("| eggbox (10) "))
        .nth(1)
        .unwrap();
    assert_eq!(ablation_row.matches('|').count(), 5, "{ablation_row}");

    // A set without a Direct head: the column is '-', and no ablation.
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
    let r2 = row(&md2, "eggbox (10)");
    assert_eq!(
        (r2[2].as_str(), r2[4].as_str(), r2[5].as_str()),
        ("-", "-", "-")
    );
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
