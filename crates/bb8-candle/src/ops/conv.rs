//! 2D convolution on CPU as im2col + GEMM, forward and backward, as candle custom ops.
//!
//! Forward, per chunk of images or output rows that fits L2 (`geom::COL_CHUNK_ELEMS`):
//! `col = im2col(x)`, `y[g] = W[g] · col[g]`. The output comes out of the GEMM in NCHW order.
//! f32 layers that `direct::suits` (short reduction, at most 64 output channels) take the
//! direct path of `direct.rs` instead; f64 always runs im2col + GEMM.
//! Backward: `dW[g] = Σ dY[g] · col[g]ᵀ` and `dX = col2im(W[g]ᵀ · dY[g])`, both GEMMs, instead of
//! candle's direct-loop `conv_transpose2d` for the input gradient.
//!
//! Threads: with `RAYON_NUM_THREADS` > 1 (candle's own switch) the chunks run on rayon's pool,
//! each with its own im2col buffer; with 1 everything runs on the calling thread. f32 and f64 run here; other dtypes
//! and non-CPU devices fall back to candle's own `conv2d`, so the API is the same everywhere.
//!
//! Known limitations: no second-order gradients (the backward ops have no backward); the
//! weight gradient recomputes im2col of the input rather than storing it.

use std::borrow::Cow;

use candle_core::backend::BackendStorage;
use candle_core::{bail, CpuStorage, CustomOp2, DType, Layout, Result, Shape, Tensor, WithDType};
use rayon::prelude::*;

use super::direct::DirectConv;
use super::epilogue::Epilogue;
use super::geom::{Chunk, ConvGeom};
use super::im2col::{col2im, im2col};
use super::params::ConvParams;
use super::scratch::{Scratch, Slot};
use super::strided::{contiguous, layout, matmul, View4};
use crate::simd;

/// 2D convolution of `x` `[n, c_in, h, w]` with `w` `[c_out, c_in / groups, kh, kw]` (no bias),
/// giving `[n, c_out, h_out, w_out]`; differentiable in both arguments.
///
/// Same result as `x.conv2d(w, padding, stride, dilation, groups)` up to f32 rounding.
pub fn conv2d(x: &Tensor, w: &Tensor, cfg: ConvParams) -> Result<Tensor> {
    let fast_dtype = matches!(x.dtype(), DType::F32 | DType::F64);
    if !x.device().is_cpu() || !fast_dtype {
        return x.conv2d(
            w,
            cfg.padding_px,
            cfg.stride_px,
            cfg.dilation_px,
            cfg.groups,
        );
    }
    x.apply_op2(w, Conv2dOp { params: cfg })
}

/// Runs `f::<T>` for the dtype shared by two CPU storages (f32 or f64).
macro_rules! dispatch {
    ($name:expr, $s1:expr, $s2:expr, $f:ident ( $($arg:expr),* )) => {
        match ($s1, $s2) {
            (CpuStorage::F32(_), CpuStorage::F32(_)) => $f::<f32>($($arg),*),
            (CpuStorage::F64(_), CpuStorage::F64(_)) => $f::<f64>($($arg),*),
            (a, b) => bail!("{}: f32 or f64 operands of one dtype expected, got {:?} and {:?}",
                            $name, a.dtype(), b.dtype()),
        }
    };
}

/// Forward op: `(x, w) → y`.
#[derive(Debug, Clone, Copy)]
struct Conv2dOp {
    params: ConvParams,
}

impl CustomOp2 for Conv2dOp {
    fn name(&self) -> &'static str {
        "bb8-conv2d"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = ConvGeom::new(l1.dims(), l2.dims(), &self.params)?;
        let y = dispatch!(
            self.name(),
            s1,
            s2,
            forward(&g, s1, l1, s2, l2, Epilogue::NONE)
        )?;
        Ok((y, Shape::from(g.out_dims().to_vec())))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _y: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        conv_backward(self.params, x, w, &dy.contiguous()?)
    }
}

/// The input and weight gradients of `conv2d(x, w)` for the contiguous output gradient `dy`;
/// `None` for an operand that needs no gradient.
pub(crate) fn conv_backward(
    params: ConvParams,
    x: &Tensor,
    w: &Tensor,
    dy: &Tensor,
) -> Result<(Option<Tensor>, Option<Tensor>)> {
    let x_dims = x.dims4()?;
    let w_dims = w.dims4()?;
    // An input with no history (the image) needs no gradient: skip the larger GEMM.
    let dx = if x.track_op() {
        let op = ConvInputGrad {
            params,
            x_dims: [x_dims.0, x_dims.1, x_dims.2, x_dims.3],
        };
        Some(dy.apply_op2_no_bwd(w, &op)?)
    } else {
        None
    };
    let dw = if w.track_op() {
        let op = ConvWeightGrad {
            params,
            w_dims: [w_dims.0, w_dims.1, w_dims.2, w_dims.3],
        };
        Some(x.apply_op2_no_bwd(dy, &op)?)
    } else {
        None
    };
    Ok((dx, dw))
}

/// Layout of group `grp` of the contiguous weight at `w_off` as a `[nb, c_out_g, k_g]`
/// matrix broadcast over `nb` images; `transposed` gives `[nb, k_g, c_out_g]` instead.
fn weight_layout(g: &ConvGeom, w_off: usize, grp: usize, nb: usize, transposed: bool) -> Layout {
    let (m, k) = (g.c_out_g(), g.k_g());
    let off = w_off + grp * m * k;
    if transposed {
        layout(&[nb, k, m], &[0, 1, k], off)
    } else {
        layout(&[nb, m, k], &[0, k, 1], off)
    }
}

/// Copies a `[nb, rows, pixels]` GEMM result into channel rows `ch0..ch0 + rows` and output
/// pixels `px0..px0 + pixels` of images `n0..n0 + nb` of a `[n, chans, plane]` buffer.
fn scatter_rows<T: Copy>(
    src: &[T],
    nb: usize,
    rows: usize,
    pixels: usize,
    dst: &mut [T],
    chans: usize,
    plane: usize,
    (n0, ch0, px0): (usize, usize, usize),
) {
    for (i, img) in src.chunks_exact(rows * pixels).take(nb).enumerate() {
        for (r, row) in img.chunks_exact(pixels).enumerate() {
            let at = ((n0 + i) * chans + ch0 + r) * plane + px0;
            dst[at..at + pixels].copy_from_slice(row);
        }
    }
}

pub(crate) fn forward<T: DirectConv>(
    g: &ConvGeom,
    xs: &CpuStorage,
    xl: &Layout,
    ws: &CpuStorage,
    wl: &Layout,
    ep: Epilogue<'_, T>,
) -> Result<CpuStorage> {
    let x = View4::<T>::new(xs, xl)?;
    let (ws, w_off) = contiguous::<T>(ws, wl)?;
    let (p, m) = (g.p_out(), g.c_out_g());
    if g.n == 0 {
        return Ok(T::to_cpu_storage_owned(Vec::new()));
    }

    // 1×1, stride 1, no padding: each image is already its column matrix.
    if g.is_pointwise() && x.planes_contiguous() {
        let mut y = Vec::new();
        for grp in 0..g.groups {
            let rl = layout(
                &[g.n, g.c_in_g(), p],
                &[x.stride[0], x.stride[1], 1],
                x.offset + grp * g.c_in_g() * x.stride[1],
            );
            let mut yg = matmul::<T>(&ws, &weight_layout(g, w_off, grp, g.n, false), xs, &rl)?;
            ep.apply(&mut yg, m, p, grp * m);
            if g.groups == 1 {
                return Ok(T::to_cpu_storage_owned(yg));
            }
            y.resize(g.n * g.c_out * p, T::from_f64(0.0));
            scatter_rows(&yg, g.n, m, p, &mut y, g.c_out, p, (0, grp * m, 0));
        }
        return Ok(T::to_cpu_storage_owned(y));
    }

    if g.groups == 1 {
        let w_all = T::cpu_storage_as_slice(&ws)?;
        let Some(wv) = w_all.get(w_off..w_off + g.c_out * g.k_g()) else {
            bail!("conv2d: weight storage shorter than its layout")
        };
        if let Some(y) = T::direct(g, &x, wv, ep) {
            return Ok(T::to_cpu_storage_owned(y));
        }
    }

    let chunks = g.chunks(g.c_in * g.kh * g.kw);
    if chunks.len() == 1 && g.groups == 1 {
        let mut outs = forward_chunk(g, &x, &ws, w_off, &chunks[0], ep, true)?;
        return Ok(T::to_cpu_storage_owned(outs.pop().unwrap_or_default()));
    }
    // The epilogue runs in the pass that gathers the chunks' outputs.
    let none = Epilogue::NONE;
    let outs: Vec<Vec<Vec<T>>> = if parallel(chunks.len()) {
        chunks
            .par_iter()
            .map(|c| forward_chunk(g, &x, &ws, w_off, c, none, false))
            .collect::<Result<_>>()?
    } else {
        chunks
            .iter()
            .map(|c| forward_chunk(g, &x, &ws, w_off, c, none, false))
            .collect::<Result<_>>()?
    };
    let y = simd::dispatch(GatherKernel {
        g,
        chunks: &chunks,
        outs: &outs,
        ep,
    });
    Ok(T::to_cpu_storage_owned(y))
}

/// The `[n, c_out, h_out · w_out]` output assembled from each chunk's per-group
/// `[nb, c_out_g, pixels]` results, appended in output order with the epilogue `ep` applied:
/// one pass over each value and no zeroed buffer first (a 16-channel 256×192 map is 3 MB).
#[inline(always)]
fn gather_chunks<T: WithDType>(
    g: &ConvGeom,
    chunks: &[Chunk],
    outs: &[Vec<Vec<T>>],
    ep: Epilogue<'_, T>,
) -> Vec<T> {
    let m = g.c_out_g();
    let mut y = Vec::with_capacity(g.n * g.c_out * g.p_out());
    for n in 0..g.n {
        // The chunks holding image n, in output-row order (as `ConvGeom::chunks` makes them).
        let mine: Vec<(&Chunk, &Vec<Vec<T>>)> = chunks
            .iter()
            .zip(outs)
            .filter(|(c, _)| (c.n0..c.n0 + c.nb).contains(&n))
            .collect();
        for grp in 0..g.groups {
            for r in 0..m {
                for (c, o) in &mine {
                    let pt = c.pixels(g);
                    let at = ((n - c.n0) * m + r) * pt;
                    ep.extend_applied(&mut y, &o[grp][at..at + pt], grp * m + r);
                }
            }
        }
    }
    y
}

/// [`gather_chunks`] under [`simd::dispatch`].
struct GatherKernel<'a, T> {
    g: &'a ConvGeom,
    chunks: &'a [Chunk],
    outs: &'a [Vec<Vec<T>>],
    ep: Epilogue<'a, T>,
}

impl<T: WithDType> simd::Kernel for GatherKernel<'_, T> {
    type Output = Vec<T>;

    #[inline(always)]
    fn run(self) -> Vec<T> {
        gather_chunks(self.g, self.chunks, self.outs, self.ep)
    }
}

/// The im2col matrices of a chunk's images (`col`: one block of `c_in · kh · kw` rows per
/// image) under [`simd::dispatch`].
struct Im2colKernel<'a, 'x, T> {
    x: &'a View4<'x, T>,
    g: &'a ConvGeom,
    c: &'a Chunk,
    col: &'a mut [T],
}

impl<T: WithDType> simd::Kernel for Im2colKernel<'_, '_, T> {
    type Output = ();

    #[inline(always)]
    fn run(self) {
        let Self { x, g, c, col } = self;
        let (k_all, pt) = (g.c_in * g.kh * g.kw, c.pixels(g));
        for (i, block) in col.chunks_exact_mut(k_all * pt).enumerate() {
            im2col(x, g, c.n0 + i, 0..g.c_in, c.oh0..c.oh1, block, pt);
        }
    }
}

/// A `[nb, pixels, rows]` GEMM result → `[nb, rows, pixels]` with the epilogue applied.
struct TransposeKernel<'a, T> {
    ep: Epilogue<'a, T>,
    src: &'a [T],
    rows: usize,
    pixels: usize,
    ch0: usize,
}

impl<T: WithDType> simd::Kernel for TransposeKernel<'_, T> {
    type Output = Vec<T>;

    #[inline(always)]
    fn run(self) -> Vec<T> {
        let Self {
            ep,
            src,
            rows,
            pixels,
            ch0,
        } = self;
        let mut out = Vec::with_capacity(src.len());
        for img in src.chunks_exact(rows * pixels) {
            for r in 0..rows {
                ep.extend_applied_iter(&mut out, img[r..].iter().step_by(rows).copied(), ch0 + r);
            }
        }
        out
    }
}

/// [`Epilogue::apply`] under [`simd::dispatch`].
struct EpilogueKernel<'a, T> {
    ep: Epilogue<'a, T>,
    out: &'a mut [T],
    rows: usize,
    pixels: usize,
    ch0: usize,
}

impl<T: WithDType> simd::Kernel for EpilogueKernel<'_, T> {
    type Output = ();

    #[inline(always)]
    fn run(self) {
        self.ep.apply(self.out, self.rows, self.pixels, self.ch0);
    }
}

/// True when chunks should run on rayon's pool: more than one chunk and more than one thread
/// allowed by `RAYON_NUM_THREADS` (candle's own rule for its matmul threads).
fn parallel(n_chunks: usize) -> bool {
    n_chunks > 1 && candle_core::utils::get_num_threads() > 1
}

/// Convs with at most this many output channels (per group) run their GEMM pixel-major when
/// they are one chunk (see [`forward_chunk`]).
const PIXEL_MAJOR_MAX_C_OUT: usize = 32;

/// im2col + GEMM of one chunk: the `[nb, c_out_g, pixels]` output of each group, with the
/// epilogue applied while it is still in cache.
///
/// With `pixel_major_ok` (the conv is this one chunk, as a window net's layers are at batch 1),
/// one image and few output channels, the GEMM computes the pixel-major product `colᵀ · Wᵀ` and the
/// epilogue writes it back channel-major. gemm's AVX-512 f32 kernels cover 64 rows at a time,
/// so `W · col` with 16 or 32 channel rows leaves most of each kernel idle. Measured on the
/// corner net (`nets` bench, thread CPU time, one thread): 1.43 and 1.35 ms → 1.19 and 1.17
/// ms. The multi-chunk layers of the segmentation nets got slower (their outputs are copied
/// once more), so they keep the channel-major product.
fn forward_chunk<T: Scratch>(
    g: &ConvGeom,
    x: &View4<'_, T>,
    ws: &CpuStorage,
    w_off: usize,
    c: &Chunk,
    ep: Epilogue<'_, T>,
    pixel_major_ok: bool,
) -> Result<Vec<Vec<T>>> {
    let (k_all, pt) = (g.c_in * g.kh * g.kw, c.pixels(g));
    let mut col = T::take_len(Slot::Col, c.nb * k_all * pt);
    simd::dispatch(Im2colKernel {
        x,
        g,
        c,
        col: &mut col,
    });
    let col_s = T::to_cpu_storage_owned(col);
    let outs = (0..g.groups)
        .map(|grp| {
            let rl = layout(
                &[c.nb, g.k_g(), pt],
                &[k_all * pt, pt, 1],
                grp * g.k_g() * pt,
            );
            let m = g.c_out_g();
            if pixel_major_ok && c.nb == 1 && m <= PIXEL_MAJOR_MAX_C_OUT {
                let lt = layout(
                    &[c.nb, pt, g.k_g()],
                    &[k_all * pt, 1, pt],
                    grp * g.k_g() * pt,
                );
                let yt = matmul::<T>(&col_s, &lt, ws, &weight_layout(g, w_off, grp, c.nb, true))?;
                return Ok(simd::dispatch(TransposeKernel {
                    ep,
                    src: &yt,
                    rows: m,
                    pixels: pt,
                    ch0: grp * m,
                }));
            }
            let mut yg = matmul::<T>(ws, &weight_layout(g, w_off, grp, c.nb, false), &col_s, &rl)?;
            simd::dispatch(EpilogueKernel {
                ep,
                out: &mut yg,
                rows: g.c_out_g(),
                pixels: pt,
                ch0: grp * g.c_out_g(),
            });
            Ok(yg)
        })
        .collect();
    T::give(Slot::Col, T::cpu_storage_data(col_s)?);
    outs
}

/// Input-gradient op: `(dy, w) → dx = col2im(Wᵀ · dY)`; `dy` must be contiguous.
#[derive(Debug, Clone, Copy)]
struct ConvInputGrad {
    params: ConvParams,
    x_dims: [usize; 4],
}

impl CustomOp2 for ConvInputGrad {
    fn name(&self) -> &'static str {
        "bb8-conv2d-input-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = ConvGeom::new(&self.x_dims, l2.dims(), &self.params)?;
        check_grad_layout(&g, l1)?;
        let dx = dispatch!(self.name(), s1, s2, input_grad(&g, s1, l1, s2, l2))?;
        Ok((dx, Shape::from(self.x_dims.to_vec())))
    }
}

/// Fails unless `dy` is a contiguous `[n, c_out, h_out, w_out]` tensor.
fn check_grad_layout(g: &ConvGeom, dyl: &Layout) -> Result<()> {
    if dyl.dims() != g.out_dims() || !dyl.is_contiguous() {
        bail!(
            "conv2d backward: gradient must be contiguous {:?}, got {:?} / {:?}",
            g.out_dims(),
            dyl.dims(),
            dyl.stride()
        )
    }
    Ok(())
}

fn input_grad<T: Scratch>(
    g: &ConvGeom,
    dys: &CpuStorage,
    dyl: &Layout,
    ws: &CpuStorage,
    wl: &Layout,
) -> Result<CpuStorage> {
    let (ws, w_off) = contiguous::<T>(ws, wl)?;
    let (p, m, k) = (g.p_out(), g.c_out_g(), g.k_g());
    let dy_off = dyl.start_offset();
    let dy_layout = |c: &Chunk, grp: usize| {
        let off = dy_off + (c.n0 * g.c_out + grp * m) * p + c.oh0 * g.w_out;
        layout(&[c.nb, m, c.pixels(g)], &[g.c_out * p, p, 1], off)
    };
    let mut dx = vec![T::from_f64(0.0); g.n * g.c_in * g.p_in()];
    if g.n == 0 {
        return Ok(T::to_cpu_storage_owned(dx));
    }

    // 1×1, stride 1, no padding: dX[g] = W[g]ᵀ · dY[g] is already the input gradient.
    if g.is_pointwise() {
        let all = Chunk {
            n0: 0,
            nb: g.n,
            oh0: 0,
            oh1: g.h_out,
        };
        for grp in 0..g.groups {
            let dxg = matmul::<T>(
                &ws,
                &weight_layout(g, w_off, grp, g.n, true),
                dys,
                &dy_layout(&all, grp),
            )?;
            if g.groups == 1 {
                return Ok(T::to_cpu_storage_owned(dxg));
            }
            scatter_rows(
                &dxg,
                g.n,
                g.c_in_g(),
                p,
                &mut dx,
                g.c_in,
                p,
                (0, grp * g.c_in_g(), 0),
            );
        }
        return Ok(T::to_cpu_storage_owned(dx));
    }

    // Chunks that write the same images' gradient run in order on one thread: row bands of an
    // image overlap at their borders.
    let chunks = g.chunks(k);
    let img = g.c_in * g.p_in();
    let mut units: Vec<(&[Chunk], &mut [T])> = Vec::new();
    let (mut rest, mut first) = (dx.as_mut_slice(), 0);
    while first < chunks.len() {
        let n0 = chunks[first].n0;
        let n1 = chunks[first].n0 + chunks[first].nb;
        let len = chunks[first..].iter().take_while(|c| c.n0 < n1).count();
        let (part, tail) = std::mem::take(&mut rest).split_at_mut((n1 - n0) * img);
        units.push((&chunks[first..first + len], part));
        rest = tail;
        first += len;
    }
    let unit = |(cs, part): (&[Chunk], &mut [T])| -> Result<()> {
        let n0 = cs.first().map_or(0, |c| c.n0);
        for c in cs {
            let pt = c.pixels(g);
            for grp in 0..g.groups {
                let wl = weight_layout(g, w_off, grp, c.nb, true);
                let dcol = matmul::<T>(&ws, &wl, dys, &dy_layout(c, grp))?;
                let chans = grp * g.c_in_g()..(grp + 1) * g.c_in_g();
                for (i, block) in dcol.chunks_exact(k * pt).enumerate() {
                    let n = c.n0 + i - n0;
                    col2im(block, pt, g, n, chans.clone(), c.oh0..c.oh1, part);
                }
            }
        }
        Ok(())
    };
    if parallel(units.len()) {
        units.into_par_iter().try_for_each(unit)?;
    } else {
        units.into_iter().try_for_each(unit)?;
    }
    Ok(T::to_cpu_storage_owned(dx))
}

/// Weight-gradient op: `(x, dy) → dW[g] = Σ dY[g] · col[g]ᵀ`; `dy` must be contiguous.
#[derive(Debug, Clone, Copy)]
struct ConvWeightGrad {
    params: ConvParams,
    w_dims: [usize; 4],
}

impl CustomOp2 for ConvWeightGrad {
    fn name(&self) -> &'static str {
        "bb8-conv2d-weight-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = ConvGeom::new(l1.dims(), &self.w_dims, &self.params)?;
        check_grad_layout(&g, l2)?;
        let dw = dispatch!(self.name(), s1, s2, weight_grad(&g, s1, l1, s2, l2))?;
        Ok((dw, Shape::from(self.w_dims.to_vec())))
    }
}

fn weight_grad<T: Scratch>(
    g: &ConvGeom,
    xs: &CpuStorage,
    xl: &Layout,
    dys: &CpuStorage,
    dyl: &Layout,
) -> Result<CpuStorage> {
    let x = View4::<T>::new(xs, xl)?;
    let chunks = g.chunks(g.c_in * g.kh * g.kw);
    // Each thread sums a contiguous run of chunks; the runs are then added in order, so the
    // result depends only on the thread count.
    let threads = candle_core::utils::get_num_threads().max(1);
    let run = |cs: &[Chunk]| -> Result<Vec<T>> {
        let mut dw = vec![T::from_f64(0.0); g.c_out * g.k_g()];
        for c in cs {
            weight_grad_chunk(g, &x, dys, dyl.start_offset(), c, &mut dw)?;
        }
        Ok(dw)
    };
    if !parallel(chunks.len()) {
        return Ok(T::to_cpu_storage_owned(run(&chunks)?));
    }
    let parts: Vec<Vec<T>> = chunks
        .par_chunks(chunks.len().div_ceil(threads))
        .map(run)
        .collect::<Result<_>>()?;
    let mut parts = parts.into_iter();
    let mut dw = parts.next().unwrap_or_default();
    for part in parts {
        for (d, s) in dw.iter_mut().zip(part) {
            *d += s;
        }
    }
    Ok(T::to_cpu_storage_owned(dw))
}

/// Adds one chunk's `dY[g] · col[g]ᵀ` to `dw`. The reduction runs over the pixels of all images
/// in the chunk: col is `[k_all, nb * pt]` and the chunk's dY is gathered into `[c_out, nb * pt]`.
fn weight_grad_chunk<T: Scratch>(
    g: &ConvGeom,
    x: &View4<'_, T>,
    dys: &CpuStorage,
    dy_off: usize,
    c: &Chunk,
    dw: &mut [T],
) -> Result<()> {
    let (p, m, k) = (g.p_out(), g.c_out_g(), g.k_g());
    let k_all = g.c_in * g.kh * g.kw;
    let pt = c.pixels(g);
    let ld = c.nb * pt;
    let mut col = T::take_len(Slot::Col, k_all * ld);
    for i in 0..c.nb {
        im2col(
            x,
            g,
            c.n0 + i,
            0..g.c_in,
            c.oh0..c.oh1,
            &mut col[i * pt..],
            ld,
        );
    }
    // dY rows for this chunk: one image is a strided view, several are gathered.
    let (dy_s, dy_base, dy_ld) = if c.nb == 1 {
        let off = dy_off + c.n0 * g.c_out * p + c.oh0 * g.w_out;
        (Cow::Borrowed(dys), off, p)
    } else {
        let dy = T::cpu_storage_as_slice(dys)?;
        let mut dyb = T::take(Slot::Grad);
        dyb.clear();
        for o in 0..g.c_out {
            for i in 0..c.nb {
                let at = dy_off + ((c.n0 + i) * g.c_out + o) * p;
                dyb.extend_from_slice(&dy[at..at + p]);
            }
        }
        (Cow::Owned(T::to_cpu_storage_owned(dyb)), 0, ld)
    };
    let col_s = T::to_cpu_storage_owned(col);
    for grp in 0..g.groups {
        let ll = layout(&[1, m, ld], &[0, dy_ld, 1], dy_base + grp * m * dy_ld);
        let rl = layout(&[1, ld, k], &[0, 1, ld], grp * k * ld);
        let part = matmul::<T>(&dy_s, &ll, &col_s, &rl)?;
        for (d, &s) in dw[grp * m * k..(grp + 1) * m * k].iter_mut().zip(&part) {
            *d += s;
        }
    }
    T::give(Slot::Col, T::cpu_storage_data(col_s)?);
    if let Cow::Owned(s) = dy_s {
        T::give(Slot::Grad, T::cpu_storage_data(s)?);
    }
    Ok(())
}
