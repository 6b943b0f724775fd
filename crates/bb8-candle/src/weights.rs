//! The bb8 weights file (see `weights_format/SPEC.md`): safetensors tensors
//! named by module path, and `__metadata__` keys that describe the nets, the
//! objects and how the file was made, and (format 1.1) the object meshes the
//! refiners render (`mesh.<obj_id>.*`, see [`crate::mesh`]).
//! [`WeightsFile::from_bytes`] checks everything before the first forward pass.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use safetensors::{Dtype, SafeTensors};
use serde::{Deserialize, Serialize};

use crate::mesh::{self, MeshViews, ObjectMesh};
use crate::nets::{SegNet, SegNetConfig, WindowNet, WindowNetConfig, WindowNetKind};
use crate::{Error, Result};

/// The format version this crate writes.
pub const FORMAT_VERSION: &str = "1.5";
/// The major version this crate reads; other majors are rejected.
pub const FORMAT_MAJOR: u32 = 1;
/// Largest weights file accepted \[bytes\]; shipped sets are a few MB.
pub const MAX_FILE_BYTES: usize = 256 << 20;
/// The corner order written into every file (bb8-core's `bbox` module).
pub const CORNER_ORDER: &str = "x-slowest z-fastest min-first";

/// Metadata keys.
pub mod keys {
    /// Format version, "major.minor".
    pub const VERSION: &str = "bb8.format_version";
    /// JSON object: net key → architecture.
    pub const NETS: &str = "bb8.nets";
    /// JSON array of [`super::ObjectInfo`].
    pub const OBJECTS: &str = "bb8.objects";
    /// The corner order string, [`super::CORNER_ORDER`].
    pub const CORNER_ORDER: &str = "bb8.corner_order";
    /// JSON [`super::InputSpec`].
    pub const INPUT: &str = "bb8.input";
    /// JSON [`super::WindowRuleSpec`].
    pub const WINDOW_RULE: &str = "bb8.window_rule";
    /// JSON [`super::Thresholds`].
    pub const THRESHOLDS: &str = "bb8.thresholds";
    /// JSON object: how the weights were made.
    pub const PROVENANCE: &str = "bb8.provenance";
    /// Optional JSON [`crate::verify::Verifier`]: the candidate verifier
    /// (format 1.2).
    pub const VERIFIER: &str = "bb8.verifier";
}

/// How run time handles an object's symmetry (paper §3.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SymmetryHandling {
    /// No symmetry: the pose net sees every pose.
    None,
    /// Discrete symmetry of angle α: ranges r1 = [0, α/2), r2 = [α/2, α); r2 is mirrored.
    TwoRanges,
    /// The "not exactly symmetrical" case: four quarter-turn ranges.
    FourRanges,
    /// An object of revolution: canonical pose, mirrored in r2.
    Revolution,
}

/// The object's mirror plane used when a window is mirrored (paper §3.3),
/// named by the object axis its normal points along.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MirrorPlaneSpec {
    /// The y–z plane.
    X,
    /// The x–z plane.
    Y,
    /// The x–y plane.
    Z,
}

impl From<MirrorPlaneSpec> for bb8_core::mirror::MirrorPlane {
    fn from(p: MirrorPlaneSpec) -> Self {
        match p {
            MirrorPlaneSpec::X => Self::X,
            MirrorPlaneSpec::Y => Self::Y,
            MirrorPlaneSpec::Z => Self::Z,
        }
    }
}

/// A continuous BOP symmetry: rotation about `axis` through `offset_mm`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContinuousSymmetry {
    /// Axis direction (object frame).
    pub axis: [f64; 3],
    /// A point on the axis \[mm\].
    pub offset_mm: [f64; 3],
}

/// One object of a weights set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectInfo {
    /// BOP object id.
    pub obj_id: u32,
    /// Human-readable name.
    pub name: String,
    /// 3D box minimum \[mm\] (BOP min_x, min_y, min_z).
    pub bbox_min_mm: [f64; 3],
    /// 3D box size \[mm\] (BOP size_x, size_y, size_z).
    pub bbox_size_mm: [f64; 3],
    /// The 8 box corners \[mm\] in [`CORNER_ORDER`]; must match the box.
    pub corners_mm: [[f64; 3]; 8],
    /// Model diameter \[mm\].
    pub diameter_mm: f64,
    /// BOP `symmetries_discrete`: row-major 4×4 transforms, translation in mm.
    #[serde(default)]
    pub symmetries_discrete: Vec<[f64; 16]>,
    /// BOP `symmetries_continuous`.
    #[serde(default)]
    pub symmetries_continuous: Vec<ContinuousSymmetry>,
    /// How the pose net handles the symmetry.
    pub symmetry_handling: SymmetryHandling,
    /// The mirror plane (a plane of the object's mirror symmetry that
    /// contains its symmetry axis); required unless `symmetry_handling` is `none`.
    #[serde(default)]
    pub mirror_plane: Option<MirrorPlaneSpec>,
}

impl ObjectInfo {
    /// The object's symmetry as bb8-core's type, from the BOP lists, the
    /// handling and the mirror plane.
    pub fn symmetry(&self) -> Result<bb8_core::Symmetry> {
        use bb8_core::symmetry::ContinuousSymmetry as CoreCont;
        let bad = |what: String| {
            Error::metadata(keys::OBJECTS, format!("object {}: {what}", self.obj_id))
        };
        if self.symmetry_handling == SymmetryHandling::None {
            return Ok(bb8_core::Symmetry::None);
        }
        let plane = self
            .mirror_plane
            .ok_or_else(|| bad("a symmetric object needs `mirror_plane`".into()))?;
        let cont: Vec<CoreCont> = self
            .symmetries_continuous
            .iter()
            .map(|c| CoreCont {
                axis: c.axis,
                offset_mm: c.offset_mm,
            })
            .collect();
        let s = bb8_core::Symmetry::from_bop(&self.symmetries_discrete, &cont, plane.into())
            .map_err(|e| bad(format!("symmetry: {e}")))?;
        let s = match self.symmetry_handling {
            SymmetryHandling::FourRanges => s
                .into_nearly_symmetric()
                .map_err(|e| bad(format!("symmetry: {e}")))?,
            _ => s,
        };
        let ok = matches!(
            (self.symmetry_handling, &s),
            (
                SymmetryHandling::TwoRanges,
                bb8_core::Symmetry::Discrete { .. }
            ) | (
                SymmetryHandling::Revolution,
                bb8_core::Symmetry::Revolution { .. }
            ) | (
                SymmetryHandling::FourRanges,
                bb8_core::Symmetry::NearlySymmetric { .. }
            )
        );
        if !ok {
            return Err(bad(format!(
                "the BOP symmetries do not describe `{:?}` handling",
                self.symmetry_handling
            )));
        }
        Ok(s)
    }
}

/// Input normalisation: `x = (rgb / 255 − mean) / std` per channel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct InputSpec {
    /// Per-channel mean (of values in [0, 1]).
    pub mean_rgb: [f32; 3],
    /// Per-channel standard deviation.
    pub std_rgb: [f32; 3],
    /// Image size the segmentation nets see \[px\] (paper: 512 × 384).
    pub seg_input_wh: [usize; 2],
    /// How the colours of a window cut from the frame are evened out before
    /// the normalisation above (format 1.5; absent, and left out of the
    /// files that keep them: [`WindowColour::AsIs`]). Not in the paper.
    #[serde(default, skip_serializing_if = "WindowColour::is_as_is")]
    pub window_colour: WindowColour,
}

/// The colour step of every window cut from the frame for the image
/// channels of the corner, Direct, range-classifier and refiner nets, in
/// training and at run time alike
/// ([`crate::preprocess::window_to_planes`]); the segmentation nets' frame,
/// the refiners' renderings and the verifier net's input never take it. Not
/// in the paper.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WindowColour {
    /// The window's bytes as the camera gave them (every file before 1.5).
    #[default]
    AsIs,
    /// Grey world: each channel's bytes times `m / m_c`, `m_c` the channel's
    /// mean over the window and `m` the mean of the three, capped at 255
    /// (the gain held to [`GREY_WORLD_GAIN_RANGE`]; a channel that is all 0
    /// keeps gain 1), so that a white under a warm light and the same white
    /// under a white-balancing camera reach the nets alike.
    GreyWorld,
}

/// The range of a grey-world channel gain ([`WindowColour::GreyWorld`]).
pub const GREY_WORLD_GAIN_RANGE: (f32, f32) = (0.25, 4.0);

impl WindowColour {
    /// Whether this is [`WindowColour::AsIs`] (left out of the metadata).
    pub fn is_as_is(&self) -> bool {
        *self == Self::AsIs
    }
}

impl Default for InputSpec {
    fn default() -> Self {
        Self {
            mean_rgb: [0.5; 3],
            std_rgb: [0.25; 3],
            seg_input_wh: [512, 384],
            window_colour: WindowColour::AsIs,
        }
    }
}

/// The window rule: side = `margin` × the largest side of the segmented 2D
/// box, resampled to `size_px`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WindowRuleSpec {
    /// Window side / box side.
    pub margin: f64,
    /// Net input side \[px\].
    pub size_px: usize,
}

/// Run-time thresholds (paper Eq. 2–3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Thresholds {
    /// τ₁ on the coarse sigmoid output.
    pub tau_coarse: f32,
    /// τ₂ on the fine sigmoid output.
    pub tau_fine: f32,
    /// Fewest coarse cells of the largest component for the object to count as visible.
    pub min_coarse_cells: u32,
    /// Split levels of the coarse map (0 to [`MAX_SPLIT_LEVELS`]; 0, the
    /// default and the paper: none): candidates are also taken from the
    /// components above this many higher thresholds, evenly spaced between
    /// `tau_coarse` and 1 ([`split_thresholds`]), so that an object whose
    /// component merged with a neighbouring false detection at `tau_coarse`
    /// still gets a candidate of its own. Not in the paper; absent from
    /// files written before session 24 (read as 0), and left out of the
    /// files written with 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub split_levels: u32,
}

/// Whether `n` is 0 (a field left out of the metadata when it is).
fn is_zero(n: &u32) -> bool {
    *n == 0
}

/// Most split levels ([`Thresholds::split_levels`]).
pub const MAX_SPLIT_LEVELS: u32 = 4;

/// The coarse thresholds candidates are taken at: `tau_coarse` first, then
/// `levels` more, `tau_coarse + (1 − tau_coarse)·k / (levels + 1)` for
/// `k = 1..=levels` (with 0.3 and 2 levels: 0.3, 0.533, 0.767).
pub fn split_thresholds(tau_coarse: f32, levels: u32) -> impl Iterator<Item = f32> {
    (0..=levels).map(move |k| tau_coarse + (1.0 - tau_coarse) * k as f32 / (levels + 1) as f32)
}

impl Default for Thresholds {
    fn default() -> Self {
        Self {
            tau_coarse: 0.5,
            tau_fine: 0.5,
            min_coarse_cells: 1,
            split_levels: 0,
        }
    }
}

/// The architecture of one net of the set.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum NetConfig {
    /// A segmentation net (`coarse`, `fine`).
    Seg(SegNetConfig),
    /// A window net (`corners`, `direct`, `classifier.<obj_id>`, `refiner_mask.<obj_id>`, …).
    Window(WindowNetConfig),
}

/// Everything in `__metadata__`, parsed.
#[derive(Debug, Clone, PartialEq)]
pub struct WeightsMeta {
    /// "major.minor".
    pub version: String,
    /// Net key → architecture.
    pub nets: BTreeMap<String, NetConfig>,
    /// The objects, in output-channel order.
    pub objects: Vec<ObjectInfo>,
    /// Input normalisation.
    pub input: InputSpec,
    /// Window rule.
    pub window_rule: WindowRuleSpec,
    /// Thresholds.
    pub thresholds: Thresholds,
    /// Free-form provenance (data, steps, seed, validation scores, command).
    pub provenance: serde_json::Value,
    /// The candidate verifier, when one was fitted (`bb8 fit-verifier`).
    pub verifier: Option<crate::verify::Verifier>,
}

/// The role of a net key.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NetRole {
    /// `coarse`.
    Coarse,
    /// `fine`.
    Fine,
    /// `corners`.
    Corners,
    /// `direct`.
    Direct,
    /// `classifier.<obj_id>`.
    Classifier(u32),
    /// `refiner_mask.<obj_id>`.
    RefinerMask(u32),
    /// `refiner_color.<obj_id>`.
    RefinerColor(u32),
    /// `verifier_net`: the candidate verifier's net, one for all objects.
    VerifierNet,
}

impl NetRole {
    /// Parses a net key.
    pub fn parse(key: &str) -> Option<Self> {
        let per_object = |prefix: &str| -> Option<u32> { key.strip_prefix(prefix)?.parse().ok() };
        Some(match key {
            "coarse" => Self::Coarse,
            "fine" => Self::Fine,
            "corners" => Self::Corners,
            "direct" => Self::Direct,
            "verifier_net" => Self::VerifierNet,
            _ => {
                if let Some(id) = per_object("classifier.") {
                    Self::Classifier(id)
                } else if let Some(id) = per_object("refiner_mask.") {
                    Self::RefinerMask(id)
                } else {
                    Self::RefinerColor(per_object("refiner_color.")?)
                }
            }
        })
    }

    /// The net key.
    pub fn key(self) -> String {
        match self {
            Self::Coarse => "coarse".into(),
            Self::Fine => "fine".into(),
            Self::Corners => "corners".into(),
            Self::Direct => "direct".into(),
            Self::Classifier(id) => format!("classifier.{id}"),
            Self::RefinerMask(id) => format!("refiner_mask.{id}"),
            Self::RefinerColor(id) => format!("refiner_color.{id}"),
            Self::VerifierNet => "verifier_net".into(),
        }
    }
}

impl WeightsMeta {
    /// Parses and checks the metadata map.
    pub fn from_map(map: &HashMap<String, String>) -> Result<Self> {
        let get = |k: &str| map.get(k).ok_or_else(|| Error::metadata(k, "missing"));
        let version = get(keys::VERSION)?.clone();
        let major: u32 = version
            .split('.')
            .next()
            .and_then(|m| m.parse().ok())
            .ok_or_else(|| {
                Error::metadata(keys::VERSION, format!("`{version}` is not major.minor"))
            })?;
        if major != FORMAT_MAJOR {
            return Err(Error::metadata(
                keys::VERSION,
                format!("version {version} is not supported (this build reads {FORMAT_MAJOR}.x)"),
            ));
        }
        let order = get(keys::CORNER_ORDER)?;
        if order != CORNER_ORDER {
            return Err(Error::metadata(
                keys::CORNER_ORDER,
                format!("`{order}` is not `{CORNER_ORDER}`"),
            ));
        }
        fn parse<T: serde::de::DeserializeOwned>(key: &str, s: &str) -> Result<T> {
            serde_json::from_str(s).map_err(|e| Error::metadata(key, e.to_string()))
        }
        let meta = Self {
            version,
            nets: parse(keys::NETS, get(keys::NETS)?)?,
            objects: parse(keys::OBJECTS, get(keys::OBJECTS)?)?,
            input: parse(keys::INPUT, get(keys::INPUT)?)?,
            window_rule: parse(keys::WINDOW_RULE, get(keys::WINDOW_RULE)?)?,
            thresholds: parse(keys::THRESHOLDS, get(keys::THRESHOLDS)?)?,
            provenance: parse(keys::PROVENANCE, get(keys::PROVENANCE)?)?,
            verifier: map
                .get(keys::VERIFIER)
                .map(|v| parse(keys::VERIFIER, v))
                .transpose()?,
        };
        meta.validate()?;
        Ok(meta)
    }

    /// The metadata map to write.
    pub fn to_map(&self) -> Result<HashMap<String, String>> {
        let json = |k: &str, v: &dyn erased::Json| v.to_json().map_err(|e| Error::metadata(k, e));
        let mut m = HashMap::new();
        m.insert(keys::VERSION.into(), self.version.clone());
        m.insert(keys::CORNER_ORDER.into(), CORNER_ORDER.into());
        m.insert(keys::NETS.into(), json(keys::NETS, &self.nets)?);
        m.insert(keys::OBJECTS.into(), json(keys::OBJECTS, &self.objects)?);
        m.insert(keys::INPUT.into(), json(keys::INPUT, &self.input)?);
        m.insert(
            keys::WINDOW_RULE.into(),
            json(keys::WINDOW_RULE, &self.window_rule)?,
        );
        m.insert(
            keys::THRESHOLDS.into(),
            json(keys::THRESHOLDS, &self.thresholds)?,
        );
        m.insert(
            keys::PROVENANCE.into(),
            json(keys::PROVENANCE, &self.provenance)?,
        );
        if let Some(v) = &self.verifier {
            m.insert(keys::VERIFIER.into(), json(keys::VERIFIER, v)?);
        }
        Ok(m)
    }

    /// Checks that nets, objects and specs agree with each other.
    pub fn validate(&self) -> Result<()> {
        let n_obj = self.objects.len();
        if n_obj == 0 {
            return Err(Error::metadata(keys::OBJECTS, "no objects"));
        }
        let mut ids = std::collections::BTreeSet::new();
        for o in &self.objects {
            if !ids.insert(o.obj_id) {
                return Err(Error::metadata(
                    keys::OBJECTS,
                    format!("object id {} appears twice", o.obj_id),
                ));
            }
            check_object(o)?;
        }
        let in_spec = &self.input;
        if in_spec
            .std_rgb
            .iter()
            .chain(&in_spec.mean_rgb)
            .any(|v| !v.is_finite())
            || in_spec.std_rgb.iter().any(|&s| s <= 0.0)
            || in_spec.seg_input_wh.contains(&0)
        {
            return Err(Error::metadata(
                keys::INPUT,
                "mean/std must be finite, std > 0, sizes > 0",
            ));
        }
        let w = &self.window_rule;
        if !(w.margin.is_finite() && w.margin > 0.0) || w.size_px == 0 {
            return Err(Error::metadata(
                keys::WINDOW_RULE,
                "margin must be > 0 and size_px > 0",
            ));
        }
        let t = &self.thresholds;
        if !(0.0..=1.0).contains(&t.tau_coarse) || !(0.0..=1.0).contains(&t.tau_fine) {
            return Err(Error::metadata(
                keys::THRESHOLDS,
                "thresholds must lie in [0, 1]",
            ));
        }
        if t.split_levels > MAX_SPLIT_LEVELS {
            return Err(Error::metadata(
                keys::THRESHOLDS,
                format!(
                    "split_levels {} is more than {MAX_SPLIT_LEVELS}",
                    t.split_levels
                ),
            ));
        }
        for (key, cfg) in &self.nets {
            let role = NetRole::parse(key)
                .ok_or_else(|| Error::metadata(keys::NETS, format!("unknown net key `{key}`")))?;
            let bad = |what: String| Error::metadata(keys::NETS, format!("net `{key}`: {what}"));
            match (role, cfg) {
                (NetRole::Coarse | NetRole::Fine, NetConfig::Seg(c)) => {
                    c.validate().map_err(bad)?;
                    if c.n_objects != n_obj {
                        return Err(bad(format!("{} outputs for {n_obj} objects", c.n_objects)));
                    }
                }
                (NetRole::Coarse | NetRole::Fine, NetConfig::Window(_)) => {
                    return Err(bad("must be a segmentation net".into()))
                }
                (_, NetConfig::Seg(_)) => return Err(bad("must be a window net".into())),
                (role, NetConfig::Window(c)) => {
                    c.validate().map_err(bad)?;
                    let (kind, out) = match role {
                        NetRole::Corners => (WindowNetKind::Corners, 16 * n_obj),
                        NetRole::Direct => (WindowNetKind::Direct, 6 * n_obj),
                        NetRole::Classifier(id) => {
                            let o = self
                                .object(id)
                                .ok_or_else(|| bad(format!("no object {id}")))?;
                            let n = match o.symmetry_handling {
                                SymmetryHandling::TwoRanges | SymmetryHandling::Revolution => 2,
                                SymmetryHandling::FourRanges => 4,
                                SymmetryHandling::None => {
                                    return Err(bad(format!(
                                        "object {id} has no symmetry handling"
                                    )))
                                }
                            };
                            (WindowNetKind::RangeClassifier, n)
                        }
                        NetRole::RefinerMask(id) | NetRole::RefinerColor(id) => {
                            self.object(id)
                                .ok_or_else(|| bad(format!("no object {id}")))?;
                            let kind = if matches!(role, NetRole::RefinerMask(_)) {
                                WindowNetKind::RefinerMask
                            } else {
                                WindowNetKind::RefinerColor
                            };
                            (kind, 16)
                        }
                        NetRole::VerifierNet => (WindowNetKind::CandidateVerifier, 1),
                        NetRole::Coarse | NetRole::Fine => unreachable_role(),
                    };
                    if c.kind != kind || c.out_dim != out {
                        return Err(bad(format!(
                            "is a {:?} net with {} outputs; this role needs {kind:?} with {out}",
                            c.kind, c.out_dim
                        )));
                    }
                    if c.input_px != self.window_rule.size_px {
                        return Err(bad(format!(
                            "input {} px differs from the window rule's {} px",
                            c.input_px, self.window_rule.size_px
                        )));
                    }
                }
            }
        }
        for required in ["coarse", "fine", "corners"] {
            if !self.nets.contains_key(required) {
                return Err(Error::metadata(
                    keys::NETS,
                    format!("the `{required}` net is required"),
                ));
            }
        }
        if let Some(v) = &self.verifier {
            v.validate()
                .map_err(|e| Error::metadata(keys::VERIFIER, e.to_string()))?;
            if v.uses_net() && !self.nets.contains_key("verifier_net") {
                return Err(Error::metadata(
                    keys::VERIFIER,
                    "it scores `net_logit`, but the set has no `verifier_net`",
                ));
            }
        }
        Ok(())
    }

    /// The object with BOP id `obj_id`.
    pub fn object(&self, obj_id: u32) -> Option<&ObjectInfo> {
        self.objects.iter().find(|o| o.obj_id == obj_id)
    }
}

/// Coarse and fine are matched first in `validate`, so this arm is never taken.
fn unreachable_role() -> (WindowNetKind, usize) {
    (WindowNetKind::Corners, 0)
}

/// Tolerance between stored corners and corners recomputed from the box \[mm\].
const CORNER_TOL_MM: f64 = 1e-6;

fn check_object(o: &ObjectInfo) -> Result<()> {
    let key = keys::OBJECTS;
    let bbox = bb8_core::Bbox3::from_extents(o.bbox_min_mm, o.bbox_size_mm)
        .map_err(|e| Error::metadata(key, format!("object {}: box: {e}", o.obj_id)))?;
    for (c, stored) in bbox.corners().iter().zip(&o.corners_mm) {
        let d = (c.coords - bb8_core::nalgebra::Vector3::from(*stored)).amax();
        if d.is_nan() || d > CORNER_TOL_MM {
            return Err(Error::metadata(
                key,
                format!(
                    "object {}: corners_mm do not match the box in {CORNER_ORDER} order",
                    o.obj_id
                ),
            ));
        }
    }
    if !(o.diameter_mm.is_finite() && o.diameter_mm > 0.0) {
        return Err(Error::metadata(
            key,
            format!("object {}: diameter must be > 0", o.obj_id),
        ));
    }
    let finite = o
        .symmetries_discrete
        .iter()
        .flatten()
        .all(|v| v.is_finite())
        && o.symmetries_continuous
            .iter()
            .all(|c| c.axis.iter().chain(&c.offset_mm).all(|v| v.is_finite()));
    if !finite {
        return Err(Error::metadata(
            key,
            format!("object {}: non-finite symmetry", o.obj_id),
        ));
    }
    o.symmetry()?;
    Ok(())
}

/// Small helper so `to_map` can serialise values of different types.
mod erased {
    pub trait Json {
        fn to_json(&self) -> Result<String, String>;
    }
    impl<T: serde::Serialize> Json for T {
        fn to_json(&self) -> Result<String, String> {
            serde_json::to_string(self).map_err(|e| e.to_string())
        }
    }
}

/// A checked weights file: metadata, F32 net tensors on the CPU and the
/// object meshes (none in a format 1.0 file).
#[derive(Debug, Clone)]
pub struct WeightsFile {
    /// The parsed metadata.
    pub meta: WeightsMeta,
    tensors: HashMap<String, Tensor>,
    meshes: BTreeMap<u32, ObjectMesh>,
}

impl WeightsFile {
    /// Parses and checks a weights file held in memory (e.g. `include_bytes!`
    /// or a mobile asset): header, metadata, every tensor's presence, shape,
    /// dtype and finiteness, and no extra tensors.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        if bytes.len() > MAX_FILE_BYTES {
            return Err(Error::BadFile {
                what: format!(
                    "{} bytes is larger than the {MAX_FILE_BYTES}-byte limit",
                    bytes.len()
                ),
            });
        }
        let st = SafeTensors::deserialize(bytes).map_err(|e| Error::BadFile {
            what: e.to_string(),
        })?;
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| Error::BadFile {
            what: e.to_string(),
        })?;
        let map = header
            .metadata()
            .as_ref()
            .ok_or_else(|| Error::metadata("__metadata__", "missing"))?;
        let meta = WeightsMeta::from_map(map)?;
        let expected = expected_shapes(&meta)?;
        let mut tensors = HashMap::with_capacity(expected.len());
        let mut mesh_views: BTreeMap<u32, MeshViews<'_>> = BTreeMap::new();
        for (name, view) in st.iter() {
            if let Some((id, part)) = mesh::parse_tensor_name(name) {
                let views = id.map(|id| mesh_views.entry(id).or_default());
                let slot = match (views, part) {
                    (Some(v), mesh::VERTICES_PART) => &mut v.vertices,
                    (Some(v), mesh::FACES_PART) => &mut v.faces,
                    (Some(v), mesh::COLORS_PART) => &mut v.colors,
                    _ => return Err(Error::ExtraTensor { name: name.into() }),
                };
                *slot = Some((name.to_string(), view));
                continue;
            }
            let Some(shape) = expected.get(name) else {
                return Err(Error::ExtraTensor { name: name.into() });
            };
            if view.shape() != shape.as_slice() {
                return Err(Error::BadShape {
                    name: name.into(),
                    expected: shape.clone(),
                    got: view.shape().to_vec(),
                });
            }
            let t = to_f32(name, view.dtype(), view.data(), shape)?;
            tensors.insert(name.to_string(), t);
        }
        if let Some(name) = expected.keys().find(|n| !tensors.contains_key(*n)) {
            return Err(Error::MissingTensor { name: name.clone() });
        }
        let mut meshes = BTreeMap::new();
        for (id, views) in &mesh_views {
            let obj = meta.object(*id).ok_or_else(|| Error::BadMesh {
                obj_id: *id,
                what: format!("the file has a mesh for object {id}, which is not in `bb8.objects`"),
            })?;
            let m = views.decode(*id)?;
            let bbox = bb8_core::Bbox3::from_extents(obj.bbox_min_mm, obj.bbox_size_mm)?;
            m.check_inside(*id, &bbox, obj.diameter_mm)?;
            meshes.insert(*id, m);
        }
        // The verifier's features render each candidate's pose.
        if meta.verifier.is_some() {
            if let Some(o) = meta
                .objects
                .iter()
                .find(|o| !meshes.contains_key(&o.obj_id))
            {
                return Err(Error::metadata(
                    keys::VERIFIER,
                    format!(
                        "a candidate verifier needs every object's mesh; object {} has none",
                        o.obj_id
                    ),
                ));
            }
        }
        Ok(Self {
            meta,
            tensors,
            meshes,
        })
    }

    /// Reads and checks a weights file from disk.
    pub fn read(path: &Path) -> Result<Self> {
        let len = std::fs::metadata(path)
            .map_err(|e| Error::BadFile {
                what: format!("{}: {e}", path.display()),
            })?
            .len();
        if len > MAX_FILE_BYTES as u64 {
            return Err(Error::BadFile {
                what: format!(
                    "{}: {len} bytes is larger than the {MAX_FILE_BYTES}-byte limit",
                    path.display()
                ),
            });
        }
        let bytes = std::fs::read(path).map_err(|e| Error::BadFile {
            what: format!("{}: {e}", path.display()),
        })?;
        Self::from_bytes(&bytes).map_err(|e| match e {
            Error::BadFile { what } => Error::BadFile {
                what: format!("{}: {what}", path.display()),
            },
            other => other,
        })
    }

    /// A var builder over the tensors of net `key` (names without the key prefix).
    pub fn var_builder(&self, key: &str) -> VarBuilder<'static> {
        let prefix = format!("{key}.");
        let sub: HashMap<String, Tensor> = self
            .tensors
            .iter()
            .filter_map(|(n, t)| n.strip_prefix(&prefix).map(|s| (s.to_string(), t.clone())))
            .collect();
        VarBuilder::from_tensors(sub, DType::F32, &Device::Cpu)
    }

    /// All net tensors, by full name.
    pub fn tensors(&self) -> &HashMap<String, Tensor> {
        &self.tensors
    }

    /// The object meshes, by BOP id (empty for a format 1.0 file).
    pub fn meshes(&self) -> &BTreeMap<u32, ObjectMesh> {
        &self.meshes
    }
}

fn to_f32(name: &str, dtype: Dtype, data: &[u8], shape: &[usize]) -> Result<Tensor> {
    let values: Vec<f32> = match dtype {
        Dtype::F32 => data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect(),
        Dtype::F16 => data
            .chunks_exact(2)
            .map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32())
            .collect(),
        other => {
            return Err(Error::BadDtype {
                name: name.into(),
                got: format!("{other:?}"),
            })
        }
    };
    if values.iter().any(|v| !v.is_finite()) {
        return Err(Error::NonFiniteWeights { name: name.into() });
    }
    Ok(Tensor::from_vec(values, shape, &Device::Cpu)?)
}

/// The tensor names and shapes the metadata's nets need, found by building
/// each net into a scratch `VarMap`.
pub fn expected_shapes(meta: &WeightsMeta) -> Result<BTreeMap<String, Vec<usize>>> {
    let mut out = BTreeMap::new();
    for (key, cfg) in &meta.nets {
        let vm = VarMap::new();
        build_net(&vm, cfg)?;
        let data = vm
            .data()
            .lock()
            .map_err(|_| Error::input("var map lock poisoned"))?;
        for (name, var) in data.iter() {
            out.insert(format!("{key}.{name}"), var.dims().to_vec());
        }
    }
    Ok(out)
}

/// A net built from its config into `vm` (fresh random weights), for training
/// or for shape checks.
pub enum AnyNet {
    /// A segmentation net.
    Seg(SegNet),
    /// A window net.
    Window(WindowNet),
}

/// Builds the net of `cfg` with new variables in `vm`.
pub fn build_net(vm: &VarMap, cfg: &NetConfig) -> Result<AnyNet> {
    let vb = VarBuilder::from_varmap(vm, DType::F32, &Device::Cpu);
    Ok(match cfg {
        NetConfig::Seg(c) => AnyNet::Seg(SegNet::load(vb, c)?),
        NetConfig::Window(c) => AnyNet::Window(WindowNet::load(vb, c)?),
    })
}

/// Builds the net of `cfg` for training, with batch norms in its trunk
/// (fold them with [`crate::nets::fold_batch_norms`] before writing).
pub fn build_net_for_training(vm: &VarMap, cfg: &NetConfig) -> Result<AnyNet> {
    let vb = VarBuilder::from_varmap(vm, DType::F32, &Device::Cpu);
    Ok(match cfg {
        NetConfig::Seg(c) => AnyNet::Seg(SegNet::load_for_training(vb, c)?),
        NetConfig::Window(c) => AnyNet::Window(WindowNet::load_for_training(vb, c)?),
    })
}

/// Whether to store tensors as F32 or F16.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StoreDtype {
    /// 4 bytes a value.
    F32,
    /// 2 bytes a value (converted back to F32 at load).
    F16,
}

/// `t` as a weights file stores it: F32 or F16.
fn stored(t: &Tensor, dtype: StoreDtype) -> Result<Tensor> {
    Ok(match dtype {
        StoreDtype::F32 => t.to_dtype(DType::F32)?,
        StoreDtype::F16 => t.to_dtype(DType::F16)?,
    })
}

/// Writes a weights file: `nets` maps each net key to its variables, `meshes`
/// each object id to its render mesh (always stored as F32/U32/U8, whatever
/// `dtype` says for the nets). The file is written to a temporary name beside
/// `path` and renamed, so a failure never leaves a half-written file.
pub fn write_weights(
    path: &Path,
    meta: &WeightsMeta,
    nets: &BTreeMap<String, VarMap>,
    meshes: &BTreeMap<u32, ObjectMesh>,
    dtype: StoreDtype,
) -> Result<()> {
    meta.validate()?;
    let mut tensors: Vec<(String, Tensor)> = Vec::new();
    for (key, vm) in nets {
        let data = vm
            .data()
            .lock()
            .map_err(|_| Error::input("var map lock poisoned"))?;
        for (name, var) in data.iter() {
            tensors.push((format!("{key}.{name}"), stored(var.as_tensor(), dtype)?));
        }
    }
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    let expected = expected_shapes(meta)?;
    for (name, t) in &tensors {
        match expected.get(name) {
            None => return Err(Error::ExtraTensor { name: name.clone() }),
            Some(s) if s.as_slice() != t.dims() => {
                return Err(Error::BadShape {
                    name: name.clone(),
                    expected: s.clone(),
                    got: t.dims().to_vec(),
                })
            }
            Some(_) => {}
        }
    }
    if let Some(name) = expected
        .keys()
        .find(|n| !tensors.iter().any(|(m, _)| m == *n))
    {
        return Err(Error::MissingTensor { name: name.clone() });
    }
    for (id, m) in meshes {
        let obj = meta.object(*id).ok_or_else(|| Error::BadMesh {
            obj_id: *id,
            what: format!("object {id} is not in the metadata's objects"),
        })?;
        let bbox = bb8_core::Bbox3::from_extents(obj.bbox_min_mm, obj.bbox_size_mm)?;
        m.check_inside(*id, &bbox, obj.diameter_mm)?;
        tensors.extend(m.to_tensors(*id)?);
    }
    let bytes = safetensors::serialize(
        tensors.iter().map(|(n, t)| (n.as_str(), t)),
        Some(meta.to_map()?),
    )
    .map_err(|e| Error::BadFile {
        what: e.to_string(),
    })?;
    write_atomic(path, &bytes)
}

/// Writes the weights file `src_bytes` (a complete safetensors file) to
/// `path` with its metadata replaced by `meta` and every tensor kept as it
/// is (dtype and bytes): how a fitted candidate verifier is added to a set.
/// `meta` must describe the same nets and objects (the file is checked by
/// loading it back before it replaces anything).
pub fn write_with_metadata(src_bytes: &[u8], meta: &WeightsMeta, path: &Path) -> Result<()> {
    meta.validate()?;
    let st = safetensors::SafeTensors::deserialize(src_bytes).map_err(|e| Error::BadFile {
        what: e.to_string(),
    })?;
    let bytes =
        safetensors::serialize(st.tensors(), Some(meta.to_map()?)).map_err(|e| Error::BadFile {
            what: e.to_string(),
        })?;
    WeightsFile::from_bytes(&bytes)?;
    write_atomic(path, &bytes)
}

/// The weights file `src_bytes` with the net `key` (its variables `vars`,
/// stored as `dtype`) added or replaced, under the metadata `meta`, which
/// must list that net: how `bb8 fit-verifier` adds the verifier's net to a
/// set. Every other tensor is kept as it is; the result is checked by
/// loading it.
pub fn with_net(
    src_bytes: &[u8],
    meta: &WeightsMeta,
    key: &str,
    vars: &VarMap,
    dtype: StoreDtype,
) -> Result<Vec<u8>> {
    meta.validate()?;
    let st = safetensors::SafeTensors::deserialize(src_bytes).map_err(|e| Error::BadFile {
        what: e.to_string(),
    })?;
    let prefix = format!("{key}.");
    let added: Vec<(String, Tensor)> = {
        let data = vars
            .data()
            .lock()
            .map_err(|_| Error::input("var map lock poisoned"))?;
        data.iter()
            .map(|(name, var)| Ok((format!("{prefix}{name}"), stored(var.as_tensor(), dtype)?)))
            .collect::<Result<_>>()?
    };
    let added_bytes: Vec<(&str, &Tensor, std::borrow::Cow<'_, [u8]>)> = added
        .iter()
        .map(|(n, t)| (n.as_str(), t, safetensors::View::data(t)))
        .collect();
    let mut views: Vec<(String, safetensors::tensor::TensorView<'_>)> = st
        .tensors()
        .into_iter()
        .filter(|(n, _)| !n.starts_with(&prefix))
        .collect();
    for (n, t, bytes) in &added_bytes {
        let view = safetensors::tensor::TensorView::new(
            safetensors::View::dtype(*t),
            t.dims().to_vec(),
            bytes,
        )
        .map_err(|e| Error::BadFile {
            what: e.to_string(),
        })?;
        views.push(((*n).to_string(), view));
    }
    views.sort_by(|a, b| a.0.cmp(&b.0));
    let bytes =
        safetensors::serialize(views, Some(meta.to_map()?)).map_err(|e| Error::BadFile {
            what: e.to_string(),
        })?;
    WeightsFile::from_bytes(&bytes)?;
    Ok(bytes)
}

/// Writes `bytes` to a temporary name beside `path`, then renames it, so a
/// failure never leaves a half-written file.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("safetensors.partial");
    std::fs::write(&tmp, bytes).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::BadFile {
            what: format!("{}: {e}", tmp.display()),
        }
    })?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::BadFile {
            what: format!("{}: {e}", path.display()),
        }
    })
}
