//! Training-time batch norm and ReLU as one candle op, forward and backward.
//!
//! candle_nn's `BatchNorm::forward_train` on an NCHW activation makes a transposed contiguous
//! copy of it, then runs a mean, a subtract, a square, a second mean, a divide, a multiply and
//! an add, each a full pass with its own allocation, and as many again backward; the ReLU after
//! it and the copy back to NCHW for the next conv add more. On the coarse net's first
//! activation (batch 16, 8 channels, 384 × 512) that was most of a training step, much of it
//! in the kernel's page-fault handler zeroing the fresh buffers. Here the batch statistics take
//! one pass over the input, the normalise-scale-shift-clamp one more, and the backward two (the
//! per-channel sums, then the input gradient).

use candle_core::backend::BackendStorage;
use candle_core::{bail, CpuStorage, CustomOp1, CustomOp3, DType, Layout, Result};
use candle_core::{Shape, Tensor, WithDType};

/// Per-channel mean and biased variance of an NCHW batch, over its images and pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelStats {
    /// Mean of each channel.
    pub mean: Vec<f64>,
    /// Biased variance of each channel (divided by [`ChannelStats::count`]).
    pub var: Vec<f64>,
    /// Values per channel: images × height × width.
    pub count: usize,
}

/// `relu(γ · (x − μ) / √(σ² + eps) + β)` with `μ`, `σ²` the batch statistics of `x` `[n, c, h,
/// w]` per channel (as training-time batch norm uses them) and `γ`, `β` of shape `[c]`, as one
/// op differentiable in `x` (through the statistics as well), `γ` and `β`; also returns the
/// statistics, for the running averages.
///
/// The values are those of candle_nn's `BatchNorm::forward_train` followed by `relu` up to
/// rounding (the statistics are summed in f64, and `γ · invstd` is one factor per channel).
/// The ReLU gradient passes where the output is positive. CPU, f32 or f64, with at least two
/// values per channel; anything else is an error.
pub fn batch_norm_relu_train(
    x: &Tensor,
    gamma: &Tensor,
    beta: &Tensor,
    eps: f64,
) -> Result<(Tensor, ChannelStats)> {
    let (_, c, _, _) = x.dims4()?;
    if !x.device().is_cpu() || !matches!(x.dtype(), DType::F32 | DType::F64) {
        bail!(
            "batch_norm_relu_train: a CPU f32 or f64 input expected, got {:?}",
            x.dtype()
        )
    }
    if gamma.dims() != [c] || beta.dims() != [c] {
        bail!(
            "batch_norm_relu_train: scale {:?} and shift {:?} for {c} channels",
            gamma.dims(),
            beta.dims()
        )
    }
    if !(eps >= 0.0 && eps.is_finite()) {
        bail!("batch_norm_relu_train: eps {eps} is not a finite value >= 0")
    }
    let x = x.contiguous()?;
    let stats = channel_stats(&x)?;
    if stats.count < 2 {
        bail!(
            "batch_norm_relu_train: {} value(s) per channel; batch statistics need 2 or more",
            stats.count
        )
    }
    let invstd = stats.var.iter().map(|v| 1.0 / (v + eps).sqrt()).collect();
    let op = BnRelu {
        mean: stats.mean.clone(),
        invstd,
    };
    let gamma = gamma.to_dtype(x.dtype())?.contiguous()?;
    let beta = beta.to_dtype(x.dtype())?.contiguous()?;
    Ok((x.apply_op3(&gamma, &beta, op)?, stats))
}

/// The per-channel mean and biased variance of an NCHW `x`, summed in f64.
pub fn channel_stats(x: &Tensor) -> Result<ChannelStats> {
    let (n, _, h, w) = x.dims4()?;
    let x = x.contiguous()?;
    let sums = x.apply_op1_no_bwd(&MomentSums)?.to_vec2::<f64>()?;
    let count = n * h * w;
    let m = count.max(1) as f64;
    let mean: Vec<f64> = sums[0].iter().map(|s| s / m).collect();
    let var = sums[1]
        .iter()
        .zip(&mean)
        .map(|(s2, mu)| (s2 / m - mu * mu).max(0.0))
        .collect();
    Ok(ChannelStats { mean, var, count })
}

/// The contiguous data of a `[n, c, h, w]` operand and its dims.
fn nchw<'a, T: WithDType>(
    s: &'a CpuStorage,
    l: &Layout,
    what: &str,
) -> Result<(&'a [T], [usize; 4])> {
    let (&[n, c, h, w], Some((a, b))) = (l.dims(), l.contiguous_offsets()) else {
        bail!(
            "{what}: a contiguous NCHW operand expected, got {:?}",
            l.dims()
        )
    };
    let data = T::cpu_storage_as_slice(s)?;
    if b > data.len() || b - a != n * c * h * w {
        bail!("{what}: layout past its storage")
    }
    Ok((&data[a..b], [n, c, h, w]))
}

/// The contiguous data of a `[c]` operand.
fn per_channel<'a, T: WithDType>(
    s: &'a CpuStorage,
    l: &Layout,
    c: usize,
    what: &str,
) -> Result<&'a [T]> {
    let data = T::cpu_storage_as_slice(s)?;
    match l.contiguous_offsets() {
        Some((a, b)) if l.dims() == [c] && b <= data.len() => Ok(&data[a..b]),
        _ => bail!("{what}: a contiguous [{c}] expected, got {:?}", l.dims()),
    }
}

/// Lanes of the f64 accumulators: independent sums, so the adds vectorise.
const LANES: usize = 8;

/// `(Σ v, Σ v²)` in f64.
fn moments<T: WithDType>(v: &[T]) -> (f64, f64) {
    let (mut s, mut s2) = ([0f64; LANES], [0f64; LANES]);
    let mut blocks = v.chunks_exact(LANES);
    for b in &mut blocks {
        for i in 0..LANES {
            let x = b[i].to_f64();
            s[i] += x;
            s2[i] += x * x;
        }
    }
    let (mut ts, mut ts2) = (0.0, 0.0);
    for x in blocks.remainder() {
        let x = x.to_f64();
        ts += x;
        ts2 += x * x;
    }
    (s.iter().sum::<f64>() + ts, s2.iter().sum::<f64>() + ts2)
}

/// `x [n, c, h, w] → [2, c]` f64: each channel's sum and sum of squares.
#[derive(Debug, Clone, Copy)]
struct MomentSums;

fn moment_sums<T: WithDType>(s: &CpuStorage, l: &Layout) -> Result<(Vec<f64>, usize)> {
    let (x, [n, c, h, w]) = nchw::<T>(s, l, "batch statistics")?;
    let mut out = vec![0f64; 2 * c];
    let plane = h * w;
    if plane > 0 {
        for (i, p) in x.chunks_exact(plane).enumerate().take(n * c) {
            let (a, b) = moments(p);
            out[i % c] += a;
            out[c + i % c] += b;
        }
    }
    Ok((out, c))
}

impl CustomOp1 for MomentSums {
    fn name(&self) -> &'static str {
        "bb8-batch-moments"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let (sums, c) = match s {
            CpuStorage::F32(_) => moment_sums::<f32>(s, l)?,
            CpuStorage::F64(_) => moment_sums::<f64>(s, l)?,
            _ => bail!("batch statistics: f32 or f64 expected, got {:?}", s.dtype()),
        };
        Ok((CpuStorage::F64(sums), Shape::from((2, c))))
    }
}

/// Forward op: `(x, γ, β) → relu(γ · (x − mean) · invstd + β)` with this batch's statistics.
#[derive(Debug, Clone)]
struct BnRelu {
    mean: Vec<f64>,
    invstd: Vec<f64>,
}

impl BnRelu {
    /// Each channel's mean, scale `γ · invstd` and shift `β`: `z = (x − mean) · scale + β`
    /// (subtracting first keeps a channel far from 0 but nearly constant exact).
    fn affine<T: WithDType>(&self, gamma: &[T], beta: &[T]) -> Vec<(T, T, T)> {
        (0..self.mean.len())
            .map(|ch| {
                let s = gamma[ch].to_f64() * self.invstd[ch];
                (T::from_f64(self.mean[ch]), T::from_f64(s), beta[ch])
            })
            .collect()
    }

    fn forward<T: WithDType>(
        &self,
        (xs, xl): (&CpuStorage, &Layout),
        (gs, gl): (&CpuStorage, &Layout),
        (bs, bl): (&CpuStorage, &Layout),
    ) -> Result<CpuStorage> {
        let what = "batch norm";
        let (x, [n, c, h, w]) = nchw::<T>(xs, xl, what)?;
        if c != self.mean.len() {
            bail!("{what}: {c} channels, statistics of {}", self.mean.len())
        }
        let gamma = per_channel::<T>(gs, gl, c, what)?;
        let ss = self.affine(gamma, per_channel::<T>(bs, bl, c, what)?);
        let zero = T::from_f64(0.0);
        let plane = h * w;
        let mut y = vec![zero; n * c * plane];
        if plane > 0 {
            for (i, (yp, xp)) in y
                .chunks_exact_mut(plane)
                .zip(x.chunks_exact(plane))
                .enumerate()
            {
                let (mu, s, t) = ss[i % c];
                for (o, &v) in yp.iter_mut().zip(xp) {
                    let z = (v - mu) * s + t;
                    *o = if z > zero { z } else { zero };
                }
            }
        }
        Ok(T::to_cpu_storage_owned(y))
    }
}

impl CustomOp3 for BnRelu {
    fn name(&self) -> &'static str {
        "bb8-batch-norm-relu"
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
        let ops = [(s1, l1), (s2, l2), (s3, l3)];
        let y = dispatch3(
            self.name(),
            ops,
            |[x, g, b]| self.forward::<f32>(x, g, b),
            |[x, g, b]| self.forward::<f64>(x, g, b),
        )?;
        Ok((y, l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        gamma: &Tensor,
        _beta: &Tensor,
        y: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let dy = dy.contiguous()?;
        let y = y.contiguous()?;
        // Σ g and Σ g · x̂ per channel, g = dy · [y > 0], x̂ = (x − mean) · invstd.
        let sums = x
            .apply_op3_no_bwd(&y, &dy, &GradSums(self.clone()))?
            .to_vec2::<f64>()?;
        let dx = x.apply_op3_no_bwd(
            &y,
            &dy,
            &InputGrad {
                stats: self.clone(),
                gamma: gamma.to_dtype(DType::F64)?.to_vec1::<f64>()?,
                sum_g: sums[0].clone(),
                sum_gx: sums[1].clone(),
            },
        )?;
        let chan = |v: &[f64]| Tensor::from_slice(v, v.len(), x.device())?.to_dtype(gamma.dtype());
        Ok((Some(dx), Some(chan(&sums[1])?), Some(chan(&sums[0])?)))
    }
}

/// `(x, y, dy) → [2, c]` f64: `Σ g` and `Σ g · x̂` per channel (the shift's and the scale's
/// gradients), `g = dy · [y > 0]`.
#[derive(Debug, Clone)]
struct GradSums(BnRelu);

/// The three same-shaped contiguous NCHW operands of a backward op, checked.
fn three<'a, T: WithDType>(
    (xs, xl): (&'a CpuStorage, &Layout),
    (ys, yl): (&'a CpuStorage, &Layout),
    (ds, dl): (&'a CpuStorage, &Layout),
    c: usize,
) -> Result<([&'a [T]; 3], [usize; 4])> {
    let what = "batch norm gradient";
    let (x, dims) = nchw::<T>(xs, xl, what)?;
    let (y, ydims) = nchw::<T>(ys, yl, what)?;
    let (d, ddims) = nchw::<T>(ds, dl, what)?;
    if dims != ydims || dims != ddims || dims[1] != c {
        bail!("{what}: operands {dims:?}, {ydims:?} and {ddims:?} for {c} channels")
    }
    Ok(([x, y, d], dims))
}

/// `(Σ g, Σ g · (x − mean))` in f64 over one plane, `g = dy · [y > 0]`.
fn masked_sums<T: WithDType>(x: &[T], y: &[T], dy: &[T], mean: f64) -> (f64, f64) {
    let zero = T::from_f64(0.0);
    let (mut sg, mut sgx) = ([0f64; LANES], [0f64; LANES]);
    let mut add = |lane: usize, xv: T, yv: T, dv: T| {
        let g = if yv > zero { dv.to_f64() } else { 0.0 };
        sg[lane] += g;
        sgx[lane] += g * (xv.to_f64() - mean);
    };
    let n = x.len().min(y.len()).min(dy.len());
    let full = n - n % LANES;
    for b in (0..full).step_by(LANES) {
        for l in 0..LANES {
            add(l, x[b + l], y[b + l], dy[b + l]);
        }
    }
    for i in full..n {
        add(0, x[i], y[i], dy[i]);
    }
    (sg.iter().sum(), sgx.iter().sum())
}

fn grad_sums<T: WithDType>(st: &BnRelu, ops: [(&CpuStorage, &Layout); 3]) -> Result<Vec<f64>> {
    let c = st.mean.len();
    let ([x, y, d], [_, _, h, w]) = three::<T>(ops[0], ops[1], ops[2], c)?;
    let plane = h * w;
    let mut out = vec![0f64; 2 * c];
    if plane == 0 {
        return Ok(out);
    }
    let planes = x
        .chunks_exact(plane)
        .zip(y.chunks_exact(plane))
        .zip(d.chunks_exact(plane));
    for (i, ((xp, yp), dp)) in planes.enumerate() {
        let ch = i % c;
        let (sg, sgx) = masked_sums(xp, yp, dp, st.mean[ch]);
        out[ch] += sg;
        out[c + ch] += st.invstd[ch] * sgx;
    }
    Ok(out)
}

/// Dispatches a backward op over f32 and f64 operands of one dtype.
fn dispatch3<R>(
    name: &str,
    s: [(&CpuStorage, &Layout); 3],
    f32_op: impl FnOnce([(&CpuStorage, &Layout); 3]) -> Result<R>,
    f64_op: impl FnOnce([(&CpuStorage, &Layout); 3]) -> Result<R>,
) -> Result<R> {
    match (s[0].0, s[1].0, s[2].0) {
        (CpuStorage::F32(_), CpuStorage::F32(_), CpuStorage::F32(_)) => f32_op(s),
        (CpuStorage::F64(_), CpuStorage::F64(_), CpuStorage::F64(_)) => f64_op(s),
        (a, b, c) => bail!(
            "{name}: f32 or f64 operands of one dtype expected, got {:?}, {:?} and {:?}",
            a.dtype(),
            b.dtype(),
            c.dtype()
        ),
    }
}

impl CustomOp3 for GradSums {
    fn name(&self) -> &'static str {
        "bb8-batch-norm-grad-sums"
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
        let ops = [(s1, l1), (s2, l2), (s3, l3)];
        let sums = dispatch3(
            self.name(),
            ops,
            |o| grad_sums::<f32>(&self.0, o),
            |o| grad_sums::<f64>(&self.0, o),
        )?;
        Ok((CpuStorage::F64(sums), Shape::from((2, self.0.mean.len()))))
    }
}

/// `(x, y, dy) → dx = γ · invstd · (g − Σg / m − x̂ · Σ(g · x̂) / m)`, the input gradient of
/// batch norm through its batch statistics, `m` values per channel.
#[derive(Debug, Clone)]
struct InputGrad {
    stats: BnRelu,
    gamma: Vec<f64>,
    sum_g: Vec<f64>,
    sum_gx: Vec<f64>,
}

impl InputGrad {
    fn run<T: WithDType>(&self, ops: [(&CpuStorage, &Layout); 3]) -> Result<CpuStorage> {
        let st = &self.stats;
        let c = st.mean.len();
        let ([x, y, d], [n, _, h, w]) = three::<T>(ops[0], ops[1], ops[2], c)?;
        let plane = h * w;
        let m = (n * plane).max(1) as f64;
        let zero = T::from_f64(0.0);
        // Per channel, dx = a · g + b · (x − mean) + e, with a = γ·invstd,
        // b = −a·invstd·Σ(g·x̂)/m and e = −a·Σg/m: two multiply-adds per value.
        let coef: Vec<(T, T, T, T)> = (0..c)
            .map(|ch| {
                let a = self.gamma[ch] * st.invstd[ch];
                let b = -a * st.invstd[ch] * self.sum_gx[ch] / m;
                let e = -a * self.sum_g[ch] / m;
                let mu = T::from_f64(st.mean[ch]);
                (T::from_f64(a), T::from_f64(b), T::from_f64(e), mu)
            })
            .collect();
        let mut dx = vec![zero; x.len()];
        if plane > 0 {
            let planes = dx
                .chunks_exact_mut(plane)
                .zip(x.chunks_exact(plane))
                .zip(y.chunks_exact(plane).zip(d.chunks_exact(plane)));
            for (i, ((op, xp), (yp, dp))) in planes.enumerate() {
                let (a, b, e, mu) = coef[i % c];
                for (((o, &xv), &yv), &dv) in op.iter_mut().zip(xp).zip(yp).zip(dp) {
                    let g = if yv > zero { dv } else { zero };
                    *o = a * g + b * (xv - mu) + e;
                }
            }
        }
        Ok(T::to_cpu_storage_owned(dx))
    }
}

impl CustomOp3 for InputGrad {
    fn name(&self) -> &'static str {
        "bb8-batch-norm-input-grad"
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
        let ops = [(s1, l1), (s2, l2), (s3, l3)];
        let dx = dispatch3(
            self.name(),
            ops,
            |o| self.run::<f32>(o),
            |o| self.run::<f64>(o),
        )?;
        Ok((dx, l1.shape().clone()))
    }
}
