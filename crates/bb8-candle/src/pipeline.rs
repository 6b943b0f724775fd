//! The BB8 run-time pipeline (paper §3): RGB image + intrinsics → 6D poses.
//!
//! ```text
//! frame ─► resize 512×384 ─► coarse f¹ ─► τ₁ ─► largest component (32×24)
//!       ─► fine f² on the active cells' region ─► τ₂ ─► largest component (64×48)
//!       ─► centroid, box ─► window W ─► [classifier k: range, mirror W]
//!       ─► corner net g ─► [un-mirror] ─► EPnP + refinement ─► [π for r3/r4]
//!          (or, RangeChoice::Verifier: W and its mirror both through g and
//!          EPnP, the verifier keeps one; crate::range_choice)
//!       ─► [N × (render the pose ─► refiner h ─► corners += Δ ─► EPnP)]
//! ```
//!
//! The last line is the optional refinement of §3.4 (see [`crate::refine`]),
//! run when [`EstimateOptions::refine_iterations`] > 0.
//!
//! Weights are loaded once; per frame, nothing is read from disk.

use std::collections::BTreeMap;
use std::time::Instant;

use bb8_core::box_depth::{correct_depth, silhouette_box_px, BoxDepth};
use bb8_core::components::{
    label_components, largest_components, threshold, Component, Connectivity, GridSize,
    COARSE_CELL_PX, FINE_CELL_PX,
};
use bb8_core::nalgebra::Point2;
use bb8_core::resample::resample_rgb8;
use bb8_core::symmetry::PoseRange;
use bb8_core::window::Window;
use bb8_core::{
    epnp_corners, Box2, Corners2, Corners3, EpnpConfig, Intrinsics, ObjToCam, Symmetry,
};
use candle_core::{Device, Module, Tensor};

use crate::align::{
    align_contour, align_fine_passes, AlignGradient, AlignScratch, MAX_ALIGN_ROUNDS,
    MAX_FINE_ALIGN_PASSES,
};
use crate::grades::{check_colour_grades, ColourGrade};
#[cfg(doc)]
use crate::grades::{COLOUR_GRADE_GAIN_RANGE, MAX_COLOUR_GRADES};
use crate::mesh::ObjectMesh;
use crate::nets::{SegNet, WindowNet};
use crate::preprocess::{
    graded_tensor, resize_to_tensor, window_to_planes, window_to_tensor, ImageRgb8,
};
use crate::range_choice::{best_range, most_probable, ranges_with_mirroring, RangeChoice};
use crate::refine::{
    RefineCtx, RefineKind, RefineTiming, Refined, RenderScratch, MAX_REFINE_ITERATIONS,
};
use crate::verify::{render_features, AgreementScratch, CandidateFeatures};
use crate::weights::{
    split_thresholds, NetConfig, NetRole, ObjectInfo, WeightsFile, WeightsMeta, MAX_SPLIT_LEVELS,
};
use crate::{Error, Result};

/// Fine-net context around the active coarse cells [px at 512×384]: one
/// coarse cell on each side, so the fine net's receptive field sees past the
/// object's edge.
pub const FINE_CONTEXT_PX: usize = COARSE_CELL_PX;

/// Whether coarse cell `cell` (column, row) or one of its 8 neighbours carries `label`.
///
/// The fine mask of a component keeps the fine cells under these cells: the component
/// grown by one coarse cell. A coarse cell is on only when the object covers about half
/// of it, so the component alone cuts off the object's rim, and the window the box sets
/// came out too small: on 30 held-out synthetic frames the segmented box's longest side
/// was 0.86x the visible box's (median) and the depths 1.16x too far; with the rim
/// 0.96x and 1.05x.
fn near_component(labels: &[u32], grid: GridSize, cell: (usize, usize), label: u32) -> bool {
    let (x, y) = cell;
    let xs = x.saturating_sub(1)..=(x + 1).min(grid.width - 1);
    (y.saturating_sub(1)..=(y + 1).min(grid.height - 1))
        .any(|yy| xs.clone().any(|xx| labels[yy * grid.width + xx] == label))
}

/// Smallest extent of an estimate's predicted corners in the image, as a fraction of one
/// fine segmentation cell there (8 px of the 512×384 input: 10 image px of a 640×480 frame).
/// The segmentation finds nothing smaller than about half a cell (a cell is on when the
/// object covers half of it), and an object's 3D box projects over at least its visible
/// part; corners gathered into less are the corner net's unsure collapse toward a point,
/// which EPnP turns into a pose tens of metres away (a glue estimate at 102 m on a real
/// LM-O image, 3 px across, whose translation also differed by 0.3 mm between the x86-64
/// and aarch64 builds). Such an estimate is dropped.
pub const MIN_CORNER_EXTENT_CELLS: f64 = 0.5;

/// True when the image corners `corners_px` span less than `min_extent_px` along both axes
/// (false for non-finite corners, which the caller rejects as an error first).
pub fn corners_collapsed(corners_px: &Corners2, min_extent_px: f64) -> bool {
    Box2::from_points(corners_px)
        .is_ok_and(|b| b.width() < min_extent_px && b.height() < min_extent_px)
}

/// One object the set knows, with what run time derives from its metadata.
#[derive(Debug, Clone)]
struct ObjectState {
    info: ObjectInfo,
    corners_obj: Corners3,
    symmetry: Symmetry,
}

/// Wall time of each stage \[s\].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimings {
    /// Resize to the segmentation input and normalise (shared by all objects).
    pub resize_s: f64,
    /// Coarse segmentation (shared).
    pub coarse_s: f64,
    /// Fine segmentation and components.
    pub fine_s: f64,
    /// Range classifier (symmetric objects).
    pub classifier_s: f64,
    /// Window resampling and this object's share of the corner net, which
    /// runs once on the windows of all objects of the frame.
    pub corners_s: f64,
    /// EPnP with refinement, and the depth step and the contour alignment
    /// when asked ([`EstimateOptions::box_depth`],
    /// [`EstimateOptions::align_rounds`]).
    pub pnp_s: f64,
    /// Rendering candidate poses and scoring them for the verifier (zero
    /// with one candidate).
    pub verify_s: f64,
    /// Refinement iterations run (§3.4), on the kept hypothesis when
    /// several were aligned ([`EstimateOptions::aligned_hypotheses`]).
    pub refine_iterations: usize,
    /// Each refinement iteration (summed over the aligned hypotheses when
    /// there are several); entries past the most iterations any of them ran
    /// are zero.
    pub refine: [RefineTiming; MAX_REFINE_ITERATIONS],
}

impl StageTimings {
    /// Sum of the stages \[s\].
    pub fn total_s(&self) -> f64 {
        self.resize_s
            + self.coarse_s
            + self.fine_s
            + self.classifier_s
            + self.corners_s
            + self.pnp_s
            + self.verify_s
            + self.refine_s()
    }

    /// Refinement, all iterations (of every aligned hypothesis) together \[s\].
    pub fn refine_s(&self) -> f64 {
        self.refine.iter().map(RefineTiming::total_s).sum()
    }

    /// Adds the stages one window hypothesis runs on its own (classifier,
    /// corners, EPnP, verifier) of `other` to these.
    fn add_window_stages(&mut self, other: &Self) {
        self.classifier_s += other.classifier_s;
        self.corners_s += other.corners_s;
        self.pnp_s += other.pnp_s;
        self.verify_s += other.verify_s;
    }
}

/// The pose of one object in one image.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// BOP object id.
    pub obj_id: u32,
    /// Object-to-camera pose (translation in mm).
    pub pose: ObjToCam,
    /// The 8 box corners \[px\] the pose was solved from (after un-mirroring).
    pub corners_px: Corners2,
    /// Reprojection RMSE of the corners under the pose EPnP (and any
    /// refinement) gave them, before the depth step and the contour
    /// alignment move it \[px\].
    pub reprojection_rmse_px: f64,
    /// Detection confidence: the mean fine-mask probability over the
    /// object's component (0–1).
    pub score: f32,
    /// The 2D centre \[px\] that the window was centred on.
    pub center_px: Point2<f64>,
    /// The segmented 2D box \[px\].
    pub box_px: Box2,
    /// The pose range the classifier chose (symmetric objects).
    pub range: Option<PoseRange>,
    /// Refinement updates applied to the pose (at most the iterations asked).
    pub refine_updates: usize,
    /// Which candidate location it came from: 0 for the largest coarse
    /// component (always, with one candidate or known boxes), k for the
    /// (k+1)-th largest, counted within its threshold level and, with
    /// [`EstimateOptions::colour_grades`], within its graded copy.
    pub candidate: usize,
    /// The candidate verifier's probability (0–1) that this candidate is
    /// the object ([`crate::verify::Verifier`]), when several candidate
    /// locations were asked ([`EstimateOptions::candidates`] > 1, even if
    /// the segmentation gave only one); `None` otherwise.
    pub verification: Option<f32>,
    /// Per-stage times for this object (shared stages counted in full; with
    /// several candidates, every candidate's per-object stages summed).
    pub timings: StageTimings,
}

/// Options of one [`Bb8::estimate`] call.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimateOptions {
    /// Only these objects (BOP ids); `None`: every object of the set.
    pub objects: Option<Vec<u32>>,
    /// Skip segmentation and use these 2D boxes \[px\] (e.g. the ground truth,
    /// to score the pose net alone as the paper's Table 1 does).
    pub known_boxes: Option<BTreeMap<u32, Box2>>,
    /// Refinement iterations (paper §3.4; 0: none, the paper uses 2, at most
    /// [`MAX_REFINE_ITERATIONS`]). Needs the object's refiner of
    /// `refine_kind` and its mesh in the weights file.
    pub refine_iterations: usize,
    /// Which refiner to run.
    pub refine_kind: RefineKind,
    /// Candidate locations tried per object (1 to [`MAX_CANDIDATES`];
    /// default 1). With 1, the paper's rule: the largest coarse component.
    /// With more, the largest components each go through the fine net, the
    /// window, the corner net and EPnP, and the set's candidate verifier
    /// ([`crate::verify::Verifier`]; `bb8 fit-verifier`, and the objects'
    /// meshes) keeps the most probable. Ignored with `known_boxes`.
    pub candidates: usize,
    /// With several candidates: one place, one object. Objects are given
    /// their candidates most probable first over all objects, and a
    /// candidate at the place of another object's (each centre inside the
    /// other's box) is passed over. Default true.
    pub exclusive_places: bool,
    /// The depth step after EPnP and refinement ([`bb8_core::box_depth`],
    /// not in the paper): the estimate moved along its line of sight so that
    /// its silhouette's box fits the located box (with segmentation, the box
    /// with sub-cell edges from the fine mask's coverage scores; a known box
    /// as given). Needs the object's mesh in the weights file unless
    /// [`BoxDepth::Off`] (the default).
    pub box_depth: BoxDepth,
    /// How a symmetric object's pose range is picked ([`RangeChoice`]):
    /// the set's classifier (the paper's rule, the default), or both
    /// mirrorings posed and the candidate verifier's choice (needs the
    /// verifier and the object's mesh).
    pub range_choice: RangeChoice,
    /// Window sizes tried per candidate, as factors of the window rule's
    /// side (paper §3.2: 1.4× the segmented box's longest side); default
    /// `[1.0]`, the paper. With several (1 to [`MAX_WINDOW_SCALES`], each in
    /// [`WINDOW_SCALE_RANGE`]), each window goes through the corner net and
    /// EPnP and the candidate verifier keeps the most probable pose, as
    /// among range hypotheses (needs the verifier). Not in the paper.
    pub window_scales: Vec<f64>,
    /// Re-centring passes after the candidate is chosen (0 to
    /// [`MAX_RECENTRE_PASSES`]; default 0, the paper): the window again,
    /// centred on the box of the pose's silhouette and sized from it, through
    /// the corner net and EPnP. With the set's candidate verifier the more
    /// probable of the two poses is kept, without it the new one. Needs the
    /// object's mesh. Not in the paper.
    pub recentre_passes: usize,
    /// The coarse segmentation's threshold (0–1) for the candidate
    /// components; `None` (the default): the set's own `tau_coarse` (0.5 in
    /// the paper's rule). Ignored with `known_boxes`.
    pub coarse_threshold: Option<f32>,
    /// Split levels of the coarse map (0 to
    /// [`crate::weights::MAX_SPLIT_LEVELS`]); `None` (the default): the
    /// set's own [`crate::weights::Thresholds::split_levels`]. With `n`,
    /// each object's candidates are the `candidates` largest components at
    /// the coarse threshold and at each of `n` higher thresholds
    /// ([`crate::weights::split_thresholds`]), a component whose centroid
    /// lies within [`SAME_CANDIDATE_CELLS`] of an earlier one's passed over.
    /// Ignored with `known_boxes` and with one candidate (the paper's rule).
    /// Not in the paper.
    pub split_levels: Option<u32>,
    /// Contour-alignment rounds after everything else (0 to
    /// [`crate::align::MAX_ALIGN_ROUNDS`]; default 0, the paper): a pattern
    /// search over small pose changes that raises the image gradient across
    /// the outline of the pose's rendered silhouette
    /// ([`crate::align::align_contour`]). Needs the object's mesh. Not in the
    /// paper.
    pub align_rounds: usize,
    /// The gradient the contour alignment measures the outline on
    /// ([`AlignGradient`]; default [`AlignGradient::Colour`], each colour
    /// channel's). Only with `align_rounds` > 0.
    pub align_gradient: AlignGradient,
    /// Finer contour-alignment passes after the first (0 to
    /// [`crate::align::MAX_FINE_ALIGN_PASSES`]; default 0: none): pass `i`
    /// is [`crate::align::AlignPass::fine`]`(i)`, from the pose of the pass
    /// before it, in a tighter window with smaller steps
    /// ([`crate::align::align_fine_passes`]). The last pass's support then
    /// tells the hypotheses apart
    /// ([`EstimateOptions::aligned_hypotheses`]). Needs `align_rounds` > 0.
    /// Not in the paper.
    pub fine_align_passes: usize,
    /// How many of the chosen location's hypotheses (its window scales and,
    /// with [`RangeChoice::Verifier`], mirrorings; the candidate verifier's
    /// most probable first) are finished (refined, the depth step, aligned)
    /// when `align_rounds` > 0: the one whose aligned outline is best
    /// supported by the image's edges
    /// ([`crate::align::Alignment::support_after`]) is kept, the most probable
    /// on a tie or when none could be aligned. 1 to [`MAX_ALIGNED_HYPOTHESES`];
    /// default 1: only the most probable, as the verifier chose it. More
    /// than the location has is all of them. Several need `align_rounds` >
    /// 0. Not in the paper.
    pub aligned_hypotheses: usize,
    /// Colour grades of the frame for the segmentation (0 to
    /// [`MAX_COLOUR_GRADES`]; default none, the paper): per-channel gains
    /// `[red, green, blue]`, each within [`COLOUR_GRADE_GAIN_RANGE`]. The
    /// coarse net also runs on each graded copy of the frame, and the copy's
    /// components, taken as the frame's are (`candidates` per threshold),
    /// add candidates wherever no earlier candidate's centroid lies within
    /// [`SAME_CANDIDATE_CELLS`]; their fine stage runs on that copy. The
    /// windows and the corner net always see the frame as it is. Needs the
    /// set's candidate verifier, which chooses among all the candidates;
    /// ignored with `known_boxes`. Not in the paper ([`crate::grades`]).
    pub colour_grades: Vec<ColourGrade>,
}

impl Default for EstimateOptions {
    fn default() -> Self {
        Self {
            objects: None,
            known_boxes: None,
            refine_iterations: 0,
            refine_kind: RefineKind::default(),
            candidates: 1,
            exclusive_places: true,
            box_depth: BoxDepth::Off,
            range_choice: RangeChoice::Classifier,
            window_scales: vec![1.0],
            recentre_passes: 0,
            coarse_threshold: None,
            split_levels: None,
            align_rounds: 0,
            align_gradient: AlignGradient::default(),
            fine_align_passes: 0,
            aligned_hypotheses: 1,
            colour_grades: Vec::new(),
        }
    }
}

/// Contour-alignment rounds [`Bb8::recommended_align_rounds`] gives a set
/// with its objects' meshes: on the held-out synthetic tuning frames 24
/// scored above 8 and 16, and 32 no better (training log "Session 25").
pub const RECOMMENDED_ALIGN_ROUNDS: usize = 24;

/// Fine contour-alignment passes [`Bb8::recommended_fine_align_passes`]
/// gives a set with its objects' meshes: on the held-out synthetic tuning
/// frames two (windows 1.1× and 1.05× the silhouette, steps 1/2 and 1/4)
/// scored above one, and on the twelve held-out columns raised the mean
/// AR_MSPD from 0.5628 to 0.5759 (training log "Session 30"); three and
/// four scored a little higher there, far less than a new default needs.
pub const RECOMMENDED_FINE_ALIGN_PASSES: usize = 2;

/// Hypotheses of the chosen location that [`Bb8::recommended_aligned_hypotheses`]
/// gives a set with a verifier and its objects' meshes: on the held-out
/// synthetic tuning frames 3 scored above 2, 4 and 6 (training log
/// "Session 26").
pub const RECOMMENDED_ALIGNED_HYPOTHESES: usize = 3;

/// Most hypotheses of one location: every window scale, both mirrorings
/// ([`EstimateOptions::aligned_hypotheses`]).
pub const MAX_ALIGNED_HYPOTHESES: usize = 2 * MAX_WINDOW_SCALES;

/// Most re-centring passes ([`EstimateOptions::recentre_passes`]).
pub const MAX_RECENTRE_PASSES: usize = 4;

/// An error unless `n` (of `what`, e.g. "refinement iterations") is at most
/// `max`.
fn at_most(n: usize, max: usize, what: &str) -> Result<()> {
    if n > max {
        return Err(Error::input(format!("{n} {what} asked; at most {max}")));
    }
    Ok(())
}

/// An error unless `opts.aligned_hypotheses` is 1 to
/// [`MAX_ALIGNED_HYPOTHESES`], and 1 without alignment rounds (with none,
/// nothing tells the hypotheses apart).
fn check_aligned_hypotheses(opts: &EstimateOptions) -> Result<()> {
    let n = opts.aligned_hypotheses;
    if !(1..=MAX_ALIGNED_HYPOTHESES).contains(&n) {
        return Err(Error::input(format!(
            "{n} aligned hypotheses asked; 1 to {MAX_ALIGNED_HYPOTHESES} are allowed"
        )));
    }
    if n > 1 && opts.align_rounds == 0 {
        return Err(Error::input(format!(
            "{n} aligned hypotheses asked without alignment rounds: the hypotheses are told \
             apart by their aligned outlines, so alignment rounds (at least 1) are needed"
        )));
    }
    Ok(())
}

/// Runners-up a chosen location keeps for [`EstimateOptions::aligned_hypotheses`].
fn runners_up_kept(opts: &EstimateOptions) -> usize {
    if opts.align_rounds > 0 {
        opts.aligned_hypotheses.saturating_sub(1)
    } else {
        0
    }
}

/// The error for an option that needs the set's candidate verifier.
fn no_verifier(asked: &str) -> Error {
    Error::input(format!(
        "{asked}, but this weights set has no candidate verifier (`bb8 fit-verifier` fits one \
         on synthetic frames)"
    ))
}

/// Most window scales per candidate ([`EstimateOptions::window_scales`]).
pub const MAX_WINDOW_SCALES: usize = 5;

/// Smallest and largest window scale ([`EstimateOptions::window_scales`]).
pub const WINDOW_SCALE_RANGE: (f64, f64) = (0.5, 2.0);

/// Window scales that [`Bb8::recommended_window_scales`] gives a set with a
/// verifier. On held-out synthetic LM-O frames (seeds 993 and 995, with the
/// segmentation and with known boxes) they raised the shipped set's pooled
/// AR_MSPD by 0.003–0.017 in all four runs (AR_MSSD −0.007 to +0.006), at
/// three corner-net windows per candidate (README, "Window scales").
pub const SUGGESTED_WINDOW_SCALES: [f64; 3] = [0.9, 1.0, 1.1];

/// An error unless `scales` holds 1 to [`MAX_WINDOW_SCALES`] finite factors
/// within [`WINDOW_SCALE_RANGE`].
fn check_window_scales(scales: &[f64]) -> Result<()> {
    let (lo, hi) = WINDOW_SCALE_RANGE;
    if scales.is_empty() || scales.len() > MAX_WINDOW_SCALES {
        return Err(Error::input(format!(
            "{} window scales asked; 1 to {MAX_WINDOW_SCALES}",
            scales.len()
        )));
    }
    match scales.iter().find(|f| !(lo..=hi).contains(*f)) {
        Some(f) => Err(Error::input(format!(
            "window scale {f} is outside {lo} to {hi}"
        ))),
        None => Ok(()),
    }
}

/// Most candidate locations per object ([`EstimateOptions::candidates`]).
pub const MAX_CANDIDATES: usize = 8;

/// A coarse component whose centroid lies within this many coarse cells of
/// a candidate's found at a lower threshold is that candidate again
/// ([`EstimateOptions::split_levels`]).
pub const SAME_CANDIDATE_CELLS: f64 = 1.0;

/// One frame's segmentation input for [`Bb8::locate_one`]: the normalised
/// frame (or a graded copy), one object's coarse map over its grid, and the
/// image the pixels refer to.
#[derive(Clone, Copy)]
struct LocateInput<'a> {
    x: &'a Tensor,
    coarse_probs: &'a [f32],
    grid: GridSize,
    image: &'a ImageRgb8<'a>,
}

/// Where the coarse segmentation's candidates are taken.
#[derive(Debug, Clone, Copy)]
struct Candidates {
    /// The largest components taken at each threshold.
    per_level: usize,
    /// The lowest threshold.
    tau_coarse: f32,
    /// Higher thresholds ([`crate::weights::split_thresholds`]).
    split_levels: u32,
}

/// Candidate locations per object that [`Bb8::recommended_candidates`]
/// gives a set with a verifier: on held-out synthetic frames of the LM-O
/// set (60 frames of 8 objects, `bb8 synth --seed 993`) 4 candidates scored
/// as 8 (pooled AR_MSPD 0.214 both, one candidate 0.180, two 0.212), at
/// half the windows.
pub const RECOMMENDED_CANDIDATES: usize = 4;

/// Loaded nets and object data, ready to estimate poses.
#[derive(Debug)]
pub struct Bb8 {
    meta: WeightsMeta,
    coarse: SegNet,
    fine: SegNet,
    corners: WindowNet,
    classifiers: BTreeMap<u32, WindowNet>,
    refiners: BTreeMap<(u32, RefineKind), WindowNet>,
    /// The candidate verifier's net (`verifier_net`), when the set has one.
    verifier_net: Option<WindowNet>,
    meshes: BTreeMap<u32, ObjectMesh>,
    objects: Vec<ObjectState>,
    epnp: EpnpConfig,
}

impl Bb8 {
    /// Loads a weights set from bytes (a file read once, an asset, `include_bytes!`).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        Self::from_weights(&WeightsFile::from_bytes(bytes)?)
    }

    /// Loads a weights set from a file.
    pub fn from_file(path: &std::path::Path) -> Result<Self> {
        Self::from_weights(&WeightsFile::read(path)?)
    }

    /// Builds the nets of a checked weights file.
    pub fn from_weights(w: &WeightsFile) -> Result<Self> {
        let meta = w.meta.clone();
        let seg = |key: &str| -> Result<SegNet> {
            match meta.nets.get(key) {
                Some(NetConfig::Seg(c)) => Ok(SegNet::load(w.var_builder(key), c)?),
                _ => Err(Error::metadata(
                    "bb8.nets",
                    format!("`{key}` must be a segmentation net"),
                )),
            }
        };
        let window = |key: &str| -> Result<WindowNet> {
            match meta.nets.get(key) {
                Some(NetConfig::Window(c)) => Ok(WindowNet::load(w.var_builder(key), c)?),
                _ => Err(Error::metadata(
                    "bb8.nets",
                    format!("`{key}` must be a window net"),
                )),
            }
        };
        let mut classifiers = BTreeMap::new();
        let mut refiners = BTreeMap::new();
        let mut verifier_net = None;
        for key in meta.nets.keys() {
            match NetRole::parse(key) {
                Some(NetRole::Classifier(id)) => {
                    classifiers.insert(id, window(key)?);
                }
                Some(NetRole::RefinerMask(id)) => {
                    refiners.insert((id, RefineKind::Mask), window(key)?);
                }
                Some(NetRole::RefinerColor(id)) => {
                    refiners.insert((id, RefineKind::Color), window(key)?);
                }
                Some(NetRole::VerifierNet) => verifier_net = Some(window(key)?),
                _ => {}
            }
        }
        let mut objects = Vec::with_capacity(meta.objects.len());
        for info in &meta.objects {
            let bbox = bb8_core::Bbox3::from_extents(info.bbox_min_mm, info.bbox_size_mm)?;
            objects.push(ObjectState {
                corners_obj: bbox.corners(),
                symmetry: info.symmetry()?,
                info: info.clone(),
            });
        }
        Ok(Self {
            coarse: seg("coarse")?,
            fine: seg("fine")?,
            corners: window("corners")?,
            classifiers,
            refiners,
            verifier_net,
            meshes: w.meshes().clone(),
            objects,
            epnp: EpnpConfig::default(),
            meta,
        })
    }

    /// The weights metadata.
    pub fn meta(&self) -> &WeightsMeta {
        &self.meta
    }

    /// The BOP ids of the objects this set knows, in output order.
    pub fn object_ids(&self) -> Vec<u32> {
        self.objects.iter().map(|o| o.info.obj_id).collect()
    }

    /// The candidate verifier of the set, if one was fitted (`bb8 fit-verifier`).
    pub fn verifier(&self) -> Option<&crate::verify::Verifier> {
        self.meta.verifier.as_ref()
    }

    /// [`RECOMMENDED_CANDIDATES`] for a set with a candidate verifier, 1
    /// (the paper's largest component) for one without.
    pub fn recommended_candidates(&self) -> usize {
        if self.meta.verifier.is_some() {
            RECOMMENDED_CANDIDATES
        } else {
            1
        }
    }

    /// [`BoxDepth::Cover`] for a set with every object's mesh (the depth
    /// step needs it), [`BoxDepth::Off`] (the paper's method) otherwise. On
    /// held-out synthetic LM-O frames with the shipped set, `Cover` raised
    /// the pooled AR_MSSD by 0.02 (segmentation) and 0.08 (known boxes) and
    /// left AR_MSPD within ±0.007 (README, "Depth from the located box").
    pub fn recommended_box_depth(&self) -> BoxDepth {
        if self.has_every_mesh() {
            BoxDepth::Cover
        } else {
            BoxDepth::Off
        }
    }

    /// [`RECOMMENDED_ALIGN_ROUNDS`] for a set with every object's mesh (the
    /// contour alignment renders it), 0 (the paper's method) otherwise. On
    /// the twelve held-out synthetic LM-O columns with the shipped set it
    /// raised the mean AR_MSPD from 0.4786 to 0.5241 and every column's
    /// AR_MSSD (README, "Contour alignment").
    pub fn recommended_align_rounds(&self) -> usize {
        if self.has_every_mesh() {
            RECOMMENDED_ALIGN_ROUNDS
        } else {
            0
        }
    }

    /// [`RECOMMENDED_FINE_ALIGN_PASSES`] for a set with every object's mesh
    /// (the passes render it), 0 otherwise. On the twelve held-out synthetic
    /// LM-O columns with the shipped set and the other recommendations it
    /// raised the mean AR_MSPD from 0.5628 to 0.5759 (README, "Fine
    /// alignment passes").
    pub fn recommended_fine_align_passes(&self) -> usize {
        if self.has_every_mesh() {
            RECOMMENDED_FINE_ALIGN_PASSES
        } else {
            0
        }
    }

    /// [`RECOMMENDED_ALIGNED_HYPOTHESES`] for a set with a candidate
    /// verifier (which ranks a location's hypotheses) and every object's
    /// mesh (which the alignment renders), 1 otherwise. On the twelve
    /// held-out synthetic LM-O columns with the shipped set and 24
    /// alignment rounds it raised the mean AR_MSPD from 0.5241 to 0.5422
    /// (README, "Several hypotheses aligned").
    pub fn recommended_aligned_hypotheses(&self) -> usize {
        if self.meta.verifier.is_some() && self.has_every_mesh() {
            RECOMMENDED_ALIGNED_HYPOTHESES
        } else {
            1
        }
    }

    /// Whether the set holds the mesh of every object it knows.
    fn has_every_mesh(&self) -> bool {
        self.objects
            .iter()
            .all(|o| self.meshes.contains_key(&o.info.obj_id))
    }

    /// [`RangeChoice::Verifier`] for a set with a candidate verifier (a set
    /// holds one only with every object's mesh), else
    /// [`RangeChoice::Classifier`] (the paper's rule). On held-out synthetic
    /// LM-O frames with the shipped set, the verifier's choice raised the
    /// pooled AR_MSPD by 0.003–0.020 and AR_MSSD by 0.003–0.017 in all four
    /// runs ([`crate::range_choice`]).
    pub fn recommended_range_choice(&self) -> RangeChoice {
        if self.meta.verifier.is_some() {
            RangeChoice::Verifier
        } else {
            RangeChoice::Classifier
        }
    }

    /// [`SUGGESTED_WINDOW_SCALES`] for a set with a candidate verifier (which
    /// several scales need), else `[1.0]` (the paper's window).
    pub fn recommended_window_scales(&self) -> Vec<f64> {
        if self.meta.verifier.is_some() {
            SUGGESTED_WINDOW_SCALES.to_vec()
        } else {
            vec![1.0]
        }
    }

    /// Estimates the poses of the visible objects in `image` taken with
    /// intrinsics `k`. Objects that are not found are absent from the result.
    pub fn estimate(
        &self,
        image: &ImageRgb8<'_>,
        k: &Intrinsics,
        opts: &EstimateOptions,
    ) -> Result<Vec<Estimate>> {
        let wanted = self.checked_request(image, k, opts)?;
        at_most(
            opts.refine_iterations,
            MAX_REFINE_ITERATIONS,
            "refinement iterations",
        )?;
        if opts.refine_iterations > 0 {
            for &i in &wanted {
                self.refine_ctx(self.objects[i].info.obj_id, opts.refine_kind)?;
            }
        }
        at_most(
            opts.recentre_passes,
            MAX_RECENTRE_PASSES,
            "re-centring passes",
        )?;
        if opts.recentre_passes > 0 {
            for &i in &wanted {
                self.mesh_of(self.objects[i].info.obj_id, "re-centring projects")?;
            }
        }
        at_most(opts.align_rounds, MAX_ALIGN_ROUNDS, "alignment rounds")?;
        at_most(
            opts.fine_align_passes,
            MAX_FINE_ALIGN_PASSES,
            "fine alignment passes",
        )?;
        if opts.fine_align_passes > 0 && opts.align_rounds == 0 {
            return Err(Error::input(format!(
                "{} fine alignment passes asked without alignment rounds: the fine passes start \
                 from the first pass's pose, so alignment rounds (at least 1) are needed",
                opts.fine_align_passes
            )));
        }
        check_aligned_hypotheses(opts)?;
        if opts.align_rounds > 0 {
            for &i in &wanted {
                self.mesh_of(self.objects[i].info.obj_id, "contour alignment renders")?;
            }
        }
        let compare = opts.candidates > 1 && opts.known_boxes.is_none();
        let verifier = match (&self.meta.verifier, compare) {
            (Some(v), true) => Some(v),
            (None, true) => return Err(no_verifier("several candidate locations asked")),
            (_, false) => None,
        };
        let (shared, by_object) =
            self.solve_candidates(image, k, &wanted, opts, verifier.is_some())?;
        let mut pools: Vec<(Vec<Solved>, StageTimings)> = Vec::new();
        for (_, mut mine) in by_object {
            // Every candidate's per-object stages count, found or not.
            let mut t = StageTimings {
                resize_s: shared.resize_s,
                coarse_s: shared.coarse_s,
                ..StageTimings::default()
            };
            for s in &mine {
                t.fine_s += s.p.t.fine_s;
                t.add_window_stages(&s.p.t);
            }
            mine.retain(|s| s.pose.is_some());
            if let Some(v) = verifier {
                for s in &mut mine {
                    s.verification = s.features.as_ref().map(|f| v.probability(f));
                }
            }
            pools.push((mine, t));
        }
        let picks = if verifier.is_some() && opts.exclusive_places {
            assign_places(&pools)
        } else {
            pools.iter().map(|(mine, _)| pick_candidate(mine)).collect()
        };
        let mut out = Vec::new();
        let mut scratch = AgreementScratch::default();
        let mut align_scratch = AlignScratch::default();
        for ((mine, mut t), pick) in pools.into_iter().zip(picks) {
            let Some(mut best) = pick.and_then(|c| mine.into_iter().nth(c)) else {
                continue;
            };
            for _ in 0..opts.recentre_passes {
                let (kept, spent) = self.recentre(image, k, best, opts, &mut scratch)?;
                best = kept;
                t.add_window_stages(&spent);
            }
            best.p.t = t;
            out.push(self.finish(image, k, best, opts, &mut align_scratch)?);
        }
        let order = |e: &Estimate| {
            wanted
                .iter()
                .position(|&i| self.objects[i].info.obj_id == e.obj_id)
        };
        out.sort_by_key(order);
        Ok(out)
    }

    /// Every candidate location of the wanted objects (the
    /// `opts.candidates` largest coarse components of each, or its known
    /// box) with the pose the corner net and EPnP give it and the features
    /// the candidate verifier scores: what `bb8 fit-verifier` learns from
    /// (on frames with ground truth) and what [`Bb8::estimate`] chooses
    /// among. Candidates without a pose are left out. Needs the objects'
    /// meshes.
    pub fn candidate_poses(
        &self,
        image: &ImageRgb8<'_>,
        k: &Intrinsics,
        opts: &EstimateOptions,
    ) -> Result<Vec<CandidatePose>> {
        let wanted = self.checked_request(image, k, opts)?;
        let (_, by_object) = self.solve_candidates(image, k, &wanted, opts, true)?;
        let mut out = Vec::new();
        for (_, mine) in by_object {
            for s in mine {
                let (Some(pose), Some(features)) = (s.pose, s.features) else {
                    continue;
                };
                out.push(CandidatePose {
                    obj_id: self.objects[s.p.i].info.obj_id,
                    rank: s.p.loc.rank,
                    center_px: s.p.loc.center_px,
                    box_px: s.p.loc.box_px,
                    pose: pose.pose,
                    features,
                    verifier_net_input: s.net_input,
                });
            }
        }
        Ok(out)
    }

    /// The located, prepared and solved candidates of the objects `wanted`,
    /// grouped by object index, with the shared stages' times; with
    /// `features`, each posed candidate's verifier features.
    fn solve_candidates(
        &self,
        image: &ImageRgb8<'_>,
        k: &Intrinsics,
        wanted: &[usize],
        opts: &EstimateOptions,
        features: bool,
    ) -> Result<(StageTimings, BTreeMap<usize, Vec<Solved>>)> {
        if features {
            for &i in wanted {
                self.mesh_of(
                    self.objects[i].info.obj_id,
                    "the candidate verifier renders",
                )?;
            }
        }
        if self.meta.verifier.is_none() {
            if opts.window_scales.len() > 1 {
                return Err(no_verifier("several window scales asked"));
            }
            if !opts.colour_grades.is_empty() {
                return Err(no_verifier("colour grades asked"));
            }
            // A set holds a verifier only with every object's mesh, so the
            // renders it needs are there once it is.
            let symmetric = wanted
                .iter()
                .any(|&i| self.objects[i].symmetry != Symmetry::None);
            if opts.range_choice == RangeChoice::Verifier && symmetric {
                return Err(no_verifier("the verifier's range choice asked"));
            }
        }
        let mut shared = StageTimings::default();
        let located: Vec<(usize, Located)> = match &opts.known_boxes {
            Some(boxes) => wanted
                .iter()
                .filter_map(|&i| {
                    let b = boxes.get(&self.objects[i].info.obj_id).copied()?;
                    Some((
                        i,
                        Located {
                            center_px: b.center(),
                            box_px: b,
                            soft_box_px: b,
                            score: 1.0,
                            fine_s: 0.0,
                            rank: 0,
                        },
                    ))
                })
                .collect(),
            None => {
                let tau = opts
                    .coarse_threshold
                    .unwrap_or(self.meta.thresholds.tau_coarse);
                // One candidate is the paper's rule: the largest component
                // at the coarse threshold, never one of a split level.
                let levels = match opts.candidates {
                    1 => 0,
                    _ => opts
                        .split_levels
                        .unwrap_or(self.meta.thresholds.split_levels),
                };
                let candidates = Candidates {
                    per_level: opts.candidates,
                    tau_coarse: tau,
                    split_levels: levels,
                };
                self.locate(image, wanted, candidates, &opts.colour_grades, &mut shared)?
            }
        };
        let groups = map_objects(&located, |&(i, loc)| {
            let mut t = shared;
            t.fine_s = loc.fine_s;
            self.prepare(image, i, loc, &loc.box_px, t, opts)
        })?;
        let sizes: Vec<usize> = groups.iter().map(Vec::len).collect();
        let mut prepared: Vec<Prepared> = groups.into_iter().flatten().collect();
        let rows = self.corner_rows(&mut prepared)?;
        let mut by_object: BTreeMap<usize, Vec<Solved>> = BTreeMap::new();
        let mut scratch = AgreementScratch::default();
        // What `candidate_poses` hands out for training the verifier's net.
        scratch.keep_net_input = features;
        let mut hypotheses = prepared.into_iter().zip(&rows);
        for n in sizes {
            let group = hypotheses
                .by_ref()
                .take(n)
                .map(|(p, row)| self.solve(k, p, row))
                .collect::<Result<Vec<_>>>()?;
            let kept =
                self.keep_most_probable(image, k, group, runners_up_kept(opts), &mut scratch)?;
            let Some(mut s) = kept else {
                continue;
            };
            if features && s.pose.is_some() && s.features.is_none() {
                let t0 = Instant::now();
                s.features = Some(self.features(image, k, &mut s, &mut scratch)?);
                s.p.t.verify_s = t0.elapsed().as_secs_f64();
            }
            by_object.entry(s.p.i).or_default().push(s);
        }
        Ok((shared, by_object))
    }

    /// Checks the intrinsics, the image and the candidate count of a call and
    /// returns the indices of the objects it asks for.
    fn checked_request(
        &self,
        image: &ImageRgb8<'_>,
        k: &Intrinsics,
        opts: &EstimateOptions,
    ) -> Result<Vec<usize>> {
        k.validate()?;
        ImageRgb8::new(image.data, image.width, image.height)?;
        if !(1..=MAX_CANDIDATES).contains(&opts.candidates) {
            return Err(Error::input(format!(
                "{} candidate locations asked; 1 to {MAX_CANDIDATES}",
                opts.candidates
            )));
        }
        check_window_scales(&opts.window_scales)?;
        check_colour_grades(&opts.colour_grades)?;
        if let Some(tau) = opts.coarse_threshold {
            if !(0.0..=1.0).contains(&tau) {
                return Err(Error::input(format!(
                    "coarse threshold {tau} is outside 0 to 1"
                )));
            }
        }
        if let Some(n) = opts.split_levels {
            at_most(n as usize, MAX_SPLIT_LEVELS as usize, "split levels")?;
        }
        self.wanted(opts)
    }

    /// Indices of the objects `opts` asks for (all by default), or an error
    /// naming an id the set lacks.
    fn wanted(&self, opts: &EstimateOptions) -> Result<Vec<usize>> {
        match &opts.objects {
            None => Ok((0..self.objects.len()).collect()),
            Some(ids) => ids
                .iter()
                .map(|id| {
                    self.objects
                        .iter()
                        .position(|o| o.info.obj_id == *id)
                        .ok_or_else(|| Error::input(format!("this weights set has no object {id}")))
                })
                .collect(),
        }
    }

    /// Coarse-to-fine segmentation of every wanted object (paper §3.1): up
    /// to `candidates.per_level` locations per object and threshold, the
    /// largest coarse component first, each with its share of the object's
    /// fine-stage time; then those of each graded copy of the frame
    /// ([`EstimateOptions::colour_grades`]) at places not yet taken.
    fn locate(
        &self,
        image: &ImageRgb8<'_>,
        wanted: &[usize],
        candidates: Candidates,
        grades: &[ColourGrade],
        t: &mut StageTimings,
    ) -> Result<Vec<(usize, Located)>> {
        let [sw, sh] = self.meta.input.seg_input_wh;
        let t0 = Instant::now();
        let x = resize_to_tensor(image, sw, sh, &self.meta.input)?;
        t.resize_s = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let mut frames = vec![x];
        for &g in grades {
            frames.push(graded_tensor(&frames[0], g, &self.meta.input)?);
        }
        let mut maps = Vec::with_capacity(frames.len());
        for x in &frames {
            let coarse = candle_nn::ops::sigmoid(&self.coarse.forward(x)?)?;
            let (_, _, gh, gw) = coarse.dims4()?;
            maps.push((GridSize::new(gw, gh), coarse.squeeze(0)?.to_vec3::<f32>()?));
        }
        t.coarse_s = t1.elapsed().as_secs_f64();
        let per_object = map_objects(wanted, |&i| {
            let t2 = Instant::now();
            let mut seen_cells = Vec::new();
            let mut locs = Vec::new();
            for (x, (grid, coarse)) in frames.iter().zip(&maps) {
                let probs: Vec<f32> = coarse[i].iter().flatten().copied().collect();
                let found = LocateInput {
                    x,
                    coarse_probs: &probs,
                    grid: *grid,
                    image,
                };
                locs.extend(self.locate_one(found, i, candidates, &mut seen_cells)?);
            }
            let fine_s = t2.elapsed().as_secs_f64() / locs.len().max(1) as f64;
            for l in &mut locs {
                l.fine_s = fine_s;
            }
            Ok(locs.into_iter().map(|l| (i, l)).collect::<Vec<_>>())
        })?;
        Ok(per_object.into_iter().flatten().collect())
    }

    /// The locations of object `obj` in one frame (`input`): at each of the
    /// thresholds of `candidates` (the coarse threshold, then the split
    /// levels), for each of the `per_level` largest coarse components whose
    /// centroid is not within [`SAME_CANDIDATE_CELLS`] of one in
    /// `seen_cells` (the centroids found before, to which it adds its own),
    /// the fine net on its region and the largest fine component under it
    /// (the coarse component itself when the fine net rejects all of it).
    fn locate_one(
        &self,
        input: LocateInput<'_>,
        obj: usize,
        candidates: Candidates,
        seen_cells: &mut Vec<Point2<f64>>,
    ) -> Result<Vec<Located>> {
        let th = self.meta.thresholds;
        let (coarse_probs, grid) = (input.coarse_probs, input.grid);
        let n = coarse_probs.len();
        let mut mask = vec![false; n];
        // The coarse grid's labels; each fine stage labels its own grid.
        let mut labels = vec![0u32; n];
        let mut stack = vec![0u32; n];
        let mut ranked = [None; MAX_CANDIDATES];
        let ranked = &mut ranked[..candidates.per_level.min(MAX_CANDIDATES)];
        let mut out = Vec::with_capacity(ranked.len());
        for tau in split_thresholds(candidates.tau_coarse, candidates.split_levels) {
            threshold(coarse_probs, grid, f64::from(tau), &mut mask)?;
            let found = largest_components(
                &mask,
                grid,
                Connectivity::Eight,
                &mut labels,
                &mut stack,
                ranked,
            )?;
            for (rank, c) in ranked[..found].iter().flatten().enumerate() {
                if (c.cell_count as u32) < th.min_coarse_cells {
                    break;
                }
                let seen = seen_cells
                    .iter()
                    .any(|p| (p - c.centroid_cells).norm() <= SAME_CANDIDATE_CELLS);
                if seen {
                    continue;
                }
                seen_cells.push(c.centroid_cells);
                out.push(self.refine_location(input, obj, (c, &labels), rank)?);
            }
        }
        Ok(out)
    }

    /// The fine stage for coarse component `c` (labelled in `coarse_labels`)
    /// of object `obj` in the frame of `input`: the fine net on the region of
    /// the component's cells plus context, thresholded under the component's
    /// cells, and the largest fine component's centroid and box.
    fn refine_location(
        &self,
        input: LocateInput<'_>,
        obj: usize,
        (c, coarse_labels): (&Component, &[u32]),
        rank: usize,
    ) -> Result<Located> {
        let LocateInput {
            x,
            coarse_probs,
            grid,
            image,
        } = input;
        let fine_grid = GridSize::new(grid.width * 2, grid.height * 2);
        let th = self.meta.thresholds;
        let b = c.box_cells;
        let (sw, sh) = (grid.width * COARSE_CELL_PX, grid.height * COARSE_CELL_PX);
        let u0 = (b.x_min * COARSE_CELL_PX).saturating_sub(FINE_CONTEXT_PX);
        let v0 = (b.y_min * COARSE_CELL_PX).saturating_sub(FINE_CONTEXT_PX);
        let u1 = ((b.x_max + 1) * COARSE_CELL_PX + FINE_CONTEXT_PX).min(sw);
        let v1 = ((b.y_max + 1) * COARSE_CELL_PX + FINE_CONTEXT_PX).min(sh);
        let crop = x.narrow(2, v0, v1 - v0)?.narrow(3, u0, u1 - u0)?;
        let fine = candle_nn::ops::sigmoid(&self.fine.forward(&crop)?)?;
        let fine = fine.squeeze(0)?.get(obj)?.to_vec2::<f32>()?;
        // Fine cells of the crop at (fx, fy) are fine-grid cells
        // (u0 / 8 + fx, v0 / 8 + fy); keep those under the component's coarse cells
        // and their neighbours (the crop's context), so the object's rim is kept.
        let (fx0, fy0) = (u0 / FINE_CELL_PX, v0 / FINE_CELL_PX);
        let mut fine_probs = vec![0.0f32; fine_grid.cell_count()?];
        for (fy, row) in fine.iter().enumerate() {
            for (fx, &p) in row.iter().enumerate() {
                let (gx, gy) = (fx0 + fx, fy0 + fy);
                if gx >= fine_grid.width || gy >= fine_grid.height {
                    continue;
                }
                if near_component(coarse_labels, grid, (gx / 2, gy / 2), c.label) {
                    fine_probs[gy * fine_grid.width + gx] = p;
                }
            }
        }
        let mut fine_mask = vec![false; fine_probs.len()];
        threshold(
            &fine_probs,
            fine_grid,
            f64::from(th.tau_fine),
            &mut fine_mask,
        )?;
        let mut fine_labels = vec![0u32; fine_probs.len()];
        let mut stack = vec![0u32; fine_probs.len()];
        let fl = label_components(
            &fine_mask,
            fine_grid,
            Connectivity::Eight,
            &mut fine_labels,
            &mut stack,
        )?;
        let (comp, comp_grid, probs, comp_labels): (Component, GridSize, &[f32], &[u32]) =
            match fl.largest {
                Some(f) => (f, fine_grid, &fine_probs, &fine_labels),
                // The fine net rejected every cell: fall back to the coarse component.
                None => (*c, grid, coarse_probs, coarse_labels),
            };
        let sum: f32 = probs
            .iter()
            .zip(comp_labels)
            .filter(|(_, &l)| l == comp.label)
            .map(|(p, _)| *p)
            .sum();
        Ok(Located {
            center_px: comp.centroid_px(comp_grid, image.width, image.height)?,
            box_px: comp.box_px(comp_grid, image.width, image.height)?,
            soft_box_px: comp.soft_box_px(
                probs,
                comp_labels,
                comp_grid,
                image.width,
                image.height,
            )?,
            score: (sum / comp.cell_count.max(1) as f32).clamp(0.0, 1.0),
            fine_s: 0.0,
            rank,
        })
    }

    /// The window of object `i` (paper §3.2) and its hypotheses, each with
    /// the window pixels for the corner net, mirrored when its range says so
    /// (§3.3): for each of `opts.window_scales` (the window's side times
    /// it), one hypothesis with the classifier's range (or none without a
    /// classifier), or with [`RangeChoice::Verifier`] for a symmetric object
    /// one unmirrored and one mirrored ([`crate::range_choice`]). The
    /// windows are centred on `loc.center_px` and sized from `side_box_px`
    /// (the located box, or on re-centring the pose's silhouette box).
    fn prepare(
        &self,
        image: &ImageRgb8<'_>,
        i: usize,
        loc: Located,
        side_box_px: &Box2,
        mut t: StageTimings,
        opts: &EstimateOptions,
    ) -> Result<Vec<Prepared>> {
        let choice = opts.range_choice;
        let obj = &self.objects[i];
        let rule = self.meta.window_rule;
        let side = rule.margin * side_box_px.width().max(side_box_px.height()).max(1.0);
        let window = Window::centered(&loc.center_px, side, rule.size_px)?;
        let s = rule.size_px;
        let symmetric = obj.symmetry != Symmetry::None;
        let n_ranges = obj.symmetry.num_ranges();
        let both = symmetric && choice == RangeChoice::Verifier;
        let mut win_rgb = vec![0u8; s * s * 3];
        let t0 = Instant::now();
        // The classifier runs for its own rule, and for the π shift that
        // the verifier cannot see (four ranges: the same window).
        let logits = match self.classifiers.get(&obj.info.obj_id) {
            Some(k_net) if symmetric && (!both || n_ranges >= 4) => {
                resample_rgb8(
                    image.data,
                    image.width,
                    image.height,
                    &window.resample_spec(false),
                    &mut win_rgb,
                )?;
                let logits = k_net.forward(&window_to_tensor(&win_rgb, s, &self.meta.input)?)?;
                Some(logits.squeeze(0)?.to_vec1::<f32>()?)
            }
            _ => None,
        };
        let ranges: Vec<Option<PoseRange>> = if both {
            [false, true]
                .map(|m| {
                    Some(best_range(
                        ranges_with_mirroring(n_ranges, m),
                        logits.as_deref(),
                    ))
                })
                .to_vec()
        } else {
            let all = [PoseRange::R1, PoseRange::R2, PoseRange::R3, PoseRange::R4];
            let n = usize::from(n_ranges).min(all.len());
            vec![logits.as_deref().map(|l| best_range(&all[..n], Some(l)))]
        };
        // Only the classifier's own work is its stage's time.
        t.classifier_s = if logits.is_some() {
            t0.elapsed().as_secs_f64()
        } else {
            0.0
        };
        let scales = opts.window_scales.as_slice();
        let n = ranges.len() * scales.len();
        let mut out = Vec::with_capacity(n);
        for (h, (&f, &range)) in scales
            .iter()
            .flat_map(|f| ranges.iter().map(move |r| (f, r)))
            .enumerate()
        {
            let window = Window::centered(&loc.center_px, side * f, rule.size_px)?;
            let t1 = Instant::now();
            let mirrored = range.is_some_and(PoseRange::mirrored);
            resample_rgb8(
                image.data,
                image.width,
                image.height,
                &window.resample_spec(mirrored),
                &mut win_rgb,
            )?;
            let mut own = t;
            own.corners_s = t1.elapsed().as_secs_f64();
            out.push(Prepared {
                i,
                loc,
                window,
                range,
                mirrored,
                // The last hypothesis takes the buffer itself.
                win_rgb: if h + 1 == n {
                    std::mem::take(&mut win_rgb)
                } else {
                    win_rgb.clone()
                },
                image_wh: (image.width, image.height),
                t: own,
            });
            // The classifier's time is charged once.
            t.classifier_s = 0.0;
        }
        Ok(out)
    }

    /// The corner net g (Eq. 4) once on the windows of every prepared object
    /// (one batch: the GEMMs run wider and, with `RAYON_NUM_THREADS` > 1, the
    /// windows spread over the threads); each object is charged an equal
    /// share of its time. Returns each window's output row.
    fn corner_rows(&self, prepared: &mut [Prepared]) -> Result<Vec<Vec<f32>>> {
        if prepared.is_empty() {
            return Ok(Vec::new());
        }
        let s = self.meta.window_rule.size_px;
        let t0 = Instant::now();
        let mut planes = Vec::with_capacity(prepared.len() * 3 * s * s);
        for p in prepared.iter() {
            planes.extend(window_to_planes(&p.win_rgb, s, &self.meta.input)?);
        }
        let x = Tensor::from_vec(planes, (prepared.len(), 3, s, s), &Device::Cpu)?;
        let rows = self.corners.forward(&x)?.to_vec2::<f32>()?;
        let share = t0.elapsed().as_secs_f64() / prepared.len() as f64;
        for p in prepared.iter_mut() {
            p.t.corners_s += share;
        }
        Ok(rows)
    }

    /// The pose of a prepared object from its corner-net output `row`:
    /// un-mirroring, EPnP, the range's pose restored (§3.3). No pose when no
    /// pose in front of the camera explains the corners.
    fn solve(&self, k: &Intrinsics, mut p: Prepared, row: &[f32]) -> Result<Solved> {
        let obj = &self.objects[p.i];
        let s = self.meta.window_rule.size_px;
        let t1 = Instant::now();
        let slice = row
            .get(16 * p.i..16 * (p.i + 1))
            .ok_or_else(|| Error::input("the corner net has too few outputs"))?;
        let mut corners_win: Corners2 = core::array::from_fn(|c| {
            Point2::new(
                denormalise(slice[2 * c], s),
                denormalise(slice[2 * c + 1], s),
            )
        });
        if let (true, Some(axis)) = (p.mirrored, obj.symmetry.axis()) {
            corners_win = bb8_core::mirror::unmirror_corners(&corners_win, s as u32, axis.mirror)?;
        }
        let corners_px = p.window.corners_to_image(&corners_win);
        p.t.corners_s += t1.elapsed().as_secs_f64();
        let t2 = Instant::now();
        if corners_px
            .iter()
            .any(|p| !(p.x.is_finite() && p.y.is_finite()))
        {
            return Err(Error::input("the corner net produced non-finite corners"));
        }
        let no_pose = |p| Solved {
            p,
            pose: None,
            features: None,
            verification: None,
            runners_up: Vec::new(),
            net_input: Vec::new(),
        };
        let [sw, sh] = self.meta.input.seg_input_wh;
        // The image size is that of the frame the window came from.
        let (img_w, img_h) = p.image_wh;
        let cell_px =
            FINE_CELL_PX as f64 * (img_w as f64 / sw as f64).max(img_h as f64 / sh as f64);
        if corners_collapsed(&corners_px, MIN_CORNER_EXTENT_CELLS * cell_px) {
            return Ok(no_pose(p));
        }
        let sol = match epnp_corners(&obj.corners_obj, &corners_px, k, &self.epnp) {
            Ok(s) => s,
            // Corners that no pose in front of the camera explains: no estimate.
            Err(bb8_core::GeomError::BehindCamera | bb8_core::GeomError::Degenerate) => {
                return Ok(no_pose(p))
            }
            Err(e) => return Err(e.into()),
        };
        let pose = match p.range {
            Some(r) => obj.symmetry.restore_from_unmirrored(&sol.pose, r)?,
            None => sol.pose,
        };
        p.t.pnp_s = t2.elapsed().as_secs_f64();
        Ok(Solved {
            p,
            pose: Some(Refined {
                pose,
                corners_px,
                reprojection_rmse_px: sol.reprojection_rmse_px,
                updates: 0,
                iterations: 0,
                timings: Default::default(),
            }),
            features: None,
            verification: None,
            runners_up: Vec::new(),
            net_input: Vec::new(),
        })
    }

    /// The hypothesis to keep among those of one location ([`Bb8::prepare`]:
    /// ranges and window scales): the only one, or the one the candidate
    /// verifier finds most probable (the first when none has a pose), with
    /// its features, charged with every hypothesis's time, and holding as
    /// its `runners_up` the next `runners_up` most probable posed ones.
    /// `None` for an empty group.
    fn keep_most_probable(
        &self,
        image: &ImageRgb8<'_>,
        k: &Intrinsics,
        mut group: Vec<Solved>,
        runners_up: usize,
        scratch: &mut AgreementScratch,
    ) -> Result<Option<Solved>> {
        if group.len() <= 1 {
            return Ok(group.pop());
        }
        let verifier = self.meta.verifier.as_ref().ok_or_else(|| {
            Error::input("internal: hypotheses to compare without a candidate verifier")
        })?;
        let mut p = Vec::with_capacity(group.len());
        for s in &mut group {
            if s.pose.is_none() {
                p.push(None);
                continue;
            }
            let t0 = Instant::now();
            let f = self.features(image, k, s, scratch)?;
            s.p.t.verify_s = t0.elapsed().as_secs_f64();
            p.push(Some(verifier.probability(&f)));
            s.features = Some(f);
        }
        let keep = most_probable(&p).unwrap_or(0);
        let mut rest: Vec<(Solved, Option<f64>)> = group.into_iter().zip(p).collect();
        let (mut kept, _) = rest.remove(keep);
        for (s, _) in &rest {
            kept.p.t.add_window_stages(&s.p.t);
        }
        if runners_up > 0 {
            // Only posed ones; the stable sort keeps the scales' order on a tie.
            rest.retain(|(s, q)| s.pose.is_some() && q.is_some());
            rest.sort_by(|a, b| b.1.unwrap_or(0.0).total_cmp(&a.1.unwrap_or(0.0)));
            kept.runners_up = rest.into_iter().take(runners_up).map(|(s, _)| s).collect();
        }
        Ok(Some(kept))
    }

    /// The verifier features of a solved candidate (with a pose): its
    /// segmentation, and its pose's rendering against its unmirrored window
    /// ([`crate::verify::render_features`]).
    fn features(
        &self,
        image: &ImageRgb8<'_>,
        k: &Intrinsics,
        s: &mut Solved,
        scratch: &mut AgreementScratch,
    ) -> Result<CandidateFeatures> {
        let pose = s
            .pose
            .as_ref()
            .ok_or_else(|| Error::input("internal: features of a candidate without a pose"))?;
        let obj_id = self.objects[s.p.i].info.obj_id;
        let mesh = self.mesh_of(obj_id, "the candidate verifier renders")?;
        if s.p.mirrored {
            s.p.unmirror_window(image)?;
        }
        let size = self.meta.window_rule.size_px;
        let r = render_features(
            mesh,
            &pose.pose,
            &s.p.window.intrinsics(k)?,
            &s.p.win_rgb,
            size,
            scratch,
        )?;
        let mut net_logit = 0.0;
        if self.verifier_net.is_some() || scratch.keep_net_input {
            let keep = scratch.keep_net_input;
            let input = scratch.verifier_net_input(&s.p.win_rgb, size)?;
            if let Some(net) = &self.verifier_net {
                net_logit = verifier_net_logit(net, input, size)?;
            }
            if keep {
                s.net_input = input.to_vec();
            }
        }
        Ok(CandidateFeatures {
            seg_score: f64::from(s.p.loc.score),
            rank: s.p.loc.rank as f64,
            coverage: r.covered_px as f64 / (size * size) as f64,
            color_agreement: r.color.map_or(0.0, f64::from),
            gray_agreement: r.gray.map_or(0.0, f64::from),
            reprojection_rmse_win_px: pose.reprojection_rmse_px * s.p.window.scale,
            // A pose with a vertex behind the camera has no silhouette box.
            box_iou: silhouette_box_px(mesh.positions_mm(), &pose.pose, k)
                .map_or(0.0, |b| b.iou(&s.p.loc.soft_box_px)),
            edge_support: r.edge_support.map_or(0.0, f64::from),
            net_logit,
        })
    }

    /// One re-centring pass ([`EstimateOptions::recentre_passes`]) of the
    /// chosen candidate `s`: its hypotheses again (ranges and window scales,
    /// as [`Bb8::prepare`] makes them) with the windows centred on the box of
    /// its pose's silhouette and sized from that box, through the corner net
    /// and EPnP. With the set's verifier, the more probable of `s` and the
    /// new pose is kept (`s` on a tie); without it, the new pose whenever it
    /// has one. Returns the kept candidate (located box, score and rank
    /// unchanged) and the time the pass spent.
    fn recentre(
        &self,
        image: &ImageRgb8<'_>,
        k: &Intrinsics,
        mut s: Solved,
        opts: &EstimateOptions,
        scratch: &mut AgreementScratch,
    ) -> Result<(Solved, StageTimings)> {
        let mut spent = StageTimings::default();
        let Some(pose) = s.pose.as_ref() else {
            return Ok((s, spent));
        };
        let mesh = self.mesh_of(self.objects[s.p.i].info.obj_id, "re-centring projects")?;
        let silhouette = match silhouette_box_px(mesh.positions_mm(), &pose.pose, k) {
            Ok(b) => b,
            // A pose with a vertex behind the camera has no silhouette box.
            Err(bb8_core::GeomError::BehindCamera) => return Ok((s, spent)),
            Err(e) => return Err(e.into()),
        };
        let loc = Located {
            center_px: silhouette.center(),
            ..s.p.loc
        };
        let mut prepared = self.prepare(
            image,
            s.p.i,
            loc,
            &silhouette,
            StageTimings::default(),
            opts,
        )?;
        let rows = self.corner_rows(&mut prepared)?;
        let group = prepared
            .into_iter()
            .zip(&rows)
            .map(|(p, row)| self.solve(k, p, row))
            .collect::<Result<Vec<_>>>()?;
        let kept = self.keep_most_probable(image, k, group, runners_up_kept(opts), scratch)?;
        let Some(mut new) = kept else {
            return Ok((s, spent));
        };
        spent.add_window_stages(&new.p.t);
        if new.pose.is_none() {
            return Ok((s, spent));
        }
        let Some(v) = self.meta.verifier.as_ref() else {
            new.verification = s.verification;
            return Ok((new, spent));
        };
        let t0 = Instant::now();
        let mut probability = |c: &mut Solved| -> Result<f64> {
            if c.features.is_none() {
                c.features = Some(self.features(image, k, c, scratch)?);
            }
            Ok(c.features.as_ref().map_or(0.0, |f| v.probability(f)))
        };
        let (p_old, p_new) = (probability(&mut s)?, probability(&mut new)?);
        spent.verify_s += t0.elapsed().as_secs_f64();
        if p_new > p_old {
            // A verification is reported only where the first pass gave one.
            new.verification = s.verification.map(|_| p_new);
            Ok((new, spent))
        } else {
            Ok((s, spent))
        }
    }

    /// The estimate of a chosen candidate: its refinement iterations (§3.4),
    /// the depth step and the contour alignment when asked, then the record.
    /// With runners-up ([`EstimateOptions::aligned_hypotheses`]) each goes
    /// through the same steps and the best supported aligned outline is
    /// kept; the record's timings count every hypothesis's steps.
    fn finish(
        &self,
        image: &ImageRgb8<'_>,
        k: &Intrinsics,
        s: Solved,
        opts: &EstimateOptions,
        align_scratch: &mut AlignScratch,
    ) -> Result<Estimate> {
        let Solved {
            mut p,
            pose,
            verification,
            runners_up,
            ..
        } = s;
        let pose =
            pose.ok_or_else(|| Error::input("internal: a candidate without a pose was chosen"))?;
        let mut t = p.t;
        let mut best = self.finish_hypothesis(image, k, &mut p, pose, opts, align_scratch)?;
        t.pnp_s += best.pnp_s;
        let mut refine = best.refined.timings;
        for mut r in runners_up {
            let Some(pose) = r.pose else { continue };
            let done = self.finish_hypothesis(image, k, &mut r.p, pose, opts, align_scratch)?;
            t.pnp_s += done.pnp_s;
            for (sum, x) in refine.iter_mut().zip(&done.refined.timings) {
                sum.render_s += x.render_s;
                sum.net_s += x.net_s;
                sum.update_s += x.update_s;
            }
            let better = match (done.support, best.support) {
                (Some(a), Some(b)) => a > b,
                (Some(_), None) => true,
                (None, _) => false,
            };
            if better {
                best = done;
            }
        }
        t.refine_iterations = best.refined.iterations;
        t.refine = refine;
        let refined = best.refined;
        Ok(Estimate {
            obj_id: self.objects[p.i].info.obj_id,
            pose: refined.pose,
            corners_px: refined.corners_px,
            reprojection_rmse_px: refined.reprojection_rmse_px,
            score: p.loc.score,
            center_px: p.loc.center_px,
            box_px: p.loc.box_px,
            range: best.range,
            refine_updates: refined.updates,
            candidate: p.loc.rank,
            verification: verification.map(|v| v as f32),
            timings: t,
        })
    }

    /// The last steps of one hypothesis `p` with pose `refined`: its
    /// refinement iterations, the depth step and the contour alignment,
    /// when asked.
    fn finish_hypothesis(
        &self,
        image: &ImageRgb8<'_>,
        k: &Intrinsics,
        p: &mut Prepared,
        mut refined: Refined,
        opts: &EstimateOptions,
        align_scratch: &mut AlignScratch,
    ) -> Result<Finished> {
        let obj = &self.objects[p.i];
        if opts.refine_iterations > 0 {
            let ctx = self.refine_ctx(obj.info.obj_id, opts.refine_kind)?;
            if p.mirrored {
                // The refiner sees the unmirrored window.
                p.unmirror_window(image)?;
            }
            refined = ctx.run(&p.win_rgb, &p.window, k, refined, opts.refine_iterations)?;
        }
        let mut pnp_s = 0.0;
        if opts.box_depth != BoxDepth::Off {
            let t0 = Instant::now();
            let mesh = self.mesh_of(obj.info.obj_id, "the box depth step projects")?;
            refined.pose = correct_depth(
                mesh.positions_mm(),
                &refined.pose,
                k,
                &p.loc.soft_box_px,
                opts.box_depth,
            )?;
            pnp_s += t0.elapsed().as_secs_f64();
        }
        let mut support = None;
        if opts.align_rounds > 0 {
            let t0 = Instant::now();
            let mesh = self.mesh_of(obj.info.obj_id, "contour alignment renders")?;
            let gradient = opts.align_gradient;
            let first = align_contour(
                mesh,
                &refined.pose,
                k,
                image,
                opts.align_rounds,
                gradient,
                align_scratch,
            )?;
            // The fine passes start from the first pass's pose; the last
            // pass that aligned gives the pose and its support.
            let last = match first {
                Some(a) => align_fine_passes(
                    mesh,
                    &a.pose,
                    k,
                    image,
                    opts.fine_align_passes,
                    gradient,
                    align_scratch,
                )?
                .or(Some(a)),
                None => None,
            };
            if let Some(a) = last {
                refined.pose = a.pose;
                support = Some(a.support_after);
            }
            pnp_s += t0.elapsed().as_secs_f64();
        }
        Ok(Finished {
            refined,
            range: p.range,
            support,
            pnp_s,
        })
    }

    /// The mesh of object `obj_id`, or an error naming what needs it.
    fn mesh_of(&self, obj_id: u32, needed_for: &str) -> Result<&ObjectMesh> {
        self.meshes.get(&obj_id).ok_or_else(|| {
            Error::input(format!(
                "this weights file has no mesh for object {obj_id} (`mesh.{obj_id}.*`, format \
                 1.1), which {needed_for}"
            ))
        })
    }

    /// The refiner of `kind` and the mesh of object `obj_id`, or an error
    /// that says which is missing.
    fn refine_ctx(&self, obj_id: u32, kind: RefineKind) -> Result<RefineCtx<'_>> {
        let obj = self
            .objects
            .iter()
            .find(|o| o.info.obj_id == obj_id)
            .ok_or_else(|| Error::input(format!("this weights set has no object {obj_id}")))?;
        let net = self.refiners.get(&(obj_id, kind)).ok_or_else(|| {
            Error::input(format!(
                "this weights set has no {} refiner for object {obj_id} (net `{}`; `bb8 train \
                 --refiner-steps` trains refiners)",
                match kind {
                    RefineKind::Mask => "mask",
                    RefineKind::Color => "colour",
                },
                kind.net_key(obj_id)
            ))
        })?;
        let mesh = self.mesh_of(obj_id, "the refiner renders")?;
        Ok(RefineCtx {
            net,
            mesh,
            corners_obj: &obj.corners_obj,
            spec: &self.meta.input,
            epnp: &self.epnp,
            kind,
        })
    }

    /// Whether object `obj_id` can be refined with `kind` (refiner and mesh present).
    pub fn can_refine(&self, obj_id: u32, kind: RefineKind) -> bool {
        self.refine_ctx(obj_id, kind).is_ok()
    }

    /// The object meshes of the weights file, by BOP id.
    pub fn meshes(&self) -> &BTreeMap<u32, ObjectMesh> {
        &self.meshes
    }

    /// Refines `pose` of object `obj_id` for `iterations` steps (paper
    /// §3.4) in `window` of `image` (camera `k`): what
    /// [`Bb8::estimate`] runs after EPnP. The returned corners and RMSE are
    /// those of the last update (the projections of `pose` when none applied).
    #[allow(clippy::too_many_arguments)]
    pub fn refine(
        &self,
        image: &ImageRgb8<'_>,
        k: &Intrinsics,
        obj_id: u32,
        window: &Window,
        pose: &ObjToCam,
        kind: RefineKind,
        iterations: usize,
    ) -> Result<Refined> {
        k.validate()?;
        ImageRgb8::new(image.data, image.width, image.height)?;
        let ctx = self.refine_ctx(obj_id, kind)?;
        let s = window.size_px;
        if s != self.meta.window_rule.size_px {
            return Err(Error::input(format!(
                "window of {s} px; the refiner takes {} px",
                self.meta.window_rule.size_px
            )));
        }
        let mut win_rgb = vec![0u8; s * s * 3];
        resample_rgb8(
            image.data,
            image.width,
            image.height,
            &window.resample_spec(false),
            &mut win_rgb,
        )?;
        let start = Refined {
            pose: *pose,
            corners_px: bb8_core::project_points(ctx.corners_obj, pose, k)?,
            reprojection_rmse_px: 0.0,
            updates: 0,
            iterations: 0,
            timings: Default::default(),
        };
        ctx.run(&win_rgb, window, k, start, iterations)
    }

    /// The refiner input (`[1, 4 or 6, s, s]`) for object `obj_id` at `pose`
    /// from the unmirrored window pixels `window_rgb` (`s × s × 3`) of
    /// `window` (camera `k`): exactly what each refinement iteration feeds
    /// its net.
    pub fn refiner_input(
        &self,
        obj_id: u32,
        kind: RefineKind,
        window_rgb: &[u8],
        window: &Window,
        k: &Intrinsics,
        pose: &ObjToCam,
    ) -> Result<Tensor> {
        let ctx = self.refine_ctx(obj_id, kind)?;
        let s = window.size_px;
        let win_planes = crate::preprocess::window_to_planes(window_rgb, s, ctx.spec)?;
        let mut planes = Vec::new();
        ctx.input(
            &win_planes,
            pose,
            &window.intrinsics(k)?,
            s,
            &mut RenderScratch::default(),
            &mut planes,
        )?;
        Ok(Tensor::from_vec(
            planes,
            (1, kind.in_channels(), s, s),
            &candle_core::Device::Cpu,
        )?)
    }
}

/// The candidate verifier net's logit on its input `input`
/// ([`AgreementScratch::verifier_net_input`], a `size_px` window).
pub fn verifier_net_logit(net: &WindowNet, input: &[u8], size_px: usize) -> Result<f64> {
    let planes: Vec<f32> = input.iter().map(|&b| f32::from(b) / 255.0).collect();
    let x = Tensor::from_vec(
        planes,
        (1, crate::verify::VERIFIER_NET_CHANNELS, size_px, size_px),
        &Device::Cpu,
    )?;
    let logit = f64::from(net.forward(&x)?.flatten_all()?.to_vec1::<f32>()?[0]);
    if !logit.is_finite() {
        return Err(Error::input(format!(
            "the candidate verifier's net gave {logit}"
        )));
    }
    Ok(logit)
}

/// `f` over the objects `items`, in order; with `RAYON_NUM_THREADS` > 1
/// (the switch of the conv op and candle's matmul) one object per rayon
/// task: objects are independent and each is milliseconds of work, coarser
/// than the per-op threading of batch-1 convolutions.
fn map_objects<T: Sync, U: Send>(
    items: &[T],
    f: impl Fn(&T) -> Result<U> + Sync + Send,
) -> Result<Vec<U>> {
    if items.len() > 1 && candle_core::utils::get_num_threads() > 1 {
        use rayon::prelude::*;
        items.par_iter().map(f).collect()
    } else {
        items.iter().map(f).collect()
    }
}

/// Normalised window coordinate in [-1, 1] → window pixel (SPEC "Corner outputs").
pub fn denormalise(value: f32, size_px: usize) -> f64 {
    (f64::from(value) + 1.0) * size_px as f64 / 2.0 - 0.5
}

/// Window pixel → normalised window coordinate (the training target).
pub fn normalise(u_px: f64, size_px: usize) -> f32 {
    ((u_px + 0.5) * 2.0 / size_px as f64 - 1.0) as f32
}

/// A located object with its window, pose range and corner-net window pixels.
#[derive(Debug, Clone)]
struct Prepared {
    i: usize,
    loc: Located,
    window: Window,
    range: Option<PoseRange>,
    mirrored: bool,
    win_rgb: Vec<u8>,
    /// Width and height of the frame \[px\].
    image_wh: (usize, usize),
    t: StageTimings,
}

impl Prepared {
    /// Resamples the window's pixels again without the mirroring (what the
    /// refiner and the colour check see); clears `mirrored`.
    fn unmirror_window(&mut self, image: &ImageRgb8<'_>) -> Result<()> {
        resample_rgb8(
            image.data,
            image.width,
            image.height,
            &self.window.resample_spec(false),
            &mut self.win_rgb,
        )?;
        self.mirrored = false;
        Ok(())
    }
}

/// A prepared candidate after the corner net and EPnP: its pose (`None`
/// when no pose explains the corners), its verifier features when asked,
/// and once compared, the verifier's probability.
struct Solved {
    p: Prepared,
    pose: Option<Refined>,
    features: Option<CandidateFeatures>,
    verification: Option<f64>,
    /// Once chosen: the location's next most probable posed hypotheses
    /// ([`EstimateOptions::aligned_hypotheses`]), most probable first.
    runners_up: Vec<Solved>,
    /// The candidate verifier net's input, kept when asked
    /// ([`AgreementScratch::keep_net_input`]); empty otherwise.
    net_input: Vec<u8>,
}

/// One hypothesis after [`Bb8::finish_hypothesis`]: its pose and range, the aligned
/// outline's support (`None` when it was not aligned) and the time its depth
/// step and alignment took \[s\].
struct Finished {
    refined: Refined,
    range: Option<PoseRange>,
    support: Option<f32>,
    pnp_s: f64,
}

/// One candidate location of an object and its pose ([`Bb8::candidate_poses`]).
#[derive(Debug, Clone, PartialEq)]
pub struct CandidatePose {
    /// BOP object id.
    pub obj_id: u32,
    /// Rank of its coarse component by size (0: the largest; 0 for a known box).
    pub rank: usize,
    /// The 2D centre \[px\] its window was centred on.
    pub center_px: Point2<f64>,
    /// Its segmented 2D box \[px\].
    pub box_px: Box2,
    /// The pose the corner net and EPnP gave it (no refinement).
    pub pose: ObjToCam,
    /// What the candidate verifier scores.
    pub features: CandidateFeatures,
    /// The input of the candidate verifier's net for this pose
    /// ([`crate::verify::VERIFIER_NET_CHANNELS`] planes of the window's
    /// size, bytes): what `bb8 fit-verifier` trains that net on.
    pub verifier_net_input: Vec<u8>,
}

/// The candidate to keep among one object's solved candidates (all with a
/// pose), as an index: the most probable by the verifier, a candidate
/// without a probability ranking below every candidate with one; on a tie,
/// the larger component.
fn pick_candidate(candidates: &[Solved]) -> Option<usize> {
    (0..candidates.len()).reduce(|best, c| {
        if preferred(&candidates[c], &candidates[best]) {
            c
        } else {
            best
        }
    })
}

/// Whether candidate `a` comes before `b`: more probable, or as probable
/// (or neither scored) and from a larger component.
fn preferred(a: &Solved, b: &Solved) -> bool {
    let key = |s: &Solved| s.verification.unwrap_or(f64::NEG_INFINITY);
    key(a) > key(b) || (key(a) == key(b) && a.p.loc.rank < b.p.loc.rank)
}

/// One place, one object: each object's candidate (an index into its pool,
/// or none), chosen over all objects at once. The most probable candidate
/// of any object is taken first; a later one is passed over when it and an
/// already chosen candidate of another object each have their centre inside
/// the other's segmented box (the same place in the image), so an object
/// whose best candidate sits on an object found more surely takes its next
/// one, or none.
fn assign_places(pools: &[(Vec<Solved>, StageTimings)]) -> Vec<Option<usize>> {
    let mut order: Vec<(usize, usize)> = pools
        .iter()
        .enumerate()
        .flat_map(|(o, (mine, _))| (0..mine.len()).map(move |c| (o, c)))
        .collect();
    order.sort_by(|&(oa, ca), &(ob, cb)| {
        let (a, b) = (&pools[oa].0[ca], &pools[ob].0[cb]);
        if preferred(a, b) {
            core::cmp::Ordering::Less
        } else if preferred(b, a) {
            core::cmp::Ordering::Greater
        } else {
            (oa, ca).cmp(&(ob, cb))
        }
    });
    let mut picks: Vec<Option<usize>> = vec![None; pools.len()];
    let mut taken: Vec<&Located> = Vec::new();
    for (o, c) in order {
        if picks[o].is_some() {
            continue;
        }
        let loc = &pools[o].0[c].p.loc;
        if taken.iter().any(|t| same_place(loc, t)) {
            continue;
        }
        picks[o] = Some(c);
        taken.push(loc);
    }
    picks
}

/// Two locations whose centres each lie inside the other's box.
fn same_place(a: &Located, b: &Located) -> bool {
    let inside = |p: &Point2<f64>, bx: &Box2| {
        (bx.u_min..=bx.u_max).contains(&p.x) && (bx.v_min..=bx.v_max).contains(&p.y)
    };
    inside(&a.center_px, &b.box_px) && inside(&b.center_px, &a.box_px)
}

/// A found object: its 2D centre, box, detection score, and the time its
/// fine segmentation took \[s\].
#[derive(Debug, Clone, Copy, PartialEq)]
struct Located {
    center_px: Point2<f64>,
    box_px: Box2,
    /// The box with sub-cell edges from the mask's coverage scores
    /// ([`bb8_core::components::Component::soft_box_px`]; the known box
    /// itself with known boxes): what the depth step fits.
    soft_box_px: Box2,
    score: f32,
    fine_s: f64,
    /// Rank of its coarse component by size (0: the largest).
    rank: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fine_mask_may_reach_one_coarse_cell_past_the_component() {
        // 4×3 grid, label 2 at (1, 1) only; label 1 at (3, 0).
        let grid = GridSize::new(4, 3);
        let labels = [0, 0, 0, 1, 0, 2, 0, 0, 0, 0, 0, 0];
        for y in 0..3 {
            for x in 0..4 {
                assert_eq!(
                    near_component(&labels, grid, (x, y), 2),
                    x <= 2,
                    "({x}, {y})"
                );
            }
        }
        assert!(near_component(&labels, grid, (2, 1), 1));
        assert!(!near_component(&labels, grid, (1, 1), 1));
        assert!(!near_component(&labels, grid, (0, 2), 3));
    }

    #[test]
    fn corners_within_a_few_pixels_are_collapsed() {
        let box_of = |side: f64| -> Corners2 {
            core::array::from_fn(|c| {
                Point2::new(
                    300.0 + side * ((c >> 2) & 1) as f64,
                    200.0 + side * ((c >> 1) & 1) as f64,
                )
            })
        };
        assert!(corners_collapsed(&box_of(0.0), 5.0));
        assert!(corners_collapsed(&box_of(4.9), 5.0));
        assert!(!corners_collapsed(&box_of(5.0), 5.0));
        assert!(!corners_collapsed(&box_of(40.0), 5.0));
        // Thin along one axis only is a box seen edge-on, not a collapse.
        let mut flat = box_of(40.0);
        for c in &mut flat {
            c.y = 200.0;
        }
        assert!(!corners_collapsed(&flat, 5.0));
    }

    /// A posed candidate of object `i` centred at (u, v) with a square box
    /// of side `side` px, component rank `rank` and verifier probability `p`.
    #[allow(clippy::unwrap_used)]
    fn candidate(i: usize, (u, v): (f64, f64), side: f64, rank: usize, p: f64) -> Solved {
        let center_px = Point2::new(u, v);
        let h = side / 2.0;
        let b = Box2 {
            u_min: u - h,
            v_min: v - h,
            u_max: u + h,
            v_max: v + h,
        };
        Solved {
            p: Prepared {
                i,
                loc: Located {
                    center_px,
                    box_px: b,
                    soft_box_px: b,
                    score: 0.5,
                    fine_s: 0.0,
                    rank,
                },
                window: Window::centered(&center_px, side, 8).unwrap(),
                range: None,
                mirrored: false,
                win_rgb: Vec::new(),
                image_wh: (640, 480),
                t: StageTimings::default(),
            },
            pose: None,
            features: None,
            verification: Some(p),
            runners_up: Vec::new(),
            net_input: Vec::new(),
        }
    }

    #[test]
    fn the_surer_object_keeps_a_shared_place_and_the_other_moves_on() {
        let pools = vec![
            // Object 0: its best candidate is at (100, 100).
            (
                vec![
                    candidate(0, (100.0, 100.0), 60.0, 0, 0.6),
                    candidate(0, (400.0, 300.0), 60.0, 1, 0.4),
                ],
                StageTimings::default(),
            ),
            // Object 1: surer of the same place, so object 0 takes (400, 300).
            (
                vec![candidate(1, (105.0, 95.0), 50.0, 0, 0.9)],
                StageTimings::default(),
            ),
            // Object 2: only candidate at object 1's place: none.
            (
                vec![candidate(2, (98.0, 102.0), 40.0, 0, 0.3)],
                StageTimings::default(),
            ),
            // Object 3: nearby but not the same place (its centre is outside
            // the others' boxes): kept.
            (
                vec![candidate(3, (160.0, 100.0), 40.0, 0, 0.2)],
                StageTimings::default(),
            ),
        ];
        assert_eq!(assign_places(&pools), [Some(1), Some(0), None, Some(0)]);
        let alone: Vec<Option<usize>> = pools.iter().map(|(m, _)| pick_candidate(m)).collect();
        assert_eq!(alone, [Some(0), Some(0), Some(0), Some(0)]);
    }

    #[test]
    fn ties_go_to_the_larger_component() {
        let mine = vec![
            candidate(0, (10.0, 10.0), 8.0, 1, 0.5),
            candidate(0, (50.0, 50.0), 8.0, 0, 0.5),
        ];
        assert_eq!(pick_candidate(&mine), Some(1));
        let mut unscored = mine;
        for s in &mut unscored {
            s.verification = None;
        }
        assert_eq!(pick_candidate(&unscored), Some(1));
        assert_eq!(pick_candidate(&[]), None);
    }
}
