//! The BOP19 results CSV (`bop_toolkit/docs/bop_challenge_2019.md`):
//!
//! ```text
//! scene_id,im_id,obj_id,score,R,t,time
//! 2,3,1,0.93,r11 r12 r13 r21 r22 r23 r31 r32 r33,tx ty tz,0.52
//! ```
//!
//! `R` is the row-major model-to-camera rotation (9 space-separated values),
//! `t` the translation \[mm\], `time` the wall time spent on the whole image
//! \[s\], equal on every row of that image (a negative time means "not
//! measured", as the toolkit's writer uses −1).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use bb8_core::nalgebra::{Matrix3, Rotation3, Vector3};
use bb8_core::ObjToCam;

use crate::bop::FILE_ROTATION_TOL;
use crate::{DataError, Result};

/// The header line of a BOP19 results file.
pub const RESULTS_HEADER: &str = "scene_id,im_id,obj_id,score,R,t,time";

/// Largest difference between the times of two rows of one image \[s\]
/// (`bop_toolkit` `check_bop_results` and `eval_bop19_pose.py` use 0.001).
pub const TIME_TOLERANCE_S: f64 = 0.001;

/// Number of comma-separated fields of a row.
const FIELDS: usize = 7;

/// One pose estimate: a row of the results CSV.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BopEstimate {
    /// Scene id.
    pub scene_id: u32,
    /// Image id within the scene.
    pub im_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Confidence (higher is more confident).
    pub score: f64,
    /// Model-to-camera rotation, row-major, as stored.
    pub cam_r_m2c: [f64; 9],
    /// Model-to-camera translation \[mm\].
    pub cam_t_m2c_mm: [f64; 3],
    /// Time spent on the image \[s\]; negative when not measured.
    pub time_s: f64,
}

impl BopEstimate {
    /// The pose, with the stored rotation matrix kept exactly (it was checked
    /// to be a rotation within [`FILE_ROTATION_TOL`] when read).
    pub fn pose(&self) -> ObjToCam {
        ObjToCam::new(
            Rotation3::from_matrix_unchecked(Matrix3::from_row_slice(&self.cam_r_m2c)),
            Vector3::from(self.cam_t_m2c_mm),
        )
    }

    /// Builds an estimate from a pose (its rotation written row-major).
    pub fn from_pose(
        scene_id: u32,
        im_id: u32,
        obj_id: u32,
        score: f64,
        pose: &ObjToCam,
        time_s: f64,
    ) -> Self {
        let t = pose.cam_t_obj;
        Self {
            scene_id,
            im_id,
            obj_id,
            score,
            cam_r_m2c: pose.r_row_major(),
            cam_t_m2c_mm: [t.x, t.y, t.z],
            time_s,
        }
    }

    /// Checks that every number is finite and `R` is a rotation; `what` names
    /// the row in the message.
    fn validate(&self, path: &Path, what: &str) -> Result<()> {
        if !self.score.is_finite() {
            return Err(DataError::format(
                path,
                format!("{what}: score is not finite"),
            ));
        }
        if !self.time_s.is_finite() {
            return Err(DataError::format(
                path,
                format!("{what}: time is not finite"),
            ));
        }
        if !self.cam_r_m2c.iter().all(|v| v.is_finite()) {
            return Err(DataError::format(path, format!("{what}: R is not finite")));
        }
        if !self.cam_t_m2c_mm.iter().all(|v| v.is_finite()) {
            return Err(DataError::format(path, format!("{what}: t is not finite")));
        }
        bb8_core::rotation_from_matrix(
            &Matrix3::from_row_slice(&self.cam_r_m2c),
            FILE_ROTATION_TOL,
        )
        .map_err(|e| DataError::geom(path, format!("{what}: R is not a rotation"), e))?;
        Ok(())
    }
}

/// Reads a BOP19 results file. The header line is optional (as in the
/// toolkit); blank lines are skipped. Errors name the file and line.
pub fn read_results(path: impl AsRef<Path>) -> Result<Vec<BopEstimate>> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    parse_results(&text, path)
}

/// Parses the text of a results file; `path` is used in error messages.
pub fn parse_results(text: &str, path: &Path) -> Result<Vec<BopEstimate>> {
    let mut out = Vec::new();
    // First line of each (scene, image) and its time, for the consistency check.
    let mut times: BTreeMap<(u32, u32), (usize, f64)> = BTreeMap::new();
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = raw.trim();
        if line.is_empty() || (line_no == 1 && line == RESULTS_HEADER) {
            continue;
        }
        let what = format!("line {line_no}");
        let est = parse_row(line, path, &what)?;
        est.validate(path, &what)?;
        match times.get(&(est.scene_id, est.im_id)) {
            Some(&(first_line, t)) if (t - est.time_s).abs() > TIME_TOLERANCE_S => {
                return Err(DataError::format(
                    path,
                    format!(
                        "line {line_no}: time {} s differs from {t} s on line {first_line} \
                         for scene {} image {}",
                        est.time_s, est.scene_id, est.im_id
                    ),
                ));
            }
            Some(_) => {}
            None => {
                times.insert((est.scene_id, est.im_id), (line_no, est.time_s));
            }
        }
        out.push(est);
    }
    Ok(out)
}

fn parse_row(line: &str, path: &Path, what: &str) -> Result<BopEstimate> {
    let fields: Vec<&str> = line.split(',').collect();
    if fields.len() != FIELDS {
        return Err(DataError::format(
            path,
            format!(
                "{what}: expected {FIELDS} comma-separated fields ({RESULTS_HEADER}), found {}",
                fields.len()
            ),
        ));
    }
    let id = |k: usize, name: &str| -> Result<u32> {
        fields[k].trim().parse::<u32>().map_err(|_| {
            DataError::format(
                path,
                format!(
                    "{what}: {name} \"{}\" is not an unsigned integer",
                    fields[k]
                ),
            )
        })
    };
    let num = |s: &str, name: &str| -> Result<f64> {
        s.trim()
            .parse::<f64>()
            .map_err(|_| DataError::format(path, format!("{what}: {name} \"{s}\" is not a number")))
    };
    let nums = |k: usize, name: &str, n: usize| -> Result<Vec<f64>> {
        let vals: Vec<&str> = fields[k].split_whitespace().collect();
        if vals.len() != n {
            return Err(DataError::format(
                path,
                format!("{what}: {name} has {} values, expected {n}", vals.len()),
            ));
        }
        vals.iter().map(|s| num(s, name)).collect()
    };
    let r = nums(4, "R", 9)?;
    let t = nums(5, "t", 3)?;
    let mut cam_r_m2c = [0.0; 9];
    cam_r_m2c.copy_from_slice(&r);
    let mut cam_t_m2c_mm = [0.0; 3];
    cam_t_m2c_mm.copy_from_slice(&t);
    Ok(BopEstimate {
        scene_id: id(0, "scene_id")?,
        im_id: id(1, "im_id")?,
        obj_id: id(2, "obj_id")?,
        score: num(fields[3], "score")?,
        cam_r_m2c,
        cam_t_m2c_mm,
        time_s: num(fields[6], "time")?,
    })
}

/// Writes a BOP19 results file with the header. The estimates are checked
/// first (finite, rotations, one time per image); the text goes to a
/// temporary file in the same folder that is then renamed over `path`, so a
/// failure never leaves a half-written file. Floats are written in Rust's
/// shortest round-trip form, so [`read_results`] gives the same values back.
pub fn write_results(path: impl AsRef<Path>, estimates: &[BopEstimate]) -> Result<()> {
    let path = path.as_ref();
    let mut times: BTreeMap<(u32, u32), (usize, f64)> = BTreeMap::new();
    for (i, e) in estimates.iter().enumerate() {
        let what = format!("estimate {i}");
        e.validate(path, &what)?;
        match times.get(&(e.scene_id, e.im_id)) {
            Some(&(first, t)) if (t - e.time_s).abs() > TIME_TOLERANCE_S => {
                return Err(DataError::format(
                    path,
                    format!(
                        "{what}: time {} s differs from {t} s of estimate {first} for scene {} image {}",
                        e.time_s, e.scene_id, e.im_id
                    ),
                ));
            }
            Some(_) => {}
            None => {
                times.insert((e.scene_id, e.im_id), (i, e.time_s));
            }
        }
    }
    let mut text = String::with_capacity(64 + estimates.len() * 200);
    text.push_str(RESULTS_HEADER);
    text.push('\n');
    for e in estimates {
        let r: Vec<String> = e.cam_r_m2c.iter().map(f64::to_string).collect();
        let t: Vec<String> = e.cam_t_m2c_mm.iter().map(f64::to_string).collect();
        text.push_str(&format!(
            "{},{},{},{},{},{},{}\n",
            e.scene_id,
            e.im_id,
            e.obj_id,
            e.score,
            r.join(" "),
            t.join(" "),
            e.time_s
        ));
    }
    write_atomically(path, text.as_bytes())
}

/// Writes `bytes` to a sibling temporary file, syncs it, and renames it over
/// `path`; the temporary file is removed on failure.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let file_name = path
        .file_name()
        .ok_or_else(|| DataError::format(path, "not a file path"))?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(file_name);
    tmp_name.push(format!(".tmp-{}", std::process::id()));
    let tmp: PathBuf = path.with_file_name(tmp_name);
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        DataError::io(path, e)
    })
}

/// Mean over images of the per-image time \[s\], as `eval_bop19_pose.py`
/// computes `bop19_average_time_per_image`; `None` when there is no
/// estimate or some time is negative (not measured). Assumes the one-time-
/// per-image rule that [`read_results`] enforces (the first row's time is
/// used).
pub fn mean_time_per_image_s(estimates: &[BopEstimate]) -> Option<f64> {
    let mut times: BTreeMap<(u32, u32), f64> = BTreeMap::new();
    for e in estimates {
        if e.time_s < 0.0 {
            return None;
        }
        times.entry((e.scene_id, e.im_id)).or_insert(e.time_s);
    }
    if times.is_empty() {
        return None;
    }
    Some(times.values().sum::<f64>() / times.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bop::test_support::TempDir;

    const ROW_A: &str = "2,3,1,0.9,1 0 0 0 1 0 0 0 1,10 -20 800,0.5";
    const ROW_B: &str = "2,3,5,0.4,0 -1 0 1 0 0 0 0 1,1.5 2.5 900.25,0.5";
    const ROW_C: &str = "2,61,1,0.7,1 0 0 0 1 0 0 0 1,0 0 700,1.5";

    fn parse(text: &str) -> Result<Vec<BopEstimate>> {
        parse_results(text, Path::new("results.csv"))
    }

    fn msg(e: DataError) -> String {
        e.to_string()
    }

    #[test]
    fn parses_rows_with_and_without_header() {
        let text = format!("{RESULTS_HEADER}\n{ROW_A}\n{ROW_B}\n\n{ROW_C}\n");
        let ests = parse(&text).unwrap();
        assert_eq!(ests.len(), 3);
        assert_eq!(ests[1].obj_id, 5);
        assert_eq!(ests[1].cam_r_m2c[1], -1.0);
        assert_eq!(ests[1].cam_t_m2c_mm, [1.5, 2.5, 900.25]);
        assert_eq!(ests[2].time_s, 1.5);
        let no_header = parse(&format!("{ROW_A}\n{ROW_C}")).unwrap();
        assert_eq!(no_header.len(), 2);
        assert_eq!(mean_time_per_image_s(&ests), Some(1.0));
    }

    #[test]
    fn bad_rows_name_file_and_line() {
        let cases = [
            (
                format!("{RESULTS_HEADER}\n{ROW_A}\n2,3,1,0.9"),
                "line 3: expected 7",
            ),
            (
                format!("{ROW_A}\nx,3,1,0.9,1 0 0 0 1 0 0 0 1,0 0 1,0.5"),
                "line 2: scene_id",
            ),
            (
                format!("{ROW_A}\n2,3,1,0.9,1 0 0 0 1 0 0 0,0 0 1,0.5"),
                "line 2: R has 8 values",
            ),
            (
                format!("{ROW_A}\n2,3,1,0.9,1 0 0 0 1 0 0 0 1,0 0,0.5"),
                "line 2: t has 2",
            ),
            (
                format!("{ROW_A}\n2,3,1,NaN,1 0 0 0 1 0 0 0 1,0 0 1,0.5"),
                "line 2: score is not finite",
            ),
            (
                format!("{ROW_A}\n2,3,1,0.9,1 0 0 0 1 0 0 0 1,0 nan 1,0.5"),
                "line 2: t is not finite",
            ),
            (
                format!("{ROW_A}\n2,3,1,0.9,2 0 0 0 1 0 0 0 1,0 0 1,0.5"),
                "line 2: R is not a rotation",
            ),
            (
                format!("{ROW_A}\n2,3,1,0.9,1 0 0 0 1 0 0 0 1,0 0 1,abc"),
                "line 2: time \"abc\"",
            ),
            (
                format!("{ROW_A}\n2,3,1,0.9,1 0 0 0 1 0 0 0 1,0 0 1,0.6"),
                "line 2: time 0.6 s differs from 0.5 s on line 1",
            ),
        ];
        for (text, want) in cases {
            let got = msg(parse(&text).unwrap_err());
            assert!(got.starts_with("results.csv: "), "{got}");
            assert!(got.contains(want), "{got} should contain {want}");
        }
        // Within the 1 ms tolerance is fine.
        assert!(parse(&format!(
            "{ROW_A}\n2,3,9,0.9,1 0 0 0 1 0 0 0 1,0 0 1,0.5005"
        ))
        .is_ok());
    }

    #[test]
    fn real_annotation_rotations_are_kept_as_stored() {
        // A row of LM-O's ground truth (image 750, object 5): 1.4e-2 off orthonormal, as LINEMOD's
        // annotations are. It is accepted and its numbers are not changed.
        let row = "2,750,5,1.0,-0.67149847 -0.74655826 -0.02263605 -0.45048134 0.42841167 \
                   -0.78915854 0.59627354 -0.51759666 -0.62117029,-68.99246058 -121.95122534 \
                   1013.80832745,1.0";
        let est = &parse(row).unwrap()[0];
        assert_eq!(est.cam_r_m2c[1], -0.74655826);
        assert_eq!(est.pose().cam_r_obj.matrix()[(2, 2)], -0.62117029);
    }

    #[test]
    fn missing_file_is_io_error() {
        let dir = TempDir::new("results-missing");
        let p = dir.path().join("nope.csv");
        let e = read_results(&p).unwrap_err();
        assert!(matches!(e, DataError::Io { .. }));
        assert_eq!(e.path(), p.as_path());
    }

    #[test]
    fn write_read_round_trip_is_exact() {
        let dir = TempDir::new("results-roundtrip");
        let p = dir.path().join("m_lmo-test.csv");
        let pose = ObjToCam::new(
            Rotation3::from_euler_angles(0.1, 0.2, -2.3),
            Vector3::new(1.0 / 3.0, -7.25, 1234.5678901234),
        );
        let ests = vec![
            BopEstimate::from_pose(2, 3, 1, 0.123456789012345, &pose, 0.25),
            BopEstimate::from_pose(2, 3, 5, 1.0, &pose, 0.25),
            BopEstimate::from_pose(2, 61, 5, 0.5, &ObjToCam::identity(), -1.0),
        ];
        write_results(&p, &ests).unwrap();
        let back = read_results(&p).unwrap();
        assert_eq!(back, ests);
        assert_eq!(mean_time_per_image_s(&back), None, "a time is not measured");
        // No temporary file is left behind.
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1);
    }

    #[test]
    fn writer_refuses_bad_estimates_and_leaves_old_file() {
        let dir = TempDir::new("results-refuse");
        let p = dir.path().join("r.csv");
        let good = BopEstimate::from_pose(2, 3, 1, 0.9, &ObjToCam::identity(), 0.5);
        write_results(&p, &[good]).unwrap();
        let before = std::fs::read_to_string(&p).unwrap();
        let mut nan = good;
        nan.cam_t_m2c_mm[2] = f64::NAN;
        let e = msg(write_results(&p, &[good, nan]).unwrap_err());
        assert!(e.contains("estimate 1: t is not finite"), "{e}");
        let mut other_time = good;
        other_time.obj_id = 5;
        other_time.time_s = 0.7;
        let e = msg(write_results(&p, &[good, other_time]).unwrap_err());
        assert!(e.contains("estimate 1: time 0.7 s differs"), "{e}");
        assert_eq!(std::fs::read_to_string(&p).unwrap(), before);
        // A folder that does not exist: an Io error naming the target path.
        let q = dir.path().join("missing").join("r.csv");
        let e = write_results(&q, &[good]).unwrap_err();
        assert!(matches!(e, DataError::Io { .. }));
        assert_eq!(e.path(), q.as_path());
    }

    #[test]
    fn mean_time_counts_each_image_once() {
        let ests = parse(&format!("{ROW_A}\n{ROW_B}\n{ROW_C}")).unwrap();
        // Images (2,3) at 0.5 s and (2,61) at 1.5 s: mean 1.0, not (0.5+0.5+1.5)/3.
        assert_eq!(mean_time_per_image_s(&ests), Some(1.0));
        assert_eq!(mean_time_per_image_s(&[]), None);
    }
}
