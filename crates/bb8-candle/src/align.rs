//! Contour alignment: a last, net-free step that moves a pose so that the
//! outline of its rendered silhouette lies on the image's edges (not in the
//! paper).
//!
//! The corner net sees the object through a 64-pixel window, so its pose is
//! only as precise as a few window pixels, which for an object 150 image
//! pixels wide is several image pixels and a few percent of depth. The
//! object's mesh (shipped in the weights file) says where its outline should
//! be. This step resamples the image around the pose's silhouette at a finer
//! scale ([`ALIGN_WINDOW_PX`]), takes the Sobel gradient of each colour
//! channel (or of the grey levels, [`AlignGradient`]) once, and runs a
//! pattern search over six small pose changes (image-plane shift
//! in u and v, depth, and rotation about the camera's three axes through the
//! object's origin), keeping a change only when the mean gradient across the
//! outline ([`outline_support_max`]) rises, and halving the steps when none does.
//! Finer passes ([`AlignPass::fine`]) may follow from the first pass's
//! pose, each in a tighter window with smaller steps than the one before.
//!
//! With `RAYON_NUM_THREADS` > 1 the twelve poses of a round are rendered
//! and scored on rayon's pool, each into its own buffers of the
//! [`AlignScratch`], and the best is picked in the same order: the same
//! alignment to the bit (`tests/align_threads.rs`), in about half the time
//! on two cores. This is what makes a single object fast on a phone's
//! several cores; a frame of several objects already runs its objects in
//! parallel.

use bb8_core::box_depth::silhouette_box_px;
use bb8_core::nalgebra::{Rotation3, Vector3};
use bb8_core::render::{render_silhouette, RenderConfig, SilhouetteTarget};
use bb8_core::resample::resample_rgb8;
use bb8_core::window::Window;
use bb8_core::{GeomError, Intrinsics, ObjToCam};

use crate::gradient::{gray_levels, outline_sum, outline_sum_max, sobel_field, MIN_OUTLINE_PIXELS};
use crate::mesh::ObjectMesh;
use crate::preprocess::ImageRgb8;
use crate::{Error, Result};

/// Side of the alignment window \[px\]: twice the pose net's 64, so that a
/// step of one window pixel is half the pose net's.
pub const ALIGN_WINDOW_PX: usize = 128;

/// Side of the alignment window over the longest side of the pose's
/// silhouette box: room for the outline to move (1.6 scored above 1.3 and
/// 2.0 on the held-out synthetic tuning frames, training log "Session 25").
pub const ALIGN_MARGIN: f64 = 1.6;

/// Passes of the 5-tap binomial blur over the gradient (2 scored above 0,
/// 1 and 3 on the same frames).
pub const BLUR_PASSES: usize = 2;

/// Most pattern-search rounds ([`crate::pipeline::EstimateOptions::align_rounds`]).
pub const MAX_ALIGN_ROUNDS: usize = 32;

/// First step of the image-plane shift, as a fraction of the silhouette
/// box's longest side.
pub const SHIFT_STEP_FRACTION: f64 = 0.03;

/// First step of the depth, as a fraction of the depth.
pub const DEPTH_STEP_FRACTION: f64 = 0.03;

/// First step of each rotation \[rad\] (4°).
pub const ROTATION_STEP_RAD: f64 = 4.0 * core::f64::consts::PI / 180.0;

/// Times the steps are halved before the search stops.
pub const MAX_HALVINGS: usize = 4;

/// Rounds of each fine pass ([`AlignPass::fine`]; 12 scored no better
/// than 8 on the held-out synthetic tuning frames, training log "Session
/// 30").
pub const FINE_ALIGN_ROUNDS: usize = 8;

/// Most fine passes ([`crate::pipeline::EstimateOptions::fine_align_passes`]).
pub const MAX_FINE_ALIGN_PASSES: usize = 4;

/// How much wider than the aligned silhouette box the first fine pass's
/// window is (its margin is 1 + this; each further pass halves it).
pub const FINE_MARGIN_EXCESS: f64 = 0.1;

/// Which gradient of the alignment window the outline is measured on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AlignGradient {
    /// The grey levels' (the mean of the three channels): sessions 25 to
    /// 28's step, blind to an edge between two colours of one grey level.
    Grey,
    /// Each colour channel's, and at each outline pixel the channel that
    /// changes most across it ([`outline_support_max`]).
    #[default]
    Colour,
}

/// Reusable buffers of [`align_contour`] (grown, never shrunk): the
/// window's gradient, and a silhouette render's mask, row sums, projected
/// vertices and facings, one set per pose of a round when they are scored
/// in parallel (twelve sets of 128 × 128 buffers, about 1.1 MB for a mesh
/// of 1400 vertices and 2800 faces).
#[derive(Debug, Default)]
pub struct AlignScratch {
    rgb: Vec<u8>,
    /// One channel's (or the grey) levels.
    levels: Vec<f32>,
    /// The smoothed gradient `(gx, gy)` of each channel (only the first
    /// with [`AlignGradient::Grey`]).
    fields: [(Vec<f32>, Vec<f32>); 3],
    /// The blur's field between its two passes.
    blur: Vec<f32>,
    /// One set per pose of a round when they are scored in parallel (the
    /// first alone otherwise).
    renders: Vec<RenderBuffers>,
}

/// The buffers of one silhouette render of the search
/// ([`render_silhouette`]).
#[derive(Debug, Default)]
struct RenderBuffers {
    mask: Vec<u8>,
    screen: Vec<[i32; 2]>,
    front: Vec<bool>,
    winding: Vec<i32>,
}

/// Poses scored per round: the six changes, both ways.
const ROUND_POSES: usize = 12;

/// What [`align_contour`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment {
    /// The aligned pose (the given one when no change raised the support).
    pub pose: ObjToCam,
    /// [`outline_support_max`] of the given pose in the alignment window,
    /// over the fields of the asked [`AlignGradient`] \[levels per pixel\].
    pub support_before: f32,
    /// The same for the aligned pose (never lower).
    pub support_after: f32,
    /// Poses rendered and scored, the given one included.
    pub evaluations: usize,
}

/// The gradient of a `size × size` one-channel image, smoothed: Sobel (levels
/// per pixel) then [`BLUR_PASSES`] of a 5-tap binomial blur along each
/// axis, so that an outline a few pixels off an edge still sees it.
/// `gx`/`gy` are resized to `size²`; `tmp` is the blur's buffer.
fn smoothed_gradient(
    gray: &[f32],
    size: usize,
    gx: &mut Vec<f32>,
    gy: &mut Vec<f32>,
    tmp: &mut Vec<f32>,
) {
    sobel_field(gray, size, gx, gy);
    if size < 3 {
        return;
    }
    for _ in 0..BLUR_PASSES {
        blur_binomial5(gx, size, tmp);
        blur_binomial5(gy, size, tmp);
    }
}

/// Taps of the binomial blur.
const BLUR_TAPS: [f32; 5] = [1.0 / 16.0, 4.0 / 16.0, 6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0];

/// In-place separable `[1, 4, 6, 4, 1] / 16` blur of a `size × size` field,
/// clamped at the borders; `tmp` holds the field between the two passes
/// (resized to `size²`). Both passes run along rows, the vertical one over
/// five whole rows at a time, and each output is the taps' products summed
/// in tap order.
fn blur_binomial5(f: &mut [f32], size: usize, tmp: &mut Vec<f32>) {
    let n = size * size;
    tmp.resize(n, 0.0);
    let last = size as isize - 1;
    let at = |i: isize| i.clamp(0, last) as usize;
    let tap_sum = |x: [f32; 5]| {
        let mut s = BLUR_TAPS[0] * x[0];
        for j in 1..5 {
            s += BLUR_TAPS[j] * x[j];
        }
        s
    };
    for (row, out) in f[..n].chunks_exact(size).zip(tmp.chunks_exact_mut(size)) {
        for (u, o) in out.iter_mut().enumerate() {
            let x = if u >= 2 && u + 2 < size {
                [row[u - 2], row[u - 1], row[u], row[u + 1], row[u + 2]]
            } else {
                core::array::from_fn(|j| row[at(u as isize + j as isize - 2)])
            };
            *o = tap_sum(x);
        }
    }
    for v in 0..size {
        let rows: [&[f32]; 5] =
            core::array::from_fn(|j| &tmp[at(v as isize + j as isize - 2) * size..][..size]);
        for (u, o) in f[v * size..(v + 1) * size].iter_mut().enumerate() {
            *o = tap_sum(core::array::from_fn(|j| rows[j][u]));
        }
    }
}

/// Mean, over the outline pixels of the silhouette `mask` (non-zero:
/// covered; outline: where the mask's Sobel gradient is not zero, inside
/// the one-pixel border), of the gradient `(gx, gy)` projected on the
/// outline's normal, in absolute value (an object may be lighter or darker
/// than what is behind it) \[levels of the field's image per pixel\]. `None` with fewer than
/// [`MIN_OUTLINE_PIXELS`] outline pixels or a buffer shorter than `size²`.
pub fn outline_support(mask: &[u8], gx: &[f32], gy: &[f32], size: usize) -> Option<f32> {
    mean_along(outline_sum(mask, gx, gy, size)?)
}

/// [`outline_support`] over several gradient fields `(gx, gy)` of one
/// window (its colour channels): at each outline pixel, the largest of
/// their projections on the outline's normal, in absolute value \[levels
/// per pixel\]. `None` as there, or without a field.
pub fn outline_support_max(mask: &[u8], fields: &[(&[f32], &[f32])], size: usize) -> Option<f32> {
    mean_along(outline_sum_max(mask, fields, size)?)
}

/// The mean of an outline sum over its pixels, `None` under
/// [`MIN_OUTLINE_PIXELS`] of them.
fn mean_along((along, outline): (f64, usize)) -> Option<f32> {
    (outline >= MIN_OUTLINE_PIXELS).then(|| (along / outline as f64) as f32)
}

/// One of the six pose changes of the search, by `step` (its unit: image px
/// for the shifts, a fraction of the depth, rad for the rotations).
fn perturbed(pose: &ObjToCam, k: &Intrinsics, axis: usize, step: f64) -> ObjToCam {
    let t = pose.cam_t_obj;
    match axis {
        // The origin's projection moves by `step` px at its depth.
        0 => ObjToCam::new(
            pose.cam_r_obj,
            t + Vector3::new(step * t.z / k.fx, 0.0, 0.0),
        ),
        1 => ObjToCam::new(
            pose.cam_r_obj,
            t + Vector3::new(0.0, step * t.z / k.fy, 0.0),
        ),
        // Along the line of sight: the origin's projection stays.
        2 => ObjToCam::new(pose.cam_r_obj, t * (1.0 + step)),
        _ => {
            let mut w = Vector3::zeros();
            w[axis - 3] = step;
            ObjToCam::new(Rotation3::new(w) * pose.cam_r_obj, t)
        }
    }
}

/// Contour alignment of `pose` (object `mesh`, camera `k`) on `image`, on
/// the window's `gradient`: at most `rounds` rounds of a pattern search
/// (each tries the six changes both ways and moves to the best that raises
/// [`outline_support_max`] over the gradient's fields, or
/// halves the steps when none does, at most [`MAX_HALVINGS`] times). The
/// window is [`ALIGN_WINDOW_PX`] wide, [`ALIGN_MARGIN`] × the longest side
/// of the given pose's silhouette box, around that box.
///
/// Returns `None` (nothing to align) when a vertex of the pose is behind
/// the camera or its outline in the window is under [`MIN_OUTLINE_PIXELS`]
/// pixels. Errors: what the renderer or the resampler reject (a bad mesh,
/// intrinsics, or an image of the wrong length).
pub fn align_contour(
    mesh: &ObjectMesh,
    pose: &ObjToCam,
    k: &Intrinsics,
    image: &ImageRgb8<'_>,
    rounds: usize,
    gradient: AlignGradient,
    scratch: &mut AlignScratch,
) -> Result<Option<Alignment>> {
    align_contour_pass(
        mesh,
        pose,
        k,
        image,
        &AlignPass::first(rounds),
        gradient,
        scratch,
    )
}

/// One pass of the contour alignment ([`align_contour_pass`]): its rounds,
/// its window's margin and the scale of its first steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignPass {
    /// Most pattern-search rounds.
    pub rounds: usize,
    /// Side of the window over the longest side of the pose's silhouette box.
    pub margin: f64,
    /// Factor on the first steps ([`SHIFT_STEP_FRACTION`],
    /// [`DEPTH_STEP_FRACTION`], [`ROTATION_STEP_RAD`]).
    pub step_scale: f64,
}

impl AlignPass {
    /// The first pass: `rounds` rounds, [`ALIGN_MARGIN`], the full steps.
    pub fn first(rounds: usize) -> Self {
        Self {
            rounds,
            margin: ALIGN_MARGIN,
            step_scale: 1.0,
        }
    }

    /// Fine pass `level` (1, 2, ...), run from the pose of the pass before
    /// it: [`FINE_ALIGN_ROUNDS`] rounds in a window of margin 1 +
    /// [`FINE_MARGIN_EXCESS`] / 2^(level − 1) (1.1, 1.05, ...: finer window
    /// pixels, less background) with first steps 1 / 2^level of the first
    /// pass's (0.5, 0.25, ...).
    pub fn fine(level: u32) -> Self {
        let halving = 0.5f64.powi(level.min(60) as i32);
        Self {
            rounds: FINE_ALIGN_ROUNDS,
            margin: 1.0 + 2.0 * FINE_MARGIN_EXCESS * halving,
            step_scale: halving,
        }
    }
}

/// The fine passes `1..=passes` ([`AlignPass::fine`]) after a first pass
/// that left `pose`, each from the pose the one before left (a pass with
/// nothing to align, `None`, leaves it as it was). Returns the last pass
/// that aligned, whose pose is the final one, or `None` when none did.
/// Errors as [`align_contour_pass`].
pub fn align_fine_passes(
    mesh: &ObjectMesh,
    pose: &ObjToCam,
    k: &Intrinsics,
    image: &ImageRgb8<'_>,
    passes: usize,
    gradient: AlignGradient,
    scratch: &mut AlignScratch,
) -> Result<Option<Alignment>> {
    let mut last: Option<Alignment> = None;
    for level in (1..).take(passes) {
        let from = last.map_or(*pose, |a| a.pose);
        let pass = AlignPass::fine(level);
        if let Some(a) = align_contour_pass(mesh, &from, k, image, &pass, gradient, scratch)? {
            last = Some(a);
        }
    }
    Ok(last)
}

/// [`align_contour`] with the rounds, the window's margin and the first
/// steps of `pass`. Errors as there, and for a margin or a step scale that
/// is not finite and positive.
pub fn align_contour_pass(
    mesh: &ObjectMesh,
    pose: &ObjToCam,
    k: &Intrinsics,
    image: &ImageRgb8<'_>,
    pass: &AlignPass,
    gradient: AlignGradient,
    scratch: &mut AlignScratch,
) -> Result<Option<Alignment>> {
    for (x, what) in [(pass.margin, "margin"), (pass.step_scale, "step scale")] {
        if !(x.is_finite() && x > 0.0) {
            return Err(Error::input(format!(
                "an alignment pass's {what} must be finite and positive, not {x}"
            )));
        }
    }
    let rounds = pass.rounds;
    let silhouette = match silhouette_box_px(mesh.positions_mm(), pose, k) {
        Ok(b) => b,
        Err(GeomError::BehindCamera) => return Ok(None),
        Err(e) => return Err(e.into()),
    };
    let longest = silhouette.width().max(silhouette.height()).max(1.0);
    let size = ALIGN_WINDOW_PX;
    let window = Window::centered(&silhouette.center(), pass.margin * longest, size)?;
    let k_win = window.intrinsics(k)?;
    let sc = scratch;
    sc.rgb.resize(3 * size * size, 0);
    resample_rgb8(
        image.data,
        image.width,
        image.height,
        &window.resample_spec(false),
        &mut sc.rgb,
    )?;
    let channels = match gradient {
        AlignGradient::Grey => {
            gray_levels(&sc.rgb, &mut sc.levels);
            let (gx, gy) = &mut sc.fields[0];
            smoothed_gradient(&sc.levels, size, gx, gy, &mut sc.blur);
            1
        }
        AlignGradient::Colour => {
            for (c, (gx, gy)) in sc.fields.iter_mut().enumerate() {
                sc.levels.clear();
                sc.levels
                    .extend(sc.rgb.chunks_exact(3).map(|p| f32::from(p[c])));
                smoothed_gradient(&sc.levels, size, gx, gy, &mut sc.blur);
            }
            3
        }
    };
    let all: [(&[f32], &[f32]); 3] =
        core::array::from_fn(|c| (sc.fields[c].0.as_slice(), sc.fields[c].1.as_slice()));
    let fields = &all[..channels];
    // A round's poses on rayon's pool when it has more than one thread
    // (the same switch as the objects of a frame): each has its own
    // buffers, and the best is picked in the same order either way.
    let parallel = candle_core::utils::get_num_threads() > 1;
    let sets = if parallel { ROUND_POSES } else { 1 };
    sc.renders
        .resize_with(sets.max(sc.renders.len()), Default::default);
    for r in &mut sc.renders[..sets] {
        r.mask.resize(size * size, 0);
        r.winding.resize(size * size, 0);
        r.screen.resize(mesh.positions_mm().len(), [0; 2]);
        r.front.resize(mesh.faces().len(), false);
    }
    let mesh_ref = mesh.mesh_ref()?;
    let support = |p: &ObjToCam, r: &mut RenderBuffers| -> Result<Option<f32>> {
        let mut t = SilhouetteTarget::new(
            size,
            size,
            &mut r.mask,
            &mut r.screen,
            &mut r.front,
            &mut r.winding,
        );
        // A closed mesh's front faces cover its whole silhouette: the back
        // faces, about half, need no rasterising, and of the front faces
        // only the contour (the same pixels as `render` with back faces
        // culled).
        let cfg = RenderConfig::default();
        match render_silhouette(&mesh_ref, mesh.face_neighbours(), p, &k_win, &mut t, &cfg) {
            Ok(_) => {}
            // A change that puts a vertex behind the camera is not taken.
            Err(GeomError::BehindCamera) => return Ok(None),
            Err(e) => return Err(e.into()),
        }
        Ok(outline_support_max(&r.mask, fields, size))
    };
    let renders = &mut sc.renders[..sets];
    let Some(before) = support(pose, &mut renders[0])? else {
        return Ok(None);
    };
    let mut evaluations = 1usize;
    let mut steps = [
        SHIFT_STEP_FRACTION * longest,
        SHIFT_STEP_FRACTION * longest,
        DEPTH_STEP_FRACTION,
        ROTATION_STEP_RAD,
        ROTATION_STEP_RAD,
        ROTATION_STEP_RAD,
    ]
    .map(|s| s * pass.step_scale);
    let (mut best, mut best_support, mut halvings) = (*pose, before, 0usize);
    for _ in 0..rounds {
        // Each change both ways, in this order.
        let poses: [ObjToCam; ROUND_POSES] = core::array::from_fn(|j| {
            let sign = if j % 2 == 0 { 1.0 } else { -1.0 };
            perturbed(&best, k, j / 2, sign * steps[j / 2])
        });
        let mut scored: [Result<Option<f32>>; ROUND_POSES] = core::array::from_fn(|_| Ok(None));
        if parallel {
            use rayon::prelude::*;
            scored
                .par_iter_mut()
                .zip(renders.par_iter_mut())
                .zip(poses.par_iter())
                .for_each(|((out, r), p)| *out = support(p, r));
        } else {
            for (out, p) in scored.iter_mut().zip(&poses) {
                *out = support(p, &mut renders[0]);
            }
        }
        evaluations += ROUND_POSES;
        let mut round_best: Option<(ObjToCam, f32)> = None;
        for (p, s) in poses.iter().zip(scored) {
            if let Some(s) = s? {
                if s > round_best.map_or(best_support, |(_, b)| b) {
                    round_best = Some((*p, s));
                }
            }
        }
        match round_best {
            Some((p, s)) => (best, best_support) = (p, s),
            None if halvings < MAX_HALVINGS => {
                halvings += 1;
                steps.iter_mut().for_each(|s| *s *= 0.5);
            }
            None => break,
        }
    }
    Ok(Some(Alignment {
        pose: best,
        support_before: before,
        support_after: best_support,
        evaluations,
    }))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    use bb8_core::nalgebra::Point3;
    use bb8_core::render::{render, RenderTarget};

    /// An 80 × 50 × 36 mm box (no symmetry that a small turn would hide).
    fn box_mesh() -> ObjectMesh {
        let (x, y, z) = (40.0, 25.0, 18.0);
        let p: Vec<Point3<f64>> = (0..8)
            .map(|i| {
                Point3::new(
                    if i & 1 == 0 { -x } else { x },
                    if i & 2 == 0 { -y } else { y },
                    if i & 4 == 0 { -z } else { z },
                )
            })
            .collect();
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        let faces = quads
            .iter()
            .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        ObjectMesh::from_f64(1, &p, faces, Some(vec![[210, 180, 90]; 8])).unwrap()
    }

    fn k() -> Intrinsics {
        Intrinsics::new(500.0, 500.0, 160.0, 120.0).unwrap()
    }

    /// The box rendered at `pose` over a 320 × 240 background of soft
    /// stripes (edges of its own that the outline must not take).
    fn scene(mesh: &ObjectMesh, pose: &ObjToCam) -> Vec<u8> {
        let (w, h) = (320, 240);
        let mut rgb = vec![0u8; 3 * w * h];
        for v in 0..h {
            for u in 0..w {
                let g = (70.0 + 25.0 * ((u as f64) * 0.15 + (v as f64) * 0.05).sin()) as u8;
                rgb[3 * (v * w + u)..3 * (v * w + u) + 3].copy_from_slice(&[g, g, g + 10]);
            }
        }
        let mut depth = vec![0f32; w * h];
        let mut mask = vec![0u8; w * h];
        let mut t = RenderTarget::new(w, h)
            .with_rgb(&mut rgb)
            .with_depth(&mut depth)
            .with_mask(&mut mask);
        render(
            &mesh.mesh_ref().unwrap(),
            pose,
            &k(),
            &mut t,
            &RenderConfig::default(),
        )
        .unwrap();
        rgb
    }

    /// The box's pose in the tests' scenes.
    fn truth() -> ObjToCam {
        ObjToCam::new(
            Rotation3::new(Vector3::new(0.5, -0.6, 0.3)),
            Vector3::new(10.0, -5.0, 450.0),
        )
    }

    /// [`truth`] moved by about 3° and 6 px: what the alignment must undo.
    fn off_pose() -> ObjToCam {
        ObjToCam::new(
            Rotation3::new(Vector3::new(0.03, -0.02, 0.04)) * truth().cam_r_obj,
            Vector3::new(16.0, -10.0, 470.0),
        )
    }

    /// Mean distance \[px\] between the projections of the mesh's vertices
    /// under two poses.
    fn mean_shift_px(mesh: &ObjectMesh, a: &ObjToCam, b: &ObjToCam) -> f64 {
        let k = k();
        let p = mesh.positions_mm();
        p.iter()
            .map(|x| {
                let (u, v) = (
                    k.project(&a.transform_point(x)).unwrap(),
                    k.project(&b.transform_point(x)).unwrap(),
                );
                (u - v).norm()
            })
            .sum::<f64>()
            / p.len() as f64
    }

    #[test]
    fn alignment_brings_a_perturbed_pose_back_onto_the_outline() {
        let mesh = box_mesh();
        let rgb = scene(&mesh, &truth());
        let image = ImageRgb8::new(&rgb, 320, 240).unwrap();
        let off = off_pose();
        let before = mean_shift_px(&mesh, &off, &truth());
        assert!(before > 4.0, "{before}");
        let mut scratch = AlignScratch::default();
        for gradient in [AlignGradient::Grey, AlignGradient::Colour] {
            let align = |pose: &ObjToCam, rounds: usize, scratch: &mut AlignScratch| {
                align_contour(&mesh, pose, &k(), &image, rounds, gradient, scratch).unwrap()
            };
            let a = align(&off, 24, &mut scratch).unwrap();
            let after = mean_shift_px(&mesh, &a.pose, &truth());
            assert!(
                after < 0.3 * before,
                "{gradient:?}: {after} px after, {before} before"
            );
            assert!(a.support_after > a.support_before);
            assert!(a.evaluations > 12 && a.evaluations <= 1 + 24 * 12);
            // The true pose stays where it is, to a fraction of a pixel.
            let stay = align(&truth(), 24, &mut scratch).unwrap();
            assert!(mean_shift_px(&mesh, &stay.pose, &truth()) < 1.0);
            // Zero rounds: the pose as given, scored once.
            let none = align(&off, 0, &mut scratch).unwrap();
            assert_eq!((none.pose, none.evaluations), (off, 1));
            assert_eq!(none.support_after, none.support_before);
            // Deterministic, whatever the scratch held before.
            assert_eq!(align(&off, 24, &mut AlignScratch::default()), Some(a));
            // Behind the camera: nothing to align.
            let behind = ObjToCam::new(truth().cam_r_obj, Vector3::new(0.0, 0.0, -450.0));
            assert_eq!(align(&behind, 4, &mut scratch), None);
        }
    }

    #[test]
    fn the_fine_pass_starts_where_the_first_ended_and_never_loses_support() {
        let mesh = box_mesh();
        let rgb = scene(&mesh, &truth());
        let image = ImageRgb8::new(&rgb, 320, 240).unwrap();
        let mut scratch = AlignScratch::default();
        let gradient = AlignGradient::Colour;
        let pass = |pose: &ObjToCam, pass: &AlignPass, scratch: &mut AlignScratch| {
            align_contour_pass(&mesh, pose, &k(), &image, pass, gradient, scratch)
        };
        // The first pass is `align_contour`.
        let first = pass(&off_pose(), &AlignPass::first(24), &mut scratch)
            .unwrap()
            .unwrap();
        assert_eq!(
            align_contour(&mesh, &off_pose(), &k(), &image, 24, gradient, &mut scratch).unwrap(),
            Some(first)
        );
        // Each fine pass halves the window's excess over the silhouette and
        // the first steps.
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        for (level, margin, step) in [(1, 1.1, 0.5), (2, 1.05, 0.25), (3, 1.025, 0.125)] {
            let p = AlignPass::fine(level);
            assert_eq!(p.rounds, FINE_ALIGN_ROUNDS);
            assert!(
                close(p.margin, margin) && close(p.step_scale, step),
                "{p:?}"
            );
        }
        let fine = pass(&first.pose, &AlignPass::fine(1), &mut scratch)
            .unwrap()
            .unwrap();
        assert!(fine.support_after >= fine.support_before);
        assert!(fine.evaluations > 1 && fine.evaluations <= 1 + FINE_ALIGN_ROUNDS * 12);
        let (a, b) = (
            mean_shift_px(&mesh, &first.pose, &truth()),
            mean_shift_px(&mesh, &fine.pose, &truth()),
        );
        assert!(b <= a + 0.05, "{b} px after the fine pass, {a} before");
        // Its window is tighter than the first pass's, so the same pose
        // scores otherwise there.
        assert_ne!(fine.support_before, first.support_after);
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            for p in [
                AlignPass {
                    margin: bad,
                    ..AlignPass::fine(1)
                },
                AlignPass {
                    step_scale: bad,
                    ..AlignPass::fine(1)
                },
            ] {
                let err = pass(&first.pose, &p, &mut scratch).unwrap_err().to_string();
                assert!(err.contains("must be finite and positive"), "{err}");
            }
        }
    }

    #[test]
    fn only_the_colour_gradient_sees_an_edge_between_two_colours_of_one_grey() {
        // The box's silhouette painted red on green, both of grey level 100.
        let mesh = box_mesh();
        let (w, h) = (320, 240);
        let mut mask = vec![0u8; w * h];
        let mut t = RenderTarget::new(w, h).with_mask(&mut mask);
        render(
            &mesh.mesh_ref().unwrap(),
            &truth(),
            &k(),
            &mut t,
            &RenderConfig::default(),
        )
        .unwrap();
        let rgb: Vec<u8> = mask
            .iter()
            .flat_map(|&m| if m > 0 { [190, 60, 50] } else { [50, 190, 60] })
            .collect();
        let image = ImageRgb8::new(&rgb, w, h).unwrap();
        let off = off_pose();
        let before = mean_shift_px(&mesh, &off, &truth());
        let align = |gradient| {
            align_contour(
                &mesh,
                &off,
                &k(),
                &image,
                24,
                gradient,
                &mut AlignScratch::default(),
            )
            .unwrap()
            .unwrap()
        };
        let colour = align(AlignGradient::Colour);
        let after = mean_shift_px(&mesh, &colour.pose, &truth());
        assert!(after < 0.3 * before, "{after} px after, {before} before");
        // The grey levels are flat but for the window resampling's rounding
        // of each channel where the outline crosses a pixel.
        let grey = align(AlignGradient::Grey);
        assert!(grey.support_after < 0.5, "{}", grey.support_after);
        assert!(colour.support_after > 20.0, "{}", colour.support_after);
        assert!(mean_shift_px(&mesh, &grey.pose, &truth()) > after);
    }

    #[test]
    fn the_colour_support_is_the_channel_that_changes_most_across_the_outline() {
        // A vertical step at u = 8: red rises by 160, green falls by 40.
        let size = 16;
        let step = |lo: f32, hi: f32| -> Vec<f32> {
            (0..size * size)
                .map(|i| if i % size < 8 { lo } else { hi })
                .collect()
        };
        let field = |levels: &[f32]| {
            let (mut gx, mut gy) = (Vec::new(), Vec::new());
            smoothed_gradient(levels, size, &mut gx, &mut gy, &mut Vec::new());
            (gx, gy)
        };
        let (red, green) = (field(&step(20.0, 180.0)), field(&step(90.0, 50.0)));
        let mask: Vec<u8> = (0..size * size).map(|i| u8::from(i % size < 8)).collect();
        let one = |f: &(Vec<f32>, Vec<f32>)| outline_support(&mask, &f.0, &f.1, size).unwrap();
        let both =
            outline_support_max(&mask, &[(&red.0, &red.1), (&green.0, &green.1)], size).unwrap();
        assert!(one(&red) > 3.0 * one(&green));
        assert_eq!(both, one(&red));
        assert_eq!(outline_support_max(&mask, &[], size), None);
    }

    #[test]
    fn outline_support_follows_the_edge() {
        // A vertical step at u = 8 of a 16-pixel image, gradient along u.
        let size = 16;
        let gray: Vec<f32> = (0..size * size)
            .map(|i| if i % size < 8 { 20.0 } else { 180.0 })
            .collect();
        let (mut gx, mut gy) = (Vec::new(), Vec::new());
        smoothed_gradient(&gray, size, &mut gx, &mut gy, &mut Vec::new());
        let mask_left_of =
            |c: usize| -> Vec<u8> { (0..size * size).map(|i| u8::from(i % size < c)).collect() };
        let on = outline_support(&mask_left_of(8), &gx, &gy, size).unwrap();
        let near = outline_support(&mask_left_of(10), &gx, &gy, size).unwrap();
        let far = outline_support(&mask_left_of(13), &gx, &gy, size).unwrap();
        assert!(on > near && near > far, "{on} {near} {far}");
        assert!(far < 0.05 * on, "{far} {on}");
        // Full or empty mask: no outline.
        assert_eq!(outline_support(&vec![1; size * size], &gx, &gy, size), None);
        assert_eq!(outline_support(&vec![0; size * size], &gx, &gy, size), None);
        assert_eq!(outline_support(&[1; 4], &gx, &gy, size), None);
    }

    /// The blur as first written: one tap sum per pixel through clamped
    /// indices, the vertical pass down each column.
    fn blur_reference(f: &mut [f32], size: usize) {
        let last = size as isize - 1;
        let at = |i: isize| i.clamp(0, last) as usize;
        let mut line = vec![0.0f32; size];
        for v in 0..size {
            for (u, out) in line.iter_mut().enumerate() {
                *out = (0..5)
                    .map(|j| BLUR_TAPS[j] * f[v * size + at(u as isize + j as isize - 2)])
                    .sum();
            }
            f[v * size..(v + 1) * size].copy_from_slice(&line);
        }
        for u in 0..size {
            for (v, out) in line.iter_mut().enumerate() {
                *out = (0..5)
                    .map(|j| BLUR_TAPS[j] * f[at(v as isize + j as isize - 2) * size + u])
                    .sum();
            }
            for (v, &x) in line.iter().enumerate() {
                f[v * size + u] = x;
            }
        }
    }

    #[test]
    fn the_blur_gives_the_reference_s_values_to_the_bit() {
        let mut seed = 7u32;
        for size in [1usize, 2, 3, 4, 5, 6, 9, 128] {
            let field: Vec<f32> = (0..size * size)
                .map(|_| {
                    seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    (seed >> 8) as f32 / 65_536.0 - 128.0
                })
                .collect();
            let (mut fast, mut slow) = (field.clone(), field);
            blur_binomial5(&mut fast, size, &mut Vec::new());
            blur_reference(&mut slow, size);
            let bits = |f: &[f32]| f.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&fast), bits(&slow), "size {size}");
        }
    }

    #[test]
    fn blur_keeps_a_constant_and_spreads_a_spike() {
        let mut flat = vec![3.0f32; 25];
        blur_binomial5(&mut flat, 5, &mut Vec::new());
        assert!(flat.iter().all(|&x| (x - 3.0).abs() < 1e-6));
        let mut spike = vec![0.0f32; 81];
        spike[4 * 9 + 4] = 256.0;
        blur_binomial5(&mut spike, 9, &mut Vec::new());
        assert!((spike[4 * 9 + 4] - 36.0).abs() < 1e-4);
        assert!((spike[4 * 9 + 5] - 24.0).abs() < 1e-4);
        assert!((spike[3 * 9 + 5] - 16.0).abs() < 1e-4);
        assert!((spike.iter().sum::<f32>() - 256.0).abs() < 1e-3);
    }
}
