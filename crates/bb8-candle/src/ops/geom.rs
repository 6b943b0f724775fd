//! Validated shapes of one convolution and the work split into cache-sized chunks.

use candle_core::{bail, Result};

use super::params::ConvParams;

/// Elements of the im2col buffer per chunk: 64 Ki elements is 256 KiB of f32, an eighth of the
/// 2 MiB per-core L2 of the project's Xeon, so the buffer, the GEMM's packed panels and the
/// chunk's output all stay in L2. Measured on the 3×3 layers of `benches/conv.rs` at batch 1
/// (CPU time, 3 repeats): 64 Ki was fastest or tied; 256 Ki was 15–35 % slower (its per-chunk
/// GEMM outputs sit at glibc's 128 KiB mmap threshold) and 1 Mi was 0–25 % slower.
pub(crate) const COL_CHUNK_ELEMS: usize = 64 * 1024;

/// Fewest output pixels in a band of rows, whatever its im2col size: the GEMM of a band of
/// a few pixels (a 1-row rest of an 8×8 map with 1152 column rows) runs far below the
/// kernel's rate. With this floor and bands of equal height, the pose net's layers at 16×16
/// and 8×8 ran 15 % faster (0.88 → 0.74 ms for its seven convs, one thread) and the coarse
/// net's no slower.
const MIN_CHUNK_PIXELS: usize = 256;

/// Every size of one 2D convolution, checked once: input `[n, c_in, h_in, w_in]`,
/// weight `[c_out, c_in / groups, kh, kw]`, output `[n, c_out, h_out, w_out]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct ConvGeom {
    pub n: usize,
    pub c_in: usize,
    pub h_in: usize,
    pub w_in: usize,
    pub c_out: usize,
    pub kh: usize,
    pub kw: usize,
    pub h_out: usize,
    pub w_out: usize,
    pub pad: usize,
    pub stride: usize,
    pub dil: usize,
    pub groups: usize,
}

/// Output size along one axis, or `None` when the dilated kernel is larger than the padded input.
fn out_len(in_len: usize, k: usize, p: &ConvParams) -> Option<usize> {
    let padded = in_len.checked_add(p.padding_px.checked_mul(2)?)?;
    let span = p
        .dilation_px
        .checked_mul(k.checked_sub(1)?)?
        .checked_add(1)?;
    Some(padded.checked_sub(span)? / p.stride_px + 1)
}

impl ConvGeom {
    /// Checks an input and weight shape against `p` and derives the output size.
    pub fn new(x_dims: &[usize], w_dims: &[usize], p: &ConvParams) -> Result<Self> {
        let (&[n, c_in, h_in, w_in], &[c_out, c_in_g, kh, kw]) = (x_dims, w_dims) else {
            bail!("conv2d: input must be NCHW and weight OIHW (rank 4), got {x_dims:?} and {w_dims:?}")
        };
        if p.stride_px == 0 || p.dilation_px == 0 || p.groups == 0 {
            bail!("conv2d: stride, dilation and groups must be >= 1, got {p:?}")
        }
        if c_in == 0 || c_out == 0 || kh == 0 || kw == 0 {
            bail!("conv2d: empty channels or kernel: input {x_dims:?}, weight {w_dims:?}")
        }
        if !c_in.is_multiple_of(p.groups)
            || !c_out.is_multiple_of(p.groups)
            || c_in_g * p.groups != c_in
        {
            bail!(
                "conv2d: input {x_dims:?} and weight {w_dims:?} do not match {} groups",
                p.groups
            )
        }
        let (Some(h_out), Some(w_out)) = (out_len(h_in, kh, p), out_len(w_in, kw, p)) else {
            bail!("conv2d: kernel {kh}x{kw} with {p:?} does not fit input {h_in}x{w_in}")
        };
        Ok(Self {
            n,
            c_in,
            h_in,
            w_in,
            c_out,
            kh,
            kw,
            h_out,
            w_out,
            pad: p.padding_px,
            stride: p.stride_px,
            dil: p.dilation_px,
            groups: p.groups,
        })
    }

    /// Input channels per group.
    pub fn c_in_g(&self) -> usize {
        self.c_in / self.groups
    }

    /// Output channels per group.
    pub fn c_out_g(&self) -> usize {
        self.c_out / self.groups
    }

    /// GEMM reduction length of one group: `c_in_g * kh * kw`.
    pub fn k_g(&self) -> usize {
        self.c_in_g() * self.kh * self.kw
    }

    /// Output pixels per image and channel.
    pub fn p_out(&self) -> usize {
        self.h_out * self.w_out
    }

    /// Input pixels per image and channel.
    pub fn p_in(&self) -> usize {
        self.h_in * self.w_in
    }

    /// True when the im2col matrix of an image is the image itself (1×1, stride 1, no padding).
    pub fn is_pointwise(&self) -> bool {
        self.kh == 1 && self.kw == 1 && self.stride == 1 && self.pad == 0
    }

    /// Output shape `[n, c_out, h_out, w_out]`.
    pub fn out_dims(&self) -> [usize; 4] {
        [self.n, self.c_out, self.h_out, self.w_out]
    }

    /// Splits the batch into chunks whose im2col matrix (`rows` rows) holds about
    /// [`COL_CHUNK_ELEMS`] elements: several whole images, or bands of output rows of one image,
    /// all of one height (the last may be shorter) and of at least [`MIN_CHUNK_PIXELS`] pixels.
    pub fn chunks(&self, rows: usize) -> Vec<Chunk> {
        let budget = COL_CHUNK_ELEMS;
        let per_out_row = rows * self.w_out;
        let rows_fit = (budget / per_out_row.max(1))
            .max(MIN_CHUNK_PIXELS.div_ceil(self.w_out.max(1)))
            .max(1);
        let mut out = Vec::new();
        if rows_fit >= self.h_out {
            let images_fit = (budget / (per_out_row * self.h_out).max(1)).max(1);
            let mut n0 = 0;
            while n0 < self.n {
                let nb = images_fit.min(self.n - n0);
                out.push(Chunk {
                    n0,
                    nb,
                    oh0: 0,
                    oh1: self.h_out,
                });
                n0 += nb;
            }
        } else {
            let bands = self.h_out.div_ceil(rows_fit);
            let band_rows = self.h_out.div_ceil(bands);
            for n0 in 0..self.n {
                let mut oh0 = 0;
                while oh0 < self.h_out {
                    let oh1 = (oh0 + band_rows).min(self.h_out);
                    out.push(Chunk {
                        n0,
                        nb: 1,
                        oh0,
                        oh1,
                    });
                    oh0 = oh1;
                }
            }
        }
        out
    }
}

/// Images `n0..n0 + nb`, output rows `oh0..oh1` of each; `nb > 1` only with all rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Chunk {
    pub n0: usize,
    pub nb: usize,
    pub oh0: usize,
    pub oh1: usize,
}

impl Chunk {
    /// Output pixels of one image in this chunk.
    pub fn pixels(&self, g: &ConvGeom) -> usize {
        (self.oh1 - self.oh0) * g.w_out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_size_matches_formula() {
        let p = ConvParams::new()
            .with_padding_px(1)
            .with_stride_px(2)
            .with_dilation_px(2);
        let g = ConvGeom::new(&[1, 4, 11, 8], &[6, 4, 3, 3], &p).unwrap();
        // (11 + 2 - 4 - 1) / 2 + 1 = 5, (8 + 2 - 4 - 1) / 2 + 1 = 3
        assert_eq!(g.out_dims(), [1, 6, 5, 3]);
    }

    #[test]
    fn rejects_bad_shapes() {
        let p = ConvParams::new();
        assert!(ConvGeom::new(&[1, 4, 2, 2], &[6, 4, 3, 3], &p).is_err());
        assert!(ConvGeom::new(&[1, 4, 8, 8], &[6, 3, 3, 3], &p).is_err());
        assert!(ConvGeom::new(&[1, 4, 8, 8], &[6, 2, 3, 3], &p.with_groups(3)).is_err());
        assert!(ConvGeom::new(&[1, 4, 8, 8], &[6, 4, 3, 3], &p.with_stride_px(0)).is_err());
        assert!(ConvGeom::new(&[4, 8, 8], &[6, 4, 3, 3], &p).is_err());
    }

    #[test]
    fn chunks_cover_every_row_once() {
        let p = ConvParams::new().with_padding_px(1);
        for dims in [[3, 16, 130, 97], [40, 2, 5, 7], [1, 64, 512, 384]] {
            let g = ConvGeom::new(&dims, &[8, dims[1], 3, 3], &p).unwrap();
            let mut seen = vec![0u8; g.n * g.h_out];
            for c in g.chunks(g.c_in * 9) {
                assert!(c.nb == 1 || (c.oh0 == 0 && c.oh1 == g.h_out));
                for n in c.n0..c.n0 + c.nb {
                    for oh in c.oh0..c.oh1 {
                        seen[n * g.h_out + oh] += 1;
                    }
                }
            }
            assert!(seen.iter().all(|&s| s == 1), "{dims:?}");
        }
    }
}
