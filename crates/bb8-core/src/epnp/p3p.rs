//! Grunert's P3P (three points, up to four poses) and the real roots of a
//! polynomial of degree ≤ 4. EPnP uses them only for n = 4 non-coplanar
//! points, where its 8 × 12 system leaves a kernel of dimension ≥ 4 that the
//! β linearisations do not cover (see the module docs of [`super`]).
//!
//! Reference: R. M. Haralick, C.-N. Lee, K. Ottenberg, M. Nölle, "Review and
//! analysis of solutions of the three point perspective pose estimation
//! problem", IJCV 13(3), 1994 — Grunert's solution, §2.1.

use nalgebra::{Matrix3, Point3, Vector3};

use crate::{math, nearest_rotation, ObjToCam};

/// At most four real solutions of the P3P quartic.
pub(super) const P3P_MAX_SOLUTIONS: usize = 4;

/// A leading coefficient below this fraction of the largest one is dropped
/// (the polynomial has a root near infinity, which no pose can use).
const POLY_LEAD_REL_EPS: f64 = 1e-14;

/// A critical point whose value is within this fraction of the polynomial's
/// magnitude there counts as a (double) root: tangency survives round-off.
const POLY_DOUBLE_ROOT_REL_EPS: f64 = 1e-12;

/// Roots closer than this (relative) are one root: round-off splits a double
/// root into a close pair; as poses the two would be the same.
const POLY_MERGE_REL: f64 = 1e-6;

/// Bisection steps per root; 200 halvings reach f64 resolution from any
/// Cauchy bound below 1e300.
const POLY_BISECTION_STEPS: u32 = 200;

/// Newton steps polishing the P3P depths; from Grunert's roots 2 suffice.
const P3P_POLISH_STEPS: u32 = 3;

/// The P3P denominator `2 (cos γ − v cos α)` is rejected when smaller than
/// this (the root does not determine u).
const P3P_DEN_EPS: f64 = 1e-12;

/// Evaluates `c[0] + c[1] x + … + c[deg] x^deg` (Horner).
fn horner(c: &[f64; 5], deg: usize, x: f64) -> f64 {
    let mut acc = c[deg];
    for i in (0..deg).rev() {
        acc = acc * x + c[i];
    }
    acc
}

/// `Σ |c_i| |x|^i`: the size of the terms summed at `x`, to make root tests
/// relative.
fn horner_abs(c: &[f64; 5], deg: usize, x: f64) -> f64 {
    let ax = math::abs(x);
    let mut acc = math::abs(c[deg]);
    for i in (0..deg).rev() {
        acc = acc * ax + math::abs(c[i]);
    }
    acc
}

/// Bisection for the root of `c` in `[lo, hi]`, where the signs at the ends
/// differ. Stops at f64 resolution.
fn bisect(c: &[f64; 5], deg: usize, mut lo: f64, mut hi: f64) -> f64 {
    let f_lo = horner(c, deg, lo);
    for _ in 0..POLY_BISECTION_STEPS {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        let f_mid = horner(c, deg, mid);
        if f_mid == 0.0 {
            return mid;
        }
        if (f_mid < 0.0) == (f_lo < 0.0) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Appends `x` to the ascending roots unless it repeats the last one (a
/// double root found from both sides and as a tangent point) or `out` is full.
fn push_root(out: &mut [f64; 4], n: &mut usize, x: f64) {
    if *n > 0 && math::abs(x - out[*n - 1]) <= POLY_MERGE_REL * (1.0 + math::abs(x)) {
        return;
    }
    if *n < out.len() {
        out[*n] = x;
        *n += 1;
    }
}

/// The real roots of `c[0] + c[1] x + … + c[4] x⁴`, ascending, into `out`;
/// returns how many. A double root is reported once (roots closer than
/// [`POLY_MERGE_REL`] merge).
///
/// Method: the critical points (roots of the derivative, found the same way,
/// recursively) split the line into monotone pieces; each piece whose ends
/// differ in sign holds one root, found by bisection. Robust for any
/// coefficients and allocation-free.
pub(super) fn poly_real_roots(c: &[f64; 5], out: &mut [f64; 4]) -> usize {
    let scale = c.iter().fold(0.0f64, |m, v| m.max(math::abs(*v)));
    if !(scale > 0.0 && scale.is_finite()) {
        return 0;
    }
    let mut deg = 4;
    while deg > 0 && math::abs(c[deg]) <= POLY_LEAD_REL_EPS * scale {
        deg -= 1;
    }
    roots_of_degree(c, deg, out)
}

#[allow(clippy::needless_range_loop)] // k also indexes the intervals
fn roots_of_degree(c: &[f64; 5], deg: usize, out: &mut [f64; 4]) -> usize {
    match deg {
        0 => 0,
        1 => {
            out[0] = -c[0] / c[1];
            1
        }
        _ => {
            // Derivative coefficients and its roots (the critical points).
            let mut d = [0.0; 5];
            for i in 0..deg {
                d[i] = (i + 1) as f64 * c[i + 1];
            }
            let mut crit = [0.0; 4];
            let n_crit = roots_of_degree(&d, deg - 1, &mut crit);
            // Cauchy bound: every real root lies in (−bound, bound).
            let bound = 1.0
                + c[..deg]
                    .iter()
                    .fold(0.0f64, |m, v| m.max(math::abs(*v / c[deg])));
            let mut n = 0;
            let mut lo = -bound;
            for k in 0..=n_crit {
                let hi = if k < n_crit {
                    crit[k].clamp(-bound, bound)
                } else {
                    bound
                };
                let (f_lo, f_hi) = (horner(c, deg, lo), horner(c, deg, hi));
                if (f_lo < 0.0) != (f_hi < 0.0) && hi > lo {
                    push_root(out, &mut n, bisect(c, deg, lo, hi));
                }
                if k < n_crit {
                    if math::abs(f_hi) <= POLY_DOUBLE_ROOT_REL_EPS * horner_abs(c, deg, hi) {
                        push_root(out, &mut n, hi);
                    }
                    lo = hi;
                }
            }
            n
        }
    }
}

/// Grunert's P3P: the poses that put the three object points `p_obj` [mm] on
/// the three unit camera rays `rays`. Writes up to four poses into `out` and
/// returns how many; configurations with coincident points or parallel rays
/// give none.
pub(super) fn p3p_grunert(
    p_obj: &[Point3<f64>; 3],
    rays: &[Vector3<f64>; 3],
    out: &mut [ObjToCam; P3P_MAX_SOLUTIONS],
) -> usize {
    // Side lengths opposite each point and the cosines between rays
    // (Haralick's notation: a = |P2 P3|, α between rays 2 and 3, …).
    let a2 = (p_obj[1] - p_obj[2]).norm_squared();
    let b2 = (p_obj[0] - p_obj[2]).norm_squared();
    let c2 = (p_obj[0] - p_obj[1]).norm_squared();
    if !(a2 > 0.0 && b2 > 0.0 && c2 > 0.0) {
        return 0;
    }
    let cos_a = rays[1].dot(&rays[2]);
    let cos_b = rays[0].dot(&rays[2]);
    let cos_g = rays[0].dot(&rays[1]);
    let amc = (a2 - c2) / b2;
    let apc = (a2 + c2) / b2;
    // Quartic in v = s3 / s1 (Haralick 1994, eq. 9–10), coefficients A0..A4.
    let coeffs = [
        (1.0 + amc) * (1.0 + amc) - 4.0 * a2 / b2 * cos_g * cos_g,
        4.0 * (-amc * (1.0 + amc) * cos_b + 2.0 * a2 / b2 * cos_g * cos_g * cos_b
            - (1.0 - apc) * cos_a * cos_g),
        2.0 * (amc * amc - 1.0
            + 2.0 * amc * amc * cos_b * cos_b
            + 2.0 * (b2 - c2) / b2 * cos_a * cos_a
            - 4.0 * apc * cos_a * cos_b * cos_g
            + 2.0 * (b2 - a2) / b2 * cos_g * cos_g),
        4.0 * (amc * (1.0 - amc) * cos_b - (1.0 - apc) * cos_a * cos_g
            + 2.0 * c2 / b2 * cos_a * cos_a * cos_b),
        (amc - 1.0) * (amc - 1.0) - 4.0 * c2 / b2 * cos_a * cos_a,
    ];
    let mut roots = [0.0; 4];
    let n_roots = poly_real_roots(&coeffs, &mut roots);
    let mut n = 0;
    for &v in &roots[..n_roots] {
        if v <= 0.0 {
            continue;
        }
        // u = s2 / s1 from v (Haralick eq. 11).
        let den = 2.0 * (cos_g - v * cos_a);
        if math::abs(den) < P3P_DEN_EPS {
            continue;
        }
        let u = ((amc - 1.0) * v * v - 2.0 * amc * cos_b * v + 1.0 + amc) / den;
        let q = 1.0 + u * u - 2.0 * u * cos_g;
        if u <= 0.0 || q <= 0.0 {
            continue;
        }
        // Distances along the rays [mm], polished on the three equations.
        let s1 = math::sqrt(c2 / q);
        let d = polish_depths(
            Vector3::new(s1, u * s1, v * s1),
            [a2, b2, c2],
            [cos_a, cos_b, cos_g],
        );
        let p_cam = [rays[0] * d[0], rays[1] * d[1], rays[2] * d[2]];
        if let Some(pose) = align_three(p_obj, &p_cam) {
            out[n] = pose;
            n += 1;
        }
    }
    n
}

/// Newton steps on the law-of-cosines system in the depths `s` [mm]
/// (`s₂² + s₃² − 2 s₂ s₃ cos α = a²`, …): Grunert's elimination loses digits
/// in some configurations, and these steps restore them (as Lambda Twist,
/// Persson & Nordberg 2018, does). A step that does not lower the residual
/// ends it.
fn polish_depths(mut s: Vector3<f64>, sides2: [f64; 3], cos: [f64; 3]) -> Vector3<f64> {
    let [a2, b2, c2] = sides2;
    let [ca, cb, cg] = cos;
    let residual = |s: &Vector3<f64>| {
        Vector3::new(
            s[1] * s[1] + s[2] * s[2] - 2.0 * s[1] * s[2] * ca - a2,
            s[0] * s[0] + s[2] * s[2] - 2.0 * s[0] * s[2] * cb - b2,
            s[0] * s[0] + s[1] * s[1] - 2.0 * s[0] * s[1] * cg - c2,
        )
    };
    let mut r = residual(&s);
    for _ in 0..P3P_POLISH_STEPS {
        #[rustfmt::skip]
        let jac = Matrix3::new(
            0.0, 2.0 * (s[1] - s[2] * ca), 2.0 * (s[2] - s[1] * ca),
            2.0 * (s[0] - s[2] * cb), 0.0, 2.0 * (s[2] - s[0] * cb),
            2.0 * (s[0] - s[1] * cg), 2.0 * (s[1] - s[0] * cg), 0.0,
        );
        let Some(inv) = jac.try_inverse() else {
            break;
        };
        let next = s - inv * r;
        let r_next = residual(&next);
        if r_next.norm_squared() >= r.norm_squared() || !r_next.iter().all(|v| v.is_finite()) {
            break;
        }
        (s, r) = (next, r_next);
    }
    s
}

/// The rigid transform taking three object points to three camera points
/// (Procrustes on the centred sets; exact when the triangles are congruent).
fn align_three(p_obj: &[Point3<f64>; 3], p_cam: &[Vector3<f64>; 3]) -> Option<ObjToCam> {
    let c_obj = (p_obj[0].coords + p_obj[1].coords + p_obj[2].coords) / 3.0;
    let c_cam = (p_cam[0] + p_cam[1] + p_cam[2]) / 3.0;
    let mut h = Matrix3::zeros();
    for (po, pc) in p_obj.iter().zip(p_cam.iter()) {
        h += (pc - c_cam) * (po.coords - c_obj).transpose();
    }
    let r = nearest_rotation(&h).ok()?;
    Some(ObjToCam::new(r, c_cam - r * c_obj))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rotation_error_deg;
    use nalgebra::Rotation3;

    /// (coefficients c0..c4, expected real roots ascending).
    #[allow(clippy::type_complexity)]
    const VECTORS: &[([f64; 5], &[f64])] = &[
        // (x − 1)(x − 2)(x − 3)(x − 4)
        ([24.0, -50.0, 35.0, -10.0, 1.0], &[1.0, 2.0, 3.0, 4.0]),
        // (x² + 1)(x − 0.5)(x + 7): two real roots.
        ([-3.5, 6.5, -2.5, 6.5, 1.0], &[-7.0, 0.5]),
        // Cubic with a zero leading term: (x − 2)(x + 1)(x − 10).
        ([20.0, 8.0, -11.0, 1.0, 0.0], &[-1.0, 2.0, 10.0]),
        // Double root: (x − 1)² (x + 2)(x − 5).
        ([-10.0, 17.0, -3.0, -5.0, 1.0], &[-2.0, 1.0, 5.0]),
        // No real root: x⁴ + 1.
        ([1.0, 0.0, 0.0, 0.0, 1.0], &[]),
        // Linear.
        ([3.0, -1.5, 0.0, 0.0, 0.0], &[2.0]),
    ];
    const TOL: f64 = 1e-7;

    #[test]
    fn poly_roots_match_the_table() {
        for (c, want) in VECTORS {
            let mut out = [0.0; 4];
            let n = poly_real_roots(c, &mut out);
            let near = |a: f64, b: &[f64]| b.iter().any(|x| (a - x).abs() < TOL);
            assert!(
                out[..n].iter().all(|g| near(*g, want)),
                "{c:?} gave {:?}",
                &out[..n]
            );
            assert!(
                want.iter().all(|w| near(*w, &out[..n])),
                "{c:?} gave {:?}",
                &out[..n]
            );
            assert_eq!(n, want.len(), "{c:?} gave {:?}", &out[..n]);
            assert!(out[..n].windows(2).all(|w| w[0] < w[1]), "ascending");
        }
    }

    #[test]
    fn p3p_recovers_the_true_pose_among_its_solutions() {
        let p_obj = [
            Point3::new(-40.0, 10.0, 5.0),
            Point3::new(30.0, -20.0, 15.0),
            Point3::new(5.0, 35.0, -25.0),
        ];
        for (i, euler) in [(0.3, -1.1, 2.4), (2.0, 0.4, -0.7), (-0.2, 0.1, 0.05)]
            .iter()
            .enumerate()
        {
            let gt = ObjToCam::new(
                Rotation3::from_euler_angles(euler.0, euler.1, euler.2),
                Vector3::new(20.0 * i as f64, -30.0, 600.0 + 200.0 * i as f64),
            );
            let rays = p_obj.map(|p| gt.transform_point(&p).coords.normalize());
            let mut sols = [ObjToCam::identity(); P3P_MAX_SOLUTIONS];
            let n = p3p_grunert(&p_obj, &rays, &mut sols);
            assert!(n >= 1);
            let best = sols[..n]
                .iter()
                .map(|s| rotation_error_deg(&s.cam_r_obj, &gt.cam_r_obj))
                .fold(f64::INFINITY, f64::min);
            assert!(best < 1e-6, "case {i}: best of {n} is {best}°");
        }
    }

    #[test]
    fn p3p_rejects_coincident_points() {
        let p = Point3::new(1.0, 2.0, 3.0);
        let rays = [Vector3::z(), Vector3::z(), Vector3::z()];
        let mut sols = [ObjToCam::identity(); P3P_MAX_SOLUTIONS];
        assert_eq!(p3p_grunert(&[p, p, p], &rays, &mut sols), 0);
    }
}
