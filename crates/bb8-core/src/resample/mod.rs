//! Resampling an RGB8 image region into a smaller or larger buffer: the
//! 512×384 segmentation input and the pose-net window W. Training and run
//! time both use this function so the nets see the same kind of pixels.
//!
//! Output pixel `(x, y)` is centred on image position
//! `origin + (x + 0.5, y + 0.5) / scale` (pixel-centre coordinates, pixel `u`
//! covers `[u − 0.5, u + 0.5]`). When the output is smaller than the region
//! (`scale < 1`) each output pixel averages an n × n grid of bilinear samples,
//! `n = ⌈1 / scale⌉` (at most [`MAX_SUPERSAMPLES`]), so downscaling does not
//! alias. Positions outside the image read [`OUTSIDE_RGB`].
//!
//! Each sample of grid row `j` and column `i` has the horizontal values
//! `topᵢ = p00 + (p10 − p00) · fuᵢ` and `botᵢ = p01 + (p11 − p01) · fuᵢ` in
//! the source rows above and below it; they are summed over the columns,
//! `Top = ((top₀ + top₁) + …)`, `Bot` likewise, then `sⱼ = Top + (Bot − Top)
//! · fvⱼ` and `sum = ((s₀ + s₁) + …)`, all in f32 (positions in f64, clamped
//! to the edge pixels, `fu`, `fv` rounded to f32); the output byte is
//! `sum / n² + 0.5` clamped to \[0, 255\] and truncated. These operations and
//! their order are the definition: the bytes are the same on every target.
//! (Until session 8 each sample took its own vertical step before the sum,
//! twice the vertical work. For the segmentation input of a 640×480 frame
//! the bytes are the same in both orders, as every weight is a multiple of
//! 1/16 and every operation exact; at other scales rounding can differ.) They are
//! evaluated by column tiles, without allocating: a tile's column positions
//! are computed once, each source row's `Top` values once per tile (one row
//! serves as `Bot` for one sample row and `Top` for the next), and the
//! vertical step and sums run over whole tile rows, several floats at a
//! time. The tile buffers take about 20 KiB of stack.
//!
//! For the specs where the definition's float operations are all exact
//! (among them a 640×480 frame to the 512×384 segmentation input), [`grid`]
//! evaluates it in integers, about 2× faster, with the same bytes.

use nalgebra::Point2;

use crate::{math, GeomError};

pub mod grid;

/// Colour of samples outside the image: mid grey, which the nets' input
/// normalisation maps to about zero.
pub const OUTSIDE_RGB: [u8; 3] = [128, 128, 128];

/// Largest supersampling grid side for downscaling.
pub const MAX_SUPERSAMPLES: usize = 4;

/// Where to read and how large to write.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResampleSpec {
    /// Image position of the region's top-left edge \[px\] (pixel-centre coordinates).
    pub origin_px: Point2<f64>,
    /// Output pixels per image pixel along u.
    pub scale_u: f64,
    /// Output pixels per image pixel along v.
    pub scale_v: f64,
    /// Output width \[px\].
    pub out_w: usize,
    /// Output height \[px\].
    pub out_h: usize,
    /// Mirror left-right: output column `x` reads the position of column `out_w − 1 − x`.
    pub mirror: bool,
}

impl ResampleSpec {
    /// The whole `src_w × src_h` image stretched onto `out_w × out_h` (the
    /// segmentation input), unmirrored. Training and run time both use it.
    pub fn whole_image(src_w: usize, src_h: usize, out_w: usize, out_h: usize) -> Self {
        Self {
            origin_px: Point2::new(-0.5, -0.5),
            scale_u: out_w as f64 / src_w as f64,
            scale_v: out_h as f64 / src_h as f64,
            out_w,
            out_h,
            mirror: false,
        }
    }
}

/// Resamples `src` (`src_w × src_h × 3`, row-major RGB8) into `out`
/// (`out_w × out_h × 3`) as described in the module docs.
///
/// Errors: buffer sizes that do not match ([`GeomError::BufferTooSmall`]),
/// zero sizes, non-positive or non-finite scales ([`GeomError::OutOfRange`],
/// [`GeomError::NonFinite`]).
pub fn resample_rgb8(
    src: &[u8],
    src_w: usize,
    src_h: usize,
    spec: &ResampleSpec,
    out: &mut [u8],
) -> Result<(), GeomError> {
    resample_rgb8_inlined(src, src_w, src_h, spec, out)
}

/// [`resample_rgb8`] with its whole body forced inline into the caller, so
/// that a caller compiled for more instruction-set features than the crate's
/// target (for example inside a runtime SIMD dispatch, as bb8-candle runs the
/// frame's resize) vectorizes the loops with them. The same operations in
/// the same order: the bytes are the same as [`resample_rgb8`]'s.
#[inline(always)]
pub fn resample_rgb8_inlined(
    src: &[u8],
    src_w: usize,
    src_h: usize,
    spec: &ResampleSpec,
    out: &mut [u8],
) -> Result<(), GeomError> {
    check_args(src, src_w, src_h, spec, out.len())?;
    let n_u = supersamples(spec.scale_u);
    let n_v = supersamples(spec.scale_v);
    let inv = 1.0 / (n_u * n_v) as f32;
    let grey = OUTSIDE_RGB.map(f32::from);
    let mut taps = ColumnTaps::EMPTY;
    let mut spans = Spans::EMPTY;
    let mut rows = RowCache::EMPTY;
    let mut acc = [0.0f32; TILE_TAPS * 3];
    // A sample row outside the image: each column's n_u grey samples, summed
    // in the order of `sum_column_samples` (small integers: exact).
    let mut grey_sum = [0.0f32; 3];
    for _ in 0..n_u {
        for (s, g) in grey_sum.iter_mut().zip(grey) {
            *s += g;
        }
    }
    let mut grey_row = [0.0f32; ROW_FLOATS];
    for (k, g) in grey_row.iter_mut().enumerate() {
        *g = grey_sum[k % 3];
    }
    let cols = tile_cols(spec.scale_u, n_u);
    for x0 in (0..spec.out_w).step_by(cols) {
        let tile_w = cols.min(spec.out_w - x0);
        taps.fill(spec, src_w, x0, tile_w, n_u);
        rows.clear();
        spans.clear();
        let acc = &mut acc[..tile_w * 3];
        let row_len = tile_w * 3;
        for y in 0..spec.out_h {
            let o = (y * spec.out_w + x0) * 3;
            let out_row = &mut out[o..o + tile_w * 3];
            for j in 0..n_v {
                let v = sample_position(spec.origin_px.y, spec.scale_v, n_v, y, j);
                let (top, bot, fv) = if is_outside(v, src_h) {
                    // The whole sample row is outside: grey + (grey − grey) · 0
                    // gives each sample the grey of the outside rule.
                    (&grey_row[..row_len], &grey_row[..row_len], 0.0)
                } else {
                    let (j0, j1, fv) = bilinear_pair(v, src_h);
                    let ((s0, s1), missing) = rows.assign(j0, j1);
                    // Not a closure handed to `assign`: closures are not
                    // forced inline (see `resample_rgb8_inlined`).
                    for (r, s) in missing.into_iter().flatten() {
                        let h_row = &mut rows.rows[s];
                        interpolate_row(src, (src_w, src_h), r, &taps, grey, &mut spans, h_row);
                        sum_column_samples(h_row, n_u, row_len);
                    }
                    (&rows.rows[s0][..row_len], &rows.rows[s1][..row_len], fv)
                };
                let pass = SampleRow {
                    top,
                    bot,
                    fv,
                    first: j == 0,
                    last: j + 1 == n_v,
                };
                pass.accumulate(acc, out_row, inv);
            }
        }
    }
    Ok(())
}

/// The argument checks of [`resample_rgb8`]: sizes, buffer lengths
/// (`out_len` values: `out_w × out_h × 3`), then [`check_spec`].
#[inline(always)]
fn check_args(
    src: &[u8],
    src_w: usize,
    src_h: usize,
    spec: &ResampleSpec,
    out_len: usize,
) -> Result<(), GeomError> {
    if src_w == 0 || src_h == 0 || spec.out_w == 0 || spec.out_h == 0 {
        return Err(GeomError::OutOfRange);
    }
    if src.len() != src_w * src_h * 3 {
        return Err(GeomError::BufferTooSmall {
            needed: src_w * src_h * 3,
            got: src.len(),
        });
    }
    if out_len != spec.out_w * spec.out_h * 3 {
        return Err(GeomError::BufferTooSmall {
            needed: spec.out_w * spec.out_h * 3,
            got: out_len,
        });
    }
    check_spec(spec, src_w, src_h)
}

/// The checks of a spec on its own: non-zero sizes, a finite origin, finite
/// positive scales.
#[inline(always)]
fn check_spec(spec: &ResampleSpec, src_w: usize, src_h: usize) -> Result<(), GeomError> {
    if src_w == 0 || src_h == 0 || spec.out_w == 0 || spec.out_h == 0 {
        return Err(GeomError::OutOfRange);
    }
    let finite = spec.origin_px.x.is_finite()
        && spec.origin_px.y.is_finite()
        && spec.scale_u.is_finite()
        && spec.scale_v.is_finite();
    if !finite {
        return Err(GeomError::NonFinite);
    }
    if spec.scale_u <= 0.0 || spec.scale_v <= 0.0 {
        return Err(GeomError::OutOfRange);
    }
    Ok(())
}

/// Image position \[px\] of sample `i` (of `n`) of output index `o` along one
/// axis, as the module docs define it.
#[inline(always)]
fn sample_position(origin_px: f64, scale: f64, n: usize, o: usize, i: usize) -> f64 {
    origin_px + (o as f64 + (i as f64 + 0.5) / n as f64) / scale
}

/// Whether position `p` lies more than half a pixel outside an axis of `len` pixels.
#[inline(always)]
fn is_outside(p: f64, len: usize) -> bool {
    p < -0.5 || p > len as f64 - 0.5
}

/// The two source pixels a sample at `p` reads along an axis of `len` pixels
/// (`p` clamped to the edge pixels) and the weight of the second.
#[inline(always)]
fn bilinear_pair(p: f64, len: usize) -> (usize, usize, f32) {
    let pc = p.clamp(0.0, (len - 1) as f64);
    // `pc ≥ 0`, so truncation is its floor.
    let i0 = pc as usize;
    (i0, (i0 + 1).min(len - 1), (pc - i0 as f64) as f32)
}

/// 2^23: adding it to `y` in [0, 2^23) rounds `y` to the nearest integer,
/// which lands in the low mantissa bits (the f32 spacing there is 1).
const ROUND_MAGIC: f32 = 8_388_608.0;

/// `y as u8` for `y` in \[0, 255\] (the clamped, never NaN, output value),
/// in operations that run 4 lanes at a time (`as u8` on a float compiles to
/// one scalar conversion per value): round to nearest through
/// [`ROUND_MAGIC`], then step down where that rounded up.
#[inline(always)]
fn truncate_to_u8(y: f32) -> u8 {
    let shifted = y + ROUND_MAGIC;
    let nearest = shifted.to_bits().wrapping_sub(ROUND_MAGIC.to_bits());
    let rounded_up = u32::from(shifted - ROUND_MAGIC > y);
    nearest.wrapping_sub(rounded_up) as u8
}

fn supersamples(scale: f64) -> usize {
    if scale >= 1.0 {
        1
    } else {
        (math::ceil(1.0 / scale) as usize).clamp(1, MAX_SUPERSAMPLES)
    }
}

/// Column taps (bilinear samples along u) of one column tile: the tile's
/// output columns times `n_u`. They are computed once per tile and reused for
/// every output row. With 256 taps a tile's buffers take about 20 KiB of
/// stack (`ColumnTaps`, two interpolated rows and a grey one, the sums,
/// two `Spans` buffers), and the 512 columns of the segmentation input
/// (`n_u = 2`) take 4 tiles.
const TILE_TAPS: usize = 256;

/// Floats of one horizontally interpolated tile row: 3 channels per tap,
/// plus the lane that the last tap's 4-lane store writes past its pixel.
const ROW_FLOATS: usize = TILE_TAPS * 3 + 1;

/// Source pixels of one row that a column tile reads through [`Spans`]; the
/// tile width shrinks at small scales to keep its taps inside this many.
const SPAN_PX: usize = 168;

/// Mask that keeps a tap's float offset inside a span buffer, so that its
/// reads need no bounds check. Offsets never exceed `3 · SPAN_PX + 3` (the
/// first grey pixel), so the mask changes none of them.
const SPAN_MASK: usize = 511;

/// Floats of a span buffer (layout in [`Spans`]), with room for a tap's
/// reads (7 floats) at any masked offset.
const SPAN_FLOATS: usize = SPAN_MASK + 1 + 7;

const _: () = assert!(3 * SPAN_PX + 3 <= SPAN_MASK);

/// Output columns per tile: `TILE_TAPS / n_u`, fewer where their taps would
/// span more than [`SPAN_PX`] source pixels (a tile of `c` columns reads at
/// most `c / scale_u + 2` pixels).
fn tile_cols(scale_u: f64, n_u: usize) -> usize {
    let most = TILE_TAPS / n_u;
    let fit = math::floor((SPAN_PX - 2) as f64 * scale_u);
    if fit >= most as f64 {
        most
    } else if fit >= 1.0 {
        fit as usize
    } else {
        1
    }
}

/// Source rows under a column tile as floats: the row being interpolated
/// and the next one, converted ahead so that the 4-lane reads of the taps
/// do not wait on the stores that wrote it.
///
/// A buffer holds the `span` floats of the tile's pixels, a copy of the last
/// pixel, two grey pixels and one more float. Every tap reads its left pixel
/// at its offset and its right pixel 3 floats on: a tap clamped at the right
/// image edge reads the last pixel and its copy, an outside tap the two grey
/// pixels (`grey + (grey − grey) · 0 = grey`, as the outside rule asks).
struct Spans {
    buf: [[f32; SPAN_FLOATS]; 2],
    /// Source row held by each buffer; `usize::MAX` for none.
    row: [usize; 2],
}

impl Spans {
    const EMPTY: Self = Self {
        buf: [[0.0; SPAN_FLOATS]; 2],
        row: [usize::MAX; 2],
    };

    fn clear(&mut self) {
        self.row = [usize::MAX; 2];
    }

    /// Buffer holding source row `r` (`row` is the row's bytes) under the
    /// tile of `taps`, converting it into buffer `slot` if neither holds it.
    #[inline(always)]
    fn get(
        &mut self,
        r: usize,
        row: &[u8],
        taps: &ColumnTaps,
        grey: [f32; 3],
        slot: usize,
    ) -> usize {
        if let Some(s) = self.row.iter().position(|&q| q == r) {
            return s;
        }
        let buf = &mut self.buf[slot];
        let (pixels, rest) = buf.split_at_mut(taps.span);
        for (d, &b) in pixels
            .iter_mut()
            .zip(&row[taps.base..taps.base + taps.span])
        {
            *d = f32::from(b);
        }
        let last = match pixels {
            [.., r, g, b] => [*r, *g, *b],
            _ => [0.0; 3],
        };
        let [gr, gg, gb] = grey;
        rest[..10].copy_from_slice(&[last[0], last[1], last[2], gr, gg, gb, gr, gg, gb, 0.0]);
        self.row[slot] = r;
        slot
    }
}

/// Where the horizontal bilinear samples of one column tile read.
///
/// Tap `t = i * tile_w + x` is sample `i` of tile column `x`, so that the
/// interpolated row holds sample `i` of all columns as one contiguous run.
struct ColumnTaps {
    /// Offset of the left pixel (3 × its index): into the [`Spans`] buffer
    /// when `in_span`, else into the source row. The right pixel is the next
    /// one, or the left one at the right image edge.
    left: [usize; TILE_TAPS],
    /// Weight of the right pixel.
    fu: [f32; TILE_TAPS],
    /// The sample is more than half a pixel outside the image along u.
    outside: [bool; TILE_TAPS],
    /// Taps in use: `n_u × tile_w`.
    len: usize,
    /// The taps read a [`Spans`] buffer of `span` bytes of each source row
    /// from byte `base` on.
    in_span: bool,
    base: usize,
    span: usize,
}

impl ColumnTaps {
    const EMPTY: Self = Self {
        left: [0; TILE_TAPS],
        fu: [0.0; TILE_TAPS],
        outside: [false; TILE_TAPS],
        len: 0,
        in_span: false,
        base: 0,
        span: 0,
    };

    /// The taps of output columns `x0 .. x0 + tile_w`, with the position
    /// arithmetic of the module docs (f64, clamped to the edge pixels).
    fn fill(&mut self, spec: &ResampleSpec, src_w: usize, x0: usize, tile_w: usize, n_u: usize) {
        let (mut lo, mut hi) = (usize::MAX, 0);
        for i in 0..n_u {
            for x in 0..tile_w {
                let xs = if spec.mirror {
                    spec.out_w - 1 - (x0 + x)
                } else {
                    x0 + x
                };
                let u = sample_position(spec.origin_px.x, spec.scale_u, n_u, xs, i);
                let t = i * tile_w + x;
                let outside = is_outside(u, src_w);
                let (i0, i1, fu) = bilinear_pair(u, src_w);
                self.outside[t] = outside;
                self.left[t] = i0 * 3;
                self.fu[t] = fu;
                if !outside {
                    lo = lo.min(i0 * 3);
                    hi = hi.max(i1 * 3);
                }
            }
        }
        self.len = n_u * tile_w;
        let (base, span) = if lo <= hi { (lo, hi + 3 - lo) } else { (0, 0) };
        self.in_span = span <= SPAN_PX * 3;
        if self.in_span {
            self.base = base;
            self.span = span;
            for t in 0..self.len {
                if self.outside[t] {
                    (self.left[t], self.fu[t]) = (span + 3, 0.0);
                } else {
                    self.left[t] -= base;
                }
            }
        }
    }
}

/// A source row and the [`RowCache`] slot it goes to.
type RowSlot = (usize, usize);

/// The interpolated rows of the two source rows read last, by row index.
struct RowCache {
    rows: [[f32; ROW_FLOATS]; 2],
    /// Source row held by each slot; `usize::MAX` for none.
    tag: [usize; 2],
}

impl RowCache {
    const EMPTY: Self = Self {
        rows: [[0.0; ROW_FLOATS]; 2],
        tag: [usize::MAX; 2],
    };

    fn clear(&mut self) {
        self.tag = [usize::MAX; 2];
    }

    /// Slots holding source rows `j0` and `j1`, and the rows that are missing
    /// with the slot each must be computed into, in order (a slot that does
    /// not hold the other row). The tags already name the new rows.
    #[inline(always)]
    fn assign(&mut self, j0: usize, j1: usize) -> ((usize, usize), [Option<RowSlot>; 2]) {
        let mut missing = [None; 2];
        let s0 = match self.tag.iter().position(|&r| r == j0) {
            Some(s) => s,
            None => {
                let s = usize::from(self.tag[0] == j1);
                missing[0] = Some((j0, s));
                self.tag[s] = j0;
                s
            }
        };
        if j1 == j0 {
            return ((s0, s0), missing);
        }
        let s1 = 1 - s0;
        if self.tag[s1] != j1 {
            missing[1] = Some((j1, s1));
            self.tag[s1] = j1;
        }
        ((s0, s1), missing)
    }
}

/// Horizontal pass of source row `r`: `top = p0 + (p1 − p0) · fu` per tap
/// and channel, grey for taps outside the image. Each tap is computed in 4
/// lanes (its 3 channels and the next pixel's first one) and stored over the
/// next tap's first lane, which that tap then overwrites.
#[inline(always)]
fn interpolate_row(
    src: &[u8],
    (src_w, src_h): (usize, usize),
    r: usize,
    taps: &ColumnTaps,
    grey: [f32; 3],
    spans: &mut Spans,
    out: &mut [f32; ROW_FLOATS],
) {
    let stride = src_w * 3;
    // From the row's start to the image's end: 4-byte reads of the row's
    // last pixel stay inside unless it is the image's last pixel.
    let row = &src[r * stride..];
    let n = taps.len.min(TILE_TAPS);
    if taps.in_span {
        let s = spans.get(r, row, taps, grey, 0);
        let a = &spans.buf[s];
        for t in 0..n {
            let o = taps.left[t] & SPAN_MASK;
            let p0 = [a[o], a[o + 1], a[o + 2], a[o + 3]];
            let p1 = [a[o + 3], a[o + 4], a[o + 5], a[o + 6]];
            out[t * 3..t * 3 + 4].copy_from_slice(&lerp4(p0, p1, taps.fu[t]));
        }
        if r + 1 < src_h {
            spans.get(r + 1, &src[(r + 1) * stride..], taps, grey, 1 - s);
        }
    } else {
        let last = stride - 3;
        for t in 0..n {
            let top = if taps.outside[t] {
                [grey[0], grey[1], grey[2], 0.0]
            } else {
                let o = taps.left[t];
                lerp4(pixel4(row, o), pixel4(row, (o + 3).min(last)), taps.fu[t])
            };
            out[t * 3..t * 3 + 4].copy_from_slice(&top);
        }
    }
}

/// `p0 + (p1 − p0) · f` per lane.
#[inline(always)]
fn lerp4(p0: [f32; 4], p1: [f32; 4], f: f32) -> [f32; 4] {
    [
        p0[0] + (p1[0] - p0[0]) * f,
        p0[1] + (p1[1] - p0[1]) * f,
        p0[2] + (p1[2] - p0[2]) * f,
        p0[3] + (p1[3] - p0[3]) * f,
    ]
}

/// The pixel at byte offset `o` and the byte after it, as floats (zero past
/// the end of the image).
#[inline(always)]
fn pixel4(row: &[u8], o: usize) -> [f32; 4] {
    let b = match row.get(o..o + 4) {
        Some(&[r, g, b, next]) => [r, g, b, next],
        _ => [row[o], row[o + 1], row[o + 2], 0],
    };
    b.map(f32::from)
}

/// One sample row `j` of an output row: the interpolated source rows above
/// and below it and its weight.
struct SampleRow<'a> {
    top: &'a [f32],
    bot: &'a [f32],
    fv: f32,
    /// `j = 0`: the sums start at zero.
    first: bool,
    /// `j = n_v − 1`: the sums are complete and go to the output bytes.
    last: bool,
}

impl SampleRow<'_> {
    /// Vertical pass and sum: for each output value `k`, `sum += top + (bot
    /// − top) · fv` over the column-summed rows; the sums carry over in `acc`
    /// to the next sample row, or the last row writes `(sum · inv + 0.5)`
    /// clamped and truncated to `out`.
    #[inline(always)]
    fn accumulate(&self, acc: &mut [f32], out: &mut [u8], inv: f32) {
        match (self.first, self.last) {
            (true, true) => self.pass::<true, true>(acc, out, inv),
            (true, false) => self.pass::<true, false>(acc, out, inv),
            (false, true) => self.pass::<false, true>(acc, out, inv),
            (false, false) => self.pass::<false, false>(acc, out, inv),
        }
    }

    #[inline(always)]
    fn pass<const FIRST: bool, const LAST: bool>(&self, acc: &mut [f32], out: &mut [u8], inv: f32) {
        let n = acc.len();
        let (out, top, bot) = (&mut out[..n], &self.top[..n], &self.bot[..n]);
        let fv = self.fv;
        for (((a, o), &t), &b) in acc.iter_mut().zip(out.iter_mut()).zip(top).zip(bot) {
            let s = t + (b - t) * fv;
            let sum = if FIRST { s } else { *a + s };
            if LAST {
                *o = truncate_to_u8((sum * inv + 0.5).clamp(0.0, 255.0));
            } else {
                *a = sum;
            }
        }
    }
}

/// Sums the `n_u` column samples of each output column of a horizontally
/// interpolated row (sample `i` of all columns is the run `i · n .. (i + 1)
/// · n`) into the first run: `((s₀ + s₁) + s₂) + s₃`.
#[inline(always)]
fn sum_column_samples(row: &mut [f32; ROW_FLOATS], n_u: usize, n: usize) {
    let (head, rest) = row.split_at_mut(n);
    for i in 1..n_u {
        for (h, &s) in head.iter_mut().zip(&rest[(i - 1) * n..i * n]) {
            *h += s;
        }
    }
}

#[cfg(test)]
mod tests {
    // Tests compare whole images in heap buffers; the library itself stays no_std.
    extern crate std;

    use super::*;
    use proptest::prelude::*;

    /// A per-output-pixel implementation of the module docs' definition, the
    /// reference the tiled one must match byte for byte.
    fn reference_resample_rgb8(
        src: &[u8],
        src_w: usize,
        src_h: usize,
        spec: &ResampleSpec,
        out: &mut [u8],
    ) -> Result<(), GeomError> {
        if src_w == 0 || src_h == 0 || spec.out_w == 0 || spec.out_h == 0 {
            return Err(GeomError::OutOfRange);
        }
        if src.len() != src_w * src_h * 3 {
            return Err(GeomError::BufferTooSmall {
                needed: src_w * src_h * 3,
                got: src.len(),
            });
        }
        if out.len() != spec.out_w * spec.out_h * 3 {
            return Err(GeomError::BufferTooSmall {
                needed: spec.out_w * spec.out_h * 3,
                got: out.len(),
            });
        }
        let finite = spec.origin_px.x.is_finite()
            && spec.origin_px.y.is_finite()
            && spec.scale_u.is_finite()
            && spec.scale_v.is_finite();
        if !finite {
            return Err(GeomError::NonFinite);
        }
        if spec.scale_u <= 0.0 || spec.scale_v <= 0.0 {
            return Err(GeomError::OutOfRange);
        }
        let n_u = supersamples(spec.scale_u);
        let n_v = supersamples(spec.scale_v);
        let inv = 1.0 / (n_u * n_v) as f32;
        for y in 0..spec.out_h {
            for x in 0..spec.out_w {
                let xs = if spec.mirror { spec.out_w - 1 - x } else { x };
                let mut acc = [0.0f32; 3];
                for j in 0..n_v {
                    let v = spec.origin_px.y
                        + (y as f64 + (j as f64 + 0.5) / n_v as f64) / spec.scale_v;
                    // The row's column samples summed above and below, then
                    // one vertical step.
                    let (mut top, mut bot, mut fv) = ([0.0f32; 3], [0.0f32; 3], 0.0);
                    for i in 0..n_u {
                        let u = spec.origin_px.x
                            + (xs as f64 + (i as f64 + 0.5) / n_u as f64) / spec.scale_u;
                        let (t, b, f) = reference_bilinear(src, src_w, src_h, u, v);
                        for c in 0..3 {
                            top[c] += t[c];
                            bot[c] += b[c];
                        }
                        fv = f;
                    }
                    for c in 0..3 {
                        acc[c] += top[c] + (bot[c] - top[c]) * fv;
                    }
                }
                let o = (y * spec.out_w + x) * 3;
                for c in 0..3 {
                    out[o + c] = (acc[c] * inv + 0.5).clamp(0.0, 255.0) as u8;
                }
            }
        }
        Ok(())
    }

    /// The two horizontal samples of a bilinear sample at pixel-centre
    /// position (u, v), in the rows above and below it, and its vertical
    /// weight; positions more than half a pixel outside the image read
    /// [`OUTSIDE_RGB`] (weight 0 when v is outside), the half-pixel border is
    /// clamped to the edge pixels.
    fn reference_bilinear(
        src: &[u8],
        w: usize,
        h: usize,
        u: f64,
        v: f64,
    ) -> ([f32; 3], [f32; 3], f32) {
        let grey = OUTSIDE_RGB.map(f32::from);
        if v < -0.5 || v > h as f64 - 0.5 {
            return (grey, grey, 0.0);
        }
        let vc = v.clamp(0.0, (h - 1) as f64);
        let j0 = math::floor(vc) as usize;
        let j1 = (j0 + 1).min(h - 1);
        let fv = (vc - j0 as f64) as f32;
        if u < -0.5 || u > w as f64 - 0.5 {
            return (grey, grey, fv);
        }
        let uc = u.clamp(0.0, (w - 1) as f64);
        let i0 = math::floor(uc) as usize;
        let i1 = (i0 + 1).min(w - 1);
        let fu = (uc - i0 as f64) as f32;
        let px = |i: usize, j: usize, c: usize| f32::from(src[(j * w + i) * 3 + c]);
        let (mut top, mut bot) = ([0.0; 3], [0.0; 3]);
        for c in 0..3 {
            top[c] = px(i0, j0, c) + (px(i1, j0, c) - px(i0, j0, c)) * fu;
            bot[c] = px(i0, j1, c) + (px(i1, j1, c) - px(i0, j1, c)) * fu;
        }
        (top, bot, fv)
    }

    fn ramp(w: usize, h: usize) -> [u8; 48] {
        let mut a = [0u8; 48];
        for y in 0..h {
            for x in 0..w {
                let o = (y * w + x) * 3;
                a[o] = (x * 50) as u8;
                a[o + 1] = (y * 60) as u8;
                a[o + 2] = 9;
            }
        }
        a
    }

    #[test]
    fn identity_resample_copies() {
        let src = ramp(4, 4);
        let mut out = [0u8; 48];
        let spec = ResampleSpec {
            origin_px: Point2::new(-0.5, -0.5),
            scale_u: 1.0,
            scale_v: 1.0,
            out_w: 4,
            out_h: 4,
            mirror: false,
        };
        resample_rgb8(&src, 4, 4, &spec, &mut out).unwrap();
        assert_eq!(src, out);
        let spec = ResampleSpec {
            mirror: true,
            ..spec
        };
        resample_rgb8(&src, 4, 4, &spec, &mut out).unwrap();
        for y in 0..4 {
            for x in 0..4 {
                assert_eq!(out[(y * 4 + x) * 3], src[(y * 4 + 3 - x) * 3]);
            }
        }
    }

    #[test]
    fn halving_averages_blocks_and_outside_is_grey() {
        let src = ramp(4, 4);
        let mut out = [0u8; 12];
        let spec = ResampleSpec {
            origin_px: Point2::new(-0.5, -0.5),
            scale_u: 0.5,
            scale_v: 0.5,
            out_w: 2,
            out_h: 2,
            mirror: false,
        };
        resample_rgb8(&src, 4, 4, &spec, &mut out).unwrap();
        // Output pixel 0 averages image pixels 0 and 1 along u: (0 + 50) / 2.
        assert_eq!(out[0], 25);
        let mut far = [0u8; 3];
        let spec = ResampleSpec {
            origin_px: Point2::new(100.0, 100.0),
            out_w: 1,
            out_h: 1,
            ..spec
        };
        resample_rgb8(&src, 4, 4, &spec, &mut far).unwrap();
        assert_eq!(far, OUTSIDE_RGB);
    }

    #[test]
    fn bad_arguments_are_errors() {
        let src = ramp(4, 4);
        let mut out = [0u8; 12];
        let spec = ResampleSpec {
            origin_px: Point2::new(0.0, 0.0),
            scale_u: 1.0,
            scale_v: 1.0,
            out_w: 2,
            out_h: 2,
            mirror: false,
        };
        assert!(matches!(
            resample_rgb8(&src[..40], 4, 4, &spec, &mut out),
            Err(GeomError::BufferTooSmall { .. })
        ));
        assert!(matches!(
            resample_rgb8(&src, 4, 4, &spec, &mut out[..6]),
            Err(GeomError::BufferTooSmall { .. })
        ));
        let bad = ResampleSpec {
            scale_u: 0.0,
            ..spec
        };
        assert_eq!(
            resample_rgb8(&src, 4, 4, &bad, &mut out),
            Err(GeomError::OutOfRange)
        );
        let bad = ResampleSpec {
            scale_v: f64::NAN,
            ..spec
        };
        assert_eq!(
            resample_rgb8(&src, 4, 4, &bad, &mut out),
            Err(GeomError::NonFinite)
        );
    }

    /// SplitMix64 bytes: a deterministic random image.
    fn noise(len: usize, seed: u64) -> std::vec::Vec<u8> {
        let mut z = seed;
        (0..len)
            .map(|_| {
                z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
                let mut x = z;
                x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                (x ^ (x >> 31)) as u8
            })
            .collect()
    }

    /// Runs both implementations and asserts byte equality (and equal errors).
    fn assert_matches_reference(src: &[u8], w: usize, h: usize, spec: &ResampleSpec) {
        let len = spec.out_w * spec.out_h * 3;
        let mut want = std::vec![0u8; len];
        let mut got = std::vec![1u8; len];
        let r_want = reference_resample_rgb8(src, w, h, spec, &mut want);
        let r_got = resample_rgb8(src, w, h, spec, &mut got);
        assert_eq!(r_got, r_want, "{spec:?}");
        let first_diff = (0..len).find(|&k| got[k] != want[k]);
        assert!(
            first_diff.is_none(),
            "{w}x{h} {spec:?}: first differing byte {first_diff:?} of {len}"
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(1024))]
        #[test]
        fn tiled_matches_reference(
            w in 1usize..40,
            h in 1usize..40,
            out_w in 1usize..100,
            out_h in 1usize..40,
            ox in -20.0f64..60.0,
            oy in -20.0f64..60.0,
            scale_u in 0.2f64..3.0,
            scale_v in 0.2f64..3.0,
            mirror in any::<bool>(),
            seed in any::<u64>(),
        ) {
            let src = noise(w * h * 3, seed);
            let spec = ResampleSpec {
                origin_px: Point2::new(ox, oy),
                scale_u,
                scale_v,
                out_w,
                out_h,
                mirror,
            };
            assert_matches_reference(&src, w, h, &spec);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]
        /// Wide images at small scales along u: narrower tiles, and below
        /// about 1/200 taps too far apart for a span buffer (read from the
        /// bytes directly).
        #[test]
        fn wide_regions_match_reference(
            w in 1usize..2500,
            h in 1usize..6,
            out_w in 1usize..70,
            out_h in 1usize..6,
            ox in -50.0f64..2500.0,
            oy in -3.0f64..6.0,
            ln_scale_u in -9.0f64..-0.7,
            scale_v in 0.2f64..3.0,
            mirror in any::<bool>(),
            seed in any::<u64>(),
        ) {
            let src = noise(w * h * 3, seed);
            let spec = ResampleSpec {
                origin_px: Point2::new(ox, oy),
                scale_u: libm::exp(ln_scale_u),
                scale_v,
                out_w,
                out_h,
                mirror,
            };
            assert_matches_reference(&src, w, h, &spec);
        }
    }

    /// Many windows over one frame: a sum computed in another order or form
    /// than the reference's changes an output byte only about once in 10^5
    /// values, so this runs about 5 · 10^6 of them.
    #[test]
    fn many_windows_match_reference() {
        let (w, h) = (640, 480);
        let src = noise(w * h * 3, 13);
        let params = noise(400 * 4, 17);
        for p in params.chunks_exact(4) {
            let side = 20.0 + f64::from(p[0]) * 1.5 + f64::from(p[1]) / 256.0;
            let spec = ResampleSpec {
                origin_px: Point2::new(
                    f64::from(p[2]) * 2.7 - 60.0 + f64::from(p[1]) / 97.0,
                    f64::from(p[3]) * 2.0 - 50.0 + f64::from(p[0]) / 89.0,
                ),
                scale_u: 64.0 / side,
                scale_v: 64.0 / side,
                out_w: 64,
                out_h: 64,
                mirror: p[1] % 2 == 1,
            };
            assert_matches_reference(&src, w, h, &spec);
        }
    }

    #[test]
    fn samples_on_the_half_pixel_border_are_inside() {
        let src = ramp(4, 4);
        // Sample positions u = 3.5 = w − 0.5 and v = −0.5: the edge pixel
        // (3, 0); a hair further out, grey.
        for (origin, want) in [
            ((3.0, -1.0), [src[9], src[10], src[11]]),
            ((3.0 + 1e-9, -1.0), OUTSIDE_RGB),
            ((3.0, -1.0 - 1e-9), OUTSIDE_RGB),
            ((-1.0, 3.0), [src[36], src[37], src[38]]),
        ] {
            let spec = ResampleSpec {
                origin_px: Point2::new(origin.0, origin.1),
                scale_u: 1.0,
                scale_v: 1.0,
                out_w: 1,
                out_h: 1,
                mirror: false,
            };
            let mut got = [0u8; 3];
            resample_rgb8(&src, 4, 4, &spec, &mut got).unwrap();
            assert_eq!(got, want, "{origin:?}");
            assert_matches_reference(&src, 4, 4, &spec);
        }
    }

    #[test]
    fn wide_upscaling_matches_reference() {
        // One sample per pixel: tiles of up to 256 columns.
        let (w, h) = (300, 20);
        let src = noise(w * h * 3, 3);
        for mirror in [false, true] {
            let spec = ResampleSpec {
                origin_px: Point2::new(-3.2, -1.7),
                scale_u: 1.9,
                scale_v: 1.3,
                out_w: 600,
                out_h: 30,
                mirror,
            };
            assert_matches_reference(&src, w, h, &spec);
        }
    }

    #[test]
    fn truncate_to_u8_is_a_cast_on_0_to_255() {
        let check = |y: f32| assert_eq!(truncate_to_u8(y), y as u8, "{y}");
        for n in 0..=255u16 {
            for base in [f32::from(n), f32::from(n) + 0.5] {
                check(base);
                check(f32::from_bits(base.to_bits() + 1));
                if base > 0.0 {
                    check(f32::from_bits(base.to_bits() - 1));
                }
            }
        }
        let mut z = 0x1234_5678u32;
        for _ in 0..100_000 {
            z = z.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            check(((z >> 8) as f32 / (1u32 << 24) as f32 * 255.0).min(255.0));
        }
    }

    #[test]
    fn frame_to_segmentation_input_matches_reference() {
        let (w, h) = (640, 480);
        let src = noise(w * h * 3, 7);
        let spec = ResampleSpec {
            origin_px: Point2::new(-0.5, -0.5),
            scale_u: 512.0 / 640.0,
            scale_v: 384.0 / 480.0,
            out_w: 512,
            out_h: 384,
            mirror: false,
        };
        assert_matches_reference(&src, w, h, &spec);
        // Off the exact binary fractions of 0.8 and −0.5.
        let spec = ResampleSpec {
            origin_px: Point2::new(-0.371, -0.613),
            scale_u: 0.7999,
            scale_v: 0.8003,
            ..spec
        };
        assert_matches_reference(&src, w, h, &spec);
    }

    #[test]
    fn windows_match_reference() {
        let (w, h) = (640, 480);
        let src = noise(w * h * 3, 11);
        // (origin, side of the square region [px]): inside, across the
        // top-left and bottom-right corners, tiny (4 × 4 samples) and
        // upscaled; each mirrored and not.
        let regions = [
            ((245.3, 165.7), 150.0),
            ((-75.2, -40.9), 150.0),
            ((590.6, 430.1), 150.0),
            ((100.0, 100.0), 400.0),
            ((300.2, 200.6), 40.0),
            ((-0.5, -0.5), 64.0),
        ];
        for ((x, y), side) in regions {
            for mirror in [false, true] {
                let spec = ResampleSpec {
                    origin_px: Point2::new(x, y),
                    scale_u: 64.0 / side,
                    scale_v: 64.0 / side,
                    out_w: 64,
                    out_h: 64,
                    mirror,
                };
                assert_matches_reference(&src, w, h, &spec);
            }
        }
    }
}
