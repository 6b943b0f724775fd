//! Convolution, bias and activation as one candle op, forward and backward.
//!
//! As separate candle ops, a conv layer's bias add and ReLU cost three extra passes over the
//! output forward, and backward a strided sum over `(n, h, w)` for the bias gradient plus the
//! mask, compare, cast and multiply of candle's ReLU gradient, each with its own allocation
//! and gradient accumulator. Here the forward adds the bias and clamps each GEMM output block
//! while it is in cache, and the backward masks the output gradient and sums it per channel in
//! one pass each.

use candle_core::backend::BackendStorage;
use candle_core::{bail, CpuStorage, CustomOp1, CustomOp2, CustomOp3, DType, Layout, Result};
use candle_core::{Shape, Tensor, WithDType};

use super::conv::{conv2d, conv_backward, forward};
use super::direct::DirectConv;
use super::epilogue::{Activation, Epilogue};
use super::geom::ConvGeom;
use super::params::ConvParams;

/// `act(conv2d(x, w) + bias)` with the bias `[c_out]` broadcast over images and pixels, as one
/// op; differentiable in `x`, `w` and `bias`.
///
/// The forward is exactly `conv2d(x, w, cfg)`, then `broadcast_add` of the bias, then candle's
/// `relu` (the same f32 operations in the same order). The ReLU gradient passes where the
/// output is positive (PyTorch's rule); candle's `relu` also passes it where the
/// pre-activation is exactly 0, which is the only difference. Devices other than the CPU and
/// dtypes other than f32/f64 run the three candle ops instead.
pub fn conv2d_bias_act(
    x: &Tensor,
    w: &Tensor,
    bias: Option<&Tensor>,
    cfg: ConvParams,
    act: Activation,
) -> Result<Tensor> {
    let fast = x.device().is_cpu() && matches!(x.dtype(), DType::F32 | DType::F64);
    if !fast {
        let mut y = conv2d(x, w, cfg)?;
        if let Some(b) = bias {
            y = y.broadcast_add(&b.reshape((1, b.elem_count(), 1, 1))?)?;
        }
        return match act {
            Activation::Identity => Ok(y),
            Activation::Relu => y.relu(),
        };
    }
    let c_out = w.dims4()?.0;
    let bias = match bias {
        Some(b) if b.dims() == [c_out] => b.contiguous()?,
        Some(b) => bail!(
            "conv2d_bias_act: bias {:?} for {c_out} output channels",
            b.dims()
        ),
        None if act == Activation::Identity => return conv2d(x, w, cfg),
        None => Tensor::zeros(c_out, x.dtype(), x.device())?,
    };
    x.apply_op3(w, &bias, ConvBiasAct { params: cfg, act })
}

/// Forward op: `(x, w, b) → act(conv(x, w) + b)`.
#[derive(Debug, Clone, Copy)]
struct ConvBiasAct {
    params: ConvParams,
    act: Activation,
}

/// The contiguous `[c_out]` bias inside its storage.
fn bias_slice<'a, T: WithDType>(s: &'a CpuStorage, l: &Layout, c_out: usize) -> Result<&'a [T]> {
    let data = T::cpu_storage_as_slice(s)?;
    match l.contiguous_offsets() {
        Some((a, b)) if l.dims() == [c_out] && b <= data.len() => Ok(&data[a..b]),
        _ => bail!(
            "conv2d_bias_act: bias must be a contiguous [{c_out}], got {:?}",
            l.dims()
        ),
    }
}

fn forward_fused<T: DirectConv>(
    g: &ConvGeom,
    act: Activation,
    (xs, xl): (&CpuStorage, &Layout),
    (ws, wl): (&CpuStorage, &Layout),
    (bs, bl): (&CpuStorage, &Layout),
) -> Result<CpuStorage> {
    let ep = Epilogue {
        bias: Some(bias_slice::<T>(bs, bl, g.c_out)?),
        act,
    };
    forward::<T>(g, xs, xl, ws, wl, ep)
}

impl CustomOp3 for ConvBiasAct {
    fn name(&self) -> &'static str {
        "bb8-conv2d-bias-act"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = ConvGeom::new(l1.dims(), l2.dims(), &self.params)?;
        let ops = ((s1, l1), (s2, l2), (s3, l3));
        let y = match (s1, s2, s3) {
            (CpuStorage::F32(_), CpuStorage::F32(_), CpuStorage::F32(_)) => {
                forward_fused::<f32>(&g, self.act, ops.0, ops.1, ops.2)?
            }
            (CpuStorage::F64(_), CpuStorage::F64(_), CpuStorage::F64(_)) => {
                forward_fused::<f64>(&g, self.act, ops.0, ops.1, ops.2)?
            }
            (a, b, c) => bail!(
                "{}: f32 or f64 operands of one dtype expected, got {:?}, {:?} and {:?}",
                self.name(),
                a.dtype(),
                b.dtype(),
                c.dtype()
            ),
        };
        Ok((y, Shape::from(g.out_dims().to_vec())))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        y: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let dy = dy.contiguous()?;
        // The gradient at the pre-activation: dy where the output is positive.
        let dz = match self.act {
            Activation::Identity => dy,
            Activation::Relu => y.apply_op2_no_bwd(&dy, &ReluGrad)?,
        };
        let db = if b.track_op() {
            Some(dz.apply_op1_no_bwd(&ChannelSum)?)
        } else {
            None
        };
        let (dx, dw) = conv_backward(self.params, x, w, &dz)?;
        Ok((dx, dw, db))
    }
}

/// `(y, dy) → dy · [y > 0]`, the ReLU gradient from the ReLU's output; both contiguous.
#[derive(Debug, Clone, Copy)]
struct ReluGrad;

fn relu_grad<T: WithDType>(
    ys: &CpuStorage,
    yl: &Layout,
    dys: &CpuStorage,
    dyl: &Layout,
) -> Result<CpuStorage> {
    let (Some((y0, y1)), Some((d0, d1))) = (yl.contiguous_offsets(), dyl.contiguous_offsets())
    else {
        bail!("relu gradient: contiguous operands expected")
    };
    let (y, dy) = (T::cpu_storage_as_slice(ys)?, T::cpu_storage_as_slice(dys)?);
    if yl.dims() != dyl.dims() || y1 > y.len() || d1 > dy.len() {
        bail!(
            "relu gradient: output {:?} and gradient {:?} differ",
            yl.dims(),
            dyl.dims()
        )
    }
    let zero = T::from_f64(0.0);
    let dz: Vec<T> = y[y0..y1]
        .iter()
        .zip(&dy[d0..d1])
        .map(|(&y, &d)| if y > zero { d } else { zero })
        .collect();
    Ok(T::to_cpu_storage_owned(dz))
}

impl CustomOp2 for ReluGrad {
    fn name(&self) -> &'static str {
        "bb8-relu-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let dz = match (s1, s2) {
            (CpuStorage::F32(_), CpuStorage::F32(_)) => relu_grad::<f32>(s1, l1, s2, l2)?,
            (CpuStorage::F64(_), CpuStorage::F64(_)) => relu_grad::<f64>(s1, l1, s2, l2)?,
            (a, b) => bail!(
                "relu gradient: f32 or f64 of one dtype expected, got {:?} and {:?}",
                a.dtype(),
                b.dtype()
            ),
        };
        Ok((dz, l1.shape().clone()))
    }
}

/// `[n, c, h, w] → [c]`: the sum over images and pixels of each channel (the bias gradient),
/// accumulated in f64; the input must be contiguous.
#[derive(Debug, Clone, Copy)]
struct ChannelSum;

fn channel_sum<T: WithDType>(s: &CpuStorage, l: &Layout) -> Result<CpuStorage> {
    let (&[n, c, h, w], Some((a, b))) = (l.dims(), l.contiguous_offsets()) else {
        bail!(
            "bias gradient: a contiguous NCHW gradient expected, got {:?}",
            l.dims()
        )
    };
    let data = T::cpu_storage_as_slice(s)?;
    if b > data.len() {
        bail!("bias gradient: layout past its storage")
    }
    let plane = h * w;
    let mut sums = vec![0f64; c];
    if plane > 0 {
        for (i, p) in data[a..b].chunks_exact(plane).enumerate().take(n * c) {
            sums[i % c] += plane_sum(p);
        }
    }
    Ok(T::to_cpu_storage_owned(
        sums.into_iter().map(T::from_f64).collect(),
    ))
}

/// Lanes of [`plane_sum`]: independent f64 accumulators, so the adds vectorise and do not
/// wait on each other (one AVX-512 register of f64).
const SUM_LANES: usize = 8;

/// The sum of `v` in f64.
fn plane_sum<T: WithDType>(v: &[T]) -> f64 {
    let mut acc = [0f64; SUM_LANES];
    let mut blocks = v.chunks_exact(SUM_LANES);
    for b in &mut blocks {
        for (a, x) in acc.iter_mut().zip(b) {
            *a += x.to_f64();
        }
    }
    let tail: f64 = blocks.remainder().iter().map(|x| x.to_f64()).sum();
    acc.iter().sum::<f64>() + tail
}

impl CustomOp1 for ChannelSum {
    fn name(&self) -> &'static str {
        "bb8-channel-sum"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let c = match l.dims() {
            &[_, c, _, _] => c,
            d => bail!("bias gradient: NCHW expected, got {d:?}"),
        };
        let sums = match s {
            CpuStorage::F32(_) => channel_sum::<f32>(s, l)?,
            CpuStorage::F64(_) => channel_sum::<f64>(s, l)?,
            _ => bail!("bias gradient: f32 or f64 expected, got {:?}", s.dtype()),
        };
        Ok((sums, Shape::from(c)))
    }
}
