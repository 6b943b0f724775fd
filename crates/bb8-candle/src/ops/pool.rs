//! 2×2 max pooling and 2× nearest upsampling with correct gradients.
//!
//! candle 0.11.1's `max_pool2d` backward scales the gradient by 1/(kh·kw), and its
//! `upsample_nearest2d` backward overwrites instead of accumulating when the input has other
//! consumers (see shared/notes/candle-cpu.md §1.2). These replacements are checked by finite
//! differences in `tests/pool.rs`.

use candle_core::backend::BackendStorage;
use candle_core::{
    bail, CpuStorage, CustomOp1, CustomOp2, DType, Layout, Result, Shape, Tensor, WithDType,
};

use super::strided::View4;

/// 2×2 max pooling with stride 2 of `x` `[n, c, h, w]`, giving `[n, c, h / 2, w / 2]`; an odd
/// last row or column is dropped, as in candle's and PyTorch's `max_pool2d(2)`. Fails when
/// `h` or `w` is below 2.
///
/// The gradient goes to one element per window, the first maximum in row-major order
/// (PyTorch's rule), so tied windows such as all-zero ReLU outputs are not counted four times.
/// A NaN in a window is its maximum. Non-CPU devices and dtypes other than f32/f64 use a
/// reshape + max formulation, whose gradient goes to every tied element.
pub fn max_pool2x2(x: &Tensor) -> Result<Tensor> {
    if x.device().is_cpu() && matches!(x.dtype(), DType::F32 | DType::F64) {
        return x.apply_op1(MaxPool2x2);
    }
    let (n, c, h, w) = x.dims4()?;
    let (h2, w2) = (h / 2, w / 2);
    x.narrow(2, 0, 2 * h2)?
        .narrow(3, 0, 2 * w2)?
        .reshape((n, c, h2, 2, w2, 2))?
        .max(5)?
        .max(3)
}

/// 2× nearest-neighbour upsampling of `x` `[n, c, h, w]` to `[n, c, 2h, 2w]`, built from a
/// broadcast so that its gradient (a 2×2 sum) accumulates like any other op's.
pub fn upsample_nearest2x(x: &Tensor) -> Result<Tensor> {
    let (n, c, h, w) = x.dims4()?;
    x.reshape((n, c, h, 1, w, 1))?
        .broadcast_as((n, c, h, 2, w, 2))?
        .reshape((n, c, 2 * h, 2 * w))
}

/// `b` if it is larger than `a` or NaN, else `a`: a maximum that propagates NaN.
#[inline]
fn nan_max<T: WithDType>(a: T, b: T) -> T {
    // `b != b` is true only for NaN.
    #[allow(clippy::eq_op)]
    let b_is_nan = b != b;
    if b > a || b_is_nan {
        b
    } else {
        a
    }
}

/// Index `0..4` (row-major in the window) and value of the first maximum of `v`; the first NaN
/// wins over every number.
#[inline]
fn first_max4<T: WithDType>(v: [T; 4]) -> (usize, T) {
    let mut best = (0, v[0]);
    for (k, &x) in v.iter().enumerate().skip(1) {
        #[allow(clippy::eq_op)]
        let best_is_nan = best.1 != best.1;
        if !best_is_nan && nan_max(best.1, x) != best.1 {
            best = (k, x);
        }
    }
    best
}

/// The four values of the 2×2 window at input `(2 oh, 2 ow)` of the plane starting at `plane`.
#[inline]
fn window<T: WithDType>(x: &View4<'_, T>, plane: usize, oh: usize, ow: usize) -> [T; 4] {
    let at = plane + 2 * oh * x.stride[2] + 2 * ow * x.stride[3];
    let (sh, sw) = (x.stride[2], x.stride[3]);
    [
        x.data[at],
        x.data[at + sw],
        x.data[at + sh],
        x.data[at + sh + sw],
    ]
}

fn pool_dims(l: &Layout) -> Result<[usize; 4]> {
    let &[n, c, h, w] = l.dims() else {
        bail!("max_pool2x2: expected an NCHW tensor, got {:?}", l.dims())
    };
    if h < 2 || w < 2 {
        bail!("max_pool2x2: input {h}x{w} has no complete 2x2 window")
    }
    Ok([n, c, h / 2, w / 2])
}

fn pool_fwd<T: WithDType>(s: &CpuStorage, l: &Layout) -> Result<CpuStorage> {
    let x = View4::<T>::new(s, l)?;
    let [n, c, h2, w2] = pool_dims(l)?;
    let mut y = Vec::with_capacity(n * c * h2 * w2);
    for a in 0..n {
        for b in 0..c {
            let plane = x.plane(a, b);
            for oh in 0..h2 {
                let top = plane + 2 * oh * x.stride[2];
                if x.stride[3] == 1 {
                    // Two input rows as slices: a branch-free loop the compiler vectorises.
                    let t = &x.data[top..top + 2 * w2];
                    let u = &x.data[top + x.stride[2]..top + x.stride[2] + 2 * w2];
                    y.extend(
                        t.chunks_exact(2)
                            .zip(u.chunks_exact(2))
                            .map(|(t, u)| nan_max(nan_max(t[0], t[1]), nan_max(u[0], u[1]))),
                    );
                } else {
                    y.extend((0..w2).map(|ow| first_max4(window(&x, plane, oh, ow)).1));
                }
            }
        }
    }
    Ok(T::to_cpu_storage_owned(y))
}

fn pool_bwd<T: WithDType>(
    xs: &CpuStorage,
    xl: &Layout,
    dys: &CpuStorage,
    dyl: &Layout,
) -> Result<CpuStorage> {
    let x = View4::<T>::new(xs, xl)?;
    let dims = pool_dims(xl)?;
    let [n, c, h2, w2] = dims;
    let Some((dy_start, _)) = dyl.contiguous_offsets().filter(|_| dyl.dims() == dims) else {
        bail!(
            "max_pool2x2 backward: gradient must be contiguous {dims:?}, got {:?}",
            dyl.dims()
        )
    };
    let dy = &T::cpu_storage_as_slice(dys)?[dy_start..];
    let [_, _, h, w] = x.dims;
    let mut dx = vec![T::from_f64(0.0); n * c * h * w];
    let mut i = 0;
    for a in 0..n {
        for b in 0..c {
            let plane = x.plane(a, b);
            let out_plane = (a * c + b) * h * w;
            for oh in 0..h2 {
                for ow in 0..w2 {
                    let (k, _) = first_max4(window(&x, plane, oh, ow));
                    dx[out_plane + (2 * oh + k / 2) * w + 2 * ow + k % 2] += dy[i];
                    i += 1;
                }
            }
        }
    }
    Ok(T::to_cpu_storage_owned(dx))
}

/// Forward op of [`max_pool2x2`].
#[derive(Debug, Clone, Copy)]
struct MaxPool2x2;

impl CustomOp1 for MaxPool2x2 {
    fn name(&self) -> &'static str {
        "bb8-max-pool2x2"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let y = match s {
            CpuStorage::F32(_) => pool_fwd::<f32>(s, l)?,
            CpuStorage::F64(_) => pool_fwd::<f64>(s, l)?,
            _ => bail!("max_pool2x2: f32 or f64 expected, got {:?}", s.dtype()),
        };
        Ok((y, Shape::from(pool_dims(l)?.to_vec())))
    }

    fn bwd(&self, x: &Tensor, _y: &Tensor, dy: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(
            x.apply_op2_no_bwd(&dy.contiguous()?, &MaxPool2x2Grad)?,
        ))
    }
}

/// Backward op of [`max_pool2x2`]: `(x, dy) → dx`, routing each gradient to its window's argmax.
#[derive(Debug, Clone, Copy)]
struct MaxPool2x2Grad;

impl CustomOp2 for MaxPool2x2Grad {
    fn name(&self) -> &'static str {
        "bb8-max-pool2x2-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let dx = match (s1, s2) {
            (CpuStorage::F32(_), CpuStorage::F32(_)) => pool_bwd::<f32>(s1, l1, s2, l2)?,
            (CpuStorage::F64(_), CpuStorage::F64(_)) => pool_bwd::<f64>(s1, l1, s2, l2)?,
            (a, b) => bail!(
                "max_pool2x2 backward: f32 or f64 of one dtype expected, got {:?} and {:?}",
                a.dtype(),
                b.dtype()
            ),
        };
        Ok((dx, l1.shape().clone()))
    }
}
