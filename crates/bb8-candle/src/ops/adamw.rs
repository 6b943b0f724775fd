//! The AdamW update of one variable in place (Loshchilov & Hutter, ICLR 2019).
//!
//! Written with candle tensor ops, one update is 12 element-wise passes, each allocating its
//! result (and on 2 threads each split on rayon): about 8 ms of a 65 ms corner-net step at
//! 1 thread and 25–35 ms of CPU time at 2 threads (`benches/train_step.rs`). Here it is three
//! in-place passes with no allocation, computing the same f32 (or f64) operations in the same
//! order, so the result is bit for bit that of the tensor-op formula.

use candle_core::{backend::BackendStorage, WithDType};
use candle_core::{bail, CpuStorage, DType, InplaceOp2, InplaceOp3, Layout, Result, Tensor, Var};

/// Hyper-parameters and step of one AdamW update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamWUpdate {
    /// Learning rate.
    pub lr: f64,
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Denominator guard.
    pub eps: f64,
    /// Decoupled weight decay (multiplied by the learning rate).
    pub weight_decay: f64,
    /// The 1-based index of this update, for the bias corrections `1 − βᵗ`.
    pub step: u64,
}

impl AdamWUpdate {
    /// `(1 − β₁ᵗ, 1 − β₂ᵗ)`.
    fn bias_corrections(&self) -> (f64, f64) {
        let t = i32::try_from(self.step).unwrap_or(i32::MAX);
        (1.0 - self.beta1.powi(t), 1.0 - self.beta2.powi(t))
    }
}

/// One AdamW update: `m ← β₁m + (1−β₁)g`, `v ← β₂v + (1−β₂)g²`,
/// `p ← p(1 − lr·wd) − lr · (m/(1−β₁ᵗ)) / (√(v/(1−β₂ᵗ)) + ε)`.
///
/// On the CPU with f32/f64 contiguous operands of one shape, `param`, `m` and `v` are updated
/// in place (so any clone sharing their storage sees the new values; `m` and `v` must not share
/// one); otherwise the same formula runs as candle tensor ops and `m` and `v` are replaced.
pub fn adamw_update(
    param: &Var,
    m: &mut Tensor,
    v: &mut Tensor,
    grad: &Tensor,
    u: &AdamWUpdate,
) -> Result<()> {
    let p = param.as_tensor();
    let all = [p, &*m, &*v, grad];
    let same = all
        .iter()
        .all(|t| t.dims() == p.dims() && t.dtype() == p.dtype() && t.is_contiguous());
    let fast = same && p.device().is_cpu() && matches!(p.dtype(), DType::F32 | DType::F64);
    if !fast {
        return adamw_tensor_ops(param, m, v, grad, u);
    }
    // candle refuses an in-place op whose source shares the destination's storage.
    m.inplace_op2(
        grad,
        &Moment {
            decay: u.beta1,
            square: false,
        },
    )?;
    v.inplace_op2(
        grad,
        &Moment {
            decay: u.beta2,
            square: true,
        },
    )?;
    p.inplace_op3(m, v, &Apply(*u))
}

/// The reference formula as candle tensor ops (what `bb8-train`'s AdamW computed before).
fn adamw_tensor_ops(
    param: &Var,
    m: &mut Tensor,
    v: &mut Tensor,
    g: &Tensor,
    u: &AdamWUpdate,
) -> Result<()> {
    let (bc1, bc2) = u.bias_corrections();
    *m = ((&*m * u.beta1)? + (g * (1.0 - u.beta1))?)?;
    *v = ((&*v * u.beta2)? + (g.sqr()? * (1.0 - u.beta2))?)?;
    let update = ((&*m / bc1)? / ((&*v / bc2)?.sqrt()? + u.eps)?)?;
    let decayed = (param.as_tensor() * (1.0 - u.lr * u.weight_decay))?;
    param.set(&(decayed - (update * u.lr)?)?)
}

/// The contiguous elements of `l` in `s`.
fn slice<'a, T: WithDType>(s: &'a CpuStorage, l: &Layout) -> Result<&'a [T]> {
    let data = T::cpu_storage_as_slice(s)?;
    match l.contiguous_offsets() {
        Some((a, b)) if b <= data.len() => Ok(&data[a..b]),
        _ => bail!("adamw_update: contiguous operands expected"),
    }
}

/// As [`slice`], mutable.
fn slice_mut<'a, T: Float>(s: &'a mut CpuStorage, l: &Layout) -> Result<&'a mut [T]> {
    let data = T::storage_mut(s)?;
    match l.contiguous_offsets() {
        Some((a, b)) if b <= data.len() => Ok(&mut data[a..b]),
        _ => bail!("adamw_update: contiguous operands expected"),
    }
}

/// `m ← m·β + g·(1−β)` (or `g²` for the second moment), as candle's `affine` and `add` do it.
#[derive(Debug, Clone, Copy)]
struct Moment {
    decay: f64,
    square: bool,
}

impl Moment {
    fn run<T: Float>(
        &self,
        ms: &mut CpuStorage,
        ml: &Layout,
        gs: &CpuStorage,
        gl: &Layout,
    ) -> Result<()> {
        let (m, g) = (slice_mut::<T>(ms, ml)?, slice::<T>(gs, gl)?);
        if m.len() != g.len() {
            bail!(
                "adamw_update: moment of {} and gradient of {} elements",
                m.len(),
                g.len()
            )
        }
        let (keep, take, zero) = (
            T::from_f64(self.decay),
            T::from_f64(1.0 - self.decay),
            T::from_f64(0.0),
        );
        for (m, &g) in m.iter_mut().zip(g) {
            let g = if self.square { g * g } else { g };
            *m = (*m * keep + zero) + (g * take + zero);
        }
        Ok(())
    }
}

impl InplaceOp2 for Moment {
    fn name(&self) -> &'static str {
        "bb8-adamw-moment"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<()> {
        match s1 {
            CpuStorage::F32(_) => self.run::<f32>(s1, l1, s2, l2),
            CpuStorage::F64(_) => self.run::<f64>(s1, l1, s2, l2),
            s => bail!("adamw_update: f32 or f64 expected, got {:?}", s.dtype()),
        }
    }
}

/// `p ← p·(1 − lr·wd) − lr · (m/bc₁) / (√(v/bc₂) + ε)`.
#[derive(Debug, Clone, Copy)]
struct Apply(AdamWUpdate);

impl Apply {
    fn run<T: Float>(
        &self,
        ps: &mut CpuStorage,
        pl: &Layout,
        (ms, ml): (&CpuStorage, &Layout),
        (vs, vl): (&CpuStorage, &Layout),
    ) -> Result<()> {
        let u = &self.0;
        let (p, m, v) = (
            slice_mut::<T>(ps, pl)?,
            slice::<T>(ms, ml)?,
            slice::<T>(vs, vl)?,
        );
        if p.len() != m.len() || p.len() != v.len() {
            bail!("adamw_update: variable and moments differ in size")
        }
        let (bc1, bc2) = u.bias_corrections();
        // candle's `t / x` for a scalar x is `affine(1 / x, 0)`, `t + x` is `affine(1, x)`.
        let f = T::from_f64;
        let (inv1, inv2, eps, one, zero) = (f(1.0 / bc1), f(1.0 / bc2), f(u.eps), f(1.0), f(0.0));
        let (decay, lr) = (f(1.0 - u.lr * u.weight_decay), f(u.lr));
        for ((p, &m), &v) in p.iter_mut().zip(m).zip(v) {
            let m_hat = m * inv1 + zero;
            let v_hat = v * inv2 + zero;
            let update = m_hat / (v_hat.sqrt() * one + eps);
            *p = (*p * decay + zero) - (update * lr + zero);
        }
        Ok(())
    }
}

impl InplaceOp3 for Apply {
    fn name(&self) -> &'static str {
        "bb8-adamw-apply"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<()> {
        match s1 {
            CpuStorage::F32(_) => self.run::<f32>(s1, l1, (s2, l2), (s3, l3)),
            CpuStorage::F64(_) => self.run::<f64>(s1, l1, (s2, l2), (s3, l3)),
            s => bail!("adamw_update: f32 or f64 expected, got {:?}", s.dtype()),
        }
    }
}

/// What the update needs of f32 and f64 beyond `WithDType`.
trait Float: WithDType {
    /// `sqrt` as the std float types compute it.
    fn sqrt(self) -> Self;
    /// The elements of a storage of this dtype, mutable.
    fn storage_mut(s: &mut CpuStorage) -> Result<&mut [Self]>;
}

impl Float for f32 {
    fn sqrt(self) -> Self {
        f32::sqrt(self)
    }

    fn storage_mut(s: &mut CpuStorage) -> Result<&mut [Self]> {
        match s {
            CpuStorage::F32(v) => Ok(v),
            s => bail!("adamw_update: f32 expected, got {:?}", s.dtype()),
        }
    }
}

impl Float for f64 {
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }

    fn storage_mut(s: &mut CpuStorage) -> Result<&mut [Self]> {
        match s {
            CpuStorage::F64(v) => Ok(v),
            s => bail!("adamw_update: f64 expected, got {:?}", s.dtype()),
        }
    }
}
