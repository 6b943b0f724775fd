//! Direct convolution for layers with a short reduction (few input channels: the RGB layers).
//!
//! im2col + GEMM is a poor fit when `c_in · kh · kw` is small: the first layer of the coarse
//! net (3 → 8 channels, stride 2, 512×384) writes a 27-row column matrix of 49 152 pixels
//! (5 MB) to multiply it by an 8-row weight, and gemm's 64-row kernels idle on the 8 rows.
//! Here each output value is summed in registers instead: each band of input rows is copied
//! (into L2) as zero-padded rows split by stride phase, so that every tap of a block of
//! [`MAX_LANES`] consecutive output pixels reads [`MAX_LANES`] consecutive inputs, and a block of
//! [`CO`] output channels shares each load.
//!
//! Values: each output is `Σ x · w` over (input channel, kernel row, kernel column) in that
//! order, starting from zero, then the epilogue (bias, activation). The multiply-adds are fused
//! where the CPU has FMA (pulp's `mul_add_e`: AVX2 + FMA and AVX-512 on x86-64, NEON on
//! aarch64), so all of those, any band split and any thread count give the same bits; an x86-64
//! CPU without FMA runs a multiply and an add (other rounding, not a slow software FMA). Fused
//! multiply-adds were 0.83–0.93× the time of a multiply and an add on this project's AVX-512
//! host (Zen 4) for the layers that take this path. The values differ from the GEMM path's
//! (another summation order) by rounding.

use rayon::prelude::*;

use super::epilogue::{Activation, Epilogue};
use super::geom::ConvGeom;
use super::im2col::gather;
use super::scratch::{Scratch, Slot};
use super::strided::View4;

/// Output channels summed together (they share each input load).
const CO: usize = 8;
/// Most f32 lanes of a SIMD vector (AVX-512): the consecutive output pixels of a row summed
/// together are one vector of the CPU's widest kind.
const MAX_LANES: usize = 16;
/// Longest reduction `c_in · kh · kw` that takes the direct path.
pub(crate) const DIRECT_MAX_K: usize = 576;
/// Most output channels that take the direct path.
pub(crate) const DIRECT_MAX_C_OUT: usize = 64;
/// Fewest multiply-adds for which the direct path splits its bands over rayon's threads; a
/// smaller layer (a window net's first) costs less than waking the pool.
const PARALLEL_MIN_MACS: usize = 2 << 20;

/// True when the direct path runs this convolution (f32 only, see [`DirectConv`]): one group,
/// a reduction of at most [`DIRECT_MAX_K`] and at most [`DIRECT_MAX_C_OUT`] output channels.
///
/// Measured against im2col + GEMM on the nets' layers at their sizes, both paths alternating in
/// one process (one thread, median of 200 calls each; the issue-4 note of session 11): direct / GEMM
/// 0.70 (coarse net's first layer, K = 27), 0.91 (K = 72), 0.95 (K = 144), 1.03 (K = 288,
/// 48 channels), 0.96 and 1.00 (the dilated K = 432 layers), 0.52–0.93 on the window nets'
/// layers up to K = 576 with 64 channels, 0.79–0.88 on batches of 16 windows (training);
/// 1.09 at 128 output channels (K = 576) and 1.78 at K = 1152, which keep the GEMM.
pub(crate) fn suits(g: &ConvGeom) -> bool {
    g.groups == 1 && g.c_in * g.kh * g.kw <= DIRECT_MAX_K && g.c_out <= DIRECT_MAX_C_OUT
}

/// Elements of a band's padded input copy: 64 Ki f32 (256 KiB) stays in the core's L2 between
/// the copy and its use, as the im2col chunks do (`geom::COL_CHUNK_ELEMS`).
const BAND_ELEMS: usize = 64 * 1024;

/// Padded input rows `r0..r0 + rows` of one image, split by stride phase: element
/// `(c, r, ph, i)` is the zero-padded input at channel `c`, padded row `r0 + r` and padded
/// column `i · stride + ph`.
struct Phased<'a> {
    data: &'a [f32],
    r0: usize,
    rows: usize,
    /// Elements per (channel, row, phase), with [`MAX_LANES`] of slack for the last block.
    len: usize,
    stride: usize,
}

impl Phased<'_> {
    /// For each tap (input channel `c`, kernel row `ki`, column `kj`, in weight order), the
    /// index of the input that output pixel (`r0 / stride`, 0) reads: output pixel (oh, ow)
    /// reads `(oh · stride - r0) · stride · len + ow` further on (padded row
    /// `oh · stride + ki · dil`, column `ow · stride + kj · dil`: phase `(kj · dil) % stride`,
    /// element `ow + (kj · dil) / stride`).
    fn tap_offsets(&self, g: &ConvGeom) -> Vec<usize> {
        let s = self.stride;
        let mut out = Vec::with_capacity(g.c_in * g.kh * g.kw);
        for c in 0..g.c_in {
            for ki in 0..g.kh {
                for kj in 0..g.kw {
                    let (q, ph) = ((kj * g.dil) / s, (kj * g.dil) % s);
                    out.push(((c * self.rows + ki * g.dil) * s + ph) * self.len + q);
                }
            }
        }
        out
    }
}

/// Elements per (channel, row, phase) of a [`Phased`] copy.
fn phased_len(g: &ConvGeom) -> usize {
    (g.w_in + 2 * g.pad).div_ceil(g.stride) + MAX_LANES
}

/// Padded input rows that output rows `oh0..oh1` read: `(r0, rows)`.
fn band_input_rows(g: &ConvGeom, oh0: usize, oh1: usize) -> (usize, usize) {
    let r0 = oh0 * g.stride;
    (r0, (oh1 - oh0 - 1) * g.stride + (g.kh - 1) * g.dil + 1)
}

/// Fills `dst` (`c_in · rows · stride · len` elements) with padded rows `r0..r0 + rows` of
/// image `n`, as [`Phased`] lays them out.
#[inline(always)]
fn fill_phased(
    x: &View4<'_, f32>,
    g: &ConvGeom,
    n: usize,
    (r0, rows): (usize, usize),
    dst: &mut [f32],
) {
    let len = phased_len(g);
    let (s, pad) = (g.stride, g.pad);
    let (sh, sw) = (x.stride[2], x.stride[3]);
    for (c, chan) in dst.chunks_exact_mut(rows * s * len).enumerate() {
        let plane = x.plane(n, c);
        for (r, row) in chan.chunks_exact_mut(s * len).enumerate() {
            let Some(ih) = (r0 + r).checked_sub(pad).filter(|&ih| ih < g.h_in) else {
                row.fill(0.0);
                continue;
            };
            let src = &x.data[plane + ih * sh..];
            for (ph, out) in row.chunks_exact_mut(len).enumerate() {
                // Element i is padded column i · s + ph, input column i · s + ph - pad: in
                // the image for i in lo..hi.
                let lo = pad.saturating_sub(ph).div_ceil(s).min(len);
                let hi = (g.w_in + pad)
                    .checked_sub(ph)
                    .map_or(0, |e| e.div_ceil(s))
                    .clamp(lo, len);
                out[..lo].fill(0.0);
                out[hi..].fill(0.0);
                let iw0 = lo * s + ph - pad;
                let run = &mut out[lo..hi];
                if s * sw == 1 {
                    run.copy_from_slice(&src[iw0..iw0 + run.len()]);
                } else {
                    gather(run, &src[iw0 * sw..], s * sw);
                }
            }
        }
    }
}

/// The weights as `[ceil(c_out / CO), c_in · kh · kw, CO]`, zero for missing channels.
fn pack_weights(w: &[f32], c_out: usize, k: usize) -> Vec<f32> {
    let blocks = c_out.div_ceil(CO);
    let mut out = vec![0.0; blocks * k * CO];
    for (co, wk) in w.chunks_exact(k).take(c_out).enumerate() {
        let (b, j) = (co / CO, co % CO);
        for (t, &v) in wk.iter().enumerate() {
            out[(b * k + t) * CO + j] = v;
        }
    }
    out
}

/// One band of output rows `oh0..` of image `n`: `planes[co]` is output channel `co`'s rows
/// of the band. Copies the band's padded input (thread's [`Slot::Phased`] buffer), then sums.
struct BandKernel<'a, 'x> {
    x: &'a View4<'x, f32>,
    g: &'a ConvGeom,
    n: usize,
    w: &'a [f32],
    ep: Epilogue<'a, f32>,
    oh0: usize,
    planes: Vec<&'a mut [f32]>,
}

impl pulp::WithSimd for BandKernel<'_, '_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        let Self {
            x,
            g,
            n,
            w,
            ep,
            oh0,
            mut planes,
        } = self;
        let (s, w_out) = (g.stride, g.w_out);
        let n_rows = planes.first().map_or(0, |p| p.len() / w_out.max(1));
        if n_rows == 0 {
            return;
        }
        let (r0, rows) = band_input_rows(g, oh0, oh0 + n_rows);
        let len = phased_len(g);
        let need = g.c_in * rows * s * len;
        // Grown, never shrunk: fill_phased writes every element used, so a buffer kept from
        // a larger layer is not re-zeroed.
        let mut buf = f32::take(Slot::Phased);
        if buf.len() < need {
            buf.resize(need, 0.0);
        }
        fill_phased(x, g, n, (r0, rows), &mut buf[..need]);
        let src = Phased {
            data: &buf[..need],
            r0,
            rows,
            len,
            stride: s,
        };
        let taps = src.tap_offsets(g);
        let lanes = S::F32_LANES;
        let k_all = taps.len();
        for j in 0..n_rows {
            let row_base = ((oh0 + j) * s - src.r0) * s * len;
            for (b, wb) in w.chunks_exact(k_all * CO).enumerate() {
                for ow0 in (0..w_out).step_by(lanes) {
                    let mut acc = [simd.splat_f32s(0.0); CO];
                    let base = row_base + ow0;
                    for (&off, wv) in taps.iter().zip(wb.chunks_exact(CO)) {
                        let at = base + off;
                        let (xv, _) = S::as_simd_f32s(&src.data[at..at + lanes]);
                        let Some(&xv) = xv.first() else {
                            unreachable!("one vector of inputs per tap")
                        };
                        for (a, &wc) in acc.iter_mut().zip(wv) {
                            *a = simd.mul_add_e_f32s(simd.splat_f32s(wc), xv, *a);
                        }
                    }
                    let n_px = lanes.min(w_out - ow0);
                    for ((co, plane), &a) in planes.iter_mut().enumerate().skip(b * CO).zip(&acc) {
                        let v = epilogue(simd, &ep, co, a);
                        simd.partial_store_f32s(&mut plane[j * w_out + ow0..][..n_px], v);
                    }
                }
            }
        }
        f32::give(Slot::Phased, buf);
    }
}

/// [`Epilogue`] of output channel `ch` on a vector: the same values as its scalar form (the
/// bias added only when there is one, `s > 0 ? s : 0` so that NaN and -0 give +0).
#[inline(always)]
fn epilogue<S: pulp::Simd>(simd: S, ep: &Epilogue<'_, f32>, ch: usize, v: S::f32s) -> S::f32s {
    let s = match ep.bias.and_then(|b| b.get(ch)) {
        Some(&b) => simd.add_f32s(v, simd.splat_f32s(b)),
        None => v,
    };
    match ep.act {
        Activation::Relu => {
            let zero = simd.splat_f32s(0.0);
            simd.select_f32s(simd.greater_than_f32s(s, zero), s, zero)
        }
        _ => s,
    }
}

/// Output rows per band: as many as keep the band's input copy within [`BAND_ELEMS`] (at
/// least one), and with several threads at most a quarter of each thread's share, for balance.
fn band_rows(g: &ConvGeom, threads: usize) -> usize {
    let per_row = g.c_in * g.stride * g.stride * phased_len(g);
    let (_, fixed) = band_input_rows(g, 0, 1);
    let fixed = g.c_in * fixed * g.stride * phased_len(g);
    let fit = (BAND_ELEMS.saturating_sub(fixed) / per_row.max(1) + 1).min(g.h_out.max(1));
    if threads <= 1 {
        fit
    } else {
        fit.min(g.h_out.div_ceil(4 * threads)).max(1)
    }
}

/// Dtypes of the conv op: f32 runs [`forward`] where it [`suits`]; f64 (gradient checks
/// only) always runs im2col + GEMM.
pub(crate) trait DirectConv: Scratch {
    /// The direct convolution's output, or `None` to take the GEMM path (the default).
    fn direct(
        _g: &ConvGeom,
        _x: &View4<'_, Self>,
        _w: &[Self],
        _ep: Epilogue<'_, Self>,
    ) -> Option<Vec<Self>> {
        None
    }
}

impl DirectConv for f32 {
    fn direct(
        g: &ConvGeom,
        x: &View4<'_, f32>,
        w: &[f32],
        ep: Epilogue<'_, f32>,
    ) -> Option<Vec<f32>> {
        suits(g).then(|| forward(g, x, w, ep))
    }
}

impl DirectConv for f64 {}

/// Direct convolution of `x` with the contiguous OIHW weight `w` (one group, at least
/// `c_out · c_in · kh · kw` values), epilogue applied: the `[n, c_out, h_out, w_out]` output.
/// Only for [`suits`] geometries.
fn forward(g: &ConvGeom, x: &View4<'_, f32>, w: &[f32], ep: Epilogue<'_, f32>) -> Vec<f32> {
    let k_all = g.c_in * g.kh * g.kw;
    let wpk = pack_weights(w, g.c_out, k_all);
    let p = g.p_out();
    let mut y = vec![0.0f32; g.n * g.c_out * p];
    if p == 0 {
        return y;
    }
    let macs = g.n * g.c_out * p * k_all;
    let threads = if macs < PARALLEL_MIN_MACS {
        1
    } else {
        candle_core::utils::get_num_threads()
    };
    let band = band_rows(g, threads);
    // bands[i][co]: band i's rows of output channel co, over all images.
    let mut bands: Vec<(usize, usize, Vec<&mut [f32]>)> = Vec::new();
    for (n, out) in y.chunks_exact_mut(g.c_out * p).enumerate() {
        let first = bands.len();
        for plane in out.chunks_exact_mut(p) {
            for (i, rows) in plane.chunks_mut(band * g.w_out).enumerate() {
                if bands.len() <= first + i {
                    bands.push((n, i * band, Vec::with_capacity(g.c_out)));
                }
                bands[first + i].2.push(rows);
            }
        }
    }
    let kernel = |(n, oh0, planes): (usize, usize, Vec<&mut [f32]>)| {
        pulp::Arch::new().dispatch(BandKernel {
            x,
            g,
            n,
            w: &wpk,
            ep,
            oh0,
            planes,
        });
    };
    if threads > 1 && bands.len() > 1 {
        bands.into_par_iter().for_each(kernel);
    } else {
        bands.into_iter().for_each(kernel);
    }
    y
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn packed_weights_put_each_channel_in_its_lane() {
        // 10 output channels of 2 taps: two blocks, the second with 2 real channels.
        let w: Vec<f32> = (0..20).map(|v| v as f32).collect();
        let p = pack_weights(&w, 10, 2);
        assert_eq!(p.len(), 2 * 2 * CO);
        for co in 0..10 {
            for t in 0..2 {
                assert_eq!(p[((co / CO) * 2 + t) * CO + co % CO], w[co * 2 + t]);
            }
        }
        assert!(p[(2 + 1) * CO + 2..].iter().all(|&v| v == 0.0));
    }

    #[test]
    fn bands_fit_the_budget_and_split_for_threads() {
        use crate::ops::ConvParams;
        for (dims, stride) in [
            ([1, 3, 384, 512], 2),
            ([1, 3, 112, 112], 1),
            ([2, 6, 5, 7], 1),
        ] {
            let p = ConvParams::new().with_padding_px(1).with_stride_px(stride);
            let g = ConvGeom::new(&dims, &[8, dims[1], 3, 3], &p).unwrap();
            for t in [1, 2, 3] {
                let b = band_rows(&g, t);
                assert!((1..=g.h_out).contains(&b), "{dims:?} {t}: {b}");
                let (_, rows) = band_input_rows(&g, 0, b);
                assert!(b == 1 || g.c_in * rows * stride * phased_len(&g) <= BAND_ELEMS);
                if t > 1 && g.h_out >= 4 * t {
                    assert!(g.h_out.div_ceil(b) >= 4 * t, "{dims:?} {t}: {b}");
                }
            }
        }
    }
}
