//! Eigen-decomposition of a small symmetric matrix: Householder reduction to
//! tridiagonal form, then the implicit QL algorithm with shifts (EISPACK
//! `tred2` / `tql2`, after the public-domain JAMA translation), on fixed-size
//! arrays.
//!
//! Why not `nalgebra::SymmetricEigen`: the EPnP steps are generic over the
//! number of control points (`const NC` = 4, or 3 when planar), and nalgebra's
//! decomposition cannot be called from such code (its bounds need typenum
//! sizes); this one can. The tests check it against nalgebra.

// The index form of EISPACK is kept, loop for loop, so that it can be
// checked against the reference.
#![allow(clippy::needless_range_loop)]

use crate::math;

/// QL sweeps allowed per eigenvalue; EISPACK's `tql2` stops at 30.
const QL_MAX_SWEEPS: u32 = 30;

/// Eigenvalues (unsorted) and eigenvectors of the symmetric `a` (only its
/// lower triangle is read): `vectors[i]` is the unit eigenvector of
/// `values[i]`. `None` when the QL iteration does not converge (non-finite
/// input).
pub(super) fn symmetric_eigen<const N: usize>(
    a: &[[f64; N]; N],
) -> Option<([f64; N], [[f64; N]; N])> {
    let mut v = *a;
    let mut d = [0.0; N];
    let mut e = [0.0; N];
    tred2(&mut v, &mut d, &mut e);
    // tql2 rotates pairs of eigenvectors: keep them as rows, contiguous.
    let mut vt = [[0.0; N]; N];
    for (i, row) in vt.iter_mut().enumerate() {
        for (k, x) in row.iter_mut().enumerate() {
            *x = v[k][i];
        }
    }
    tql2(&mut vt, &mut d, &mut e)?;
    Some((d, vt))
}

/// Householder tridiagonalisation: on return `d` is the diagonal, `e[1..]`
/// the subdiagonal and `v` the orthogonal transform.
fn tred2<const N: usize>(v: &mut [[f64; N]; N], d: &mut [f64; N], e: &mut [f64; N]) {
    // Symmetrise from the lower triangle.
    for i in 0..N {
        for j in 0..i {
            v[j][i] = v[i][j];
        }
    }
    d.copy_from_slice(&v[N - 1]);
    for i in (1..N).rev() {
        let mut scale = 0.0;
        let mut h = 0.0;
        for dk in &d[..i] {
            scale += math::abs(*dk);
        }
        if scale == 0.0 {
            e[i] = d[i - 1];
            for j in 0..i {
                d[j] = v[i - 1][j];
                v[i][j] = 0.0;
                v[j][i] = 0.0;
            }
        } else {
            for dk in &mut d[..i] {
                *dk /= scale;
                h += *dk * *dk;
            }
            let mut f = d[i - 1];
            let mut g = math::sqrt(h);
            if f > 0.0 {
                g = -g;
            }
            e[i] = scale * g;
            h -= f * g;
            d[i - 1] = f - g;
            for ej in &mut e[..i] {
                *ej = 0.0;
            }
            for j in 0..i {
                f = d[j];
                v[j][i] = f;
                g = e[j] + v[j][j] * f;
                for k in j + 1..i {
                    g += v[k][j] * d[k];
                    e[k] += v[k][j] * f;
                }
                e[j] = g;
            }
            f = 0.0;
            for j in 0..i {
                e[j] /= h;
                f += e[j] * d[j];
            }
            let hh = f / (h + h);
            for j in 0..i {
                e[j] -= hh * d[j];
            }
            for j in 0..i {
                f = d[j];
                g = e[j];
                for k in j..i {
                    v[k][j] -= f * e[k] + g * d[k];
                }
                d[j] = v[i - 1][j];
                v[i][j] = 0.0;
            }
        }
        d[i] = h;
    }
    // Accumulate the transformations.
    for i in 0..N - 1 {
        v[N - 1][i] = v[i][i];
        v[i][i] = 1.0;
        let h = d[i + 1];
        if h != 0.0 {
            for k in 0..i + 1 {
                d[k] = v[k][i + 1] / h;
            }
            for j in 0..i + 1 {
                let mut g = 0.0;
                for k in 0..i + 1 {
                    g += v[k][i + 1] * v[k][j];
                }
                for k in 0..i + 1 {
                    v[k][j] -= g * d[k];
                }
            }
        }
        for row in v.iter_mut().take(i + 1) {
            row[i + 1] = 0.0;
        }
    }
    for j in 0..N {
        d[j] = v[N - 1][j];
        v[N - 1][j] = 0.0;
    }
    v[N - 1][N - 1] = 1.0;
    e[0] = 0.0;
}

/// Implicit QL on the tridiagonal `(d, e)`, accumulating into `vt` (the
/// transform of [`tred2`], transposed). On return `d` holds the eigenvalues and
/// the rows of `vt` the eigenvectors.
fn tql2<const N: usize>(vt: &mut [[f64; N]; N], d: &mut [f64; N], e: &mut [f64; N]) -> Option<()> {
    for i in 1..N {
        e[i - 1] = e[i];
    }
    e[N - 1] = 0.0;
    let mut f = 0.0;
    let mut tst1 = 0.0f64;
    for l in 0..N {
        tst1 = tst1.max(math::abs(d[l]) + math::abs(e[l]));
        let mut m = l;
        while m < N - 1 && math::abs(e[m]) > f64::EPSILON * tst1 {
            m += 1;
        }
        if m > l {
            let mut sweeps = 0;
            loop {
                sweeps += 1;
                if sweeps > QL_MAX_SWEEPS {
                    return None;
                }
                // Implicit shift.
                let mut g = d[l];
                let mut p = (d[l + 1] - g) / (2.0 * e[l]);
                // √(p² + 1) and √(p² + e²) below: MᵀM is scale-free (its
                // entries are O(n), barycentric coordinates being normalised)
                // and the covariance is in mm², so no square overflows.
                let mut r = math::sqrt(p * p + 1.0);
                if p < 0.0 {
                    r = -r;
                }
                d[l] = e[l] / (p + r);
                d[l + 1] = e[l] * (p + r);
                let dl1 = d[l + 1];
                let mut h = g - d[l];
                for di in &mut d[l + 2..] {
                    *di -= h;
                }
                f += h;
                // Implicit QL transformation.
                p = d[m];
                let (mut c, mut c2, mut c3) = (1.0, 1.0, 1.0);
                let el1 = e[l + 1];
                let (mut s, mut s2) = (0.0, 0.0);
                for i in (l..m).rev() {
                    c3 = c2;
                    c2 = c;
                    s2 = s;
                    g = c * e[i];
                    h = c * p;
                    r = math::sqrt(p * p + e[i] * e[i]);
                    e[i + 1] = s * r;
                    s = e[i] / r;
                    c = p / r;
                    p = c * d[i] - s * g;
                    d[i + 1] = h + s * (c * g + s * d[i]);
                    let (lo, hi) = vt.split_at_mut(i + 1);
                    for (a, b) in lo[i].iter_mut().zip(hi[0].iter_mut()) {
                        let h = *b;
                        *b = s * *a + c * h;
                        *a = c * *a - s * h;
                    }
                }
                p = -s * s2 * c3 * el1 * e[l] / dl1;
                e[l] = s * p;
                d[l] = c * p;
                if !(math::abs(e[l]) > f64::EPSILON * tst1) {
                    break;
                }
            }
        }
        d[l] += f;
        e[l] = 0.0;
    }
    d.iter().all(|x| x.is_finite()).then_some(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{SMatrix, SymmetricEigen};

    /// Max |A v − λ v| and max |vᵢ·vⱼ − δᵢⱼ| over the decomposition.
    fn residuals<const N: usize>(
        a: &[[f64; N]; N],
        vals: &[f64; N],
        vecs: &[[f64; N]; N],
    ) -> (f64, f64) {
        let (mut res, mut orth) = (0.0f64, 0.0f64);
        for i in 0..N {
            for r in 0..N {
                let av: f64 = (0..N).map(|c| a[r][c] * vecs[i][c]).sum();
                res = res.max((av - vals[i] * vecs[i][r]).abs());
            }
            for j in 0..N {
                let dot: f64 = (0..N).map(|c| vecs[i][c] * vecs[j][c]).sum();
                orth = orth.max((dot - if i == j { 1.0 } else { 0.0 }).abs());
            }
        }
        (res, orth)
    }

    /// Checks the decomposition of `m` and its eigenvalues against
    /// nalgebra's (computed at the concrete call site: its bounds cannot be
    /// named generically).
    fn check<const N: usize>(m: SMatrix<f64, N, N>, nalgebra_values: &[f64]) {
        let a: [[f64; N]; N] = core::array::from_fn(|r| core::array::from_fn(|c| m[(r, c)]));
        let (vals, vecs) = symmetric_eigen(&a).unwrap();
        let scale = m.amax();
        let (res, orth) = residuals(&a, &vals, &vecs);
        assert!(res <= 1e-12 * scale, "residual {res}");
        assert!(orth < 1e-12, "orthogonality {orth}");
        let mut ours = vals;
        ours.sort_unstable_by(f64::total_cmp);
        let mut want: [f64; N] = core::array::from_fn(|i| nalgebra_values[i]);
        want.sort_unstable_by(f64::total_cmp);
        for (o, w) in ours.iter().zip(want.iter()) {
            assert!((o - w).abs() <= 1e-11 * scale, "{o} vs {w}");
        }
    }

    macro_rules! check {
        ($m:expr) => {{
            let m = $m;
            check(m, SymmetricEigen::new(m).eigenvalues.as_slice());
        }};
    }

    #[test]
    fn matches_nalgebra_on_dense_and_structured_matrices() {
        // Dense PSD, rank-deficient PSD (EPnP's case), diagonal, repeated
        // eigenvalues, zero.
        let b =
            SMatrix::<f64, 12, 12>::from_fn(|i, j| (((i * 7 + j * 3) % 11) as f64 - 5.0) * 0.37);
        check!(b * b.transpose());
        let thin = SMatrix::<f64, 12, 5>::from_fn(|i, j| ((i * 5 + j * 13) % 7) as f64 - 3.0);
        check!(thin * thin.transpose());
        check!(SMatrix::<f64, 12, 12>::from_diagonal(
            &nalgebra::SVector::from_fn(|i, _| i as f64 - 4.0),
        ));
        check!(SMatrix::<f64, 9, 9>::identity() * 3.0);
        check!(SMatrix::<f64, 9, 9>::zeros());
        let c = SMatrix::<f64, 3, 3>::new(4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0);
        check!(c);
    }

    #[test]
    fn rejects_non_finite_input() {
        let mut a = [[1.0; 4]; 4];
        a[2][1] = f64::NAN;
        assert!(symmetric_eigen(&a).is_none());
    }
}
