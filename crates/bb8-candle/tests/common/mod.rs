//! Shared helpers for the op tests: a seeded generator and naive f64 reference convolutions.
#![allow(dead_code)]

use candle_core::{DType, Device, Result, Tensor};

/// PCG32 (O'Neill 2014), seeded, so every test sees the same numbers.
pub struct Pcg32(u64);

impl Pcg32 {
    pub fn new(seed: u64) -> Self {
        Self(
            seed.wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407),
        )
    }

    pub fn next_u32(&mut self) -> u32 {
        let old = self.0;
        self.0 = old
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        xorshifted.rotate_right((old >> 59) as u32)
    }

    /// Uniform in [-1, 1).
    pub fn uniform(&mut self) -> f64 {
        f64::from(self.next_u32()) / f64::from(u32::MAX) * 2.0 - 1.0
    }

    pub fn vec(&mut self, n: usize) -> Vec<f64> {
        (0..n).map(|_| self.uniform()).collect()
    }

    pub fn tensor(&mut self, dims: &[usize], dtype: DType) -> Result<Tensor> {
        let v = self.vec(dims.iter().product());
        Tensor::from_vec(v, dims, &Device::Cpu)?.to_dtype(dtype)
    }
}

/// One convolution case: input `[n, c, h, w]`, `o` outputs, `k`×`k` kernel.
#[derive(Debug, Clone, Copy)]
pub struct Case {
    pub n: usize,
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub o: usize,
    pub k: usize,
    pub pad: usize,
    pub stride: usize,
    pub dil: usize,
    pub groups: usize,
}

#[allow(clippy::too_many_arguments)]
pub const fn case(
    n: usize,
    c: usize,
    h: usize,
    w: usize,
    o: usize,
    k: usize,
    pad: usize,
    stride: usize,
    dil: usize,
    groups: usize,
) -> Case {
    Case {
        n,
        c,
        h,
        w,
        o,
        k,
        pad,
        stride,
        dil,
        groups,
    }
}

impl Case {
    pub fn x_dims(&self) -> [usize; 4] {
        [self.n, self.c, self.h, self.w]
    }

    pub fn w_dims(&self) -> [usize; 4] {
        [self.o, self.c / self.groups, self.k, self.k]
    }

    pub fn out_hw(&self) -> (usize, usize) {
        let span = self.dil * (self.k - 1) + 1;
        (
            (self.h + 2 * self.pad - span) / self.stride + 1,
            (self.w + 2 * self.pad - span) / self.stride + 1,
        )
    }

    pub fn params(&self) -> bb8_candle::ops::ConvParams {
        bb8_candle::ops::ConvParams::new()
            .with_padding_px(self.pad)
            .with_stride_px(self.stride)
            .with_dilation_px(self.dil)
            .with_groups(self.groups)
    }

    /// Calls `f(n, o, oh, ow, c, ih, iw, ki, kj)` for every valid tap of the convolution.
    fn for_each_tap(&self, mut f: impl FnMut([usize; 9])) {
        let (ho, wo) = self.out_hw();
        let (cg, og) = (self.c / self.groups, self.o / self.groups);
        for n in 0..self.n {
            for o in 0..self.o {
                let grp = o / og;
                for oh in 0..ho {
                    for ow in 0..wo {
                        for ci in 0..cg {
                            for ki in 0..self.k {
                                for kj in 0..self.k {
                                    let ih = (oh * self.stride + ki * self.dil) as isize
                                        - self.pad as isize;
                                    let iw = (ow * self.stride + kj * self.dil) as isize
                                        - self.pad as isize;
                                    if ih < 0
                                        || iw < 0
                                        || ih >= self.h as isize
                                        || iw >= self.w as isize
                                    {
                                        continue;
                                    }
                                    f([
                                        n,
                                        o,
                                        oh,
                                        ow,
                                        grp * cg + ci,
                                        ih as usize,
                                        iw as usize,
                                        ki,
                                        kj,
                                    ]);
                                }
                            }
                        }
                    }
                }
            }
        }
    }

    /// Naive f64 convolution of contiguous NCHW `x` and OIHW `w`.
    pub fn reference(&self, x: &[f64], w: &[f64]) -> Vec<f64> {
        let (ho, wo) = self.out_hw();
        let cg = self.c / self.groups;
        let mut y = vec![0.0; self.n * self.o * ho * wo];
        self.for_each_tap(|[n, o, oh, ow, c, ih, iw, ki, kj]| {
            let wv = w[((o * cg + c % cg) * self.k + ki) * self.k + kj];
            y[((n * self.o + o) * ho + oh) * wo + ow] +=
                wv * x[((n * self.c + c) * self.h + ih) * self.w + iw];
        });
        y
    }

    /// Naive f64 gradients of `sum(conv(x, w) * r)` with respect to `x` and `w`.
    pub fn reference_grads(&self, x: &[f64], w: &[f64], r: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let (ho, wo) = self.out_hw();
        let cg = self.c / self.groups;
        let mut dx = vec![0.0; x.len()];
        let mut dw = vec![0.0; w.len()];
        self.for_each_tap(|[n, o, oh, ow, c, ih, iw, ki, kj]| {
            let wi = ((o * cg + c % cg) * self.k + ki) * self.k + kj;
            let xi = ((n * self.c + c) * self.h + ih) * self.w + iw;
            let rv = r[((n * self.o + o) * ho + oh) * wo + ow];
            dx[xi] += w[wi] * rv;
            dw[wi] += x[xi] * rv;
        });
        (dx, dw)
    }
}

/// Largest |a - b| divided by max(1, largest |b|).
pub fn max_rel_err(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    let scale = b.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

pub fn flat(t: &Tensor) -> Vec<f64> {
    t.to_dtype(DType::F64)
        .and_then(|t| t.flatten_all())
        .and_then(|t| t.to_vec1::<f64>())
        .expect("tensor to vec")
}
