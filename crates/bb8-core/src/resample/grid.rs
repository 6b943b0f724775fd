//! The module's definition evaluated in integers, for the specs where that is
//! exact: among them the 640×480 → 512×384 segmentation input of a VGA frame.
//!
//! When every bilinear fraction `fu`, `fv` of a spec is a multiple of 1/16,
//! `n_u · n_v` is a power of two and no sample falls outside the image, every
//! f32 operation of the definition is exact (each value is a multiple of
//! 1/256 below 2^12), so the output byte is `(S + 2^(s−1)) >> s`: `S = Σ
//! w_row · w_col · p` over the source pixels `p`, the weights integers in
//! sixteenths of a sample summed over the samples, `s = 8 + log2(n_u · n_v)`.
//! [`GridPlan::new`] recognises such specs; [`GridPlan::run`] evaluates them,
//! writing one plane per channel (the nets' input layout):
//!
//! - a vertical pass per output row: the (at most [`GRID_TAPS`]) source rows
//!   weighted and summed into one u16 row per channel, whole rows at a time
//!   (the row taps must repeat too, with any period up to 8 rows, so that the
//!   plan holds them without allocating);
//! - a horizontal pass over that row. The plan only takes column patterns that
//!   repeat every [`PERIOD_OUT`] output columns and [`PERIOD_SRC`] source
//!   pixels (the 5:4 scale of 640 → 512) away from the image edges, so the
//!   inner loop has fixed offsets and weights and vectorises; the few edge
//!   columns take their own taps.
//!
//! Every other spec gets `None`, and [`resample_rgb8`](super::resample_rgb8)'s
//! float evaluation. The bytes are the same as that function's (tests below
//! compare them), on every target.

use super::{bilinear_pair, check_spec, is_outside, sample_position, supersamples, ResampleSpec};
use crate::GeomError;

/// Source pixels (or rows) that one output column (or row) reads at most.
pub const GRID_TAPS: usize = 3;

/// Output columns after which the interior column taps repeat.
pub const PERIOD_OUT: usize = 4;

/// Source pixels the interior column taps move on per [`PERIOD_OUT`] columns.
pub const PERIOD_SRC: usize = 5;

/// Source values one group of [`PERIOD_OUT`] interior columns reads from
/// its first on, at most: the plan takes patterns whose taps fit.
const REACH: usize = PERIOD_SRC + GRID_TAPS;

/// Steps of a bilinear fraction that the integer evaluation is exact for.
const FRACTION_STEPS: u16 = 16;

/// Largest supersampling grid side the plan takes (`n_u · n_v` a power of two).
const MAX_N: usize = 4;

/// Output indices at each image edge, outside the repeating pattern, that a
/// plan can hold.
const MAX_EDGE: usize = 16;

/// The source pixels of one output index along one axis: `weight[k]`
/// (sixteenths of a sample, summed over the axis's samples) on source index
/// `start + k`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Taps {
    start: usize,
    weight: [u16; GRID_TAPS],
}

impl Taps {
    const ZERO: Self = Self {
        start: 0,
        weight: [0; GRID_TAPS],
    };

    /// `self` moved on by `by` source pixels.
    fn shifted(self, by: usize) -> Self {
        Self {
            start: self.start + by,
            ..self
        }
    }
}

/// One axis of a spec: output index `o`'s samples sit at `origin_px + (o +
/// (i + 0.5) / n) / scale`, as the module docs of `resample` define.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Axis {
    origin_px: f64,
    scale: f64,
    n: usize,
    src_len: usize,
}

impl Axis {
    /// The taps of output index `o`, or `None` where the integer evaluation
    /// is not exact (a fraction off the 1/16 grid, a sample outside the
    /// image) or needs more than [`GRID_TAPS`] source pixels.
    fn taps(&self, o: usize) -> Option<Taps> {
        let mut pairs = [(0usize, 0u16); 2 * MAX_N];
        for (i, pair) in pairs.chunks_exact_mut(2).take(self.n).enumerate() {
            let u = sample_position(self.origin_px, self.scale, self.n, o, i);
            if is_outside(u, self.src_len) {
                return None;
            }
            let (i0, i1, f) = bilinear_pair(u, self.src_len);
            // The f32 fraction the float evaluation uses, in sixteenths.
            let steps = f * f32::from(FRACTION_STEPS);
            let k = steps as u16;
            if f32::from(k) != steps {
                return None;
            }
            pair[0] = (i0, FRACTION_STEPS - k);
            pair[1] = (i1, k);
        }
        let used = &pairs[..2 * self.n];
        let lo = used.iter().filter(|p| p.1 > 0).map(|p| p.0).min()?;
        // Keep all taps inside the image (`src_len ≥ GRID_TAPS`, checked by
        // the plan), so the kernels read without edge cases.
        let start = lo.min(self.src_len - GRID_TAPS);
        let mut weight = [0u16; GRID_TAPS];
        for &(i, w) in used.iter().filter(|p| p.1 > 0) {
            *weight.get_mut(i - start)? += w;
        }
        Some(Taps { start, weight })
    }
}

/// Largest repeat length (output indices) that a [`Periodic`] axis takes.
const MAX_PERIOD: usize = 8;

/// The taps of all output indices of one axis: the edges one by one, the
/// interior as groups of `period_out` indices with the same taps moved on by
/// `period_src` source pixels per group.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Periodic {
    period_out: usize,
    period_src: usize,
    /// Taps of group `first_group` (its first `period_out` entries); group
    /// `g` reads them moved on by `period_src · (g − first_group)` pixels.
    phase: [Taps; MAX_PERIOD],
    /// Interior groups: `first_group .. end_group`.
    first_group: usize,
    end_group: usize,
    /// Taps of the indices before the interior (`period_out · first_group`).
    head: [Taps; MAX_EDGE],
    /// Taps of the indices from `period_out · end_group` to the last.
    tail: [Taps; MAX_EDGE],
    /// Output indices.
    len: usize,
}

impl Periodic {
    /// The taps of `axis`'s `len` output indices if, away from at most
    /// [`MAX_EDGE`] indices at each end, they repeat every `period_out`
    /// indices; `None` if not (or if any index is not exact).
    fn new(axis: &Axis, len: usize, period_out: usize) -> Option<Self> {
        if period_out == 0 || period_out > MAX_PERIOD {
            return None;
        }
        let groups = len / period_out;
        // The pattern is taken from a group just past the low edge.
        let reference = 2.min(groups.checked_sub(2)?);
        let group_taps = |g: usize| -> Option<[Taps; MAX_PERIOD]> {
            let mut t = [Taps::ZERO; MAX_PERIOD];
            for (p, t) in t.iter_mut().enumerate().take(period_out) {
                *t = axis.taps(period_out * g + p)?;
            }
            Some(t)
        };
        let phase = group_taps(reference)?;
        let period_src = group_taps(reference + 1)?[0]
            .start
            .checked_sub(phase[0].start)?;
        let matches = |g: usize| -> bool {
            let Some(t) = group_taps(g) else {
                return false;
            };
            t.iter().zip(&phase).take(period_out).all(|(t, p)| {
                // Groups before the reference read pixels before its own.
                if g >= reference {
                    *t == p.shifted(period_src * (g - reference))
                } else {
                    t.shifted(period_src * (reference - g)) == *p
                }
            })
        };
        let mut first_group = reference;
        while first_group > 0 && matches(first_group - 1) {
            first_group -= 1;
        }
        let mut end_group = reference + 1;
        while end_group < groups && matches(end_group) {
            end_group += 1;
        }
        let head_len = period_out * first_group;
        let tail_len = len - period_out * end_group;
        if head_len > MAX_EDGE || tail_len > MAX_EDGE {
            return None;
        }
        let mut head = [Taps::ZERO; MAX_EDGE];
        for (x, t) in head.iter_mut().enumerate().take(head_len) {
            *t = axis.taps(x)?;
        }
        let mut tail = [Taps::ZERO; MAX_EDGE];
        for (k, t) in tail.iter_mut().enumerate().take(tail_len) {
            *t = axis.taps(period_out * end_group + k)?;
        }
        // The interior's taps, as group `first_group` reads them (it
        // matched, so they stay inside the image).
        let mut phase = phase;
        for t in phase.iter_mut().take(period_out) {
            t.start = t
                .start
                .checked_sub(period_src * (reference - first_group))?;
        }
        Some(Self {
            period_out,
            period_src,
            phase,
            first_group,
            end_group,
            head,
            tail,
            len,
        })
    }

    /// The first period that describes `axis`, if one does.
    fn find(axis: &Axis, len: usize) -> Option<Self> {
        (1..=MAX_PERIOD).find_map(|p| Self::new(axis, len, p))
    }

    /// Index of the first output after the interior.
    fn tail_start(&self) -> usize {
        self.period_out * self.end_group
    }

    /// Index of the first interior output.
    fn head_len(&self) -> usize {
        self.period_out * self.first_group
    }

    /// The taps of output index `o < len`.
    fn taps_at(&self, o: usize) -> Taps {
        if o < self.head_len() {
            self.head[o]
        } else if o >= self.tail_start() {
            self.tail[(o - self.tail_start()).min(MAX_EDGE - 1)]
        } else {
            let k = o - self.head_len();
            let g = k / self.period_out;
            self.phase[k % self.period_out].shifted(self.period_src * g)
        }
    }
}

/// A spec that [`GridPlan::run`] evaluates exactly in integers (see the
/// module docs), with its column taps worked out.
#[derive(Debug, Clone, PartialEq)]
pub struct GridPlan {
    src_w: usize,
    src_h: usize,
    out_w: usize,
    out_h: usize,
    rows: Periodic,
    /// Taps of the columns, with `period_out = PERIOD_OUT` and `period_src = PERIOD_SRC`.
    columns: Periodic,
    /// `s` of the module docs: the output byte is `(S + 2^(s−1)) >> s`.
    shift: u32,
}

impl GridPlan {
    /// The plan for resampling a `src_w × src_h` image as `spec` says, or
    /// `None` when the integer evaluation does not cover `spec` (mirrored,
    /// any fraction off the 1/16 grid, a sample outside the image, a column
    /// pattern other than the 5:4 one, invalid arguments: the float
    /// evaluation reports those).
    pub fn new(spec: &ResampleSpec, src_w: usize, src_h: usize) -> Option<Self> {
        check_spec(spec, src_w, src_h).ok()?;
        if spec.mirror || src_w < GRID_TAPS || src_h < GRID_TAPS {
            return None;
        }
        let (n_u, n_v) = (supersamples(spec.scale_u), supersamples(spec.scale_v));
        let samples = n_u * n_v;
        if !samples.is_power_of_two() || n_u > MAX_N || n_v > MAX_N {
            return None;
        }
        let cols = Axis {
            origin_px: spec.origin_px.x,
            scale: spec.scale_u,
            n: n_u,
            src_len: src_w,
        };
        let rows = Axis {
            origin_px: spec.origin_px.y,
            scale: spec.scale_v,
            n: n_v,
            src_len: src_h,
        };
        let rows = Periodic::find(&rows, spec.out_h)?;
        let columns = Periodic::new(&cols, spec.out_w, PERIOD_OUT)?;
        if columns.period_src != PERIOD_SRC {
            return None;
        }
        let phase = &columns.phase[..PERIOD_OUT];
        let lo = phase.iter().map(|t| t.start).min()?;
        if phase.iter().any(|t| t.start - lo + GRID_TAPS > REACH) {
            return None;
        }
        Some(Self {
            src_w,
            src_h,
            out_w: spec.out_w,
            out_h: spec.out_h,
            rows,
            columns,
            shift: 8 + samples.trailing_zeros(),
        })
    }

    /// Length of the `scratch` buffer [`GridPlan::run`] needs: one u16 row
    /// of the source width per channel, each padded by [`PERIOD_SRC`] + [`GRID_TAPS`] values (the
    /// last interior group's window).
    pub fn scratch_len(&self) -> usize {
        3 * self.padded_w()
    }

    /// Values of one channel's scratch row.
    fn padded_w(&self) -> usize {
        self.src_w + REACH
    }

    /// Resamples `src` (`src_w × src_h × 3`, row-major RGB8) into `planes`
    /// (red, green, blue; `out_w × out_h` bytes each), the same bytes as
    /// [`resample_rgb8`](super::resample_rgb8) would write interleaved.
    /// `scratch` holds at least [`GridPlan::scratch_len`] values.
    ///
    /// Errors: buffers of the wrong length ([`GeomError::BufferTooSmall`]).
    pub fn run(
        &self,
        src: &[u8],
        scratch: &mut [u16],
        planes: [&mut [u8]; 3],
    ) -> Result<(), GeomError> {
        self.run_inlined(src, scratch, planes)
    }

    /// [`GridPlan::run`] forced inline into the caller, for a caller compiled
    /// with more instruction-set features (see
    /// [`resample_rgb8_inlined`](super::resample_rgb8_inlined)).
    #[inline(always)]
    pub fn run_inlined(
        &self,
        src: &[u8],
        scratch: &mut [u16],
        planes: [&mut [u8]; 3],
    ) -> Result<(), GeomError> {
        let (w, n_out) = (self.src_w, self.out_w * self.out_h);
        let short = |needed: usize, got: usize| GeomError::BufferTooSmall { needed, got };
        if src.len() != 3 * w * self.src_h {
            return Err(short(3 * w * self.src_h, src.len()));
        }
        if scratch.len() < self.scratch_len() {
            return Err(short(self.scratch_len(), scratch.len()));
        }
        if let Some(p) = planes.iter().find(|p| p.len() != n_out) {
            return Err(short(n_out, p.len()));
        }
        let stride = 3 * w;
        let [red, green, blue] = planes;
        let pw = self.padded_w();
        let (v_r, rest) = scratch.split_at_mut(pw);
        let (v_g, rest) = rest.split_at_mut(pw);
        let v_b = &mut rest[..pw];
        for y in 0..self.out_h {
            let t = self.rows.taps_at(y);
            let row = |k: usize| &src[(t.start + k) * stride..][..stride];
            vertical_pass([row(0), row(1), row(2)], t.weight, [v_r, v_g, v_b]);
            let o = y * self.out_w..(y + 1) * self.out_w;
            for (v, out) in [(&*v_r, &mut red[o.clone()]), (&*v_g, &mut green[o.clone()])]
                .into_iter()
                .chain([(&*v_b, &mut blue[o.clone()])])
            {
                self.horizontal_pass(v, out);
            }
        }
        Ok(())
    }

    /// One channel's output row from its vertically summed row `v`.
    #[inline(always)]
    fn horizontal_pass(&self, v: &[u16], out: &mut [u8]) {
        let c = &self.columns;
        let (half, shift) = (1u32 << (self.shift - 1), self.shift);
        let level = |t: &Taps| -> u8 {
            let p = &v[t.start..t.start + GRID_TAPS];
            let s: u32 = p
                .iter()
                .zip(t.weight)
                .map(|(&p, w)| u32::from(p) * u32::from(w))
                .sum();
            ((s + half) >> shift) as u8
        };
        let (head, tail) = (c.head_len(), c.tail_start());
        for (o, t) in out[..head].iter_mut().zip(&c.head) {
            *o = level(t);
        }
        for (o, t) in out[tail..].iter_mut().zip(&c.tail) {
            *o = level(t);
        }
        // The interior: fixed offsets and weights per phase, so the loop
        // vectorises across groups. Group k reads the REACH values from
        // `base + PERIOD_SRC · k` on (the scratch rows are padded for the last).
        let phase: [Taps; PERIOD_OUT] = core::array::from_fn(|p| c.phase[p]);
        let base = phase.iter().map(|t| t.start).min().unwrap_or(0);
        let off = phase.map(|t| t.start - base);
        let w = phase.map(|t| t.weight.map(u32::from));
        let interior = &mut out[head..tail];
        let windows = v[base..].windows(REACH).step_by(PERIOD_SRC);
        for (win, o) in windows.zip(interior.chunks_exact_mut(PERIOD_OUT)) {
            for p in 0..PERIOD_OUT {
                let t = &win[off[p]..off[p] + GRID_TAPS];
                let acc = w[p][0] * u32::from(t[0])
                    + w[p][1] * u32::from(t[1])
                    + w[p][2] * u32::from(t[2]);
                o[p] = ((acc + half) >> shift) as u8;
            }
        }
    }
}

/// The vertical pass of one output row: for each source pixel and channel,
/// `Σₖ weight[k] · rows[k]` (at most `255 · 16 · 4`, within u16), into one
/// row per channel.
#[inline(always)]
fn vertical_pass(rows: [&[u8]; GRID_TAPS], weight: [u16; GRID_TAPS], out: [&mut [u16]; 3]) {
    let [o_r, o_g, o_b] = out;
    let [r0, r1, r2] = rows.map(|r| r.chunks_exact(3));
    let [w0, w1, w2] = weight;
    let pixels = r0.zip(r1).zip(r2);
    for (((o_r, o_g), o_b), ((p0, p1), p2)) in o_r.iter_mut().zip(o_g).zip(o_b).zip(pixels) {
        let sum = |c: usize| w0 * u16::from(p0[c]) + w1 * u16::from(p1[c]) + w2 * u16::from(p2[c]);
        *o_r = sum(0);
        *o_g = sum(1);
        *o_b = sum(2);
    }
}

#[cfg(test)]
mod tests {
    extern crate std;

    use super::super::resample_rgb8;
    use super::*;
    use nalgebra::Point2;
    use proptest::prelude::*;
    use std::vec;
    use std::vec::Vec;

    fn noise(len: usize, seed: u64) -> Vec<u8> {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..len)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 24) as u8
            })
            .collect()
    }

    /// Runs the plan of `spec` (which must exist) and the float evaluation,
    /// and compares every byte.
    fn assert_plan_matches(src: &[u8], w: usize, h: usize, spec: &ResampleSpec) {
        let plan = GridPlan::new(spec, w, h).expect("an exact spec");
        let n = spec.out_w * spec.out_h;
        let mut want = vec![0u8; 3 * n];
        resample_rgb8(src, w, h, spec, &mut want).unwrap();
        let mut got = vec![0u8; 3 * n];
        let mut scratch = vec![0u16; plan.scratch_len()];
        let (r, rest) = got.split_at_mut(n);
        let (g, b) = rest.split_at_mut(n);
        plan.run(src, &mut scratch, [r, g, b]).unwrap();
        for (i, px) in want.chunks_exact(3).enumerate() {
            for c in 0..3 {
                assert_eq!(got[c * n + i], px[c], "pixel {i} channel {c}");
            }
        }
    }

    #[test]
    fn vga_to_segmentation_input_is_exact() {
        let (w, h) = (640, 480);
        let spec = ResampleSpec::whole_image(w, h, 512, 384);
        let plan = GridPlan::new(&spec, w, h).unwrap();
        // One edge group at each side (the samples clamped to the edge
        // pixels): 126 of the 128 groups repeat.
        assert_eq!((plan.columns.first_group, plan.columns.end_group), (1, 127));
        for seed in [1, 2, 3] {
            assert_matches_seed(w, h, &spec, seed);
        }
        // Extremes: all black, all white.
        for v in [0u8, 255] {
            assert_plan_matches(&vec![v; w * h * 3], w, h, &spec);
        }
    }

    fn assert_matches_seed(w: usize, h: usize, spec: &ResampleSpec, seed: u64) {
        assert_plan_matches(&noise(w * h * 3, seed), w, h, spec);
    }

    #[test]
    fn other_exact_sizes_match() {
        // 5:4 along u with other vertical scales (2:1, 1:1, 5:4) and widths.
        for (w, h, ow, oh) in [
            (640, 480, 512, 240),
            (320, 96, 256, 96),
            (1280, 40, 1024, 32),
        ] {
            let spec = ResampleSpec::whole_image(w, h, ow, oh);
            assert_matches_seed(w, h, &spec, 9);
        }
    }

    #[test]
    fn inexact_specs_have_no_plan() {
        let (w, h) = (640, 480);
        let whole = ResampleSpec::whole_image(w, h, 512, 384);
        let cases = [
            // Mirrored, a window inside the frame, other scales, outside samples.
            ResampleSpec {
                mirror: true,
                ..whole
            },
            ResampleSpec {
                origin_px: Point2::new(100.3, 50.0),
                scale_u: 64.0 / 150.0,
                scale_v: 64.0 / 150.0,
                out_w: 64,
                out_h: 64,
                mirror: false,
            },
            ResampleSpec::whole_image(w, h, 480, 360),
            ResampleSpec::whole_image(w, h, 256, 192),
            ResampleSpec {
                origin_px: Point2::new(-8.5, -0.5),
                ..whole
            },
            ResampleSpec {
                scale_u: f64::NAN,
                ..whole
            },
            ResampleSpec { out_w: 0, ..whole },
        ];
        for spec in cases {
            assert!(GridPlan::new(&spec, w, h).is_none(), "{spec:?}");
        }
        assert!(GridPlan::new(&whole, 0, h).is_none());
    }

    #[test]
    fn wrong_buffers_are_errors() {
        let (w, h) = (640, 480);
        let spec = ResampleSpec::whole_image(w, h, 512, 384);
        let plan = GridPlan::new(&spec, w, h).unwrap();
        let src = vec![0u8; w * h * 3];
        let n = 512 * 384;
        let mut scratch = vec![0u16; plan.scratch_len()];
        let (mut r, mut g, mut b) = (vec![0u8; n], vec![0u8; n], vec![0u8; n]);
        let short = &src[..src.len() - 1];
        assert_eq!(
            plan.run(short, &mut scratch, [&mut r, &mut g, &mut b]),
            Err(GeomError::BufferTooSmall {
                needed: src.len(),
                got: src.len() - 1
            })
        );
        let mut small = vec![0u16; plan.scratch_len() - 1];
        assert!(plan
            .run(&src, &mut small, [&mut r, &mut g, &mut b])
            .is_err());
        let mut b_short = vec![0u8; n - 1];
        assert!(plan
            .run(&src, &mut scratch, [&mut r, &mut g, &mut b_short])
            .is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        /// Any image content and any 5:4 width with a 1/16-grid height
        /// scale: the plan's bytes are the float evaluation's.
        #[test]
        fn planned_bytes_are_the_float_ones(
            groups in 3usize..40,
            v_scale in prop::sample::select(vec![(4usize, 5usize), (1, 1), (1, 2), (2, 1)]),
            rows in 2usize..12,
            seed in any::<u64>(),
        ) {
            let ow = 4 * groups;
            let w = 5 * groups;
            let (num, den) = v_scale;
            let oh = rows * num;
            let h = rows * den;
            let spec = ResampleSpec::whole_image(w, h, ow, oh);
            prop_assume!(GridPlan::new(&spec, w, h).is_some());
            assert_matches_seed(w, h, &spec, seed);
        }
    }
}
