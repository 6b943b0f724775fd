//! Synthetic training samples (paper §3.5, §4.4): the object rendered with
//! its vertex colours under random light, on a random crop of a real photo,
//! partly hidden by other objects pasted in front, with photometric noise.
//!
//! Three kinds of sample, one per net family:
//! - [`SceneGenerator::frame`]: a full frame with several objects, their
//!   visible masks, boxes and visibility (segmentation nets, BOP export);
//! - [`SceneGenerator::window`]: the window W around one object with its 8
//!   corner projections in window coordinates, the symmetry range label and
//!   the mirroring of §3.3 (corner net, Direct head, range classifier);
//! - [`SceneGenerator::refiner`]: a window plus the rendering (mask or
//!   colour) of a perturbed pose and the corner offsets that undo the
//!   perturbation (refiner, Eq. 5).
//!
//! Every sample is a pure function of `(seed, index)`.

use bb8_core::mirror::mirror_corners;
use bb8_core::nalgebra::{Point2, Point3, Rotation3, Vector3};
use bb8_core::render::{render, Lighting, MeshRef, RenderConfig, RenderTarget, VertexScratch};
use bb8_core::resample::{resample_rgb8, ResampleSpec};
use bb8_core::symmetry::PoseRange;
use bb8_core::window::Window;
use bb8_core::{project_corners, Bbox3, Box2, Corners2, GeomError, Intrinsics, ObjToCam, Symmetry};

use super::augment::{augment, AugmentConfig};
use super::background::{BackgroundBank, BackgroundCrop, PixelRect};
use super::lighting::LightConfig;
use super::recolor::{recolour_into, RecolorConfig, TargetPalette};
use super::rng::Pcg32;
use super::sampler::{place_at, PoseSampler, PoseSamplerConfig};
use super::shadow::{next_label, LabelImage, ShadowConfig};
use super::window::WindowRule;
use crate::mesh::Mesh;

/// Id-buffer value of "no mesh".
const NO_ID: u16 = 0;
/// Tries to place occluders so that the object stays visible enough.
const OCCLUDER_TRIES: usize = 4;
/// Largest [`SceneConfig::max_occlusion`]: a window's object keeps at least 5 %
/// of its pixels (BOP scores objects with at least 10 % visible).
pub const MAX_OCCLUSION: f64 = 0.95;
/// Largest [`SceneConfig::max_occluders`].
pub const MAX_OCCLUDERS: usize = 8;

/// Largest [`SceneConfig::max_distractors`] that [`SceneConfig::validate`]
/// accepts (a cluttered LM-O frame shows about 15–20 objects besides the
/// targets).
pub const MAX_DISTRACTORS: usize = 32;
/// Half the side of the square, as a fraction of the frame's width and height,
/// in which a clustered frame's object centres are drawn ([`SceneConfig::cluster_prob`]).
pub const CLUSTER_HALF_SPREAD: f64 = 0.15;
/// Depth range behind the object over which window clutter is spread \[mm\].
const CLUTTER_BEHIND_SPREAD_MM: f64 = 400.0;

/// Nearest depth at which a pasted mesh of radius `radius_mm` is placed
/// \[mm\]: 4 radii (at least 40 mm), so it is never huge or clipped.
fn nearest_paste_depth_mm(radius_mm: f64) -> f64 {
    4.0 * radius_mm.max(10.0)
}
/// Render resolution of a window's region relative to the net window (when
/// that is not finer than the image): 5/3 region pixels per window pixel,
/// averaged by the resampler (2 × 2 bilinear samples per window pixel) as
/// it averages real pixels at run time. 5/3 is the least that the earlier
/// rule (3 × the window side over the region that holds every jittered
/// window, 1.67–2.5 per window pixel) gave; every window now gets it, and
/// the regions have 2/3 as many pixels on average.
const WINDOW_OVERSAMPLE: f64 = 5.0 / 3.0;

/// Background of frames and windows when the generator has no photos.
const NO_PHOTO_GREY: u8 = 128;

/// A training object: its mesh, 3D box, diameter and symmetry.
#[derive(Debug, Clone)]
pub struct SynthObject {
    /// BOP object id.
    pub obj_id: u32,
    /// The mesh \[mm\], vertex colours used when present.
    pub mesh: Mesh,
    /// Its 3D box (from `models_info.json` or the vertices) \[mm\].
    pub bbox: Bbox3,
    /// Its diameter \[mm\].
    pub diameter_mm: f64,
    /// Its symmetry (paper §3.3).
    pub symmetry: Symmetry,
}

impl SynthObject {
    fn mesh_ref(&self) -> Result<MeshRef<'_>, GeomError> {
        mesh_ref(&self.mesh)
    }
}

fn mesh_ref(m: &Mesh) -> Result<MeshRef<'_>, GeomError> {
    let mut r = MeshRef::new(&m.positions_mm, &m.faces)?;
    if let Some(c) = &m.colors_rgb {
        r = r.with_colors(c)?;
    }
    if let Some(n) = &m.normals {
        r = r.with_normals(n)?;
    }
    Ok(r)
}

/// An occluder mesh, scaled to millimetres, with its radius \[mm\].
#[derive(Debug, Clone)]
pub struct Occluder {
    /// The mesh \[mm\], centred on its box centre.
    pub mesh: Mesh,
    /// Radius of its bounding sphere about the origin \[mm\].
    pub radius_mm: f64,
}

impl Occluder {
    /// An occluder from a mesh: centred on its box centre and, when
    /// `target_diameter_mm` is given, scaled so its box diagonal has that length
    /// (for unitless meshes such as the bunny or the teapot).
    pub fn new(mut mesh: Mesh, target_diameter_mm: Option<f64>) -> Result<Self, GeomError> {
        let b = mesh.bbox_mm()?;
        let c = b.center_mm().coords;
        for p in &mut mesh.positions_mm {
            *p -= c;
        }
        if let Some(d) = target_diameter_mm {
            if !(d.is_finite() && d > 0.0) {
                return Err(GeomError::OutOfRange);
            }
            mesh.scale(d / b.diagonal_mm())?;
        }
        let radius_mm = mesh
            .positions_mm
            .iter()
            .map(|p| p.coords.norm())
            .fold(0.0, f64::max);
        Ok(Self { mesh, radius_mm })
    }
}

/// How to synthesise samples.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct SceneConfig {
    /// Camera intrinsics of the full frame.
    pub k: Intrinsics,
    /// Full frame width \[px\].
    pub width: usize,
    /// Full frame height \[px\].
    pub height: usize,
    /// Object poses.
    pub poses: PoseSamplerConfig,
    /// Lighting.
    pub light: LightConfig,
    /// Photometric noise.
    pub augment: AugmentConfig,
    /// The pose-net window rule and its jitter.
    pub window: WindowRule,
    /// Largest number of occluders per sample.
    pub max_occluders: usize,
    /// Probability that a sample has occluders at all.
    pub occluder_prob: f64,
    /// Largest hidden fraction of a window's object (paper §4.4: up to about 60 %;
    /// at most [`MAX_OCCLUSION`]). Frames' occluders are not held to it.
    pub max_occlusion: f64,
    /// Largest number of unlabelled distractors per sample, anywhere in a
    /// frame and behind the object in a window (see
    /// [`SceneGenerator::with_distractors`]; at most [`MAX_DISTRACTORS`]); a
    /// sample with distractors has 1 to this many, uniformly.
    pub max_distractors: usize,
    /// Probability that a sample has distractors at all.
    pub distractor_prob: f64,
    /// New tones for distractors (see [`super::recolor`]).
    pub recolor: RecolorConfig,
    /// Probability that a frame's objects stand close together, as on a cluttered
    /// table: their image centres are drawn within ±[`CLUSTER_HALF_SPREAD`] of the
    /// frame's size around one common point, so they overlap and hide each other
    /// (0, the default, places each one anywhere in the frame).
    pub cluster_prob: f64,
    /// Soft shadows of the objects on the photo (off by default; see
    /// [`super::shadow`]).
    pub shadow: ShadowConfig,
}

impl SceneConfig {
    /// The LM-O camera (640×480) with the LM-O pose prior
    /// ([`PoseSamplerConfig::lmo`]) and the default ranges otherwise.
    pub fn lmo() -> Self {
        Self {
            k: Intrinsics {
                fx: 572.4114,
                fy: 573.57043,
                cx: 325.2611,
                cy: 242.04899,
            },
            width: 640,
            height: 480,
            poses: PoseSamplerConfig::lmo(),
            light: LightConfig::default(),
            augment: AugmentConfig::default(),
            window: WindowRule::default(),
            max_occluders: 2,
            occluder_prob: 0.6,
            max_occlusion: 0.6,
            max_distractors: 4,
            distractor_prob: 0.8,
            recolor: RecolorConfig::default(),
            cluster_prob: 0.0,
            shadow: ShadowConfig::default(),
        }
    }

    /// Checks the occlusion settings: `occluder_prob`, `distractor_prob` and
    /// `cluster_prob` are probabilities, `max_occlusion` is in
    /// 0–[`MAX_OCCLUSION`], at most [`MAX_OCCLUDERS`] occluders and
    /// [`MAX_DISTRACTORS`] distractors; and the shadow settings
    /// ([`ShadowConfig::validate`]).
    ///
    /// Errors: a message naming the field that is out of range.
    pub fn validate(&self) -> Result<(), String> {
        for (name, p) in [
            ("occluder probability", self.occluder_prob),
            ("distractor probability", self.distractor_prob),
            ("cluster probability", self.cluster_prob),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!("{name} {p} is not in 0-1"));
            }
        }
        if !(0.0..=MAX_OCCLUSION).contains(&self.max_occlusion) {
            return Err(format!(
                "largest occlusion {} is not in 0-{MAX_OCCLUSION}",
                self.max_occlusion
            ));
        }
        for (what, n, max) in [
            ("occluders", self.max_occluders, MAX_OCCLUDERS),
            ("distractors", self.max_distractors, MAX_DISTRACTORS),
        ] {
            if n > max {
                return Err(format!("{n} {what} per sample: at most {max}"));
            }
        }
        self.shadow.validate()
    }

    /// Sets the window rule.
    #[must_use]
    pub fn window(mut self, window: WindowRule) -> Self {
        self.window = window;
        self
    }

    /// Sets the pose sampler.
    #[must_use]
    pub fn poses(mut self, poses: PoseSamplerConfig) -> Self {
        self.poses = poses;
        self
    }

    /// Sets the lighting ranges.
    #[must_use]
    pub fn light(mut self, light: LightConfig) -> Self {
        self.light = light;
        self
    }

    /// Sets the photometric augmentation.
    #[must_use]
    pub fn augment(mut self, augment: AugmentConfig) -> Self {
        self.augment = augment;
        self
    }
}

/// One object in a synthetic frame, with BOP's `scene_gt_info` quantities.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameInstance {
    /// BOP object id.
    pub obj_id: u32,
    /// Index of the object in the generator.
    pub object_index: usize,
    /// Its pose.
    pub pose: ObjToCam,
    /// Box of the full silhouette \[px\] `[x, y, w, h]` (BOP `bbox_obj`), or −1s.
    pub bbox_obj: [i32; 4],
    /// Box of the visible part (BOP `bbox_visib`), or −1s when hidden.
    pub bbox_visib: [i32; 4],
    /// Pixels of the full silhouette.
    pub px_count_all: u32,
    /// Visible pixels.
    pub px_count_visib: u32,
    /// Visible fraction.
    pub visib_fract: f64,
}

/// A full synthetic frame.
#[derive(Debug, Clone)]
pub struct FrameSample {
    /// RGB8, `width × height × 3`.
    pub rgb: Vec<u8>,
    /// Per pixel: 1 + the instance index of the visible object, 0 for
    /// background or an occluder.
    pub visible: Vec<u16>,
    /// The objects.
    pub instances: Vec<FrameInstance>,
}

impl FrameSample {
    /// Fraction of each cell of a `grid_w × grid_h` grid over the frame that
    /// instance `inst` covers (the segmentation target S of Eq. 1 and 3).
    pub fn coverage(
        &self,
        inst: usize,
        width: usize,
        height: usize,
        grid_w: usize,
        grid_h: usize,
    ) -> Vec<f32> {
        let mut out = vec![0.0f32; grid_w * grid_h];
        if width == 0
            || height == 0
            || grid_w == 0
            || grid_h == 0
            || self.visible.len() != width * height
        {
            return out;
        }
        let id = (inst + 1) as u16;
        let mut counts = vec![0u32; grid_w * grid_h];
        let mut totals = vec![0u32; grid_w * grid_h];
        for y in 0..height {
            let gy = y * grid_h / height;
            for x in 0..width {
                let g = gy * grid_w + x * grid_w / width;
                totals[g] += 1;
                counts[g] += u32::from(self.visible[y * width + x] == id);
            }
        }
        for ((o, c), t) in out.iter_mut().zip(&counts).zip(&totals) {
            *o = if *t > 0 { *c as f32 / *t as f32 } else { 0.0 };
        }
        out
    }
}

/// A window sample for the corner net, the Direct head and the classifier.
#[derive(Debug, Clone)]
pub struct WindowSample {
    /// BOP object id.
    pub obj_id: u32,
    /// The window pixels (RGB8, `s × s × 3`), mirrored when `mirrored`.
    pub rgb: Vec<u8>,
    /// The window in the frame.
    pub window: Window,
    /// The rendered pose (frame camera).
    pub pose: ObjToCam,
    /// The pose the corners belong to: the rendered pose mapped into the
    /// restricted range (and into the mirrored window's camera frame when
    /// mirrored), paper §3.3.
    pub target_pose: ObjToCam,
    /// The 8 corner projections of `target_pose` in window pixels.
    pub corners_win: Corners2,
    /// Range label (the classifier's target) of the rendered pose.
    pub range: PoseRange,
    /// Whether the window is mirrored.
    pub mirrored: bool,
    /// Visible fraction of the object.
    pub visib_fract: f64,
}

/// A refiner sample (paper Eq. 5).
#[derive(Debug, Clone)]
pub struct RefinerSample {
    /// The window sample (unmirrored).
    pub base: WindowSample,
    /// The perturbed pose.
    pub perturbed: ObjToCam,
    /// Mask rendering of the perturbed pose in the window (0/1, `s × s`).
    pub render_mask: Vec<u8>,
    /// Colour rendering of the perturbed pose in the window (`s × s × 3`).
    pub render_rgb: Vec<u8>,
    /// Corners of the perturbed pose in window pixels.
    pub perturbed_corners_win: Corners2,
}

/// Perturbation of poses for refiner training (the set N(e, t) of Eq. 5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Perturbation {
    /// Largest rotation \[deg\] about a random axis.
    pub max_rot_deg: f64,
    /// Largest in-plane shift, fraction of the object diameter.
    pub max_shift_fraction: f64,
    /// Largest relative depth change.
    pub max_depth_fraction: f64,
}

impl Default for Perturbation {
    fn default() -> Self {
        Self {
            max_rot_deg: 15.0,
            max_shift_fraction: 0.1,
            max_depth_fraction: 0.1,
        }
    }
}

/// Renders samples of a set of objects.
#[derive(Debug, Clone)]
pub struct SceneGenerator {
    objects: Vec<SynthObject>,
    occluders: Vec<Occluder>,
    distractors: Vec<Occluder>,
    /// The targets' colours, for recoloured distractors.
    palette: TargetPalette,
    backgrounds: BackgroundBank,
    cfg: SceneConfig,
    sampler: PoseSampler,
}

/// One pasted distractor: its index in the distractors, its pose and the
/// new tone it is drawn in (`None`: its own colours).
struct Clutter {
    index: usize,
    pose: ObjToCam,
    tone: Option<[u8; 3]>,
}

/// Scratch render buffers for one region.
struct Region {
    w: usize,
    h: usize,
    k: Intrinsics,
    rgb: Vec<u8>,
    depth: Vec<f32>,
    ids: Vec<u16>,
    mask: Vec<u8>,
    /// The renderer's vertex scratch, grown to the largest mesh drawn.
    verts: Vec<VertexScratch>,
    /// Vertex colours of a recoloured distractor.
    colours: Vec<[u8; 3]>,
}

/// `verts` grown to at least one entry per vertex of `mesh`.
fn verts_for<'v>(verts: &'v mut Vec<VertexScratch>, mesh: &MeshRef<'_>) -> &'v mut [VertexScratch] {
    if verts.len() < mesh.vertex_count() {
        verts.resize(mesh.vertex_count(), VertexScratch::default());
    }
    verts
}

impl Region {
    fn new(w: usize, h: usize, k: Intrinsics) -> Self {
        Self {
            w,
            h,
            k,
            rgb: vec![0; w * h * 3],
            depth: vec![0.0; w * h],
            ids: vec![NO_ID; w * h],
            mask: vec![0; w * h],
            verts: Vec::new(),
            colours: Vec::new(),
        }
    }
}

impl SceneGenerator {
    /// A generator over `objects`, with `occluders` (may be empty) pasted in
    /// front and `backgrounds` behind (an empty bank gives grey backgrounds).
    pub fn new(
        objects: Vec<SynthObject>,
        occluders: Vec<Occluder>,
        backgrounds: BackgroundBank,
        cfg: SceneConfig,
    ) -> Result<Self, String> {
        if objects.is_empty() {
            return Err("no objects to render".into());
        }
        cfg.k.validate().map_err(|e| format!("intrinsics: {e}"))?;
        if cfg.width == 0 || cfg.height == 0 {
            return Err("frame size must be > 0".into());
        }
        for o in &objects {
            o.mesh_ref()
                .map_err(|e| format!("object {}: {e}", o.obj_id))?;
        }
        cfg.light.validate()?;
        cfg.validate()?;
        let sampler = PoseSampler::new(cfg.poses)?;
        let palette = TargetPalette::from_vertex_colours(
            objects.iter().filter_map(|o| o.mesh.colors_rgb.as_deref()),
        );
        Ok(Self {
            objects,
            occluders,
            distractors: Vec::new(),
            palette,
            backgrounds,
            cfg,
            sampler,
        })
    }

    /// Adds unlabelled clutter: up to [`SceneConfig::max_distractors`]
    /// meshes of `distractors` anywhere in a frame (at any depth, so they may
    /// hide a target, whose visible mask then shrinks) and behind the object
    /// in a window, never counted as a target. Without them every rendered
    /// surface in a frame is a target.
    #[must_use]
    pub fn with_distractors(mut self, distractors: Vec<Occluder>) -> Self {
        self.distractors = distractors;
        self
    }

    /// The objects.
    pub fn objects(&self) -> &[SynthObject] {
        &self.objects
    }

    /// The config.
    pub fn config(&self) -> &SceneConfig {
        &self.cfg
    }

    fn rng(seed: u64, index: u64, kind: u64) -> Pcg32 {
        Pcg32::new(seed ^ index.wrapping_mul(0x9e37_79b9_7f4a_7c15), kind)
    }

    /// A full frame with the objects `which` (indices into the generator)
    /// at random poses, plus occluders.
    pub fn frame(&self, seed: u64, index: u64, which: &[usize]) -> Result<FrameSample, GeomError> {
        let mut rng = Self::rng(seed, index, 1);
        let (w, h) = (self.cfg.width, self.cfg.height);
        let mut reg = Region::new(w, h, self.cfg.k);
        self.background(&mut rng, &mut reg);
        let light = self.cfg.light.sample(&mut rng);
        let mut instances = Vec::with_capacity(which.len());
        let mut all_masks: Vec<Vec<u8>> = Vec::with_capacity(which.len());
        // No draw at all when clustering is off, so such frames stay as they were.
        let cluster = (self.cfg.cluster_prob > 0.0 && rng.chance(self.cfg.cluster_prob))
            .then(|| (rng.uniform(0.3, 0.7), rng.uniform(0.3, 0.7)));
        for (n, &oi) in which.iter().enumerate() {
            let obj = self.objects.get(oi).ok_or(GeomError::OutOfRange)?;
            let (fu, fv) = match cluster {
                Some((cu, cv)) => (
                    (cu + rng.uniform(-CLUSTER_HALF_SPREAD, CLUSTER_HALF_SPREAD)).clamp(0.1, 0.9),
                    (cv + rng.uniform(-CLUSTER_HALF_SPREAD, CLUSTER_HALF_SPREAD)).clamp(0.1, 0.9),
                ),
                None => (rng.uniform(0.1, 0.9), rng.uniform(0.1, 0.9)),
            };
            let uv = Point2::new(fu * w as f64, fv * h as f64);
            let pose = self.sampler.pose_at(&mut rng, &uv, &self.cfg.k);
            reg.mask.fill(0);
            let cfg = RenderConfig::default()
                .lighting(self.cfg.light.tint_object(light, &mut rng))
                .object_id((n + 1) as u16);
            let mesh = obj.mesh_ref()?;
            let mut t = RenderTarget::new(w, h)
                .with_mask(&mut reg.mask)
                .with_depth(&mut reg.depth)
                .with_rgb(&mut reg.rgb)
                .with_ids(&mut reg.ids)
                .with_vertex_scratch(verts_for(&mut reg.verts, &mesh));
            render(&mesh, &pose, &reg.k, &mut t, &cfg)?;
            all_masks.push(reg.mask.clone());
            instances.push(FrameInstance {
                obj_id: obj.obj_id,
                object_index: oi,
                pose,
                bbox_obj: [-1; 4],
                bbox_visib: [-1; 4],
                px_count_all: 0,
                px_count_visib: 0,
                visib_fract: 0.0,
            });
        }
        // With shadows on, `reg.mask` becomes a label image: each thing drawn
        // (targets, occluders, clutter) has its own value, for its shadow.
        let shadows = self.cfg.shadow.enabled();
        let mut label = 0u8;
        if shadows {
            reg.mask.fill(0);
            for all in &all_masks {
                let Some(l) = next_label(&mut label) else {
                    break;
                };
                for (m, &a) in reg.mask.iter_mut().zip(all) {
                    if a > 0 {
                        *m = l;
                    }
                }
            }
        }
        if !self.occluders.is_empty() && rng.chance(self.cfg.occluder_prob) && !instances.is_empty()
        {
            let n_occ = 1 + rng.below(self.cfg.max_occluders.max(1));
            for _ in 0..n_occ {
                let target = &instances[rng.below(instances.len())];
                let obj = &self.objects[target.object_index];
                let occ = &self.occluders[rng.below(self.occluders.len())];
                let pose = self.occluder_pose(&mut rng, &target.pose, obj.diameter_mm, occ);
                let mut cfg = RenderConfig::default().lighting(light).object_id(NO_ID);
                let mesh = mesh_ref(&occ.mesh)?;
                let mut t = RenderTarget::new(w, h)
                    .with_depth(&mut reg.depth)
                    .with_rgb(&mut reg.rgb)
                    .with_ids(&mut reg.ids)
                    .with_vertex_scratch(verts_for(&mut reg.verts, &mesh));
                if let Some(l) = shadows.then(|| next_label(&mut label)).flatten() {
                    cfg = cfg.mask_value(l);
                    t = t.with_mask(&mut reg.mask);
                }
                // An occluder crossing the near plane is simply clipped.
                render(&mesh, &pose, &reg.k, &mut t, &cfg)?;
            }
        }
        let frame_box = Box2 {
            u_min: 0.0,
            v_min: 0.0,
            u_max: w as f64,
            v_max: h as f64,
        };
        let clutter = self.draw_distractors(&mut rng, &frame_box, None);
        let labels = shadows.then_some(&mut label);
        self.render_distractors(&clutter, &mut reg, light, None, labels)?;
        if let Some(shadow) = self.cfg.shadow.draw(&mut rng) {
            let canvas = PixelRect { x0: 0, y0: 0, w, h };
            let labels = LabelImage {
                labels: &reg.mask,
                w,
                h,
            };
            let depth = &reg.depth;
            let photo = |x: usize, y: usize| depth[y * w + x] == 0.0;
            shadow.cast(labels, canvas, &mut reg.rgb, photo, &mut Vec::new());
        }
        for (n, inst) in instances.iter_mut().enumerate() {
            let id = (n + 1) as u16;
            let all = &all_masks[n];
            inst.px_count_all = all.iter().filter(|&&m| m > 0).count() as u32;
            inst.px_count_visib = reg.ids.iter().filter(|&&i| i == id).count() as u32;
            inst.visib_fract = if inst.px_count_all > 0 {
                f64::from(inst.px_count_visib) / f64::from(inst.px_count_all)
            } else {
                0.0
            };
            inst.bbox_obj = pixel_box(w, h, |i| all[i] > 0);
            inst.bbox_visib = pixel_box(w, h, |i| reg.ids[i] == id);
        }
        let mut scratch = Vec::new();
        augment(
            &mut reg.rgb,
            w,
            h,
            &self.cfg.augment,
            &mut rng,
            &mut scratch,
        );
        Ok(FrameSample {
            rgb: reg.rgb,
            visible: reg.ids,
            instances,
        })
    }

    /// A window sample of object `obj_index` (paper §3.2, §3.3, §3.5).
    pub fn window(
        &self,
        seed: u64,
        index: u64,
        obj_index: usize,
    ) -> Result<WindowSample, GeomError> {
        let mut rng = Self::rng(seed, index, 2);
        self.window_with(&mut rng, obj_index, true)
    }

    /// An unmirrored window sample of object `obj_index`, as the range
    /// classifier sees it at run time (its target is `range`).
    pub fn classifier_window(
        &self,
        seed: u64,
        index: u64,
        obj_index: usize,
    ) -> Result<WindowSample, GeomError> {
        let mut rng = Self::rng(seed, index, 4);
        self.window_with(&mut rng, obj_index, false)
    }

    /// A refiner sample of object `obj_index`: the window (unmirrored) and
    /// the renderings of a pose perturbed by up to `p`.
    pub fn refiner(
        &self,
        seed: u64,
        index: u64,
        obj_index: usize,
        p: &Perturbation,
    ) -> Result<RefinerSample, GeomError> {
        let mut rng = Self::rng(seed, index, 3);
        let base = self.window_with(&mut rng, obj_index, false)?;
        let obj = &self.objects[obj_index];
        let axis = rng.unit_vector();
        let angle = rng.uniform(0.0, p.max_rot_deg).to_radians();
        let d = obj.diameter_mm;
        let dt = Vector3::new(
            rng.uniform(-1.0, 1.0) * p.max_shift_fraction * d,
            rng.uniform(-1.0, 1.0) * p.max_shift_fraction * d,
            rng.uniform(-1.0, 1.0) * p.max_depth_fraction * base.pose.cam_t_obj.z,
        );
        let perturbed = ObjToCam::new(
            Rotation3::from_axis_angle(&axis, angle) * base.pose.cam_r_obj,
            base.pose.cam_t_obj + dt,
        );
        let s = base.window.size_px;
        let kw = base.window.intrinsics(&self.cfg.k)?;
        let mut mask = vec![0u8; s * s];
        let mut depth = vec![0f32; s * s];
        let mut rgb = vec![0u8; s * s * 3];
        let mut t = RenderTarget::new(s, s)
            .with_mask(&mut mask)
            .with_depth(&mut depth)
            .with_rgb(&mut rgb);
        t.clear([0, 0, 0]);
        render(
            &obj.mesh_ref()?,
            &perturbed,
            &kw,
            &mut t,
            &RenderConfig::default(),
        )?;
        let perturbed_corners_win = project_corners(&obj.bbox, &perturbed, &kw)?;
        Ok(RefinerSample {
            base,
            perturbed,
            render_mask: mask,
            render_rgb: rgb,
            perturbed_corners_win,
        })
    }

    fn window_with(
        &self,
        rng: &mut Pcg32,
        obj_index: usize,
        allow_mirror: bool,
    ) -> Result<WindowSample, GeomError> {
        let obj = self.objects.get(obj_index).ok_or(GeomError::OutOfRange)?;
        let k = self.cfg.k;
        let rule = self.cfg.window;
        // Where in the frame the object is: anywhere, so perspective varies.
        let uv = Point2::new(
            rng.uniform(0.15, 0.85) * self.cfg.width as f64,
            rng.uniform(0.15, 0.85) * self.cfg.height as f64,
        );
        let pose = self.sampler.pose_at(rng, &uv, &k);
        let full = Box2::from_points(&project_corners(&obj.bbox, &pose, &k)?)?;
        // A square region that holds every jittered window.
        let side_box = full.width().max(full.height()).max(4.0);
        let region_side =
            side_box * rule.margin * rule.scale_jitter.1 * (1.0 + 2.0 * rule.shift_fraction) + 4.0;
        // The window's scale jitter, drawn now so that the region is
        // rendered at WINDOW_OVERSAMPLE times the window's resolution.
        let s_jit = rule.draw_scale(rng);
        let q =
            (WINDOW_OVERSAMPLE * rule.size_px as f64 / (rule.margin * s_jit * side_box)).min(1.0);
        let n = ((region_side * q).ceil() as usize).max(8);
        let region = Window::centered(&full.center(), region_side, n)?;
        let mut reg = Region::new(n, n, region.intrinsics(&k)?);
        // The photo crop is drawn now (the same draws as a frame's) but
        // painted only under the window's footprint, once that is known.
        let bg = self.backgrounds.draw(rng, n, n);
        let light = self.cfg.light.sample(rng);
        let cfg = RenderConfig::default()
            .lighting(self.cfg.light.tint_object(light, rng))
            .object_id(1);
        // With shadows on, `reg.mask` is a label image as in a frame: the
        // object is label 1, then each occluder and distractor its own.
        let shadows = self.cfg.shadow.enabled();
        let mut label = 0u8;
        {
            let mesh = obj.mesh_ref()?;
            let mut t = RenderTarget::new(n, n)
                .with_depth(&mut reg.depth)
                .with_rgb(&mut reg.rgb)
                .with_ids(&mut reg.ids)
                .with_vertex_scratch(verts_for(&mut reg.verts, &mesh));
            if shadows {
                label = 1;
                t = t.with_mask(&mut reg.mask);
            }
            render(&mesh, &pose, &reg.k, &mut t, &cfg)?;
        }
        // The object is the first thing drawn, so every pixel it covers has
        // its id: these are the pixels of its full mask.
        let px_all = reg.ids.iter().filter(|&&i| i == 1).count();
        if px_all == 0 {
            return Err(GeomError::Degenerate);
        }
        // Clutter behind the object, around it in the region.
        let around = Box2 {
            u_min: region.origin_px.x,
            v_min: region.origin_px.y,
            u_max: region.origin_px.x + region_side,
            v_max: region.origin_px.y + region_side,
        };
        let behind_mm = pose.cam_t_obj.z + 0.5 * obj.diameter_mm;
        // Drawn now, rendered once the window is known, only under its
        // footprint: behind the object, they change none of its pixels, so
        // neither the occluders' coverage test nor the window.
        let clutter = self.draw_distractors(rng, &around, Some(behind_mm));
        // Occluders: keep the object at least (1 − max_occlusion) visible.
        if !self.occluders.is_empty() && rng.chance(self.cfg.occluder_prob) {
            let n_occ = 1 + rng.below(self.cfg.max_occluders.max(1));
            let mut visible = px_all;
            for _ in 0..n_occ {
                let occ = &self.occluders[rng.below(self.occluders.len())];
                let mesh = mesh_ref(&occ.mesh)?;
                for _ in 0..OCCLUDER_TRIES {
                    let occ_pose = self.occluder_pose(rng, &pose, obj.diameter_mm, occ);
                    let mut oc = RenderConfig::default().lighting(light).object_id(NO_ID);
                    // The label this try would take (kept only if it stays).
                    let mut try_label = label;
                    let l = shadows.then(|| next_label(&mut try_label)).flatten();
                    if let Some(l) = l {
                        oc = oc.mask_value(l);
                    }
                    // A try writes only inside the box of its projection:
                    // that part is kept, to be put back if the try hides
                    // too much (the scissor makes sure nothing else moves).
                    let rect = touched_rect(&occ.mesh, &occ_pose, &reg.k, n, oc.near_mm);
                    let kept = RectCopy::of(&reg, &rect);
                    let mut t = RenderTarget::new(n, n)
                        .with_depth(&mut reg.depth)
                        .with_rgb(&mut reg.rgb)
                        .with_ids(&mut reg.ids)
                        .with_vertex_scratch(verts_for(&mut reg.verts, &mesh))
                        .with_scissor(rect.x0, rect.y0, rect.w, rect.h);
                    if l.is_some() {
                        t = t.with_mask(&mut reg.mask);
                    }
                    render(&mesh, &occ_pose, &reg.k, &mut t, &oc)?;
                    let now = visible - kept.object_px + count_id(&reg.ids, n, &rect, 1);
                    if now as f64 >= (1.0 - self.cfg.max_occlusion) * px_all as f64 {
                        visible = now;
                        label = try_label;
                        break;
                    }
                    kept.restore(&mut reg);
                }
            }
        }
        let visible = reg.ids.iter().filter(|&&i| i == 1).count();
        let visib_fract = visible as f64 / px_all as f64;
        // The window the segmentation would give: visible centroid and box.
        let (cen_r, box_r) = visible_centroid_box(&reg.ids, n, 1).ok_or(GeomError::Degenerate)?;
        let cen = region.to_image(&cen_r);
        let box_img = Box2 {
            u_min: region.to_image(&Point2::new(box_r.u_min, box_r.v_min)).x,
            v_min: region.to_image(&Point2::new(box_r.u_min, box_r.v_min)).y,
            u_max: region.to_image(&Point2::new(box_r.u_max, box_r.v_max)).x,
            v_max: region.to_image(&Point2::new(box_r.u_max, box_r.v_max)).y,
        };
        let window = rule.jittered_at_scale(&cen, &box_img, s_jit, rng)?;
        // Symmetry: the pose the net must predict (paper §3.3).
        let red = obj.symmetry.reduce(&pose)?;
        let mirrored = allow_mirror && red.mirrored;
        let (target_pose, range) = if allow_mirror {
            (red.pose, red.range)
        } else {
            (pose, red.range)
        };
        let kw = window.intrinsics(&k)?;
        let corners_win = if mirrored {
            let unmirrored = bb8_core::mirror::mirror_pose(&red.pose, plane_of(&obj.symmetry));
            let c = project_corners(&obj.bbox, &unmirrored, &kw)?;
            mirror_corners(&c, window.size_px as u32, plane_of(&obj.symmetry))?
        } else {
            project_corners(&obj.bbox, &target_pose, &kw)?
        };
        let s = window.size_px;
        // Window pixel x is centred at image u = o_w + (x + 0.5) / s_w, which
        // is region pixel (u − o_r)·s_r − 0.5.
        let q_r = region.scale;
        let origin = Point2::new(
            (window.origin_px.x - region.origin_px.x) * q_r - 0.5,
            (window.origin_px.y - region.origin_px.y) * q_r - 0.5,
        );
        let scale = window.scale / q_r;
        // Camera noise on the region pixels the window reads (as a real camera
        // would add it), then the run-time resampler into the window.
        let crop = footprint(&origin, s as f64 / scale, n);
        let labels = shadows.then_some(&mut label);
        self.render_distractors(&clutter, &mut reg, light, Some(&crop), labels)?;
        let mut crop_rgb = copy_rect(&crop, &reg.rgb, n, 3);
        // The background only where the window reads it and nothing was drawn.
        self.paint_background(bg.as_ref(), &crop, &reg.depth, n, &mut crop_rgb);
        let mut scratch = Vec::new();
        if let Some(shadow) = self.cfg.shadow.draw(rng) {
            let labels = LabelImage {
                labels: &reg.mask,
                w: n,
                h: n,
            };
            let depth = &reg.depth;
            let photo = |x: usize, y: usize| depth[y * n + x] == 0.0;
            shadow.cast(labels, crop, &mut crop_rgb, photo, &mut Vec::new());
        }
        augment(
            &mut crop_rgb,
            crop.w,
            crop.h,
            &self.cfg.augment,
            rng,
            &mut scratch,
        );
        let spec = ResampleSpec {
            origin_px: Point2::new(origin.x - crop.x0 as f64, origin.y - crop.y0 as f64),
            scale_u: scale,
            scale_v: scale,
            out_w: s,
            out_h: s,
            mirror: mirrored,
        };
        let mut rgb = vec![0u8; s * s * 3];
        resample_rgb8(&crop_rgb, crop.w, crop.h, &spec, &mut rgb)?;
        Ok(WindowSample {
            obj_id: obj.obj_id,
            rgb,
            window,
            pose,
            target_pose,
            corners_win,
            range,
            mirrored,
            visib_fract,
        })
    }

    /// Paints the background into `crop_rgb` (the pixels `crop` of an
    /// `n`-wide region whose depth buffer is `depth_mm`) where nothing was
    /// drawn (depth 0): the photo crop `bg`, or grey without photos, the
    /// bytes a background painted first would have left there.
    fn paint_background(
        &self,
        bg: Option<&BackgroundCrop>,
        crop: &PixelRect,
        depth_mm: &[f32],
        n: usize,
        crop_rgb: &mut [u8],
    ) {
        let empty = |i: usize| depth_mm.get(i).is_some_and(|&d| d == 0.0);
        match bg {
            Some(bg) => self.backgrounds.paint(bg, crop, crop_rgb, empty),
            None => {
                for (y, row) in (crop.y0..).zip(crop_rgb.chunks_exact_mut(crop.w * 3)) {
                    for (x, px) in (crop.x0..).zip(row.chunks_exact_mut(3)) {
                        if empty(y * n + x) {
                            px.fill(NO_PHOTO_GREY);
                        }
                    }
                }
            }
        }
    }

    fn background(&self, rng: &mut Pcg32, reg: &mut Region) {
        if self.backgrounds.is_empty() {
            reg.rgb.fill(NO_PHOTO_GREY);
        } else {
            self.backgrounds
                .sample_into(rng, &mut reg.rgb, reg.w, reg.h);
        }
        reg.depth.fill(0.0);
        reg.ids.fill(NO_ID);
        reg.mask.fill(0);
    }

    /// Draws 1..=`max_distractors` distractors (with probability
    /// `distractor_prob`) centred at uniform image points of `area_px`, at a
    /// depth from the pose prior or, with `behind_mm`, beyond that depth:
    /// each one's index in the distractors, its pose and its tone.
    fn draw_distractors(
        &self,
        rng: &mut Pcg32,
        area_px: &Box2,
        behind_mm: Option<f64>,
    ) -> Vec<Clutter> {
        if self.distractors.is_empty()
            || self.cfg.max_distractors == 0
            || !rng.chance(self.cfg.distractor_prob)
        {
            return Vec::new();
        }
        let n = 1 + rng.below(self.cfg.max_distractors);
        (0..n)
            .map(|_| {
                let i = rng.below(self.distractors.len());
                let d = &self.distractors[i];
                let uv = Point2::new(
                    rng.uniform(area_px.u_min, area_px.u_max),
                    rng.uniform(area_px.v_min, area_px.v_max),
                );
                let z = match behind_mm {
                    Some(z0) => z0 + d.radius_mm + rng.uniform(0.0, CLUTTER_BEHIND_SPREAD_MM),
                    None => self.sampler.distance_mm(rng),
                }
                .max(nearest_paste_depth_mm(d.radius_mm));
                let pose = place_at(
                    Rotation3::from_axis_angle(
                        &rng.unit_vector(),
                        rng.uniform(0.0, core::f64::consts::TAU),
                    ),
                    &uv,
                    z,
                    &self.cfg.k,
                );
                let tone = self.palette.draw_tone(rng, &self.cfg.recolor);
                Clutter {
                    index: i,
                    pose,
                    tone,
                }
            })
            .collect()
    }

    /// Renders the distractors of [`draw_distractors`](Self::draw_distractors)
    /// into `reg` (no ids), only inside `scissor` when one is given; with
    /// `labels` (the last label taken), each one also gets the next label in
    /// `reg.mask`, for its shadow.
    fn render_distractors(
        &self,
        clutter: &[Clutter],
        reg: &mut Region,
        light: Lighting,
        scissor: Option<&PixelRect>,
        mut labels: Option<&mut u8>,
    ) -> Result<(), GeomError> {
        for c in clutter {
            let mut cfg = RenderConfig::default().lighting(light).object_id(NO_ID);
            let label = labels.as_deref_mut().and_then(next_label);
            let d = self.distractors.get(c.index).ok_or(GeomError::OutOfRange)?;
            let mut mesh = mesh_ref(&d.mesh)?;
            if let Some(tone) = c.tone {
                let n = d.mesh.positions_mm.len();
                recolour_into(d.mesh.colors_rgb.as_deref(), n, tone, &mut reg.colours);
                mesh = mesh.with_colors(&reg.colours)?;
            }
            let mut t = RenderTarget::new(reg.w, reg.h)
                .with_depth(&mut reg.depth)
                .with_rgb(&mut reg.rgb)
                .with_ids(&mut reg.ids)
                .with_vertex_scratch(verts_for(&mut reg.verts, &mesh));
            if let Some(r) = scissor {
                t = t.with_scissor(r.x0, r.y0, r.w, r.h);
            }
            if let Some(l) = label {
                cfg = cfg.mask_value(l);
                t = t.with_mask(&mut reg.mask);
            }
            render(&mesh, &c.pose, &reg.k, &mut t, &cfg)?;
        }
        Ok(())
    }

    /// A pose for an occluder between the camera and the object, near the
    /// object's line of sight so that it covers part of it.
    fn occluder_pose(
        &self,
        rng: &mut Pcg32,
        obj_pose: &ObjToCam,
        obj_diameter_mm: f64,
        occ: &Occluder,
    ) -> ObjToCam {
        let z_obj = obj_pose.cam_t_obj.z;
        let gap = obj_diameter_mm * 0.5 + occ.radius_mm + rng.uniform(0.0, 150.0);
        let z = (z_obj - gap).max(nearest_paste_depth_mm(occ.radius_mm));
        // Lateral offset (at the occluder's depth) of up to the two radii.
        let reach = (obj_diameter_mm * 0.5 * z / z_obj + occ.radius_mm) * 0.9;
        let dir = rng.uniform(0.0, core::f64::consts::TAU);
        let r = reach * rng.uniform(0.3, 1.0);
        let c = obj_pose.cam_t_obj * (z / z_obj);
        let center = Point3::new(c.x + r * dir.cos(), c.y + r * dir.sin(), z);
        let uv = self.cfg.k.project_unchecked(&center);
        place_at(self.sampler.rotation(rng), &uv, z, &self.cfg.k)
    }
}

/// Region pixels kept around a window's footprint: the resampler's bilinear
/// neighbours and supersamples reach 1 px past it, and a blur of up to
/// `AugmentConfig::default().blur_sigma_px` = 1.2 px has a radius of ⌈3σ⌉ = 4 px,
/// so the augmented pixels under the window match those of the whole region.
const FOOTPRINT_MARGIN_PX: usize = 6;

/// The pixels of an `n × n` region that a mesh at `pose` can cover: the box
/// of its projected vertices (pixel centres inside it, 1 px more on each
/// side), clamped to the region; all of the region when a vertex is not in
/// front of the near plane (`near_mm`), where a clipped triangle may reach
/// anywhere.
fn touched_rect(mesh: &Mesh, pose: &ObjToCam, k: &Intrinsics, n: usize, near_mm: f64) -> PixelRect {
    let all = PixelRect {
        x0: 0,
        y0: 0,
        w: n,
        h: n,
    };
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in &mesh.positions_mm {
        let c = pose.cam_r_obj * p + pose.cam_t_obj;
        if c.z.is_nan() || c.z <= near_mm {
            return all;
        }
        let uv = k.project_unchecked(&c);
        for a in 0..2 {
            lo[a] = lo[a].min(uv[a]);
            hi[a] = hi[a].max(uv[a]);
        }
    }
    if !(lo.iter().chain(&hi).all(|v| v.is_finite())) {
        return all;
    }
    let first = |v: f64| (v.floor() - 1.0).clamp(0.0, n as f64) as usize;
    let end = |v: f64| (v.ceil() + 2.0).clamp(0.0, n as f64) as usize;
    let (x0, y0) = (first(lo[0]), first(lo[1]));
    let (x1, y1) = (end(hi[0]).max(x0), end(hi[1]).max(y0));
    PixelRect {
        x0,
        y0,
        w: x1 - x0,
        h: y1 - y0,
    }
}

/// Pixels of `rect` in an `n`-wide id buffer that hold `id`.
fn count_id(ids: &[u16], n: usize, rect: &PixelRect, id: u16) -> usize {
    (rect.y0..rect.y0 + rect.h)
        .map(|y| {
            let at = y * n + rect.x0;
            ids[at..at + rect.w].iter().filter(|&&i| i == id).count()
        })
        .sum()
}

/// A copy of the depth, colour and ids of a rectangle of a region, to put
/// back, and how many of its pixels held the object (id 1).
struct RectCopy {
    rect: PixelRect,
    depth: Vec<f32>,
    rgb: Vec<u8>,
    ids: Vec<u16>,
    /// The shadow labels (see [`SceneGenerator::window`]).
    mask: Vec<u8>,
    object_px: usize,
}

impl RectCopy {
    fn of(reg: &Region, rect: &PixelRect) -> Self {
        let n = reg.w;
        Self {
            rect: *rect,
            depth: copy_rect(rect, &reg.depth, n, 1),
            rgb: copy_rect(rect, &reg.rgb, n, 3),
            ids: copy_rect(rect, &reg.ids, n, 1),
            mask: copy_rect(rect, &reg.mask, n, 1),
            object_px: count_id(&reg.ids, n, rect, 1),
        }
    }

    fn restore(&self, reg: &mut Region) {
        let (n, r) = (reg.w, &self.rect);
        paste_rect(r, &self.depth, &mut reg.depth, n, 1);
        paste_rect(r, &self.rgb, &mut reg.rgb, n, 3);
        paste_rect(r, &self.ids, &mut reg.ids, n, 1);
        paste_rect(r, &self.mask, &mut reg.mask, n, 1);
    }
}

/// The pixels of `rect` out of an `n`-wide image of `ch` values per pixel.
fn copy_rect<T: Copy>(rect: &PixelRect, img: &[T], n: usize, ch: usize) -> Vec<T> {
    let mut out = Vec::with_capacity(rect.w * rect.h * ch);
    for y in rect.y0..rect.y0 + rect.h {
        let at = (y * n + rect.x0) * ch;
        out.extend_from_slice(&img[at..at + rect.w * ch]);
    }
    out
}

/// Writes `part` (from [`copy_rect`] with the same arguments) back.
fn paste_rect<T: Copy>(rect: &PixelRect, part: &[T], img: &mut [T], n: usize, ch: usize) {
    let row = rect.w * ch;
    for (y, src) in (rect.y0..).zip(part.chunks_exact(row.max(1))) {
        let at = (y * n + rect.x0) * ch;
        img[at..at + row].copy_from_slice(src);
    }
}

/// The part of an `n × n` region that a square window with top-left sample
/// position `origin` and a side of `side` region pixels reads, with
/// [`FOOTPRINT_MARGIN_PX`] around it, clamped to the region (never empty).
fn footprint(origin: &Point2<f64>, side: f64, n: usize) -> PixelRect {
    let m = FOOTPRINT_MARGIN_PX as f64;
    let lo = |o: f64| ((o - m).floor().max(0.0) as usize).min(n - 1);
    let hi = |o: f64| ((o + side + m).ceil().max(0.0) as usize + 1).min(n);
    let (x0, y0) = (lo(origin.x), lo(origin.y));
    let (x1, y1) = (hi(origin.x).max(x0 + 1), hi(origin.y).max(y0 + 1));
    PixelRect {
        x0,
        y0,
        w: x1 - x0,
        h: y1 - y0,
    }
}

fn plane_of(s: &Symmetry) -> bb8_core::mirror::MirrorPlane {
    s.axis()
        .map_or(bb8_core::mirror::MirrorPlane::X, |a| a.mirror)
}

/// BOP `[x, y, w, h]` box of the pixels where `hit(i)`, or −1s when none;
/// like bop_toolkit's `calc_2d_bbox`, `w = x_max − x_min` (no +1).
fn pixel_box(w: usize, h: usize, hit: impl Fn(usize) -> bool) -> [i32; 4] {
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for y in 0..h {
        for x in 0..w {
            if hit(y * w + x) {
                x0 = x0.min(x);
                y0 = y0.min(y);
                x1 = x1.max(x);
                y1 = y1.max(y);
            }
        }
    }
    if x0 == usize::MAX {
        return [-1; 4];
    }
    [
        x0 as i32,
        y0 as i32,
        (x1 - x0 + 1) as i32,
        (y1 - y0 + 1) as i32,
    ]
}

/// Centroid (pixel centres) and outer-edge box of the pixels with `id`.
fn visible_centroid_box(ids: &[u16], n: usize, id: u16) -> Option<(Point2<f64>, Box2)> {
    let (mut sx, mut sy, mut cnt) = (0.0, 0.0, 0usize);
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for (y, row) in ids.chunks_exact(n.max(1)).enumerate() {
        for (x, &v) in row.iter().enumerate() {
            if v == id {
                sx += x as f64;
                sy += y as f64;
                cnt += 1;
                x0 = x0.min(x);
                y0 = y0.min(y);
                x1 = x1.max(x);
                y1 = y1.max(y);
            }
        }
    }
    (cnt > 0).then(|| {
        (
            Point2::new(sx / cnt as f64, sy / cnt as f64),
            Box2 {
                u_min: x0 as f64 - 0.5,
                v_min: y0 as f64 - 0.5,
                u_max: x1 as f64 + 0.5,
                v_max: y1 as f64 + 0.5,
            },
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use bb8_core::symmetry::SymmetryAxis;

    /// A red cube of side 80 mm: its silhouette is the convex hull of its
    /// box corners, which checks corner targets against pixels.
    fn cube(symmetry: Symmetry) -> SynthObject {
        let h = 40.0;
        let positions_mm: Vec<Point3<f64>> = (0..8)
            .map(|i| {
                Point3::new(
                    if i & 4 != 0 { h } else { -h },
                    if i & 2 != 0 { h } else { -h },
                    if i & 1 != 0 { h } else { -h },
                )
            })
            .collect();
        #[rustfmt::skip]
        let faces = vec![
            [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
            [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],
        ];
        let mesh = Mesh {
            positions_mm,
            colors_rgb: Some(vec![[255, 0, 0]; 8]),
            faces,
            ..Default::default()
        };
        SynthObject {
            obj_id: 3,
            bbox: mesh.bbox_mm().unwrap(),
            diameter_mm: 2.0 * h * 3f64.sqrt(),
            mesh,
            symmetry,
        }
    }

    fn generator(symmetry: Symmetry) -> SceneGenerator {
        let cfg = SceneConfig::lmo().augment(AugmentConfig::none());
        SceneGenerator::new(vec![cube(symmetry)], vec![], BackgroundBank::default(), cfg).unwrap()
    }

    /// Whether p lies inside the convex hull of pts, at least `margin` px from its edges
    /// (`margin` < 0: within −margin px outside).
    fn inside_hull(pts: &Corners2, p: &Point2<f64>, margin: f64) -> bool {
        // Gift-wrap the hull (8 points).
        let mut hull: Vec<Point2<f64>> = Vec::new();
        let start = (0..8)
            .min_by(|&a, &b| pts[a].x.total_cmp(&pts[b].x))
            .unwrap();
        let mut cur = start;
        loop {
            hull.push(pts[cur]);
            let mut next = (cur + 1) % 8;
            for j in 0..8 {
                let a = pts[next] - pts[cur];
                let b = pts[j] - pts[cur];
                if a.x * b.y - a.y * b.x < 0.0 {
                    next = j;
                }
            }
            cur = next;
            if cur == start || hull.len() > 8 {
                break;
            }
        }
        let n = hull.len();
        (0..n).all(|i| {
            let (a, b) = (hull[i], hull[(i + 1) % n]);
            let e = b - a;
            let d = (e.x * (p.y - a.y) - e.y * (p.x - a.x)) / e.norm();
            d >= margin
        })
    }

    fn check_alignment(s: &WindowSample) {
        let n = s.window.size_px;
        let (mut inside, mut outside) = (0, 0);
        for y in 0..n {
            for x in 0..n {
                let p = Point2::new(x as f64, y as f64);
                let px = &s.rgb[(y * n + x) * 3..(y * n + x) * 3 + 3];
                if inside_hull(&s.corners_win, &p, 1.5) {
                    assert!(
                        px[0] > px[1] + 20 && px[1] < 60,
                        "({x},{y}) inside but {px:?}"
                    );
                    inside += 1;
                } else if !inside_hull(&s.corners_win, &p, -1.5) {
                    assert_eq!(px, [128, 128, 128], "({x},{y}) outside but {px:?}");
                    outside += 1;
                }
            }
        }
        assert!(inside > 50 && outside > 50, "{inside} {outside}");
    }

    #[test]
    fn window_corners_frame_the_rendered_object() {
        let g = generator(Symmetry::None);
        for i in 0..8 {
            let s = g.window(1, i, 0).unwrap();
            assert!(!s.mirrored && s.range == PoseRange::R1);
            check_alignment(&s);
        }
    }

    #[test]
    fn mirrored_windows_keep_corners_on_the_object() {
        let axis = SymmetryAxis::new(
            Vector3::z(),
            Point3::origin(),
            bb8_core::mirror::MirrorPlane::X,
        )
        .unwrap();
        let g = generator(Symmetry::discrete(axis, 2).unwrap());
        let mut mirrored = 0;
        for i in 0..16 {
            let s = g.window(2, i, 0).unwrap();
            mirrored += usize::from(s.mirrored);
            assert_eq!(s.mirrored, s.range.mirrored());
            check_alignment(&s);
        }
        assert!(mirrored > 0 && mirrored < 16, "{mirrored}");
    }

    #[test]
    fn samples_are_deterministic() {
        let g = generator(Symmetry::None);
        assert_eq!(
            g.window(5, 9, 0).unwrap().rgb,
            g.window(5, 9, 0).unwrap().rgb
        );
        assert_ne!(
            g.window(5, 9, 0).unwrap().rgb,
            g.window(5, 10, 0).unwrap().rgb
        );
        let a = g.frame(5, 3, &[0]).unwrap();
        assert_eq!(a.rgb, g.frame(5, 3, &[0]).unwrap().rgb);
    }

    #[test]
    fn resampling_the_footprint_equals_resampling_the_region() {
        let n = 97;
        let mut rng = Pcg32::new(3, 3);
        let region: Vec<u8> = (0..n * n * 3).map(|_| rng.below(256) as u8).collect();
        for (ox, oy, scale, mirror) in [
            (10.3, 20.7, 0.5, false),
            (-3.0, 40.0, 0.37, true),
            (60.5, 61.2, 0.9, false),
            (0.0, 0.0, 2.0, true),
            (70.0, -1.5, 0.6, false),
        ] {
            let s = 24;
            let origin = Point2::new(ox, oy);
            let crop = footprint(&origin, s as f64 / scale, n);
            let spec = |o: Point2<f64>| ResampleSpec {
                origin_px: o,
                scale_u: scale,
                scale_v: scale,
                out_w: s,
                out_h: s,
                mirror,
            };
            let mut want = vec![0u8; s * s * 3];
            resample_rgb8(&region, n, n, &spec(origin), &mut want).unwrap();
            let mut got = vec![0u8; s * s * 3];
            let o = Point2::new(ox - crop.x0 as f64, oy - crop.y0 as f64);
            resample_rgb8(
                &copy_rect(&crop, &region, n, 3),
                crop.w,
                crop.h,
                &spec(o),
                &mut got,
            )
            .unwrap();
            assert_eq!(got, want, "{ox} {oy} {scale} {mirror}");
            assert!(crop.x0 + crop.w <= n && crop.y0 + crop.h <= n);
        }
    }

    #[test]
    fn frame_instances_have_consistent_counts() {
        let g = generator(Symmetry::None);
        let f = g.frame(3, 1, &[0]).unwrap();
        let inst = &f.instances[0];
        assert!(inst.px_count_visib > 0 && inst.px_count_visib <= inst.px_count_all);
        assert!(
            (inst.visib_fract - 1.0).abs() < 1e-12,
            "no occluders: fully visible"
        );
        let cov = f.coverage(0, 640, 480, 64, 48);
        let covered: f32 = cov.iter().sum::<f32>() * 100.0;
        assert!((covered - inst.px_count_visib as f32).abs() < 1.0);
    }

    #[test]
    fn clustered_frames_put_the_objects_together() {
        let cube = || cube(Symmetry::None);
        let with = |cluster_prob: f64| {
            let mut cfg = SceneConfig::lmo().augment(AugmentConfig::none());
            cfg.cluster_prob = cluster_prob;
            SceneGenerator::new(
                vec![cube(), cube(), cube()],
                vec![],
                BackgroundBank::default(),
                cfg,
            )
            .unwrap()
        };
        // The largest distance between two of a frame's object centres in the image [px].
        let spread = |f: &FrameSample| {
            let uv: Vec<Point2<f64>> = f
                .instances
                .iter()
                .map(|i| {
                    SceneConfig::lmo()
                        .k
                        .project_unchecked(&Point3::from(i.pose.cam_t_obj))
                })
                .collect();
            let mut d: f64 = 0.0;
            for a in &uv {
                for b in &uv {
                    d = d.max((a - b).norm());
                }
            }
            d
        };
        let (apart, together) = (with(0.0), with(1.0));
        // The square's diagonal bounds a clustered frame; spread-out frames exceed it often.
        let bound = 2.0 * CLUSTER_HALF_SPREAD * (640.0f64.hypot(480.0));
        let mut wider = 0;
        for i in 0..20 {
            let f = together.frame(7, i, &[0, 1, 2]).unwrap();
            assert!(spread(&f) <= bound + 1e-6, "frame {i}: {}", spread(&f));
            if spread(&apart.frame(7, i, &[0, 1, 2]).unwrap()) > bound {
                wider += 1;
            }
        }
        assert!(wider >= 5, "only {wider} of 20 spread-out frames are wider");
        let mut bad = SceneConfig::lmo();
        bad.max_occlusion = 0.99;
        assert!(
            SceneGenerator::new(vec![cube()], vec![], BackgroundBank::default(), bad)
                .unwrap_err()
                .contains("largest occlusion")
        );
    }

    #[test]
    fn shadows_darken_only_the_photo_and_change_nothing_else() {
        let with = |prob: f64| {
            let mut cfg = SceneConfig::lmo().augment(AugmentConfig::none());
            cfg.shadow = ShadowConfig {
                prob,
                opacity: (0.5, 0.5),
            };
            cfg.occluder_prob = 1.0;
            let objects = vec![cube(Symmetry::None), cube(Symmetry::None)];
            let occluders = super::super::primitives::primitive_distractors(3, 2).unwrap();
            SceneGenerator::new(objects, occluders, BackgroundBank::default(), cfg)
                .unwrap()
                .with_distractors(super::super::primitives::primitive_distractors(6, 1).unwrap())
        };
        let (plain, shaded) = (with(0.0), with(1.0));
        let (mut darker_frames, mut darker_windows) = (0, 0);
        for i in 0..6 {
            let (a, b) = (
                plain.frame(3, i, &[0, 1]).unwrap(),
                shaded.frame(3, i, &[0, 1]).unwrap(),
            );
            assert_eq!(a.visible, b.visible, "frame {i}: the same scene");
            for (n, (pa, pb)) in a.rgb.chunks(3).zip(b.rgb.chunks(3)).enumerate() {
                if a.visible[n] != 0 {
                    assert_eq!(pa, pb, "frame {i}: an object's pixel changed");
                }
                assert!(
                    pa.iter().zip(pb).all(|(x, y)| y <= x),
                    "frame {i}: brighter"
                );
            }
            darker_frames += usize::from(a.rgb != b.rgb);
            let (wa, wb) = (
                plain.window(3, i, 0).unwrap(),
                shaded.window(3, i, 0).unwrap(),
            );
            assert_eq!(wa.corners_win, wb.corners_win);
            assert!(
                wa.rgb.iter().zip(&wb.rgb).all(|(x, y)| y <= x),
                "window {i}"
            );
            darker_windows += usize::from(wa.rgb != wb.rgb);
        }
        assert!(
            darker_frames >= 5 && darker_windows >= 5,
            "{darker_frames} {darker_windows}"
        );
        let mut bad = SceneConfig::lmo();
        bad.shadow.opacity = (0.2, 1.0);
        assert!(SceneGenerator::new(
            vec![cube(Symmetry::None)],
            vec![],
            BackgroundBank::default(),
            bad
        )
        .unwrap_err()
        .contains("shadow opacity"));
    }

    #[test]
    fn clutter_settings_are_checked() {
        let mut crowded = SceneConfig::lmo();
        crowded.max_distractors = MAX_DISTRACTORS + 1;
        assert_eq!(
            crowded.validate().unwrap_err(),
            "33 distractors per sample: at most 32"
        );
        crowded.max_distractors = MAX_DISTRACTORS;
        assert!(crowded.validate().is_ok());
        crowded.distractor_prob = 1.5;
        assert!(crowded
            .validate()
            .unwrap_err()
            .contains("distractor probability 1.5"));
    }

    fn cluttered(max_distractors: usize) -> SceneGenerator {
        let mut cfg = SceneConfig::lmo().augment(AugmentConfig::none());
        cfg.max_distractors = max_distractors;
        cfg.distractor_prob = 1.0;
        let prims = super::super::primitives::primitive_distractors(6, 1).unwrap();
        SceneGenerator::new(
            vec![cube(Symmetry::None)],
            vec![],
            BackgroundBank::default(),
            cfg,
        )
        .unwrap()
        .with_distractors(prims)
    }

    #[test]
    fn frame_distractors_are_rendered_unlabelled_and_may_hide_targets() {
        let g = cluttered(8);
        let (mut hidden, mut clutter_px) = (0, 0);
        for i in 0..20 {
            let f = g.frame(5, i, &[0]).unwrap();
            let inst = &f.instances[0];
            hidden += usize::from(inst.px_count_visib < inst.px_count_all);
            // Grey background (128) elsewhere: other colours off the target
            // are distractor pixels, and they carry no id.
            clutter_px += (0..640 * 480)
                .filter(|&p| f.visible[p] == 0 && f.rgb[3 * p..3 * p + 3] != [128; 3])
                .count();
            assert!(f.visible.iter().all(|&v| v <= 1));
        }
        assert!(hidden > 0, "some target hidden by clutter");
        assert!(clutter_px > 10_000, "clutter drawn: {clutter_px} px");
    }

    #[test]
    fn window_distractors_stay_behind_the_object() {
        let (g, plain) = (cluttered(4), generator(Symmetry::None));
        let mut differs = 0;
        for i in 0..10 {
            let s = g.window(2, i, 0).unwrap();
            assert!((s.visib_fract - 1.0).abs() < 1e-12, "nothing hides it");
            let p = plain.window(2, i, 0).unwrap();
            differs += usize::from(s.rgb != p.rgb);
        }
        assert!(differs > 0);
        assert_eq!(cluttered(0).window(2, 0, 0).unwrap().rgb, {
            plain.window(2, 0, 0).unwrap().rgb
        });
    }

    #[test]
    fn touched_rect_holds_every_pixel_a_render_writes() {
        let cube = cube(Symmetry::None).mesh;
        let n = 96;
        let k = Intrinsics::new(150.0, 150.0, 40.0, 52.0).unwrap();
        let mut rng = Pcg32::new(5, 5);
        for _ in 0..50 {
            let t = Vector3::new(
                rng.uniform(-150.0, 150.0),
                rng.uniform(-150.0, 150.0),
                rng.uniform(120.0, 900.0),
            );
            let r = Rotation3::from_axis_angle(&rng.unit_vector(), rng.uniform(0.0, 6.3));
            let pose = ObjToCam::new(r, t);
            let rect = touched_rect(&cube, &pose, &k, n, 10.0);
            let mut depth = vec![0f32; n * n];
            let mut t = RenderTarget::new(n, n).with_depth(&mut depth);
            render(
                &mesh_ref(&cube).unwrap(),
                &pose,
                &k,
                &mut t,
                &RenderConfig::default(),
            )
            .unwrap();
            for (i, &d) in depth.iter().enumerate() {
                let (x, y) = (i % n, i / n);
                let inside = (rect.x0..rect.x0 + rect.w).contains(&x)
                    && (rect.y0..rect.y0 + rect.h).contains(&y);
                assert!(d == 0.0 || inside, "{x},{y} outside {rect:?}");
            }
        }
        // A vertex behind the near plane: the whole region.
        let near = ObjToCam::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 30.0));
        let all = touched_rect(&cube, &near, &k, n, 10.0);
        assert_eq!((all.x0, all.y0, all.w, all.h), (0, 0, n, n));
    }

    #[test]
    fn refiner_sample_renders_the_perturbed_pose() {
        let g = generator(Symmetry::None);
        let r = g.refiner(4, 2, 0, &Perturbation::default()).unwrap();
        let n = r.base.window.size_px;
        let covered = r.render_mask.iter().filter(|&&m| m > 0).count();
        assert!(covered > 20);
        // Every mask pixel lies inside the hull of the perturbed corners.
        for y in 0..n {
            for x in 0..n {
                if r.render_mask[y * n + x] > 0 {
                    assert!(inside_hull(
                        &r.perturbed_corners_win,
                        &Point2::new(x as f64, y as f64),
                        -1.0
                    ));
                }
            }
        }
    }
}
