//! Grey levels, their Sobel gradient and the gradient across a silhouette's
//! outline: what the verifier's `edge_support` feature and the contour
//! alignment both measure.

use std::sync::OnceLock;

/// Fewest outline pixels over which a measure across a silhouette's outline
/// means anything: below it the verifier's `edge_support` and the contour
/// alignment's `outline_support` are `None`.
pub const MIN_OUTLINE_PIXELS: usize = 16;

/// The grey level (mean of the three channels) of each RGB8 pixel of `rgb`,
/// into `out` (cleared first).
pub(crate) fn gray_levels(rgb: &[u8], out: &mut Vec<f32>) {
    out.clear();
    out.extend(
        rgb.chunks_exact(3)
            .map(|p| (f32::from(p[0]) + f32::from(p[1]) + f32::from(p[2])) / 3.0),
    );
}

/// Sobel gradient (x, y) at interior pixel `(u, v)` of an image read
/// through `at`, divided by 8 (units of the values per pixel).
pub(crate) fn sobel(at: impl Fn(usize, usize) -> f32, u: usize, v: usize) -> (f32, f32) {
    let gx = (at(u + 1, v - 1) + 2.0 * at(u + 1, v) + at(u + 1, v + 1))
        - (at(u - 1, v - 1) + 2.0 * at(u - 1, v) + at(u - 1, v + 1));
    let gy = (at(u - 1, v + 1) + 2.0 * at(u, v + 1) + at(u + 1, v + 1))
        - (at(u - 1, v - 1) + 2.0 * at(u, v - 1) + at(u + 1, v - 1));
    (gx / 8.0, gy / 8.0)
}

/// The [`sobel`] gradient of the `size × size` image `gray` at every
/// interior pixel, into `gx` and `gy` (resized to `size²`; the one-pixel
/// border is zero).
pub(crate) fn sobel_field(gray: &[f32], size: usize, gx: &mut Vec<f32>, gy: &mut Vec<f32>) {
    let n = size * size;
    gx.clear();
    gx.resize(n, 0.0);
    gy.clear();
    gy.resize(n, 0.0);
    if size < 3 || gray.len() < n {
        return;
    }
    let level = |u: usize, v: usize| gray[v * size + u];
    for v in 1..size - 1 {
        for u in 1..size - 1 {
            let (x, y) = sobel(level, u, v);
            gx[v * size + u] = x;
            gy[v * size + u] = y;
        }
    }
}

/// Over the outline pixels of the `size × size` silhouette `mask` (non-zero:
/// covered; outline: where the mask's [`sobel`] gradient is not zero, inside
/// the one-pixel border), the sum of the gradient `(gx, gy)` projected on
/// the outline's normal, in absolute value (an object may be lighter or
/// darker than what is behind it), and the number of outline pixels, in
/// row-major order. `None` when a buffer is shorter than `size²` or `size`
/// is under 3.
pub(crate) fn outline_sum(
    mask: &[u8],
    gx: &[f32],
    gy: &[f32],
    size: usize,
) -> Option<(f64, usize)> {
    outline_sum_max(mask, &[(gx, gy)], size)
}

/// [`outline_sum`] over several gradient fields `(gx, gy)` of one image (its
/// colour channels): at each outline pixel the largest of their projections
/// on the normal, in absolute value, so that an outline counts where any
/// channel changes across it (a red object on a green ground of the same
/// grey level has an edge in red and in green, none in grey). `None` when
/// there is no field, a buffer is shorter than `size²` or `size` is under 3.
///
/// The mask's rows are packed one bit per pixel, so that uniform 3 × 3
/// neighbourhoods (most pixels) are found 64 at a time; the outline pixels
/// are then summed in row-major order, as a loop over every pixel would
/// (the same sum to the bit, tested).
pub(crate) fn outline_sum_max(
    mask: &[u8],
    fields: &[(&[f32], &[f32])],
    size: usize,
) -> Option<(f64, usize)> {
    let n = size * size;
    if size < 3
        || mask.len() < n
        || fields.is_empty()
        || fields.iter().any(|(gx, gy)| gx.len() < n || gy.len() < n)
    {
        return None;
    }
    let covered = |u: usize, v: usize| i32::from(mask[v * size + u] > 0);
    // The mask's Sobel gradient ×8, an integer in −4..=4 on each axis.
    let mask_sobel = |u: usize, v: usize| {
        let gx = (covered(u + 1, v - 1) + 2 * covered(u + 1, v) + covered(u + 1, v + 1))
            - (covered(u - 1, v - 1) + 2 * covered(u - 1, v) + covered(u - 1, v + 1));
        let gy = (covered(u - 1, v + 1) + 2 * covered(u, v + 1) + covered(u + 1, v + 1))
            - (covered(u - 1, v - 1) + 2 * covered(u, v - 1) + covered(u + 1, v - 1));
        (gx, gy)
    };
    let norms = mask_gradient_norms();
    let words = size.div_ceil(64);
    // Three packed rows (above, at and below the current one), one bit
    // per pixel, on the stack for windows up to 512 px wide.
    let mut stack = [0u64; 3 * STACK_WORDS];
    let mut heap = Vec::new();
    let packed: &mut [u64] = if words <= STACK_WORDS {
        &mut stack[..3 * words]
    } else {
        heap.resize(3 * words, 0);
        &mut heap
    };
    let row_of = |v: usize| &mask[v * size..(v + 1) * size];
    pack_row(row_of(0), &mut packed[..words]);
    pack_row(row_of(1), &mut packed[words..2 * words]);
    let (mut along, mut outline) = (0.0f64, 0usize);
    for v in 1..size - 1 {
        // Slot of row r: r mod 3.
        let slot = |r: usize| (r % 3) * words;
        let below = slot(v + 1);
        pack_row(row_of(v + 1), &mut packed[below..below + words]);
        let (up, here, down) = (slot(v - 1), slot(v), below);
        // Per pixel: some and all of its column of three covered.
        let any = |w: usize| packed[up + w] | packed[here + w] | packed[down + w];
        let all = |w: usize| packed[up + w] & packed[here + w] & packed[down + w];
        for w in 0..words {
            // The same over its 3 × 3 neighbourhood: the words shifted by
            // one pixel each way (bits across a word boundary from the
            // neighbouring words, zero past the row's ends).
            let shifted = |f: &dyn Fn(usize) -> u64| {
                let c = f(w);
                let left = if w > 0 { f(w - 1) >> 63 } else { 0 };
                let right = if w + 1 < words { f(w + 1) << 63 } else { 0 };
                [c, (c << 1) | left, (c >> 1) | right]
            };
            let [a0, a1, a2] = shifted(&any);
            let [b0, b1, b2] = shifted(&all);
            // Not uniform, so possibly a non-zero Sobel gradient (most
            // pixels are uniform and skipped before any arithmetic);
            // interior columns only.
            let mut bits = (a0 | a1 | a2) & !(b0 & b1 & b2) & interior_bits(w, size);
            while bits != 0 {
                let u = 64 * w + bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let (ix, iy) = mask_sobel(u, v);
                let (mx, my, m) = norms[(9 * (ix + 4) + iy + 4) as usize];
                if m > 0.0 {
                    let i = v * size + u;
                    along += f64::from(across_normal(fields, i, mx, my) / m);
                    outline += 1;
                }
            }
        }
    }
    Some((along, outline))
}

/// The largest over `fields` of the gradient at pixel `i` projected on the
/// outline's direction `(mx, my)`, in absolute value.
#[inline]
fn across_normal(fields: &[(&[f32], &[f32])], i: usize, mx: f32, my: f32) -> f32 {
    fields
        .iter()
        .map(|(gx, gy)| (gx[i] * mx + gy[i] * my).abs())
        .fold(0.0f32, f32::max)
}

/// For each Sobel gradient ×8 `(ix, iy)` of a 0/1 mask (−4..=4 each), at
/// index `9 · (ix + 4) + iy + 4`: the gradient `(ix / 8, iy / 8)` (what
/// [`sobel`] gives on the mask's 0/1 levels, to the bit) and its norm
/// (`f32::hypot`, computed once per process).
fn mask_gradient_norms() -> &'static [(f32, f32, f32); 81] {
    static NORMS: OnceLock<[(f32, f32, f32); 81]> = OnceLock::new();
    NORMS.get_or_init(|| {
        core::array::from_fn(|k| {
            let (ix, iy) = (k as i32 / 9 - 4, k as i32 % 9 - 4);
            let (mx, my) = (ix as f32 / 8.0, iy as f32 / 8.0);
            (mx, my, mx.hypot(my))
        })
    })
}

/// Words of a packed row kept on the stack by [`outline_sum_max`].
const STACK_WORDS: usize = 8;

/// Packs the coverage of `row` (non-zero: covered) into `out`, bit `j % 64`
/// of word `j / 64` for pixel `j` (bits past the row are zero), eight
/// pixels at a time.
fn pack_row(row: &[u8], out: &mut [u64]) {
    for (word, chunk) in out.iter_mut().zip(row.chunks(64)) {
        let mut groups = chunk.chunks_exact(8);
        let mut acc = 0u64;
        for (g, bytes) in groups.by_ref().enumerate() {
            let mut b = [0u8; 8];
            b.copy_from_slice(bytes);
            acc |= covered_bits8(u64::from_le_bytes(b)) << (8 * g);
        }
        let rest = groups.remainder();
        let base = chunk.len() - rest.len();
        for (j, &m) in rest.iter().enumerate() {
            acc |= u64::from(m > 0) << (base + j);
        }
        *word = acc;
    }
}

/// Bit k set ⇔ byte k of `x` (little-endian) is non-zero.
#[inline]
fn covered_bits8(x: u64) -> u64 {
    const LOW7: u64 = 0x7f7f_7f7f_7f7f_7f7f;
    const HIGH: u64 = 0x8080_8080_8080_8080;
    // The high bit of each byte: set when its low 7 bits carry on adding
    // 0x7f (no carry leaves the byte) or it was already set.
    let high = (((x & LOW7) + LOW7) | x) & HIGH;
    // Bit 8k + 7 → bit 56 + k: every partial product of the multiply
    // lands on a bit of its own, so nothing carries.
    ((high >> 7).wrapping_mul(0x0102_0408_1020_4080)) >> 56
}

/// The bits of word `w` of a packed `size`-pixel row that are interior
/// columns (1 to size − 2).
fn interior_bits(w: usize, size: usize) -> u64 {
    let (lo, hi) = (64 * w, 64 * w + 64);
    let first = 1usize.max(lo);
    let end = (size - 1).min(hi);
    if first >= end {
        return 0;
    }
    let width = end - first;
    let ones = if width == 64 { !0 } else { (1u64 << width) - 1 };
    ones << (first - lo)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    /// The outline sum pixel by pixel: every interior pixel whose 3 × 3
    /// neighbourhood is not uniform, in row-major order (the loop the
    /// packed rows replaced).
    fn outline_sum_max_reference(
        mask: &[u8],
        fields: &[(&[f32], &[f32])],
        size: usize,
    ) -> (f64, usize) {
        let inside = |u: usize, v: usize| f32::from(u8::from(mask[v * size + u] > 0));
        let (mut along, mut outline) = (0.0f64, 0usize);
        for v in 1..size - 1 {
            for u in 1..size - 1 {
                let x = mask[v * size + u] > 0;
                let uniform =
                    (v - 1..=v + 1).all(|r| (u - 1..=u + 1).all(|c| (mask[r * size + c] > 0) == x));
                if uniform {
                    continue;
                }
                let (mx, my) = sobel(inside, u, v);
                let m = mx.hypot(my);
                if m > 0.0 {
                    let i = v * size + u;
                    along += f64::from(across_normal(fields, i, mx, my) / m);
                    outline += 1;
                }
            }
        }
        (along, outline)
    }

    /// xorshift64: the next value of `state`.
    fn next(state: &mut u64) -> u64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        *state
    }

    #[test]
    fn the_packed_rows_give_the_pixel_loop_s_sum_to_the_bit() {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        // Around the word size, the alignment window, and past the stack
        // buffer (512 px).
        for size in [3usize, 4, 5, 63, 64, 65, 66, 127, 128, 129, 130, 520] {
            let n = size * size;
            let field = |state: &mut u64| -> Vec<f32> {
                (0..n)
                    .map(|_| (next(state) % 2001) as f32 / 100.0 - 10.0)
                    .collect()
            };
            let channels: Vec<(Vec<f32>, Vec<f32>)> = (0..3)
                .map(|_| (field(&mut state), field(&mut state)))
                .collect();
            let fields: Vec<(&[f32], &[f32])> = channels
                .iter()
                .map(|(gx, gy)| (gx.as_slice(), gy.as_slice()))
                .collect();
            for kind in 0..4 {
                // A disc, scattered pixels of values 1, 128 and 255, all covered,
                // and a disc with holes.
                let (c, r) = (size as f64 / 2.0, size as f64 / 3.0);
                let mask: Vec<u8> = (0..n)
                    .map(|i| {
                        let (u, v) = ((i % size) as f64, (i / size) as f64);
                        let disc = (u - c).hypot(v - c) < r;
                        let noise = next(&mut state) % 5;
                        match kind {
                            0 => u8::from(disc),
                            1 => [0, 0, 1, 128, 255][noise as usize],
                            2 => 1,
                            _ => u8::from(disc && noise != 0),
                        }
                    })
                    .collect();
                for k in [1, 3] {
                    let got = outline_sum_max(&mask, &fields[..k], size).unwrap();
                    let want = outline_sum_max_reference(&mask, &fields[..k], size);
                    assert_eq!(got.1, want.1, "size {size}, mask {kind}");
                    assert_eq!(
                        got.0.to_bits(),
                        want.0.to_bits(),
                        "size {size}, mask {kind}"
                    );
                    if kind == 2 {
                        assert_eq!(got.1, 0);
                    } else if size > 4 {
                        assert!(got.1 > 0, "size {size}, mask {kind}");
                    }
                }
            }
        }
    }

    #[test]
    fn eight_bytes_pack_into_their_non_zero_bits() {
        for v in 0..=255u64 {
            for k in 0..8 {
                assert_eq!(covered_bits8(v << (8 * k)), u64::from(v != 0) << k);
            }
        }
        let mut state = 7u64;
        for _ in 0..10_000 {
            // Bytes that are zero half of the time.
            let x = next(&mut state) & next(&mut state) & next(&mut state);
            let want = (0..8).fold(0, |acc, k| {
                acc | (u64::from((x >> (8 * k)) & 0xff != 0) << k)
            });
            assert_eq!(covered_bits8(x), want, "{x:#018x}");
        }
    }

    #[test]
    fn short_buffers_and_tiny_windows_have_no_outline_sum() {
        let (mask, g) = (vec![1u8; 16], vec![0.0f32; 16]);
        assert!(outline_sum_max(&mask, &[(&g, &g)], 4).is_some());
        assert!(outline_sum_max(&mask, &[(&g, &g)], 5).is_none());
        assert!(outline_sum_max(&mask, &[(&g, &g[..15])], 4).is_none());
        assert!(outline_sum_max(&mask, &[], 4).is_none());
        assert!(outline_sum_max(&mask[..4], &[(&g[..4], &g[..4])], 2).is_none());
    }
}
