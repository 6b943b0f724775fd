//! Scan conversion of one projected triangle with integer edge functions.
//!
//! Vertices are snapped to a 1/2^[`SUBPIXEL_BITS`] pixel grid and the three
//! edge functions are evaluated exactly in `i64`, so coverage is decided
//! without rounding: a pixel centre on an edge shared by two triangles goes
//! to exactly one of them (top-left rule, as in Direct3D and OpenGL). Depth
//! and colour are interpolated perspective-correctly: `1/z` and `colour/z`
//! are affine in screen space (plane equations in f32), and each written
//! pixel divides once.
//!
//! Reference: J. Pineda, "A parallel algorithm for polygon rasterization",
//! SIGGRAPH 1988 (edge functions); the Direct3D 11 rasterization rules
//! (8 sub-pixel bits, top-left rule).

use super::RenderTarget;
use crate::Intrinsics;

/// Sub-pixel precision of snapped vertices \[bits\]; Direct3D 11 uses 8.
pub const SUBPIXEL_BITS: u32 = 8;
pub(crate) const SUB: i64 = 1 << SUBPIXEL_BITS;
const SUB_F: f64 = SUB as f64;

/// Half-size of the guard band \[px\]: projected vertices must lie within
/// ±`GUARD_BAND_PX` of the window origin, so snapped coordinates stay below
/// 2^28 and edge-function products below 2^59 (no `i64` overflow).
/// Triangles reaching further are clipped in the camera frame first.
pub const GUARD_BAND_PX: f64 = (1u64 << 20) as f64;

/// Makes snapped values non-negative before the truncating cast, so that
/// the cast rounds down (|value| < 2^29 ≪ 2^31).
const SNAP_OFFSET: f64 = (1u64 << 31) as f64;

/// Widest pixel box [px] scanned with the scalar row loop.
const NARROW_PX: usize = 4;

/// What the loops write, beyond the coverage mask.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Writes {
    pub(crate) mask_value: u8,
    pub(crate) object_id: u16,
}

/// A vertex after projection: snapped position and 1/z.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct Screen {
    /// Snapped position, 1/SUB px units (|x|, |y| ≤ 2^28).
    x: i32,
    y: i32,
    /// 1 / z [1/mm].
    iz: f32,
}

impl Screen {
    /// The snapped position `[x, y]` \[1/2^[`SUBPIXEL_BITS`] px\].
    #[inline]
    pub(crate) fn xy(&self) -> [i32; 2] {
        [self.x, self.y]
    }
}

#[inline]
fn snap(px: f64) -> i32 {
    let px = px.clamp(-GUARD_BAND_PX, GUARD_BAND_PX);
    ((px * SUB_F + 0.5 + SNAP_OFFSET) as i64 - SNAP_OFFSET as i64) as i32
}

/// Projects a camera-frame point (z > 0) with the window's intrinsics and
/// snaps it. The flag is false when the point falls outside the guard band
/// (or is not finite); the position is then clamped to it.
#[inline]
pub(crate) fn project(k: &Intrinsics, p: &[f64; 3]) -> (Screen, bool) {
    let iz = 1.0 / p[2];
    let u = k.fx * p[0] * iz + k.cx;
    let v = k.fy * p[1] * iz + k.cy;
    let band = -GUARD_BAND_PX..=GUARD_BAND_PX;
    let inside = band.contains(&u) && band.contains(&v);
    (
        Screen {
            x: snap(u),
            y: snap(v),
            iz: iz as f32,
        },
        inside,
    )
}

/// The vertex in front of the near plane.
pub(crate) const NEAR_OK: u8 = 1;
/// The vertex projects inside the guard band.
pub(crate) const IN_GUARD: u8 = 2;

/// One vertex after the vertex stage (camera transform, near-plane test,
/// projection, snapping): the element of the optional scratch buffer of
/// [`RenderTarget::with_vertex_scratch`](super::RenderTarget::with_vertex_scratch).
/// Its content is private and rewritten by every render.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VertexScratch {
    pub(crate) s: Screen,
    pub(crate) flags: u8,
    /// Shaded colour (0–255 floats), when the mesh has vertex normals and
    /// colour is rendered.
    pub(crate) rgb: [f32; 3],
}

/// Twice the signed screen area of a projected triangle [1/SUB² px²]:
/// negative when it is counter-clockwise seen from the camera (v down),
/// i.e. faces the camera under the PLY/OpenGL winding rule.
#[inline]
pub(crate) fn signed_area(s: &[Screen; 3]) -> i64 {
    signed_area_xy(s[0].xy(), s[1].xy(), s[2].xy())
}

/// [`signed_area`] of snapped positions `[x, y]`.
#[inline]
pub(crate) fn signed_area_xy(a: [i32; 2], b: [i32; 2], c: [i32; 2]) -> i64 {
    let d = |p: [i32; 2]| {
        (
            i64::from(p[0]) - i64::from(a[0]),
            i64::from(p[1]) - i64::from(a[1]),
        )
    };
    let ((x1, y1), (x2, y2)) = (d(b), d(c));
    x1 * y2 - y1 * x2
}

/// An affine function of the pixel position, `value(x, y) = at_ref +
/// dx·(x − x_ref) + dy·(y − y_ref)`, with the reference at the first pixel
/// of the bounding box so that f32 offsets stay small.
#[derive(Debug, Clone, Copy, Default)]
struct PlaneEq {
    at_ref: f64,
    dx: f64,
    dy: f64,
}

/// The pixels a render may write: the window, or the part of it inside a
/// scissor rectangle. Columns `x0..x1`, rows `y0..y1` (may be empty).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Clip {
    pub(crate) x0: i64,
    pub(crate) x1: i64,
    pub(crate) y0: i64,
    pub(crate) y1: i64,
}

/// The pixel centres a triangle's bounding box holds inside the clip:
/// columns `px0..=px1`, rows `py0..=py1` (non-empty). `rx0`, `ry0` are the
/// first column and row of the box inside the whole window: the reference
/// of the depth and colour planes, so that a pixel gets the same values
/// whatever the scissor.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PixelBox {
    px0: i64,
    px1: i64,
    py0: i64,
    py1: i64,
    rx0: i64,
    ry0: i64,
}

impl PixelBox {
    /// The box of the snapped triangle `s` in `clip`; `None` when it holds
    /// no pixel centre (a triangle between pixel centres, or outside).
    #[inline]
    pub(crate) fn new(s: &[Screen; 3], clip: &Clip) -> Option<Self> {
        let min_x = s[0].x.min(s[1].x).min(s[2].x) as i64;
        let max_x = s[0].x.max(s[1].x).max(s[2].x) as i64;
        let min_y = s[0].y.min(s[1].y).min(s[2].y) as i64;
        let max_y = s[0].y.max(s[1].y).max(s[2].y) as i64;
        // Pixel centres (integer coordinates) inside the bounding box and window.
        let rx0 = (-((-min_x) >> SUBPIXEL_BITS)).max(0);
        let ry0 = (-((-min_y) >> SUBPIXEL_BITS)).max(0);
        let px0 = rx0.max(clip.x0);
        let px1 = (max_x >> SUBPIXEL_BITS).min(clip.x1 - 1);
        let py0 = ry0.max(clip.y0);
        let py1 = (max_y >> SUBPIXEL_BITS).min(clip.y1 - 1);
        (px0 <= px1 && py0 <= py1).then_some(Self {
            px0,
            px1,
            py0,
            py1,
            rx0,
            ry0,
        })
    }

    /// At most 2 × 2 pixel centres: the case of [`fill_mask_small`].
    #[inline]
    pub(crate) fn is_small(&self) -> bool {
        self.px1 - self.px0 < 2 && self.py1 - self.py0 < 2
    }
}

/// A triangle ready to scan: oriented clockwise on screen, with the pixel
/// box it may cover (non-empty, inside the window).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Setup {
    s: [Screen; 3],
    /// `order[i]`: which input vertex `s[i]` is (the orientation may swap).
    order: [usize; 3],
    /// Twice the area [1/SUB² px²], > 0.
    area: i64,
    px0: i64,
    px1: i64,
    py0: i64,
    py1: i64,
    /// Reference pixel of the depth and colour planes ([`PixelBox`]).
    rx0: i64,
    ry0: i64,
}

/// Orients the projected triangle (`area` from [`signed_area`], ≠ 0) and
/// finds its pixel box in a `width × height` window; `None` when the box
/// holds no pixel centre (most triangles of a detailed mesh in a small
/// window).
#[inline]
pub(crate) fn setup(mut s: [Screen; 3], area: i64, clip: &Clip) -> Option<Setup> {
    if area == 0 {
        return None;
    }
    let b = PixelBox::new(&s, clip)?;
    Some(setup_in(&mut s, area, &b))
}

/// [`setup`] with the pixel box known (`area` ≠ 0).
#[inline]
pub(crate) fn setup_in(s: &mut [Screen; 3], area: i64, b: &PixelBox) -> Setup {
    let mut order = [0, 1, 2];
    let mut area = area;
    if area < 0 {
        s.swap(1, 2);
        order = [0, 2, 1];
        area = -area;
    }
    Setup {
        s: *s,
        order,
        area,
        px0: b.px0,
        px1: b.px1,
        py0: b.py0,
        py1: b.py1,
        rx0: b.rx0,
        ry0: b.ry0,
    }
}

/// Scans a set-up triangle into `target`. `rgb` holds the shaded colours
/// of the input vertices (input order; used when the target has colour).
/// Returns the number of pixels covered.
#[inline]
pub(crate) fn fill(
    target: &mut RenderTarget<'_>,
    t: &Setup,
    rgb: &[[f64; 3]; 3],
    writes: Writes,
) -> u32 {
    match (target.depth.is_some(), target.rgb.is_some()) {
        (false, _) => fill_impl::<false, false>(target, t, rgb, writes),
        (true, false) => fill_impl::<true, false>(target, t, rgb, writes),
        (true, true) => fill_impl::<true, true>(target, t, rgb, writes),
    }
}

/// The three edge functions of a triangle at the first pixel centre of
/// its box, and their steps per pixel \[1/SUB² px²\]. Edge i runs between
/// the two vertices other than i; its function is ≥ 0 inside. A bias of −1
/// excludes pixel centres exactly on edges that are neither top nor left.
#[derive(Debug, Clone, Copy)]
struct Edges {
    at_first: [i64; 3],
    step_x: [i64; 3],
    step_y: [i64; 3],
}

impl Edges {
    /// The edges of `s`, clockwise on screen (as oriented by [`setup`]).
    #[inline]
    fn new(s: &[Screen; 3], px0: i64, py0: i64) -> Self {
        let mut e = Self {
            at_first: [0; 3],
            step_x: [0; 3],
            step_y: [0; 3],
        };
        for i in 0..3 {
            let (a, b) = (&s[(i + 1) % 3], &s[(i + 2) % 3]);
            let (ax, ay) = (a.x as i64, a.y as i64);
            let (dx, dy) = (b.x as i64 - ax, b.y as i64 - ay);
            // Without branches: which way an edge runs is as good as
            // random from one tiny triangle to the next.
            let top_left = (dy < 0) | ((dy == 0) & (dx > 0));
            let bias = top_left as i64 - 1;
            e.at_first[i] = dx * (py0 * SUB - ay) - dy * (px0 * SUB - ax) + bias;
            e.step_x[i] = -dy * SUB;
            e.step_y[i] = dx * SUB;
        }
        e
    }
}

/// Mask-only scan of a triangle (`area` from [`signed_area`], ≠ 0) whose
/// box `b` holds at most 2 × 2 pixel centres ([`PixelBox::is_small`]): the
/// box of most triangles of a detailed mesh in a small window (92 % of
/// the scanned ones of LM-O obj_000001 in its 128 × 128 window). No loop
/// and no data-dependent branch (coverage of pixel-sized triangles is
/// unpredictable): the four candidates are tested at once; a second column
/// (row) outside the box is the first one again, forced to fail, so
/// nothing outside the box (or the window) is touched. Same pixels and
/// count as [`fill`] on [`setup`].
#[inline(always)]
pub(crate) fn fill_mask_small(
    target: &mut RenderTarget<'_>,
    s: &[Screen; 3],
    area: i64,
    b: &PixelBox,
    value: u8,
) -> u32 {
    let width = target.width;
    let Some(mask) = target.mask.as_deref_mut() else {
        return 0;
    };
    // Vertices relative to the first candidate, oriented clockwise like
    // [`setup`]: vertices 1 and 2 swapped when area < 0, by an xor with a
    // mask (all ones then), since the sign of the area is as unpredictable
    // as coverage.
    let (ox, oy) = (b.px0 * SUB, b.py0 * SUB);
    let swap = area >> 63;
    let (x1, x2) = (s[1].x as i64, s[2].x as i64);
    let (y1, y2) = (s[1].y as i64, s[2].y as i64);
    let (dx12, dy12) = ((x1 ^ x2) & swap, (y1 ^ y2) & swap);
    let x = [s[0].x as i64 - ox, (x1 ^ dx12) - ox, (x2 ^ dx12) - ox];
    let y = [s[0].y as i64 - oy, (y1 ^ dy12) - oy, (y2 ^ dy12) - oy];
    let (wide, tall) = (b.px1 > b.px0, b.py1 > b.py0);
    // −1 (negative: fails) for a candidate beyond the box.
    let (off_x, off_y) = (wide as i64 - 1, tall as i64 - 1);
    let mut sign = [0, off_x, off_y, off_x | off_y];
    for i in 0..3 {
        // Edge i runs from vertex a to vertex c; its function at the first
        // candidate is the cross product of their relative positions; one
        // pixel right adds −dy·SUB, one down dx·SUB (as in [`Edges::new`]).
        let (a, c) = ((i + 1) % 3, (i + 2) % 3);
        let (dx, dy) = (x[c] - x[a], y[c] - y[a]);
        // Top or left ⇔ dy < 0, or dy = 0 and dx > 0 ⇔ dy·2³² − dx < 0
        // (|dx| < 2³⁰ inside the guard band): bias 0, else −1.
        let top_left_key = (dy << 32) - dx;
        let f = x[a] * y[c] - y[a] * x[c] + !(top_left_key >> 63);
        let (sx, sy) = (-dy * SUB, dx * SUB);
        let step = [0, sx, sy, sx + sy];
        for (sg, st) in sign.iter_mut().zip(step) {
            *sg |= f + st;
        }
    }
    let (x0, y0) = (b.px0 as usize, b.py0 as usize);
    let (x1, y1) = (x0 + wide as usize, y0 + tall as usize);
    let idx = [
        y0 * width + x0,
        y0 * width + x1,
        y1 * width + x0,
        y1 * width + x1,
    ];
    // Coverage of pixel-sized triangles is unpredictable, so the writes are
    // `old & keep | value & !keep` with `keep` all ones outside, never a
    // branch. `black_box` hides that `keep` is 0 or !0: otherwise the
    // compiler turns this back into a select, and the select into a branch
    // around the load of `old` (callgrind's branch simulator: 10 000 more
    // mispredicted branches per render of obj_000001).
    let keep = core::hint::black_box(sign.map(|sg| (sg >> 63) as u32));
    let value = u32::from(value);
    let mut covered = 0u32;
    for (&i, &k) in idx.iter().zip(keep.iter()) {
        if let Some(m) = mask.get_mut(i) {
            *m = ((u32::from(*m) & k) | (value & !k)) as u8;
            covered += (k & 1) ^ 1;
        }
    }
    covered
}

/// [`fill`] for a fixed set of buffers: `DEPTH` resolves visibility (and
/// writes ids), `SHADE` writes colour.
fn fill_impl<const DEPTH: bool, const SHADE: bool>(
    target: &mut RenderTarget<'_>,
    t: &Setup,
    rgb: &[[f64; 3]; 3],
    writes: Writes,
) -> u32 {
    let s = &t.s;
    let (px0, px1, py0, py1) = (t.px0, t.px1, t.py0, t.py1);
    let edges = Edges::new(s, px0, py0);
    let mut row = edges.at_first;
    let (step_x, step_y) = (edges.step_x, edges.step_y);

    // Plane equations of 1/z and colour/z over the snapped triangle (only
    // when depth is resolved: a mask alone needs none).
    let mut iz_plane = PlaneEq::default();
    let mut rgb_planes = [PlaneEq::default(); 3];
    if DEPTH {
        let xf = |i: usize| s[i].x as f64 / SUB_F;
        let yf = |i: usize| s[i].y as f64 / SUB_F;
        let (e1x, e1y, e2x, e2y) = (xf(1) - xf(0), yf(1) - yf(0), xf(2) - xf(0), yf(2) - yf(0));
        let inv_d = SUB_F * SUB_F / t.area as f64;
        let (rx, ry) = (t.rx0 as f64 - xf(0), t.ry0 as f64 - yf(0));
        let plane = |a0: f64, a1: f64, a2: f64| {
            let (d1, d2) = (a1 - a0, a2 - a0);
            let dx = (d1 * e2y - d2 * e1y) * inv_d;
            let dy = (d2 * e1x - d1 * e2x) * inv_d;
            PlaneEq {
                at_ref: a0 + dx * rx + dy * ry,
                dx,
                dy,
            }
        };
        iz_plane = plane(s[0].iz as f64, s[1].iz as f64, s[2].iz as f64);
        if SHADE {
            let c_iz = |i: usize, c: usize| rgb[t.order[i]][c] * s[i].iz as f64;
            for (c, p) in rgb_planes.iter_mut().enumerate() {
                *p = plane(c_iz(0, c), c_iz(1, c), c_iz(2, c));
            }
        }
    }

    let width = target.width;
    let (x0, x1, rx0) = (px0 as usize, px1 as usize, t.rx0 as usize);
    let mut covered = 0u32;
    for py in py0..=py1 {
        let row_base = py as usize * width;
        let mut e = row;
        if !DEPTH {
            // Mask only: branch-free, since tiny triangles make the inside
            // test unpredictable.
            if let Some(m) = target
                .mask
                .as_deref_mut()
                .and_then(|m| m.get_mut(row_base + x0..row_base + x1 + 1))
            {
                if m.len() <= NARROW_PX {
                    // Most boxes are a few pixels wide: a scalar loop, with
                    // the writes of `fill_mask_small` (and/or masks kept
                    // from becoming a branch by `black_box`, which also
                    // keeps the compiler from vectorising a loop whose
                    // set-up costs more than these few pixels).
                    let value = u32::from(writes.mask_value);
                    for px in m.iter_mut() {
                        let keep = core::hint::black_box(((e[0] | e[1] | e[2]) >> 63) as u32);
                        covered += (keep & 1) ^ 1;
                        *px = ((u32::from(*px) & keep) | (value & !keep)) as u8;
                        e[0] += step_x[0];
                        e[1] += step_x[1];
                        e[2] += step_x[2];
                    }
                } else {
                    for px in m.iter_mut() {
                        let inside = (e[0] | e[1] | e[2]) >= 0;
                        covered += inside as u32;
                        *px = if inside { writes.mask_value } else { *px };
                        for i in 0..3 {
                            e[i] += step_x[i];
                        }
                    }
                }
            }
        } else {
            let dy = (py - t.ry0) as f64;
            let iz_row = (iz_plane.at_ref + iz_plane.dy * dy) as f32;
            let iz_dx = iz_plane.dx as f32;
            for px in x0..=x1 {
                if (e[0] | e[1] | e[2]) >= 0 {
                    covered += 1;
                    let idx = row_base + px;
                    if let Some(m) = target.mask.as_deref_mut().and_then(|m| m.get_mut(idx)) {
                        *m = writes.mask_value;
                    }
                    let dx_px = px - rx0;
                    let iz = iz_row + iz_dx * dx_px as f32;
                    write_visible::<SHADE>(target, idx, iz, dx_px, dy, &rgb_planes, writes);
                }
                for i in 0..3 {
                    e[i] += step_x[i];
                }
            }
        }
        for i in 0..3 {
            row[i] += step_y[i];
        }
    }
    covered
}

/// Depth test and the depth, id and colour writes of one covered pixel.
#[inline]
fn write_visible<const SHADE: bool>(
    target: &mut RenderTarget<'_>,
    idx: usize,
    iz: f32,
    dx_px: usize,
    dy_px: f64,
    rgb_planes: &[PlaneEq; 3],
    writes: Writes,
) {
    if iz <= 0.0 {
        return;
    }
    let z = 1.0 / iz;
    let Some(d) = target.depth.as_deref_mut().and_then(|d| d.get_mut(idx)) else {
        return;
    };
    // 0 marks an empty pixel (BOP depth convention); nearer wins, ties keep
    // what was drawn first.
    if !(*d <= 0.0 || z < *d) {
        return;
    }
    *d = z;
    if let Some(id) = target.ids.as_deref_mut().and_then(|b| b.get_mut(idx)) {
        *id = writes.object_id;
    }
    if SHADE {
        if let Some(px) = target
            .rgb
            .as_deref_mut()
            .and_then(|b| b.get_mut(3 * idx..3 * idx + 3))
        {
            let dx = dx_px as f64;
            for (c, p) in rgb_planes.iter().enumerate() {
                let c_iz = (p.at_ref + p.dy * dy_px + p.dx * dx) as f32;
                // Clamped, then + 0.5 and truncated: round to nearest.
                px[c] = ((c_iz * z).clamp(0.0, 255.0) + 0.5) as u8;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn snapping_rounds_to_the_nearest_grid_step() {
        assert_eq!(snap(0.0), 0);
        assert_eq!(snap(1.0) as i64, SUB);
        assert_eq!(snap(-1.0) as i64, -SUB);
        assert_eq!(snap(-0.4 / SUB_F), 0);
        assert_eq!(snap(-0.6 / SUB_F), -1);
        assert_eq!(snap(0.6 / SUB_F), 1);
        assert_eq!(snap(1e30), snap(GUARD_BAND_PX));
        assert_eq!(snap(GUARD_BAND_PX) as i64, (1i64 << 20) * SUB);
    }
}
