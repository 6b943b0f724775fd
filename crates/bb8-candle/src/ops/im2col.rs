//! im2col and its adjoint col2im for one image, a channel range and a band of output rows.
//!
//! The column matrix has one row per (input channel, kernel row, kernel column) and one column
//! per output pixel of the band: row `r = ((c - c0) * kh + ki) * kw + kj`, column
//! `j = (oh - oh0) * w_out + ow`, stored at `col[r * ld + j]`. Then `W · col` is the output in
//! NCHW order, so no layout repack is needed before or after the GEMM.

use std::ops::Range;

use candle_core::WithDType;

use super::geom::ConvGeom;
use super::strided::View4;

/// Output positions `o` (of `out_len`) whose input index `o * stride + tap - pad` lies in
/// `0..in_len`, where `tap` is the dilated kernel offset.
fn valid_outputs(
    tap: usize,
    pad: usize,
    stride: usize,
    in_len: usize,
    out_len: usize,
) -> Range<usize> {
    let lo = pad.saturating_sub(tap).div_ceil(stride).min(out_len);
    let hi = match (in_len + pad).checked_sub(tap + 1) {
        Some(last) => (last / stride + 1).min(out_len),
        None => 0,
    };
    lo..hi.max(lo)
}

/// Input index of output position `o` for a kernel offset `tap`; only for `o` in
/// [`valid_outputs`], where it cannot underflow.
fn input_index(o: usize, tap: usize, pad: usize, stride: usize) -> usize {
    o * stride + tap - pad
}

/// `dst[i] = src[i * step]` for every `i` of `dst`; `src` must reach that far. Stride 2 (the
/// downsampling convs) reads pairs, which the compiler turns into vector shuffles.
#[inline(always)]
pub(crate) fn gather<T: Copy>(dst: &mut [T], src: &[T], step: usize) {
    let Some(last) = dst.len().checked_sub(1) else {
        return;
    };
    let src = &src[..last * step + 1];
    if step == 2 {
        for (d, pair) in dst[..last].iter_mut().zip(src.chunks_exact(2)) {
            *d = pair[0];
        }
        dst[last] = src[last * step];
    } else {
        for (d, s) in dst.iter_mut().zip(src.iter().step_by(step)) {
            *d = *s;
        }
    }
}

/// `dst[i * step] += src[i]` for every `i` of `src`: the adjoint of [`gather`].
#[inline]
fn scatter_add<T: WithDType>(dst: &mut [T], src: &[T], step: usize) {
    let Some(last) = src.len().checked_sub(1) else {
        return;
    };
    let dst = &mut dst[..last * step + 1];
    match step {
        1 => dst.iter_mut().zip(src).for_each(|(d, &s)| *d += s),
        2 => {
            for (pair, &s) in dst.chunks_exact_mut(2).zip(&src[..last]) {
                pair[0] += s;
            }
            dst[last * step] += src[last];
        }
        _ => dst
            .iter_mut()
            .step_by(step)
            .zip(src)
            .for_each(|(d, &s)| *d += s),
    }
}

/// Writes the column matrix of image `n`, input channels `chans`, output rows `rows` into
/// `col` (row stride `ld`, at least the band's pixel count). Zero padding is written as zeros.
/// Forced inline so that the conv's SIMD dispatch (`simd.rs`) compiles it for its level.
#[inline(always)]
pub(crate) fn im2col<T: WithDType>(
    x: &View4<'_, T>,
    g: &ConvGeom,
    n: usize,
    chans: Range<usize>,
    rows: Range<usize>,
    col: &mut [T],
    ld: usize,
) {
    let zero = T::from_f64(0.0);
    let (w_out, sh, sw) = (g.w_out, x.stride[2], x.stride[3]);
    let dense = g.stride == 1 && sw == 1;
    let mut r = 0;
    for c in chans {
        let plane = x.plane(n, c);
        for ki in 0..g.kh {
            let oh_ok = valid_outputs(ki * g.dil, g.pad, g.stride, g.h_in, g.h_out);
            for kj in 0..g.kw {
                let ow_ok = valid_outputs(kj * g.dil, g.pad, g.stride, g.w_in, w_out);
                let iw0 = input_index(ow_ok.start, kj * g.dil, g.pad, g.stride);
                let dst_row = &mut col[r * ld..];
                for (j, oh) in rows.clone().enumerate() {
                    let dst = &mut dst_row[j * w_out..(j + 1) * w_out];
                    if !oh_ok.contains(&oh) || ow_ok.is_empty() {
                        dst.fill(zero);
                        continue;
                    }
                    dst[..ow_ok.start].fill(zero);
                    dst[ow_ok.end..].fill(zero);
                    let ih = input_index(oh, ki * g.dil, g.pad, g.stride);
                    let src0 = plane + ih * sh + iw0 * sw;
                    let dst = &mut dst[ow_ok.clone()];
                    if dense {
                        dst.copy_from_slice(&x.data[src0..src0 + dst.len()]);
                    } else {
                        gather(dst, &x.data[src0..], g.stride * sw);
                    }
                }
                r += 1;
            }
        }
    }
}

/// Adds the column matrix `col` (layout as in [`im2col`]) back onto the contiguous NCHW
/// gradient `dx`: the adjoint of `im2col`, so overlapping taps accumulate.
pub(crate) fn col2im<T: WithDType>(
    col: &[T],
    ld: usize,
    g: &ConvGeom,
    n: usize,
    chans: Range<usize>,
    rows: Range<usize>,
    dx: &mut [T],
) {
    let (w_out, w_in) = (g.w_out, g.w_in);
    let mut r = 0;
    for c in chans {
        let plane = (n * g.c_in + c) * g.p_in();
        for ki in 0..g.kh {
            let oh_ok = valid_outputs(ki * g.dil, g.pad, g.stride, g.h_in, g.h_out);
            for kj in 0..g.kw {
                let ow_ok = valid_outputs(kj * g.dil, g.pad, g.stride, w_in, w_out);
                let iw0 = input_index(ow_ok.start, kj * g.dil, g.pad, g.stride);
                let src_row = &col[r * ld..];
                for (j, oh) in rows.clone().enumerate() {
                    if !oh_ok.contains(&oh) || ow_ok.is_empty() {
                        continue;
                    }
                    let ih = input_index(oh, ki * g.dil, g.pad, g.stride);
                    let src = &src_row[j * w_out + ow_ok.start..j * w_out + ow_ok.end];
                    let dst0 = plane + ih * w_in + iw0;
                    scatter_add(&mut dx[dst0..], src, g.stride);
                }
                r += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gather_and_scatter_add_are_adjoint_strided_copies() {
        let src: Vec<f32> = (0..40).map(|v| v as f32).collect();
        for step in 1..5 {
            for n in 0..9 {
                let mut dst = vec![-1.0f32; n];
                gather(&mut dst, &src, step);
                let want: Vec<f32> = (0..n).map(|i| src[i * step]).collect();
                assert_eq!(dst, want, "step {step} n {n}");
                let mut acc = vec![1.0f32; 40];
                scatter_add(&mut acc, &want, step);
                for (i, a) in acc.iter().enumerate() {
                    let hit = i % step == 0 && i / step < n;
                    let expect = if hit { 1.0 + src[i] } else { 1.0 };
                    assert_eq!(*a, expect, "step {step} n {n} at {i}");
                }
            }
        }
    }

    #[test]
    fn valid_outputs_match_brute_force() {
        for pad in 0..4 {
            for stride in 1..4 {
                for tap in 0..7 {
                    for in_len in 1..9 {
                        let out_len = 9;
                        let want: Vec<usize> = (0..out_len)
                            .filter(|&o| {
                                let i = (o * stride + tap) as isize - pad as isize;
                                (0..in_len as isize).contains(&i)
                            })
                            .collect();
                        let got: Vec<usize> =
                            valid_outputs(tap, pad, stride, in_len, out_len).collect();
                        assert_eq!(got, want, "pad {pad} stride {stride} tap {tap} in {in_len}");
                    }
                }
            }
        }
    }
}
