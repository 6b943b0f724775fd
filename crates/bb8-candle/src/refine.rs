//! The refinement stage (paper §3.4): render the object at the current pose
//! into the window W, let the refiner h see [W, rendering] (4 channels with a
//! binary mask, 6 with a colour rendering), move the 8 corner projections by
//! its output (Eq. 6) and solve EPnP again.
//!
//! Training (bb8-train's refiner batches) builds its inputs with
//! [`refiner_input_planes`] and its targets with [`corner_offsets`], and run
//! time uses [`render_planes`] and [`apply_offsets`], so both sides share one
//! definition of the input and of the offsets:
//! - the window is the pose net's (unmirrored: the refiner never sees a
//!   mirrored window), resampled from the image with the window rule;
//! - the rendering uses the window's own intrinsics ([`Window::intrinsics`]),
//!   bb8-core's rasterizer with [`RenderConfig::default`] (default light, no
//!   culling), the object mesh of the weights file and a black background;
//! - the mask channel is −1 outside and +1 inside the silhouette, the colour
//!   channels are normalised like the image (`bb8.input`);
//! - an offset is a difference of normalised window coordinates
//!   (SPEC "Corner outputs"): `normalise(target) − normalise(current)`.

use std::time::Instant;

use bb8_core::nalgebra::Point2;
use bb8_core::render::{render, RenderConfig, RenderTarget, VertexScratch};
use bb8_core::window::Window;
use bb8_core::{epnp_corners, project_points, Corners2, Corners3, EpnpConfig, GeomError};
use bb8_core::{Intrinsics, ObjToCam};
use candle_core::{Device, Module, Tensor};
use serde::{Deserialize, Serialize};

use crate::mesh::ObjectMesh;
use crate::nets::WindowNet;
use crate::pipeline::normalise;
use crate::preprocess::{rgb8_to_planes, window_to_planes};
use crate::weights::InputSpec;
use crate::{Error, Result};

/// Most refinement iterations one call may run (the paper reports 2).
pub const MAX_REFINE_ITERATIONS: usize = 8;

/// Background of the colour rendering: black, as `SceneGenerator::refiner`
/// renders its training samples.
pub const RENDER_BACKGROUND_RGB: [u8; 3] = [0, 0, 0];

/// Which rendering the refiner sees (paper Table 1: 'Mask Ref.', 'RGB Ref.').
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum RefineKind {
    /// A binary mask of the object (4 input channels), net `refiner_mask.<obj_id>`.
    #[default]
    Mask,
    /// A colour rendering (6 input channels), net `refiner_color.<obj_id>`.
    Color,
}

impl RefineKind {
    /// Input channels of the refiner: the RGB window plus the rendering.
    pub const fn in_channels(self) -> usize {
        match self {
            Self::Mask => 4,
            Self::Color => 6,
        }
    }

    /// The net key of object `obj_id`'s refiner of this kind.
    pub fn net_key(self, obj_id: u32) -> String {
        match self {
            Self::Mask => format!("refiner_mask.{obj_id}"),
            Self::Color => format!("refiner_color.{obj_id}"),
        }
    }
}

/// Wall time of one refinement iteration \[s\].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RefineTiming {
    /// Rendering the current pose and building the net input.
    pub render_s: f64,
    /// The refiner's forward pass.
    pub net_s: f64,
    /// Corner update (Eq. 6) and EPnP.
    pub update_s: f64,
}

impl RefineTiming {
    /// Sum of the parts \[s\].
    pub fn total_s(&self) -> f64 {
        self.render_s + self.net_s + self.update_s
    }
}

/// Reusable render buffers for an `s × s` window.
#[derive(Debug, Clone, Default)]
pub struct RenderScratch {
    mask: Vec<u8>,
    depth_mm: Vec<f32>,
    rgb: Vec<u8>,
    vertices: Vec<VertexScratch>,
}

/// Renders `mesh` at `pose` through the window intrinsics `k_win` into an
/// `s × s` window and appends the refiner's rendering planes to `out`: one
/// mask plane (−1 / +1) for [`RefineKind::Mask`], three normalised colour
/// planes for [`RefineKind::Color`].
#[allow(clippy::too_many_arguments)]
pub fn render_planes(
    mesh: &ObjectMesh,
    pose: &ObjToCam,
    k_win: &Intrinsics,
    size_px: usize,
    kind: RefineKind,
    spec: &InputSpec,
    scratch: &mut RenderScratch,
    out: &mut Vec<f32>,
) -> Result<()> {
    let n = size_px * size_px;
    let mesh_ref = mesh.mesh_ref()?;
    let sc = scratch;
    sc.depth_mm.resize(n, 0.0);
    sc.vertices
        .resize(mesh.positions_mm().len(), VertexScratch::default());
    match kind {
        RefineKind::Mask => {
            sc.mask.resize(n, 0);
            let mut t = RenderTarget::new(size_px, size_px)
                .with_mask(&mut sc.mask)
                .with_depth(&mut sc.depth_mm)
                .with_vertex_scratch(&mut sc.vertices);
            t.clear(RENDER_BACKGROUND_RGB);
            render(&mesh_ref, pose, k_win, &mut t, &RenderConfig::default())?;
            out.extend(sc.mask.iter().map(|&m| if m > 0 { 1.0f32 } else { -1.0 }));
        }
        RefineKind::Color => {
            sc.rgb.resize(3 * n, 0);
            let mut t = RenderTarget::new(size_px, size_px)
                .with_depth(&mut sc.depth_mm)
                .with_rgb(&mut sc.rgb)
                .with_vertex_scratch(&mut sc.vertices);
            t.clear(RENDER_BACKGROUND_RGB);
            render(&mesh_ref, pose, k_win, &mut t, &RenderConfig::default())?;
            out.extend(rgb8_to_planes(&sc.rgb, size_px, size_px, spec)?);
        }
    }
    Ok(())
}

/// The refiner's whole input, channel-major (`in_channels × s × s`): the
/// normalised window RGB (`window_rgb`, `s × s × 3`) then the rendering of
/// `pose` ([`render_planes`]).
pub fn refiner_input_planes(
    window_rgb: &[u8],
    mesh: &ObjectMesh,
    pose: &ObjToCam,
    k_win: &Intrinsics,
    size_px: usize,
    kind: RefineKind,
    spec: &InputSpec,
) -> Result<Vec<f32>> {
    let mut out = window_to_planes(window_rgb, size_px, spec)?;
    out.reserve((kind.in_channels() - 3) * size_px * size_px);
    render_planes(
        mesh,
        pose,
        k_win,
        size_px,
        kind,
        spec,
        &mut RenderScratch::default(),
        &mut out,
    )?;
    Ok(out)
}

/// The refiner's training target (Eq. 5): per corner, `normalise(target) −
/// normalise(current)` in window coordinates, u then v, 16 values.
pub fn corner_offsets(current_win: &Corners2, target_win: &Corners2, size_px: usize) -> [f32; 16] {
    let mut t = [0.0f32; 16];
    for (i, (c, g)) in current_win.iter().zip(target_win).enumerate() {
        t[2 * i] = normalise(g.x, size_px) - normalise(c.x, size_px);
        t[2 * i + 1] = normalise(g.y, size_px) - normalise(c.y, size_px);
    }
    t
}

/// Eq. 6: the corners `current_win` \[window px\] moved by the refiner's 16
/// normalised offsets (inverse of [`corner_offsets`]). Non-finite or missing
/// offsets are an error.
pub fn apply_offsets(current_win: &Corners2, offsets: &[f32], size_px: usize) -> Result<Corners2> {
    if offsets.len() != 16 || offsets.iter().any(|v| !v.is_finite()) {
        return Err(Error::input(format!(
            "the refiner gave {} values (16 finite ones needed)",
            offsets.len()
        )));
    }
    // A normalised unit is s / 2 window pixels (SPEC "Corner outputs").
    let half = size_px as f64 / 2.0;
    Ok(core::array::from_fn(|i| {
        let c = current_win[i];
        Point2::new(
            c.x + f64::from(offsets[2 * i]) * half,
            c.y + f64::from(offsets[2 * i + 1]) * half,
        )
    }))
}

/// A pose and the corners it was solved from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refined {
    /// The pose after the last applied update.
    pub pose: ObjToCam,
    /// The 8 corners \[image px\] the pose was solved from.
    pub corners_px: Corners2,
    /// Reprojection RMSE of those corners under the pose \[px\].
    pub reprojection_rmse_px: f64,
    /// Updates applied (an iteration whose corners no pose explains stops the loop).
    pub updates: usize,
    /// Iterations run, applied or not.
    pub iterations: usize,
    /// Per-iteration times; entries past `iterations` are zero.
    pub timings: [RefineTiming; MAX_REFINE_ITERATIONS],
}

/// What one object's refinement needs, borrowed from the loaded set.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RefineCtx<'a> {
    pub net: &'a WindowNet,
    pub mesh: &'a ObjectMesh,
    pub corners_obj: &'a Corners3,
    pub spec: &'a InputSpec,
    pub epnp: &'a EpnpConfig,
    pub kind: RefineKind,
}

impl RefineCtx<'_> {
    /// Runs `iterations` refinement steps from `start` on the unmirrored
    /// window pixels `window_rgb` of `window` (camera `k`).
    pub(crate) fn run(
        &self,
        window_rgb: &[u8],
        window: &Window,
        k: &Intrinsics,
        start: Refined,
        iterations: usize,
    ) -> Result<Refined> {
        if iterations > MAX_REFINE_ITERATIONS {
            return Err(Error::input(format!(
                "{iterations} refinement iterations asked; at most {MAX_REFINE_ITERATIONS}"
            )));
        }
        let s = window.size_px;
        let ch = self.kind.in_channels();
        let kw = window.intrinsics(k)?;
        let win_planes = window_to_planes(window_rgb, s, self.spec)?;
        let mut input = Vec::with_capacity(ch * s * s);
        let mut scratch = RenderScratch::default();
        let mut state = start;
        for it in 0..iterations {
            let t0 = Instant::now();
            self.input(&win_planes, &state.pose, &kw, s, &mut scratch, &mut input)?;
            let x = Tensor::from_slice(&input, (1, ch, s, s), &Device::Cpu)?;
            let t1 = Instant::now();
            let v = self.net.forward(&x)?.squeeze(0)?.to_vec1::<f32>()?;
            let t2 = Instant::now();
            state.iterations = it + 1;
            let applied = self.update(&mut state, &v, window, &kw, k)?;
            state.timings[it] = RefineTiming {
                render_s: (t1 - t0).as_secs_f64(),
                net_s: (t2 - t1).as_secs_f64(),
                update_s: t2.elapsed().as_secs_f64(),
            };
            if !applied {
                break;
            }
        }
        Ok(state)
    }

    /// The net input at `pose` into `out` (cleared first): the window planes
    /// `win_planes` (normalised, `3 × s × s`) then the rendering.
    pub(crate) fn input(
        &self,
        win_planes: &[f32],
        pose: &ObjToCam,
        kw: &Intrinsics,
        size_px: usize,
        scratch: &mut RenderScratch,
        out: &mut Vec<f32>,
    ) -> Result<()> {
        out.clear();
        out.extend_from_slice(win_planes);
        render_planes(
            self.mesh, pose, kw, size_px, self.kind, self.spec, scratch, out,
        )
    }

    /// Eq. 6 and EPnP; `false` when no pose in front of the camera explains
    /// the moved corners (the state is then left as it was).
    fn update(
        &self,
        state: &mut Refined,
        offsets: &[f32],
        window: &Window,
        kw: &Intrinsics,
        k: &Intrinsics,
    ) -> Result<bool> {
        // v̂: the projections of the current pose, in the window.
        let current = match project_points(self.corners_obj, &state.pose, kw) {
            Ok(c) => c,
            Err(GeomError::BehindCamera) => return Ok(false),
            Err(e) => return Err(e.into()),
        };
        let moved = apply_offsets(&current, offsets, window.size_px)?;
        let corners_px = window.corners_to_image(&moved);
        match epnp_corners(self.corners_obj, &corners_px, k, self.epnp) {
            Ok(sol) => {
                state.pose = sol.pose;
                state.corners_px = corners_px;
                state.reprojection_rmse_px = sol.reprojection_rmse_px;
                state.updates += 1;
                Ok(true)
            }
            Err(GeomError::BehindCamera | GeomError::Degenerate) => Ok(false),
            Err(e) => Err(e.into()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_and_their_application_are_inverse() {
        let s = 64;
        let a: Corners2 =
            core::array::from_fn(|i| Point2::new(3.0 + i as f64 * 7.1, 60.0 - i as f64 * 5.3));
        let b: Corners2 =
            core::array::from_fn(|i| Point2::new(a[i].x + 2.5, a[i].y - 1.25 * i as f64));
        let d = corner_offsets(&a, &b, s);
        // 2.5 window px at s = 64 is 2.5 · 2 / 64 normalised units.
        assert!((d[0] - 2.5 * 2.0 / 64.0).abs() < 1e-6);
        let back = apply_offsets(&a, &d, s).unwrap();
        for (p, q) in back.iter().zip(&b) {
            assert!((p - q).norm() < 1e-4, "{p} vs {q}");
        }
        assert!(apply_offsets(&a, &d[..15], s).is_err());
        let mut nan = d;
        nan[3] = f32::NAN;
        assert!(apply_offsets(&a, &nan, s).is_err());
    }

    #[test]
    fn kinds_name_their_nets_and_channels() {
        assert_eq!(RefineKind::Mask.net_key(5), "refiner_mask.5");
        assert_eq!(RefineKind::Color.net_key(5), "refiner_color.5");
        assert_eq!(RefineKind::Color.in_channels(), 6);
        assert_eq!(RefineKind::default(), RefineKind::Mask);
    }
}
