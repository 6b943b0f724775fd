//! Strided views of CPU storages and a bounds-checked entry to candle's CPU GEMM.

use std::borrow::Cow;

use candle_core::backend::BackendStorage;
use candle_core::{bail, CpuStorage, Layout, Result, Shape, WithDType};

/// Read-only view of a rank-4 tensor inside its storage slice: element `(a, b, c, d)` is at
/// `offset + a * stride[0] + b * stride[1] + c * stride[2] + d * stride[3]`, always in bounds.
#[derive(Debug, Clone, Copy)]
pub(crate) struct View4<'a, T> {
    pub data: &'a [T],
    pub offset: usize,
    pub dims: [usize; 4],
    pub stride: [usize; 4],
}

impl<'a, T: WithDType> View4<'a, T> {
    /// Views `storage` through `layout`; fails unless the layout is rank 4 and inside the slice.
    pub fn new(storage: &'a CpuStorage, layout: &Layout) -> Result<Self> {
        let data = T::cpu_storage_as_slice(storage)?;
        check_in_bounds(data.len(), layout)?;
        let (&[d0, d1, d2, d3], &[s0, s1, s2, s3]) = (layout.dims(), layout.stride()) else {
            bail!("expected a rank-4 tensor, got shape {:?}", layout.dims())
        };
        Ok(Self {
            data,
            offset: layout.start_offset(),
            dims: [d0, d1, d2, d3],
            stride: [s0, s1, s2, s3],
        })
    }

    /// Index of element `(a, b, 0, 0)` in `data`.
    pub fn plane(&self, a: usize, b: usize) -> usize {
        self.offset + a * self.stride[0] + b * self.stride[1]
    }

    /// True when each `[c, d]` plane is one contiguous run, so it can be read as a vector.
    pub fn planes_contiguous(&self) -> bool {
        self.stride[3] == 1 && (self.dims[2] <= 1 || self.stride[2] == self.dims[3])
    }
}

/// Fails unless every element that `layout` addresses lies inside a slice of `len` elements.
pub(crate) fn check_in_bounds(len: usize, layout: &Layout) -> Result<()> {
    let dims = layout.dims();
    if dims.contains(&0) {
        return Ok(());
    }
    let last = dims
        .iter()
        .zip(layout.stride())
        .try_fold(layout.start_offset(), |acc, (&d, &s)| {
            acc.checked_add((d - 1).checked_mul(s)?)
        });
    match last {
        Some(last) if last < len => Ok(()),
        _ => bail!(
            "layout {:?} / {:?} + {} addresses past a storage of {len} elements",
            dims,
            layout.stride(),
            layout.start_offset()
        ),
    }
}

/// A layout with explicit dims, element strides and offset.
pub(crate) fn layout(dims: &[usize], stride: &[usize], offset: usize) -> Layout {
    Layout::new(Shape::from(dims.to_vec()), stride.to_vec(), offset)
}

/// `storage` as seen through a contiguous row-major `layout`: borrowed when it already is,
/// otherwise copied. Returns the storage and the offset of the first element.
pub(crate) fn contiguous<'a, T: WithDType>(
    storage: &'a CpuStorage,
    l: &Layout,
) -> Result<(Cow<'a, CpuStorage>, usize)> {
    if let Some((start, _)) = l.contiguous_offsets() {
        check_in_bounds(T::cpu_storage_as_slice(storage)?.len(), l)?;
        return Ok((Cow::Borrowed(storage), start));
    }
    let v = View4::<T>::new(storage, l)?;
    let [d0, d1, d2, d3] = v.dims;
    let mut out = Vec::with_capacity(d0 * d1 * d2 * d3);
    for a in 0..d0 {
        for b in 0..d1 {
            for c in 0..d2 {
                let row = v.plane(a, b) + c * v.stride[2];
                out.extend((0..d3).map(|d| v.data[row + d * v.stride[3]]));
            }
        }
    }
    Ok((Cow::Owned(T::to_cpu_storage_owned(out)), 0))
}

/// Batched GEMM `[b, m, k] · [b, k, n] → [b, m, n]` (row-major result) through candle's CPU
/// matmul, which runs the `gemm` crate's runtime-dispatched SIMD kernels and threads it as
/// `RAYON_NUM_THREADS` says. Any strides are allowed (a zero batch stride broadcasts).
///
/// candle hands raw pointers to `gemm` without checking the layouts, so this checks them here.
pub(crate) fn matmul<T: WithDType>(
    lhs: &CpuStorage,
    lhs_l: &Layout,
    rhs: &CpuStorage,
    rhs_l: &Layout,
) -> Result<Vec<T>> {
    let (&[b, m, k], &[b2, k2, n]) = (lhs_l.dims(), rhs_l.dims()) else {
        bail!(
            "matmul: expected rank-3 operands, got {:?} and {:?}",
            lhs_l.dims(),
            rhs_l.dims()
        )
    };
    if b != b2 || k != k2 {
        bail!(
            "matmul: shapes {:?} and {:?} do not chain",
            lhs_l.dims(),
            rhs_l.dims()
        )
    }
    check_in_bounds(T::cpu_storage_as_slice(lhs)?.len(), lhs_l)?;
    check_in_bounds(T::cpu_storage_as_slice(rhs)?.len(), rhs_l)?;
    // candle 0.11 stacks the batches of lhs into the rows of one matrix when rhs is
    // batch-invariant and lhs's batch stride is m · k, which is only right for a row-major lhs.
    let (ls, rs) = (lhs_l.stride(), rhs_l.stride());
    if b > 1 && rs[0] == 0 && ls[0] == m * k && ls[2] != 1 {
        bail!(
            "matmul: a batched column-major lhs {:?} / {:?} with a broadcast rhs is not supported",
            lhs_l.dims(),
            ls
        )
    }
    let out = lhs.matmul(rhs, (b, m, n, k), lhs_l, rhs_l)?;
    T::cpu_storage_data(out)
}
