//! The symmetry transforms that MSSD and MSPD minimise over, built from a
//! `models_info.json` entry exactly as `bop_toolkit`'s
//! `misc.get_symmetry_transformations` builds them.
//!
//! The set is the identity plus every discrete symmetry (as stored), each
//! combined with every step of every discretised continuous symmetry:
//! `R = R_c R_d`, `t = R_c t_d + t_c`. A continuous symmetry about the axis
//! `a` through `o` becomes `n = ⌈π / max_sym_disc_step⌉` rotations by
//! `i · 2π / n` (`i = 0 … n−1`) with `t_c = −R_c o + o`; `max_sym_disc_step`
//! is the largest step, as a fraction of the diameter, that the vertex
//! farthest from the axis travels between two rotations.

use bb8_core::nalgebra::{Matrix3, Rotation3, Vector3};
use bb8_core::{math, ObjToCam};
use bb8_data::bop::{discrete_symmetry_transform, ContinuousSymmetry, ModelInfo};

use crate::{EvalError, Result};

/// BOP19's `max_sym_disc_step` (`scripts/eval_bop19_pose.py`).
pub const BOP19_MAX_SYM_DISC_STEP: f64 = 0.01;

/// The object's symmetry transforms (object frame to object frame), the
/// identity first. Errors on a step outside (0, π].
pub fn symmetry_transforms(info: &ModelInfo, max_sym_disc_step: f64) -> Result<Vec<ObjToCam>> {
    let mut discrete = vec![ObjToCam::identity()];
    discrete.extend(
        info.symmetries_discrete
            .iter()
            .map(discrete_symmetry_transform),
    );
    if info.symmetries_continuous.is_empty() {
        return Ok(discrete);
    }
    if !(max_sym_disc_step > 0.0 && max_sym_disc_step <= core::f64::consts::PI) {
        return Err(EvalError::inconsistent(format!(
            "max_sym_disc_step {max_sym_disc_step} is outside (0, pi]"
        )));
    }
    let steps = math::ceil(core::f64::consts::PI / max_sym_disc_step) as usize;
    let step_rad = 2.0 * core::f64::consts::PI / steps as f64;
    let mut continuous = Vec::with_capacity(steps * info.symmetries_continuous.len());
    for sym in &info.symmetries_continuous {
        for i in 0..steps {
            continuous.push(continuous_step(sym, i as f64 * step_rad));
        }
    }
    let mut out = Vec::with_capacity(discrete.len() * continuous.len());
    for d in &discrete {
        for c in &continuous {
            out.push(c.compose(d));
        }
    }
    Ok(out)
}

/// The rotation by `angle_rad` about `sym.axis` through `sym.offset_mm`, with
/// the Rodrigues form of the toolkit's `transform.rotation_matrix`:
/// `R = cos·I + (1 − cos)·a aᵀ + sin·[a]×` for the unit axis `a`.
fn continuous_step(sym: &ContinuousSymmetry, angle_rad: f64) -> ObjToCam {
    let a = Vector3::from(sym.axis);
    let a = a / a.norm();
    let (s, c) = (math::sin(angle_rad), math::cos(angle_rad));
    let cross = Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0);
    let r = Matrix3::from_diagonal_element(c) + a * a.transpose() * (1.0 - c) + cross * s;
    let o = Vector3::from(sym.offset_mm);
    let t = -(r * o) + o;
    ObjToCam::new(Rotation3::from_matrix_unchecked(r), t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use bb8_core::nalgebra::Point3;
    use bb8_core::Bbox3;

    fn info(discrete: Vec<[f64; 16]>, continuous: Vec<ContinuousSymmetry>) -> ModelInfo {
        ModelInfo {
            diameter_mm: 100.0,
            bbox: Bbox3::from_extents([-1.0; 3], [2.0; 3]).unwrap(),
            symmetries_discrete: discrete,
            symmetries_continuous: continuous,
        }
    }

    #[test]
    fn asymmetric_object_has_only_the_identity() {
        let s = symmetry_transforms(&info(vec![], vec![]), 0.01).unwrap();
        assert_eq!(s, vec![ObjToCam::identity()]);
    }

    #[test]
    fn discrete_symmetry_is_kept_as_stored() {
        let m = [
            -0.999964,
            -0.00333777,
            -0.0077452,
            0.232611,
            0.00321462,
            -0.999869,
            0.0158593,
            0.694388,
            -0.00779712,
            0.0158338,
            0.999844,
            -0.0792063,
            0.0,
            0.0,
            0.0,
            1.0,
        ];
        let s = symmetry_transforms(&info(vec![m], vec![]), 0.01).unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(s[1].cam_r_obj.matrix()[(1, 2)], 0.0158593);
        assert_eq!(s[1].cam_t_obj, Vector3::new(0.232611, 0.694388, -0.0792063));
    }

    #[test]
    fn continuous_symmetry_is_discretised_like_the_toolkit() {
        // Axis z through (5, 0, 0): ⌈π / 0.01⌉ = 315 steps, times 2 for the
        // discrete half turn about x through the origin.
        let half_x = [
            1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
        ];
        let cont = ContinuousSymmetry {
            axis: [0.0, 0.0, 2.0],
            offset_mm: [5.0, 0.0, 0.0],
        };
        let s = symmetry_transforms(&info(vec![half_x], vec![cont]), 0.01).unwrap();
        assert_eq!(s.len(), 2 * 315);
        // Step 0 is the identity; every step keeps the axis point fixed.
        assert!((s[0].cam_r_obj.matrix() - Matrix3::identity()).amax() < 1e-15);
        let on_axis = Point3::new(5.0, 0.0, 3.0);
        for t in &s[..315] {
            assert!((t.transform_point(&on_axis) - on_axis).norm() < 1e-12);
        }
        // Step 1 rotates by 2π/315 about +z.
        let angle = bb8_core::rotation_error_deg(&s[1].cam_r_obj, &Rotation3::identity());
        assert!((angle - 360.0 / 315.0).abs() < 1e-9);
        let p = Point3::new(6.0, 0.0, 0.0);
        let q = s[1].transform_point(&p);
        assert!(q.y > 0.0, "right-handed about +z");
        // The second half is continuous ∘ discrete.
        let d = ObjToCam::new(
            Rotation3::from_matrix_unchecked(Matrix3::new(
                1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0,
            )),
            Vector3::zeros(),
        );
        let expect = s[7].compose(&d);
        assert!((s[315 + 7].cam_r_obj.matrix() - expect.cam_r_obj.matrix()).amax() < 1e-15);
        assert!(symmetry_transforms(&info(vec![], vec![cont]), 0.0).is_err());
    }
}
