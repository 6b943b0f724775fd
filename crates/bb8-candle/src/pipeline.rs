//! The BB8 run-time pipeline (paper §3): RGB image + intrinsics → 6D poses.
//!
//! ```text
//! frame ─► resize 512×384 ─► coarse f¹ ─► τ₁ ─► largest component (32×24)
//!       ─► fine f² on the active cells' region ─► τ₂ ─► largest component (64×48)
//!       ─► centroid, box ─► window W ─► [classifier k: range, mirror W]
//!       ─► corner net g ─► [un-mirror] ─► EPnP + refinement ─► [π for r3/r4]
//!       ─► [N × (render the pose ─► refiner h ─► corners += Δ ─► EPnP)]
//! ```
//!
//! The last line is the optional refinement of §3.4 (see [`crate::refine`]),
//! run when [`EstimateOptions::refine_iterations`] > 0.
//!
//! Weights are loaded once; per frame, nothing is read from disk.

use std::collections::BTreeMap;
use std::time::Instant;

use bb8_core::components::{
    label_components, threshold, Component, Connectivity, GridSize, COARSE_CELL_PX, FINE_CELL_PX,
};
use bb8_core::nalgebra::Point2;
use bb8_core::resample::resample_rgb8;
use bb8_core::symmetry::PoseRange;
use bb8_core::window::Window;
use bb8_core::{
    epnp_corners, Box2, Corners2, Corners3, EpnpConfig, Intrinsics, ObjToCam, Symmetry,
};
use candle_core::{Device, Module, Tensor, D};

use crate::mesh::ObjectMesh;
use crate::nets::{SegNet, WindowNet};
use crate::preprocess::{resize_to_tensor, rgb8_to_planes, rgb8_to_tensor, ImageRgb8};
use crate::refine::{
    RefineCtx, RefineKind, RefineTiming, Refined, RenderScratch, MAX_REFINE_ITERATIONS,
};
use crate::weights::{NetConfig, NetRole, ObjectInfo, WeightsFile, WeightsMeta};
use crate::{Error, Result};

/// Fine-net context around the active coarse cells [px at 512×384]: one
/// coarse cell on each side, so the fine net's receptive field sees past the
/// object's edge.
pub const FINE_CONTEXT_PX: usize = COARSE_CELL_PX;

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
    /// EPnP with refinement.
    pub pnp_s: f64,
    /// Refinement iterations run (§3.4).
    pub refine_iterations: usize,
    /// Each refinement iteration; entries past `refine_iterations` are zero.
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
            + self.refine.iter().map(RefineTiming::total_s).sum::<f64>()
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
    /// Reprojection RMSE of the corners under the pose \[px\].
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
    /// Per-stage times for this object (shared stages counted in full).
    pub timings: StageTimings,
}

/// Options of one [`Bb8::estimate`] call.
#[derive(Debug, Clone, Default, PartialEq)]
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
}

/// Loaded nets and object data, ready to estimate poses.
#[derive(Debug)]
pub struct Bb8 {
    meta: WeightsMeta,
    coarse: SegNet,
    fine: SegNet,
    corners: WindowNet,
    classifiers: BTreeMap<u32, WindowNet>,
    refiners: BTreeMap<(u32, RefineKind), WindowNet>,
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

    /// Estimates the poses of the visible objects in `image` taken with
    /// intrinsics `k`. Objects that are not found are absent from the result.
    pub fn estimate(
        &self,
        image: &ImageRgb8<'_>,
        k: &Intrinsics,
        opts: &EstimateOptions,
    ) -> Result<Vec<Estimate>> {
        k.validate()?;
        ImageRgb8::new(image.data, image.width, image.height)?;
        let wanted: Vec<usize> = match &opts.objects {
            None => (0..self.objects.len()).collect(),
            Some(ids) => ids
                .iter()
                .map(|id| {
                    self.objects
                        .iter()
                        .position(|o| o.info.obj_id == *id)
                        .ok_or_else(|| Error::input(format!("this weights set has no object {id}")))
                })
                .collect::<Result<_>>()?,
        };
        if opts.refine_iterations > MAX_REFINE_ITERATIONS {
            return Err(Error::input(format!(
                "{} refinement iterations asked; at most {MAX_REFINE_ITERATIONS}",
                opts.refine_iterations
            )));
        }
        if opts.refine_iterations > 0 {
            for &i in &wanted {
                self.refine_ctx(self.objects[i].info.obj_id, opts.refine_kind)?;
            }
        }
        let mut shared = StageTimings::default();
        let located: Vec<(usize, Option<Located>)> = match &opts.known_boxes {
            Some(boxes) => wanted
                .iter()
                .map(|&i| {
                    let b = boxes.get(&self.objects[i].info.obj_id).copied();
                    (
                        i,
                        b.map(|b| Located {
                            center_px: b.center(),
                            box_px: b,
                            score: 1.0,
                            fine_s: 0.0,
                        }),
                    )
                })
                .collect(),
            None => self.locate(image, &wanted, &mut shared)?,
        };
        let found: Vec<(usize, Located)> = located
            .into_iter()
            .filter_map(|(i, loc)| Some((i, loc?)))
            .collect();
        let mut prepared = map_objects(&found, |&(i, loc)| {
            let mut t = shared;
            t.fine_s = loc.fine_s;
            self.prepare(image, i, loc, t)
        })?;
        let rows = self.corner_rows(&mut prepared)?;
        let mut out = Vec::with_capacity(prepared.len());
        for (p, row) in prepared.into_iter().zip(&rows) {
            if let Some(e) = self.finish(image, k, p, row, opts)? {
                out.push(e);
            }
        }
        Ok(out)
    }

    /// Coarse-to-fine segmentation of every wanted object (paper §3.1).
    fn locate(
        &self,
        image: &ImageRgb8<'_>,
        wanted: &[usize],
        t: &mut StageTimings,
    ) -> Result<Vec<(usize, Option<Located>)>> {
        let [sw, sh] = self.meta.input.seg_input_wh;
        let t0 = Instant::now();
        let x = resize_to_tensor(image, sw, sh, &self.meta.input)?;
        t.resize_s = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let coarse = candle_nn::ops::sigmoid(&self.coarse.forward(&x)?)?;
        let (_, _, gh, gw) = coarse.dims4()?;
        let coarse = coarse.squeeze(0)?.to_vec3::<f32>()?;
        t.coarse_s = t1.elapsed().as_secs_f64();
        let grid = GridSize::new(gw, gh);
        let fine_grid = GridSize::new(gw * 2, gh * 2);
        map_objects(wanted, |&i| {
            let t2 = Instant::now();
            let probs: Vec<f32> = coarse[i].iter().flatten().copied().collect();
            let loc = self.locate_one(&x, i, &probs, grid, fine_grid, image)?;
            let fine_s = t2.elapsed().as_secs_f64();
            Ok((i, loc.map(|l| Located { fine_s, ..l })))
        })
    }

    fn locate_one(
        &self,
        x: &Tensor,
        obj: usize,
        coarse_probs: &[f32],
        grid: GridSize,
        fine_grid: GridSize,
        image: &ImageRgb8<'_>,
    ) -> Result<Option<Located>> {
        let th = self.meta.thresholds;
        let n = coarse_probs.len();
        let mut mask = vec![false; n];
        threshold(coarse_probs, grid, f64::from(th.tau_coarse), &mut mask)?;
        let mut labels = vec![0u32; fine_grid.cell_count()?];
        let mut stack = vec![0u32; labels.len()];
        let lab = label_components(&mask, grid, Connectivity::Eight, &mut labels, &mut stack)?;
        let Some(c) = lab.largest else {
            return Ok(None);
        };
        if (c.cell_count as u32) < th.min_coarse_cells {
            return Ok(None);
        }
        // The fine net on the region of the component's cells plus context.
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
        // (u0 / 8 + fx, v0 / 8 + fy); keep those under the component's coarse cells.
        let (fx0, fy0) = (u0 / FINE_CELL_PX, v0 / FINE_CELL_PX);
        let mut fine_probs = vec![0.0f32; fine_grid.cell_count()?];
        for (fy, row) in fine.iter().enumerate() {
            for (fx, &p) in row.iter().enumerate() {
                let (gx, gy) = (fx0 + fx, fy0 + fy);
                if gx >= fine_grid.width || gy >= fine_grid.height {
                    continue;
                }
                if labels[(gy / 2) * grid.width + gx / 2] == c.label {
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
                None => (c, grid, coarse_probs, &labels[..n]),
            };
        let sum: f32 = probs
            .iter()
            .zip(comp_labels)
            .filter(|(_, &l)| l == comp.label)
            .map(|(p, _)| *p)
            .sum();
        Ok(Some(Located {
            center_px: comp.centroid_px(comp_grid, image.width, image.height)?,
            box_px: comp.box_px(comp_grid, image.width, image.height)?,
            score: (sum / comp.cell_count.max(1) as f32).clamp(0.0, 1.0),
            fine_s: 0.0,
        }))
    }

    /// The window of object `i` (paper §3.2), its pose range from the
    /// classifier and the window pixels for the corner net, mirrored when the
    /// range says so (§3.3).
    fn prepare(
        &self,
        image: &ImageRgb8<'_>,
        i: usize,
        loc: Located,
        mut t: StageTimings,
    ) -> Result<Prepared> {
        let obj = &self.objects[i];
        let rule = self.meta.window_rule;
        let side = rule.margin * loc.box_px.width().max(loc.box_px.height()).max(1.0);
        let window = Window::centered(&loc.center_px, side, rule.size_px)?;
        let s = rule.size_px;
        let mut win_rgb = vec![0u8; s * s * 3];
        let t0 = Instant::now();
        let range = match self.classifiers.get(&obj.info.obj_id) {
            Some(k_net) if obj.symmetry != Symmetry::None => {
                resample_rgb8(
                    image.data,
                    image.width,
                    image.height,
                    &window.resample_spec(false),
                    &mut win_rgb,
                )?;
                let logits = k_net.forward(&rgb8_to_tensor(&win_rgb, s, s, &self.meta.input)?)?;
                let r = logits.argmax(D::Minus1)?.squeeze(0)?.to_scalar::<u32>()?;
                Some(PoseRange::from_index(r as u8)?)
            }
            _ => None,
        };
        t.classifier_s = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let mirrored = range.is_some_and(PoseRange::mirrored);
        resample_rgb8(
            image.data,
            image.width,
            image.height,
            &window.resample_spec(mirrored),
            &mut win_rgb,
        )?;
        t.corners_s = t1.elapsed().as_secs_f64();
        Ok(Prepared {
            i,
            loc,
            window,
            range,
            mirrored,
            win_rgb,
            t,
        })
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
            planes.extend(rgb8_to_planes(&p.win_rgb, s, s, &self.meta.input)?);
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
    /// un-mirroring, EPnP, the range's pose restored (§3.3), then the
    /// refinement iterations (§3.4). `None` when no pose in front of the
    /// camera explains the corners.
    fn finish(
        &self,
        image: &ImageRgb8<'_>,
        k: &Intrinsics,
        p: Prepared,
        row: &[f32],
        opts: &EstimateOptions,
    ) -> Result<Option<Estimate>> {
        let Prepared {
            i,
            loc,
            window,
            range,
            mirrored,
            mut win_rgb,
            mut t,
        } = p;
        let obj = &self.objects[i];
        let s = self.meta.window_rule.size_px;
        let t1 = Instant::now();
        let slice = row
            .get(16 * i..16 * (i + 1))
            .ok_or_else(|| Error::input("the corner net has too few outputs"))?;
        let mut corners_win: Corners2 = core::array::from_fn(|c| {
            Point2::new(
                denormalise(slice[2 * c], s),
                denormalise(slice[2 * c + 1], s),
            )
        });
        if let (true, Some(axis)) = (mirrored, obj.symmetry.axis()) {
            corners_win = bb8_core::mirror::unmirror_corners(&corners_win, s as u32, axis.mirror)?;
        }
        let corners_px = window.corners_to_image(&corners_win);
        t.corners_s += t1.elapsed().as_secs_f64();
        let t2 = Instant::now();
        if corners_px
            .iter()
            .any(|p| !(p.x.is_finite() && p.y.is_finite()))
        {
            return Err(Error::input("the corner net produced non-finite corners"));
        }
        let [sw, sh] = self.meta.input.seg_input_wh;
        let cell_px = FINE_CELL_PX as f64
            * (image.width as f64 / sw as f64).max(image.height as f64 / sh as f64);
        if corners_collapsed(&corners_px, MIN_CORNER_EXTENT_CELLS * cell_px) {
            return Ok(None);
        }
        let sol = match epnp_corners(&obj.corners_obj, &corners_px, k, &self.epnp) {
            Ok(s) => s,
            // Corners that no pose in front of the camera explains: no estimate.
            Err(bb8_core::GeomError::BehindCamera | bb8_core::GeomError::Degenerate) => {
                return Ok(None)
            }
            Err(e) => return Err(e.into()),
        };
        let pose = match range {
            Some(r) => obj.symmetry.restore_from_unmirrored(&sol.pose, r)?,
            None => sol.pose,
        };
        t.pnp_s = t2.elapsed().as_secs_f64();
        let mut refined = Refined {
            pose,
            corners_px,
            reprojection_rmse_px: sol.reprojection_rmse_px,
            updates: 0,
            iterations: 0,
            timings: Default::default(),
        };
        if opts.refine_iterations > 0 {
            let ctx = self.refine_ctx(obj.info.obj_id, opts.refine_kind)?;
            if mirrored {
                // The refiner sees the unmirrored window.
                resample_rgb8(
                    image.data,
                    image.width,
                    image.height,
                    &window.resample_spec(false),
                    &mut win_rgb,
                )?;
            }
            refined = ctx.run(&win_rgb, &window, k, refined, opts.refine_iterations)?;
            t.refine_iterations = refined.iterations;
            t.refine = refined.timings;
        }
        Ok(Some(Estimate {
            obj_id: obj.info.obj_id,
            pose: refined.pose,
            corners_px: refined.corners_px,
            reprojection_rmse_px: refined.reprojection_rmse_px,
            score: loc.score,
            center_px: loc.center_px,
            box_px: loc.box_px,
            range,
            refine_updates: refined.updates,
            timings: t,
        }))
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
                "this weights set has no {kind:?} refiner for object {obj_id} (net `{}`)",
                kind.net_key(obj_id)
            ))
        })?;
        let mesh = self.meshes.get(&obj_id).ok_or_else(|| {
            Error::input(format!(
                "this weights file has no mesh for object {obj_id} (`mesh.{obj_id}.*`, format \
                 1.1); the refiner renders it, so refinement is unavailable"
            ))
        })?;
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
        let win_planes = crate::preprocess::rgb8_to_planes(window_rgb, s, s, ctx.spec)?;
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
    t: StageTimings,
}

/// A found object: its 2D centre, box, detection score, and the time its
/// fine segmentation took \[s\].
#[derive(Debug, Clone, Copy, PartialEq)]
struct Located {
    center_px: Point2<f64>,
    box_px: Box2,
    score: f32,
    fine_s: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
