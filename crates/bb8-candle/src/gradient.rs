//! Grey levels, their Sobel gradient and the gradient across a silhouette's
//! outline: what the verifier's `edge_support` feature and the contour
//! alignment both measure.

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
    let inside = |u: usize, v: usize| f32::from(u8::from(mask[v * size + u] > 0));
    let (mut along, mut outline) = (0.0f64, 0usize);
    for v in 1..size - 1 {
        let rows = &mask[(v - 1) * size..(v + 2) * size];
        // Rows without a change of coverage have no outline pixel.
        if rows.iter().all(|&m| m > 0) || rows.iter().all(|&m| m == 0) {
            continue;
        }
        let (up, here, down) = (&rows[..size], &rows[size..2 * size], &rows[2 * size..]);
        for u in 1..size - 1 {
            // A uniform 3 × 3 neighbourhood has a zero Sobel gradient: most
            // pixels, skipped before any arithmetic.
            let x = here[u];
            let same = |r: &[u8]| r[u - 1] == x && r[u] == x && r[u + 1] == x;
            if same(up) && same(here) && same(down) {
                continue;
            }
            let (mx, my) = sobel(inside, u, v);
            let m = mx.hypot(my);
            if m > 0.0 {
                let i = v * size + u;
                let across = fields
                    .iter()
                    .map(|(gx, gy)| (gx[i] * mx + gy[i] * my).abs())
                    .fold(0.0f32, f32::max);
                along += f64::from(across / m);
                outline += 1;
            }
        }
    }
    Some((along, outline))
}
