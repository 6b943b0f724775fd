//! Silhouette masks from the contour alone: the pixels [`render`] marks for
//! a mesh's front faces, found by rasterising only the edges where a front
//! face meets a back face or the mesh's border.
//!
//! [`render`] with [`Culling::Back`] and a mask alone marks every pixel
//! centre that a front face covers (the top-left rule decides centres on
//! edges). With that rule a triangle covers, in each pixel row whose centre
//! lies in its `[top, bottom)` range of heights, exactly the centres from
//! its left edge (inclusive) to its right edge (exclusive). So the number of
//! front faces covering a centre is a sum over their edges: each edge adds
//! ±1 (+1 for a left edge, −1 for a right one) at the first centre at or
//! right of where it crosses the row, for the rows whose centre height is in
//! its own `[top, bottom)`, and the row is summed left to right. An edge
//! that two front faces share, run once each way, adds the same crossings
//! with both signs, so it can be left out: what remains are the contour
//! edges, a few hundred of a few thousand triangles' edges in a typical
//! window. The mask is the set of centres with a positive sum, to the bit
//! what [`render`] gives, for any mesh: closed or open, with split vertices
//! or not, consistently wound or not (pairing edges only saves work; an
//! edge without a partner is rasterised by each face that has it).
//!
//! The pairs come from [`face_neighbours`], once per mesh.

use super::raster::{signed_area_xy, SUB};
use super::{render, Culling, Frame, MeshRef, RenderConfig, RenderTarget, MAX_WINDOW_PX};
use super::{IN_GUARD, NEAR_OK};
use crate::{GeomError, Intrinsics, ObjToCam};

/// "No face across this edge" in a [`face_neighbours`] table: the mesh's
/// border, or an edge that more than two faces have, or two faces that run
/// it the same way.
pub const NO_NEIGHBOUR: u32 = u32::MAX;

/// One face's edge: the scratch of [`face_neighbours`] (three per face).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HalfEdge {
    face: u32,
    slot: u8,
}

/// The positions' bit patterns, the order in which edges are sorted (equal
/// positions weld; `-0.0` and `0.0` do not, which only costs pairs).
fn position_key(mesh: &MeshRef<'_>, vertex: u32) -> [u64; 3] {
    let p = &mesh.positions_mm[vertex as usize];
    [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()]
}

/// A half-edge's end points' keys, lower first, and whether the face runs
/// it from the lower to the higher.
fn edge_key(mesh: &MeshRef<'_>, h: &HalfEdge) -> ([u64; 3], [u64; 3], bool) {
    let tri = &mesh.triangles[h.face as usize];
    let slot = usize::from(h.slot);
    let (a, b) = (
        position_key(mesh, tri[slot]),
        position_key(mesh, tri[(slot + 1) % 3]),
    );
    if a <= b {
        (a, b, true)
    } else {
        (b, a, false)
    }
}

/// Fills `neighbours[f][k]` with the face across edge `k` of face `f` (the
/// edge from its vertex `k` to vertex `(k + 1) % 3`): the one other face
/// that has that edge, run the other way, with end points compared by
/// position (so that vertices split for colour seams weld), else
/// [`NO_NEIGHBOUR`]. `half_edges` is scratch of at least three entries per
/// face, `neighbours` at least one per face ([`GeomError::BufferTooSmall`]);
/// only their first entries are used. Costs a sort of the half-edges: do
/// it once per mesh.
pub fn face_neighbours(
    mesh: &MeshRef<'_>,
    half_edges: &mut [HalfEdge],
    neighbours: &mut [[u32; 3]],
) -> Result<(), GeomError> {
    let faces = mesh.triangles.len();
    if faces >= NO_NEIGHBOUR as usize {
        return Err(GeomError::OutOfRange);
    }
    let too_small = |needed: usize, got: usize| GeomError::BufferTooSmall { needed, got };
    if half_edges.len() < 3 * faces {
        return Err(too_small(3 * faces, half_edges.len()));
    }
    if neighbours.len() < faces {
        return Err(too_small(faces, neighbours.len()));
    }
    let (half_edges, neighbours) = (&mut half_edges[..3 * faces], &mut neighbours[..faces]);
    for (i, h) in half_edges.iter_mut().enumerate() {
        // Below 3 · 2³² / 3: fits.
        *h = HalfEdge {
            face: (i / 3) as u32,
            slot: (i % 3) as u8,
        };
    }
    half_edges.sort_unstable_by(|a, b| {
        let (ka, kb) = (edge_key(mesh, a), edge_key(mesh, b));
        (ka.0, ka.1).cmp(&(kb.0, kb.1))
    });
    neighbours.fill([NO_NEIGHBOUR; 3]);
    let mut start = 0;
    while start < half_edges.len() {
        let key = edge_key(mesh, &half_edges[start]);
        let mut end = start + 1;
        while end < half_edges.len() {
            let k = edge_key(mesh, &half_edges[end]);
            if (k.0, k.1) != (key.0, key.1) {
                break;
            }
            end += 1;
        }
        if let [a, b] = half_edges[start..end] {
            let forward_b = edge_key(mesh, &b).2;
            // A zero-length edge, two faces running it the same way, or a
            // face paired with itself: no pair.
            if key.0 != key.1 && key.2 != forward_b && a.face != b.face {
                neighbours[a.face as usize][usize::from(a.slot)] = b.face;
                neighbours[b.face as usize][usize::from(b.slot)] = a.face;
            }
        }
        start = end;
    }
    Ok(())
}

/// The caller's buffers of one [`render_silhouette`] call for a
/// `width × height` window: the mask (every pixel written) and scratch.
#[derive(Debug)]
pub struct SilhouetteTarget<'a> {
    width: usize,
    height: usize,
    mask: &'a mut [u8],
    screen: &'a mut [[i32; 2]],
    front: &'a mut [bool],
    winding: &'a mut [i32],
}

impl<'a> SilhouetteTarget<'a> {
    /// Buffers for a `width × height` window: `mask` and `winding` of at
    /// least `width × height` entries, `screen` at least one per mesh
    /// vertex, `front` at least one per triangle (checked when rendering).
    pub fn new(
        width: usize,
        height: usize,
        mask: &'a mut [u8],
        screen: &'a mut [[i32; 2]],
        front: &'a mut [bool],
        winding: &'a mut [i32],
    ) -> Self {
        Self {
            width,
            height,
            mask,
            screen,
            front,
            winding,
        }
    }

    /// The sizes for `mesh`: [`GeomError::OutOfRange`] for a side outside
    /// 1..=[`MAX_WINDOW_PX`], [`GeomError::BufferTooSmall`] for a short
    /// buffer.
    fn validate(&self, mesh: &MeshRef<'_>) -> Result<(), GeomError> {
        let (w, h) = (self.width, self.height);
        if !(1..=MAX_WINDOW_PX).contains(&w) || !(1..=MAX_WINDOW_PX).contains(&h) {
            return Err(GeomError::OutOfRange);
        }
        let n = w * h;
        for (needed, got) in [
            (n, self.mask.len()),
            (n, self.winding.len()),
            (mesh.positions_mm.len(), self.screen.len()),
            (mesh.triangles.len(), self.front.len()),
        ] {
            if got < needed {
                return Err(GeomError::BufferTooSmall { needed, got });
            }
        }
        Ok(())
    }
}

/// What one [`render_silhouette`] call did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub struct SilhouetteStats {
    /// Triangles facing the camera.
    pub front_faces: u32,
    /// Edges rasterised (those not shared by two front faces).
    pub contour_edges: u32,
    /// Mask pixels set (saturating at `u32::MAX`).
    pub pixels: u32,
    /// True when a vertex lay behind the near plane or past the guard band,
    /// so that the mask came from [`render`] (which clips such triangles).
    pub through_render: bool,
}

/// The silhouette mask of `mesh`'s front faces at `pose` through `k` (the
/// window's intrinsics): every pixel of `target`'s mask is written,
/// `cfg.mask_value` where a front face covers the pixel centre and 0
/// elsewhere; the same pixels as `render` with [`Culling::Back`] into a
/// cleared mask (module docs). `neighbours` is `mesh`'s
/// [`face_neighbours`] table (one entry per triangle); a table of another
/// mesh with as many triangles gives a wrong mask. `cfg`'s near plane and
/// mask value are used; its culling is not (back faces are always culled).
///
/// Errors as [`render`]'s, and [`GeomError::BadMesh`] for a table of
/// another length or with a face index out of range. On error nothing is
/// written.
pub fn render_silhouette(
    mesh: &MeshRef<'_>,
    neighbours: &[[u32; 3]],
    pose: &ObjToCam,
    k: &Intrinsics,
    target: &mut SilhouetteTarget<'_>,
    cfg: &RenderConfig,
) -> Result<SilhouetteStats, GeomError> {
    let frame = Frame::new(mesh, pose, k, cfg)?;
    target.validate(mesh)?;
    let faces = mesh.triangles.len();
    // Every entry a face or NO_NEIGHBOUR ⇔ entry + 1 (wrapping) ≤ faces; as
    // a maximum, without early exit, so that it vectorises (it runs on
    // every call).
    let largest = neighbours
        .iter()
        .flatten()
        .fold(0, |m: u32, &f| m.max(f.wrapping_add(1)));
    if neighbours.len() != faces || largest as usize > faces {
        return Err(GeomError::BadMesh);
    }
    let (w, h) = (target.width, target.height);
    let n = w * h;
    let mask = &mut target.mask[..n];
    let screen = &mut target.screen[..mesh.positions_mm.len()];
    let mut projected = true;
    for (i, (out, p)) in screen.iter_mut().zip(mesh.positions_mm).enumerate() {
        let v = frame.vertex::<false>(i, p);
        projected &= v.flags == NEAR_OK | IN_GUARD;
        *out = v.s.xy();
    }
    if !projected {
        // Clipping in the camera frame is the general renderer's job.
        mask.fill(0);
        let mut t = RenderTarget::new(w, h).with_mask(mask);
        render(mesh, pose, k, &mut t, &cfg.culling(Culling::Back))?;
        let pixels = u32::try_from(mask.iter().filter(|&&m| m != 0).count()).unwrap_or(u32::MAX);
        return Ok(SilhouetteStats {
            pixels,
            through_render: true,
            ..SilhouetteStats::default()
        });
    }
    let screen = &*screen;
    let front = &mut target.front[..faces];
    let mut stats = SilhouetteStats::default();
    for (f, tri) in front.iter_mut().zip(mesh.triangles) {
        let [a, b, c] = tri.map(|i| screen[i as usize]);
        // Facing the camera ⇔ counter-clockwise on screen (as in `render`).
        *f = signed_area_xy(a, b, c) < 0;
        stats.front_faces += u32::from(*f);
    }
    let front = &*front;
    let winding = &mut target.winding[..n];
    winding.fill(0);
    let mut rows = Rows {
        first: h,
        last: 0,
        height: h,
        width: w,
    };
    for ((tri, across), _) in mesh
        .triangles
        .iter()
        .zip(neighbours)
        .zip(front)
        .filter(|(_, &f)| f)
    {
        for slot in 0..3 {
            let other = across[slot];
            if other != NO_NEIGHBOUR && front[other as usize] {
                continue;
            }
            let (p, q) = (
                screen[tri[slot] as usize],
                screen[tri[(slot + 1) % 3] as usize],
            );
            stats.contour_edges += 1;
            rows.add_edge(winding, p, q);
        }
    }
    let value = cfg.mask_value;
    for (y, (m_row, w_row)) in mask
        .chunks_exact_mut(w)
        .zip(winding.chunks_exact(w))
        .enumerate()
    {
        if y < rows.first || y > rows.last || value == 0 {
            m_row.fill(0);
            continue;
        }
        // Saturating: a 65536 × 65536 window has 2³² pixels.
        stats.pixels = stats.pixels.saturating_add(mask_row(m_row, w_row, value));
    }
    Ok(stats)
}

/// Pixels summed per block of [`mask_row`].
const SCAN_BLOCK: usize = 16;

/// Writes `value` where the running sum of `winding` (left to right) is
/// positive and 0 elsewhere; returns the pixels set. Blocks of
/// [`SCAN_BLOCK`] are summed in four shifted adds each, which vectorise,
/// rather than one pixel after another.
#[inline]
fn mask_row(mask: &mut [u8], winding: &[i32], value: u8) -> u32 {
    let mut carry = 0i32;
    let mut set = 0u32;
    let mut blocks_m = mask.chunks_exact_mut(SCAN_BLOCK);
    let mut blocks_w = winding.chunks_exact(SCAN_BLOCK);
    for (m, wb) in (&mut blocks_m).zip(&mut blocks_w) {
        let mut v = [0i32; SCAN_BLOCK];
        v.copy_from_slice(wb);
        let mut shift = 1;
        while shift < SCAN_BLOCK {
            let t = v;
            for i in shift..SCAN_BLOCK {
                v[i] = t[i] + t[i - shift];
            }
            shift *= 2;
        }
        for (out, &s) in m.iter_mut().zip(&v) {
            let inside = s + carry > 0;
            set += u32::from(inside);
            *out = if inside { value } else { 0 };
        }
        carry += v[SCAN_BLOCK - 1];
    }
    for (out, &d) in blocks_m
        .into_remainder()
        .iter_mut()
        .zip(blocks_w.remainder())
    {
        carry += d;
        let inside = carry > 0;
        set += u32::from(inside);
        *out = if inside { value } else { 0 };
    }
    set
}

/// The smallest integer ≥ `n / d` (`d` > 0).
#[inline]
fn ceil_div(n: i64, d: i64) -> i64 {
    -((-n).div_euclid(d))
}

/// The window's size and the rows the contour crossed so far.
struct Rows {
    first: usize,
    last: usize,
    height: usize,
    width: usize,
}

impl Rows {
    /// Adds a front face's edge from `p` to `q` (snapped, 1/SUB px) to
    /// `winding`: +1 when it runs down the screen (the left edge of the
    /// clockwise triangle the rasteriser scans), −1 up, at the first pixel
    /// centre at or right of its crossing of each row whose centre height
    /// is in `[top, bottom)`; nothing for a horizontal edge. A crossing left
    /// of the window counts at its first column, one right of it nowhere.
    #[inline]
    fn add_edge(&mut self, winding: &mut [i32], p: [i32; 2], q: [i32; 2]) {
        let (px, py, qx, qy) = (
            i64::from(p[0]),
            i64::from(p[1]),
            i64::from(q[0]),
            i64::from(q[1]),
        );
        let (sign, (x0, y0), (x1, y1)) = match py.cmp(&qy) {
            core::cmp::Ordering::Less => (1, (px, py), (qx, qy)),
            core::cmp::Ordering::Greater => (-1, (qx, qy), (px, py)),
            core::cmp::Ordering::Equal => return,
        };
        let first = ceil_div(y0, SUB).max(0);
        let last = (ceil_div(y1, SUB) - 1).min(self.height as i64 - 1);
        if first > last {
            return;
        }
        self.first = self.first.min(first as usize);
        self.last = self.last.max(last as usize);
        // Row centre y: the crossing is at x = (x0·d + (x1 − x0)(y − y0)) / d
        // (exact in i64: |x|, |y| < 2²⁹ inside the guard band), its first
        // centre at or right of it ⌈that / SUB⌉.
        let d = y1 - y0;
        let (ds, dx) = (d * SUB, x1 - x0);
        let w = self.width as i64;
        for row in first..=last {
            let col = ceil_div(x0 * d + dx * (row * SUB - y0), ds);
            if col < w {
                let at = row as usize * self.width + col.max(0) as usize;
                winding[at] += sign;
            }
        }
    }
}

#[cfg(test)]
mod tests;
