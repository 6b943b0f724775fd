//! A z-buffered triangle rasteriser into caller-provided buffers: coverage
//! mask, depth (camera z \[mm\]), shaded vertex colour and an object id, for a
//! full image or a crop window, with no heap use.
//!
//! Pipeline per triangle: object → camera frame (`ObjToCam`), optional
//! back- or front-face culling (by the projected triangle's winding; for
//! one the near plane or guard band cuts, by a 3D facing test), Lambert shading (plus an
//! optional Blinn–Phong highlight) at the vertices, clipping against the
//! near plane z = `near_mm` (and, for vertices projecting absurdly far,
//! against a guard band), projection with the window's [`Intrinsics`], then
//! scan conversion with exact integer edge functions, the top-left fill
//! rule, pixel-centre sampling (the centre of pixel (u, v) is at integer
//! (u, v), as in [`crate::camera`]) and perspective-correct interpolation of
//! depth and colour (see `raster`).
//!
//! A crop window is rendered by passing `k.crop(u0, v0, scale)`: with
//! `scale = 1` and integer `u0, v0` it shows exactly the pixels of the full
//! render shifted by (u0, v0).
//!
//! Buffers are row-major, `width × height` (colour: interleaved RGB,
//! `3 × width × height`). Nothing is cleared by [`render`]: call
//! [`RenderTarget::clear`] first, then render several meshes (the object
//! and its occluders) into the same target; the depth test (0 = empty, the
//! BOP convention) and the id buffer tell which mesh each pixel shows. The
//! mask marks every pixel a call covers, visible or not (the full
//! silhouette); the visible part of object `i` is where the id buffer is `i`.
//!
//! [`render_silhouette`] gives the mask of a mesh's front faces, the same
//! pixels as [`render`] with [`Culling::Back`], from the contour edges alone
//! (the contour alignment's renders).
//!
//! Known limitations: no far plane (depth is f32 and only meshes in front of
//! the near plane are drawn); one directional light; colours are 8-bit and
//! interpolated in sRGB values, not linear light; no anti-aliasing.

mod clip;
mod raster;
mod shade;
mod silhouette;

pub use raster::{VertexScratch, GUARD_BAND_PX, SUBPIXEL_BITS};
pub use shade::{Lighting, DEFAULT_AMBIENT, DEFAULT_DIFFUSE};
pub use silhouette::{
    face_neighbours, render_silhouette, HalfEdge, SilhouetteStats, SilhouetteTarget, NO_NEIGHBOUR,
};

use nalgebra::{Point3, Vector3};

use self::clip::{CamVertex, Plane, Poly};
use self::raster::{PixelBox, Screen, Writes, IN_GUARD, NEAR_OK};
use self::shade::Shader;
use crate::{GeomError, Intrinsics, ObjToCam};

/// Default near clipping plane \[mm\]: bop_toolkit's renderers use
/// `clip_near = 10` mm.
pub const NEAR_PLANE_MM: f64 = 10.0;

/// Default surface colour where a mesh has no vertex colours (light grey).
pub const DEFAULT_BASE_RGB: [u8; 3] = [200, 200, 200];

/// Largest window side \[px\]: keeps every pixel inside the guard band.
pub const MAX_WINDOW_PX: usize = 1 << 16;

/// A validated triangle mesh borrowed from the caller: vertex positions in
/// the object frame \[mm\], triangles as vertex index triples, and optional
/// per-vertex colours (8-bit RGB) and normals (object frame, any length).
#[derive(Debug, Clone, Copy)]
pub struct MeshRef<'a> {
    positions_mm: &'a [Point3<f64>],
    triangles: &'a [[u32; 3]],
    colors_rgb: Option<&'a [[u8; 3]]>,
    normals: Option<&'a [Vector3<f64>]>,
}

impl<'a> MeshRef<'a> {
    /// Checks and wraps a mesh: at least one vertex and one triangle, every
    /// index below the vertex count ([`GeomError::BadMesh`]) and finite
    /// positions ([`GeomError::NonFinite`]).
    pub fn new(
        positions_mm: &'a [Point3<f64>],
        triangles: &'a [[u32; 3]],
    ) -> Result<Self, GeomError> {
        if positions_mm.is_empty() || triangles.is_empty() {
            return Err(GeomError::BadMesh);
        }
        let n = positions_mm.len();
        if triangles.iter().flatten().any(|&i| i as usize >= n) {
            return Err(GeomError::BadMesh);
        }
        if !positions_mm
            .iter()
            .all(|p| p.x.is_finite() && p.y.is_finite() && p.z.is_finite())
        {
            return Err(GeomError::NonFinite);
        }
        Ok(Self {
            positions_mm,
            triangles,
            colors_rgb: None,
            normals: None,
        })
    }

    /// Number of vertices (the least length of a vertex scratch buffer, see
    /// [`RenderTarget::with_vertex_scratch`]).
    pub fn vertex_count(&self) -> usize {
        self.positions_mm.len()
    }

    /// Adds per-vertex colours (one per vertex, else
    /// [`GeomError::LengthMismatch`]).
    pub fn with_colors(mut self, colors_rgb: &'a [[u8; 3]]) -> Result<Self, GeomError> {
        if colors_rgb.len() != self.positions_mm.len() {
            return Err(GeomError::LengthMismatch {
                obj: self.positions_mm.len(),
                img: colors_rgb.len(),
            });
        }
        self.colors_rgb = Some(colors_rgb);
        Ok(self)
    }

    /// Adds per-vertex normals (object frame; one per vertex, else
    /// [`GeomError::LengthMismatch`]; finite, else [`GeomError::NonFinite`]).
    /// Without normals, each triangle is lit with its face normal.
    pub fn with_normals(mut self, normals: &'a [Vector3<f64>]) -> Result<Self, GeomError> {
        if normals.len() != self.positions_mm.len() {
            return Err(GeomError::LengthMismatch {
                obj: self.positions_mm.len(),
                img: normals.len(),
            });
        }
        if !normals.iter().all(|v| v.iter().all(|c| c.is_finite())) {
            return Err(GeomError::NonFinite);
        }
        self.normals = Some(normals);
        Ok(self)
    }

    /// The vertex positions \[mm\].
    pub fn positions_mm(&self) -> &'a [Point3<f64>] {
        self.positions_mm
    }

    /// The triangles.
    pub fn triangles(&self) -> &'a [[u32; 3]] {
        self.triangles
    }
}

/// Which triangles are skipped, by the side they show to the camera. A
/// triangle `(a, b, c)` faces the camera when it is counter-clockwise seen
/// from the camera (outward normal `(b − a) × (c − a)`, the PLY/OpenGL rule).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum Culling {
    /// Draw both sides (default: scanned meshes are not always consistently
    /// oriented, and a mask must not have holes).
    #[default]
    None,
    /// Skip triangles that face away from the camera.
    Back,
    /// Skip triangles that face the camera.
    Front,
}

/// How to render: culling, near plane, lighting, the colour of uncoloured
/// meshes, and the values written to the mask and id buffers.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct RenderConfig {
    /// Face culling (default [`Culling::None`]).
    pub culling: Culling,
    /// Near clipping plane, camera z \[mm\] (default [`NEAR_PLANE_MM`]).
    pub near_mm: f64,
    /// Lighting for the colour buffer (default [`Lighting::default`]).
    pub lighting: Lighting,
    /// Surface colour of a mesh without vertex colours
    /// (default [`DEFAULT_BASE_RGB`]).
    pub base_rgb: [u8; 3],
    /// Value written to covered mask pixels (default 1).
    pub mask_value: u8,
    /// Value written to the id buffer where this mesh is visible (default 1).
    pub object_id: u16,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            culling: Culling::None,
            near_mm: NEAR_PLANE_MM,
            lighting: Lighting::default(),
            base_rgb: DEFAULT_BASE_RGB,
            mask_value: 1,
            object_id: 1,
        }
    }
}

impl RenderConfig {
    /// Sets the face culling.
    #[must_use]
    pub fn culling(mut self, culling: Culling) -> Self {
        self.culling = culling;
        self
    }

    /// Sets the near plane \[mm\] (finite, > 0).
    #[must_use]
    pub fn near_mm(mut self, near_mm: f64) -> Self {
        self.near_mm = near_mm;
        self
    }

    /// Sets the lighting.
    #[must_use]
    pub fn lighting(mut self, lighting: Lighting) -> Self {
        self.lighting = lighting;
        self
    }

    /// Sets the colour of meshes without vertex colours.
    #[must_use]
    pub fn base_rgb(mut self, base_rgb: [u8; 3]) -> Self {
        self.base_rgb = base_rgb;
        self
    }

    /// Sets the value written to covered mask pixels.
    #[must_use]
    pub fn mask_value(mut self, mask_value: u8) -> Self {
        self.mask_value = mask_value;
        self
    }

    /// Sets the id written where this mesh is visible.
    #[must_use]
    pub fn object_id(mut self, object_id: u16) -> Self {
        self.object_id = object_id;
        self
    }
}

/// The caller's output buffers for one `width × height` window, each
/// optional. Colour and ids need the depth buffer (visibility is resolved
/// by depth).
#[derive(Debug)]
pub struct RenderTarget<'a> {
    width: usize,
    height: usize,
    mask: Option<&'a mut [u8]>,
    depth: Option<&'a mut [f32]>,
    rgb: Option<&'a mut [u8]>,
    ids: Option<&'a mut [u16]>,
    vertex_scratch: Option<&'a mut [VertexScratch]>,
    /// Pixels outside `x0..x1 × y0..y1` are left alone.
    scissor: Option<[usize; 4]>,
}

impl<'a> RenderTarget<'a> {
    /// A target of `width × height` pixels with no buffers yet.
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            mask: None,
            depth: None,
            rgb: None,
            ids: None,
            vertex_scratch: None,
            scissor: None,
        }
    }

    /// Adds the coverage mask (`width × height`).
    #[must_use]
    pub fn with_mask(mut self, mask: &'a mut [u8]) -> Self {
        self.mask = Some(mask);
        self
    }

    /// Adds the depth buffer (`width × height`, camera z \[mm\], 0 = empty).
    #[must_use]
    pub fn with_depth(mut self, depth_mm: &'a mut [f32]) -> Self {
        self.depth = Some(depth_mm);
        self
    }

    /// Adds the colour buffer (`3 × width × height`, interleaved RGB).
    #[must_use]
    pub fn with_rgb(mut self, rgb: &'a mut [u8]) -> Self {
        self.rgb = Some(rgb);
        self
    }

    /// Adds the object-id buffer (`width × height`).
    #[must_use]
    pub fn with_ids(mut self, ids: &'a mut [u16]) -> Self {
        self.ids = Some(ids);
        self
    }

    /// Adds a scratch buffer of at least one entry per mesh vertex (else
    /// [`GeomError::BufferTooSmall`] at render time). With it each vertex is
    /// transformed and projected once, instead of once per triangle that
    /// uses it (about six times in a closed mesh). The output is the same.
    #[must_use]
    pub fn with_vertex_scratch(mut self, scratch: &'a mut [VertexScratch]) -> Self {
        self.vertex_scratch = Some(scratch);
        self
    }

    /// Renders only into the pixels of columns `x0..x0 + w` and rows
    /// `y0..y0 + h` (clamped to the window); every other pixel is left as
    /// it was. Those pixels get exactly the values a render without the
    /// scissor gives them.
    #[must_use]
    pub fn with_scissor(mut self, x0: usize, y0: usize, w: usize, h: usize) -> Self {
        self.scissor = Some([x0, y0, x0.saturating_add(w), y0.saturating_add(h)]);
        self
    }

    /// The pixels this target lets a render write.
    pub(crate) fn clip(&self) -> raster::Clip {
        let (w, h) = (self.width as i64, self.height as i64);
        let [x0, y0, x1, y1] = self
            .scissor
            .map_or([0, 0, w, h], |s| s.map(|v| v.min(i64::MAX as usize) as i64));
        raster::Clip {
            x0: x0.min(w),
            x1: x1.min(w),
            y0: y0.min(h),
            y1: y1.min(h),
        }
    }

    /// Window width \[px\].
    pub fn width(&self) -> usize {
        self.width
    }

    /// Window height \[px\].
    pub fn height(&self) -> usize {
        self.height
    }

    /// Resets every buffer: mask 0, depth 0 (empty), ids 0, colour
    /// `background_rgb`.
    pub fn clear(&mut self, background_rgb: [u8; 3]) {
        if let Some(m) = self.mask.as_deref_mut() {
            m.fill(0);
        }
        if let Some(d) = self.depth.as_deref_mut() {
            d.fill(0.0);
        }
        if let Some(ids) = self.ids.as_deref_mut() {
            ids.fill(0);
        }
        if let Some(rgb) = self.rgb.as_deref_mut() {
            for px in rgb.chunks_exact_mut(3) {
                px.copy_from_slice(&background_rgb);
            }
        }
    }

    /// Checks the sizes: `width, height` in 1..=[`MAX_WINDOW_PX`]
    /// ([`GeomError::OutOfRange`]), every buffer at least its size and a
    /// depth buffer when colour or ids are asked for
    /// ([`GeomError::BufferTooSmall`]; only the first `width × height`
    /// elements are used).
    pub fn validate(&self) -> Result<(), GeomError> {
        let (w, h) = (self.width, self.height);
        if !(1..=MAX_WINDOW_PX).contains(&w) || !(1..=MAX_WINDOW_PX).contains(&h) {
            return Err(GeomError::OutOfRange);
        }
        let n = w * h;
        let check = |got: Option<usize>, needed: usize| match got {
            Some(got) if got < needed => Err(GeomError::BufferTooSmall { needed, got }),
            _ => Ok(()),
        };
        check(self.mask.as_deref().map(<[u8]>::len), n)?;
        check(self.depth.as_deref().map(<[f32]>::len), n)?;
        check(self.rgb.as_deref().map(<[u8]>::len), 3 * n)?;
        check(self.ids.as_deref().map(<[u16]>::len), n)?;
        if (self.rgb.is_some() || self.ids.is_some()) && self.depth.is_none() {
            return Err(GeomError::BufferTooSmall { needed: n, got: 0 });
        }
        Ok(())
    }
}

/// Counts from one [`render`] call.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub struct RenderStats {
    /// Triangles skipped by culling.
    pub culled: u32,
    /// Triangles entirely behind the near plane.
    pub behind_near: u32,
    /// Triangles cut by the near plane or the guard band.
    pub clipped: u32,
    /// Triangles (or pieces of clipped ones) whose pixel box held a pixel
    /// centre and were scanned.
    pub scanned: u32,
    /// Pixels covered, summed over triangles (each pixel at most once per
    /// triangle; shared edges are not counted twice).
    pub pixels_covered: u32,
}

/// Renders `mesh` at `pose` seen through `k` (the intrinsics of the
/// window: use [`Intrinsics::crop`] for a crop) into `target`.
///
/// Errors: [`GeomError::BadIntrinsics`]; [`GeomError::NonFinite`] for a
/// non-finite pose or lighting; [`GeomError::OutOfRange`] for a bad near
/// plane or window size; [`GeomError::BufferTooSmall`] (see
/// [`RenderTarget::validate`], and a vertex scratch shorter than the mesh's
/// vertices). On error nothing is written.
///
/// # Example
/// ```
/// # use bb8_core::{render, Intrinsics, MeshRef, ObjToCam, RenderConfig, RenderTarget};
/// # use nalgebra::{Point3, Rotation3, Vector3};
/// // A 20 mm square facing the camera, 200 mm away.
/// let p = [[-10.0, -10.0, 0.0], [10.0, -10.0, 0.0], [10.0, 10.0, 0.0], [-10.0, 10.0, 0.0]]
///     .map(Point3::from);
/// let tris = [[0, 1, 2], [0, 2, 3]];
/// let mesh = MeshRef::new(&p, &tris).unwrap();
/// let pose = ObjToCam::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 200.0));
/// let k = Intrinsics::new(100.0, 100.0, 16.0, 16.0).unwrap();
/// let (mut mask, mut depth) = ([0u8; 32 * 32], [0f32; 32 * 32]);
/// let mut target = RenderTarget::new(32, 32).with_mask(&mut mask).with_depth(&mut depth);
/// render(&mesh, &pose, &k, &mut target, &RenderConfig::default()).unwrap();
/// // Projected half-size 100 · 10 / 200 = 5 px: centres 11..=20 on each axis
/// // (the right and bottom edges at 21 are excluded by the fill rule).
/// assert_eq!(mask.iter().filter(|&&m| m == 1).count(), 100);
/// assert!((depth[16 * 32 + 16] - 200.0).abs() < 1e-3);
/// ```
pub fn render(
    mesh: &MeshRef<'_>,
    pose: &ObjToCam,
    k: &Intrinsics,
    target: &mut RenderTarget<'_>,
    cfg: &RenderConfig,
) -> Result<RenderStats, GeomError> {
    let frame = Frame::new(mesh, pose, k, cfg)?;
    target.validate()?;
    if let Some(scratch) = target.vertex_scratch.as_deref() {
        if scratch.len() < mesh.positions_mm.len() {
            return Err(GeomError::BufferTooSmall {
                needed: mesh.positions_mm.len(),
                got: scratch.len(),
            });
        }
    }
    Ok(if target.rgb.is_some() {
        frame.run::<true>(target)
    } else {
        frame.run::<false>(target)
    })
}

/// Everything fixed during one render call.
struct Frame<'m, 'c> {
    mesh: &'m MeshRef<'m>,
    r: nalgebra::Matrix3<f64>,
    t: Vector3<f64>,
    k: &'c Intrinsics,
    cfg: &'c RenderConfig,
    shader: Shader,
    writes: Writes,
}

impl<'m, 'c> Frame<'m, 'c> {
    /// The render of `mesh` at `pose` through `k` with `cfg`, checked:
    /// [`GeomError::BadIntrinsics`], [`GeomError::NonFinite`] for a
    /// non-finite pose or lighting, [`GeomError::OutOfRange`] for a bad near
    /// plane.
    fn new(
        mesh: &'m MeshRef<'m>,
        pose: &ObjToCam,
        k: &'c Intrinsics,
        cfg: &'c RenderConfig,
    ) -> Result<Self, GeomError> {
        k.validate()?;
        let r = pose.cam_r_obj.matrix();
        let t = pose.cam_t_obj;
        if !(r.iter().all(|v| v.is_finite()) && t.iter().all(|v| v.is_finite())) {
            return Err(GeomError::NonFinite);
        }
        if !cfg.lighting.is_valid() {
            return Err(GeomError::NonFinite);
        }
        if !(cfg.near_mm.is_finite() && cfg.near_mm > 0.0) {
            return Err(GeomError::OutOfRange);
        }
        Ok(Self {
            mesh,
            r: *r,
            t,
            k,
            cfg,
            shader: Shader::new(&cfg.lighting),
            writes: Writes {
                mask_value: cfg.mask_value,
                object_id: cfg.object_id,
            },
        })
    }
}

impl Frame<'_, '_> {
    /// Both stages; `SHADE`: the target has a colour buffer.
    fn run<const SHADE: bool>(&self, target: &mut RenderTarget<'_>) -> RenderStats {
        let mesh = self.mesh;
        // The scratch is moved out while the triangles borrow the target.
        match target.vertex_scratch.take() {
            Some(scratch) => {
                for (i, (out, p)) in scratch.iter_mut().zip(mesh.positions_mm).enumerate() {
                    *out = self.vertex::<SHADE>(i, p);
                }
                let stats = self.triangles::<SHADE>(target, |i| scratch.get(i).copied());
                target.vertex_scratch = Some(scratch);
                stats
            }
            None => self.triangles::<SHADE>(target, |i| {
                mesh.positions_mm.get(i).map(|p| self.vertex::<SHADE>(i, p))
            }),
        }
    }

    #[inline]
    fn to_cam(&self, p: &Point3<f64>) -> Vector3<f64> {
        self.r * p.coords + self.t
    }

    /// The vertex stage of vertex `i` at `p`: camera transform, near test,
    /// projection, and shading when the mesh has vertex normals.
    #[inline(always)]
    fn vertex<const SHADE: bool>(&self, i: usize, p: &Point3<f64>) -> VertexScratch {
        let c = self.to_cam(p);
        if c.z < self.cfg.near_mm {
            return VertexScratch::default();
        }
        let (s, inside) = raster::project(self.k, &[c.x, c.y, c.z]);
        let mut rgb = [0.0; 3];
        if let (true, Some(n)) = (SHADE, self.mesh.normals.and_then(|ns| ns.get(i))) {
            rgb = self.shade_vertex(i, &(self.r * n), &c);
        }
        VertexScratch {
            s,
            flags: NEAR_OK | if inside { IN_GUARD } else { 0 },
            rgb,
        }
    }

    /// Shaded colour of vertex `i` with camera-frame normal `n_cam` at
    /// `c`, kept in f32 (as in the vertex scratch) so that every path
    /// gives the same pixels.
    #[inline]
    fn shade_vertex(&self, i: usize, n_cam: &Vector3<f64>, c: &Vector3<f64>) -> [f32; 3] {
        let base = self
            .mesh
            .colors_rgb
            .and_then(|cs| cs.get(i).copied())
            .unwrap_or(self.cfg.base_rgb);
        self.shader.shade(base, n_cam, c).map(|v| v as f32)
    }

    /// Shaded colours of a triangle's vertices (camera positions `c`): the
    /// vertex normals, or the face normal for a mesh without normals.
    fn shade_tri<const SHADE: bool>(&self, tri: &[u32; 3], c: &[Vector3<f64>; 3]) -> [[f64; 3]; 3] {
        let mut rgb = [[0.0; 3]; 3];
        if !SHADE {
            return rgb;
        }
        let face_n = (c[1] - c[0]).cross(&(c[2] - c[0]));
        for (k_v, out) in rgb.iter_mut().enumerate() {
            let idx = tri[k_v] as usize;
            let n_cam = match self.mesh.normals.and_then(|ns| ns.get(idx)) {
                Some(n) => self.r * n,
                None => face_n,
            };
            *out = self.shade_vertex(idx, &n_cam, &c[k_v]).map(f64::from);
        }
        rgb
    }

    /// The triangle stage, with vertex `i`'s stage result from `vert`.
    fn triangles<const SHADE: bool>(
        &self,
        target: &mut RenderTarget<'_>,
        vert: impl Fn(usize) -> Option<VertexScratch>,
    ) -> RenderStats {
        // Only a mask to write (no depth, so no shading or interpolation):
        // a loop of its own, smaller, so that it keeps its values in
        // registers.
        if !SHADE && target.depth.is_none() {
            self.triangles_impl::<false, true>(target, vert)
        } else {
            self.triangles_impl::<SHADE, false>(target, vert)
        }
    }

    /// [`Self::triangles`]; `MASK_ONLY`: the target has no depth buffer.
    fn triangles_impl<const SHADE: bool, const MASK_ONLY: bool>(
        &self,
        target: &mut RenderTarget<'_>,
        vert: impl Fn(usize) -> Option<VertexScratch>,
    ) -> RenderStats {
        let mut stats = RenderStats::default();
        let clip = target.clip();
        let positions = self.mesh.positions_mm;
        for tri in self.mesh.triangles {
            let (Some(a), Some(b), Some(c)) = (
                vert(tri[0] as usize),
                vert(tri[1] as usize),
                vert(tri[2] as usize),
            ) else {
                continue;
            };
            if (a.flags | b.flags | c.flags) & NEAR_OK == 0 {
                stats.behind_near += 1;
                continue;
            }
            let all = a.flags & b.flags & c.flags;
            if all & (NEAR_OK | IN_GUARD) == NEAR_OK | IN_GUARD {
                // The common case: all three vertices projected. Reject
                // triangles that cover no pixel centre before any shading.
                let s = [a.s, b.s, c.s];
                let area = raster::signed_area(&s);
                if area == 0 {
                    continue;
                }
                // Facing the camera ⇔ counter-clockwise on screen (area < 0).
                let skip = match self.cfg.culling {
                    Culling::None => false,
                    Culling::Back => area > 0,
                    Culling::Front => area < 0,
                };
                if skip {
                    stats.culled += 1;
                    continue;
                }
                if MASK_ONLY {
                    // Most triangles of a detailed mesh in a small window
                    // cover at most 2 × 2 pixel centres: tested in place.
                    let Some(b) = PixelBox::new(&s, &clip) else {
                        continue;
                    };
                    stats.scanned += 1;
                    stats.pixels_covered += if b.is_small() {
                        raster::fill_mask_small(target, &s, area, &b, self.writes.mask_value)
                    } else {
                        let mut s = s;
                        let setup = raster::setup_in(&mut s, area, &b);
                        raster::fill(target, &setup, &[[0.0; 3]; 3], self.writes)
                    };
                    continue;
                }
                if let Some(setup) = raster::setup(s, area, &clip) {
                    let rgb = if SHADE && self.mesh.normals.is_some() {
                        // Shaded in the vertex stage.
                        [a.rgb, b.rgb, c.rgb].map(|v| v.map(f64::from))
                    } else if SHADE {
                        let cam = tri.map(|i| positions.get(i as usize).map(|p| self.to_cam(p)));
                        let [Some(c0), Some(c1), Some(c2)] = cam else {
                            continue;
                        };
                        self.shade_tri::<SHADE>(tri, &[c0, c1, c2])
                    } else {
                        [[0.0; 3]; 3]
                    };
                    stats.scanned += 1;
                    stats.pixels_covered += raster::fill(target, &setup, &rgb, self.writes);
                }
                continue;
            }
            self.clipped_triangle::<SHADE>(target, tri, all & NEAR_OK != 0, &mut stats);
        }
        stats
    }

    /// A triangle cut by the near plane or reaching past the guard band:
    /// clipped in the camera frame, then the convex remainder as a fan.
    fn clipped_triangle<const SHADE: bool>(
        &self,
        target: &mut RenderTarget<'_>,
        tri: &[u32; 3],
        all_near_ok: bool,
        stats: &mut RenderStats,
    ) {
        let positions = self.mesh.positions_mm;
        let cam = tri.map(|i| positions.get(i as usize).map(|p| self.to_cam(p)));
        let [Some(c0), Some(c1), Some(c2)] = cam else {
            return;
        };
        let c = [c0, c1, c2];
        if self.cfg.culling != Culling::None {
            // Faces the camera when its normal points back at the eye.
            let facing = (c[1] - c[0]).cross(&(c[2] - c[0])).dot(&c[0]) < 0.0;
            if facing == (self.cfg.culling == Culling::Front) {
                stats.culled += 1;
                return;
            }
        }
        stats.clipped += 1;
        let rgb = self.shade_tri::<SHADE>(tri, &c);
        let v: [CamVertex; 3] = core::array::from_fn(|i| CamVertex {
            p: [c[i].x, c[i].y, c[i].z],
            rgb: rgb[i],
        });
        let mut poly = Poly::triangle(v[0], v[1], v[2]);
        if !all_near_ok {
            let near = Plane {
                a: [0.0, 0.0, 1.0],
                offset: -self.cfg.near_mm,
            };
            poly = clip::clip(&poly, &near);
        }
        if !poly
            .vertices()
            .iter()
            .all(|vi| raster::project(self.k, &vi.p).1)
        {
            for plane in guard_planes(self.k) {
                poly = clip::clip(&poly, &plane);
            }
        }
        let verts = poly.vertices();
        if verts.len() < 3 || !verts.iter().all(|vi| vi.p.iter().all(|c| c.is_finite())) {
            return;
        }
        for j in 1..verts.len() - 1 {
            let fan = [&verts[0], &verts[j], &verts[j + 1]];
            let screen: [Screen; 3] = fan.map(|vi| raster::project(self.k, &vi.p).0);
            let area = raster::signed_area(&screen);
            if area == 0 {
                continue;
            }
            if let Some(setup) = raster::setup(screen, area, &target.clip()) {
                let rgb = fan.map(|vi| vi.rgb);
                stats.scanned += 1;
                stats.pixels_covered += raster::fill(target, &setup, &rgb, self.writes);
            }
        }
    }
}

/// The four planes bounding the guard band, camera frame (kept side ≥ 0):
/// `u ≤ G ⇔ (G − cx)·z − fx·x ≥ 0`, and likewise for −G and v.
fn guard_planes(k: &Intrinsics) -> [Plane; 4] {
    let g = GUARD_BAND_PX;
    [
        Plane {
            a: [-k.fx, 0.0, g - k.cx],
            offset: 0.0,
        },
        Plane {
            a: [k.fx, 0.0, g + k.cx],
            offset: 0.0,
        },
        Plane {
            a: [0.0, -k.fy, g - k.cy],
            offset: 0.0,
        },
        Plane {
            a: [0.0, k.fy, g + k.cy],
            offset: 0.0,
        },
    ]
}

#[cfg(test)]
mod tests;
