//! Checking a candidate pose against the image: how the pipeline chooses
//! between an object's candidate locations.
//!
//! The segmentation nets fire on more than the object on real, cluttered
//! images (colour is much of what they key on), and the paper's rule, the
//! largest component, then takes the wrong place. Every candidate still
//! yields a full pose after the corner net and EPnP, and the object's mesh
//! (shipped in the weights file for the refiner) says what the window should
//! look like under that pose. Each candidate gets a few numbers
//! ([`CandidateFeatures`]): how confident the segmentation was, how large its
//! component ranked, how much of the window the rendered pose covers, how
//! well the rendering's colours and shading correlate with the window's
//! pixels, how well one rigid box explains the predicted corners, how
//! well the box of the pose's silhouette matches the located box, how
//! strongly the window's edges follow the silhouette's outline and, when the
//! set has one, what a small net that sees the window beside the pose's
//! rendering says ([`VERIFIER_NET_CHANNELS`]; not in the paper). A
//! logistic model over them ([`Verifier`], fitted on synthetic frames by
//! `bb8 fit-verifier` and stored in the weights file) gives the probability
//! that the candidate is the object, and the most probable candidate is kept.

use bb8_core::render::{render, RenderConfig, RenderTarget, VertexScratch};
use bb8_core::{Intrinsics, ObjToCam};
use serde::{Deserialize, Serialize};

use crate::gradient::{gray_levels, outline_sum, sobel_field};
use crate::mesh::ObjectMesh;
use crate::{Error, Result};

/// Fewest rendered pixels over which an agreement is computed: below this
/// the object is a few pixels of the window and a correlation means
/// nothing.
pub const MIN_AGREEMENT_PIXELS: usize = 16;

pub use crate::gradient::MIN_OUTLINE_PIXELS;

/// Number of [`CandidateFeatures`] values.
pub const FEATURE_COUNT: usize = 9;

/// Index of `net_logit` in [`FEATURE_NAMES`]: a verifier over more features
/// than this needs the set's `verifier_net`.
pub const NET_LOGIT_INDEX: usize = 8;

/// Input planes of the candidate verifier's net, each `size_px × size_px`
/// in the window: the window's R, G, B, the colour rendering's R, G, B
/// (black off the silhouette) and the silhouette (255 covered, 0 not), all
/// bytes scaled to 0–1.
pub const VERIFIER_NET_CHANNELS: usize = 7;

/// Names of the features in [`CandidateFeatures::to_array`] order, as the
/// weights file's `bb8.verifier` lists them.
pub const FEATURE_NAMES: [&str; FEATURE_COUNT] = [
    "seg_score",
    "rank",
    "coverage",
    "color_agreement",
    "gray_agreement",
    "reprojection_rmse_win_px",
    "box_iou",
    "edge_support",
    "net_logit",
];

/// Features of a verifier written before `box_iou` (files up to session 15):
/// the first six of [`FEATURE_NAMES`]. Such a verifier still loads and
/// scores over them, as one written before `edge_support` (up to session 23)
/// does over the first seven and one without `net_logit` (up to session 27)
/// over the first eight.
pub const OLDEST_FEATURE_COUNT: usize = 6;

/// What the verifier knows of one candidate.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct CandidateFeatures {
    /// The segmentation's mean probability over the candidate's component (0–1).
    pub seg_score: f64,
    /// Rank of its coarse component by size (0: the largest).
    pub rank: f64,
    /// Fraction of the window the rendered pose covers (0–1).
    pub coverage: f64,
    /// Pearson correlation of rendering and window over the rendered
    /// pixels, RGB pooled (−1–1; 0 when too little rendered).
    pub color_agreement: f64,
    /// The same on grey levels (shading and texture without chroma).
    pub gray_agreement: f64,
    /// RMSE of the predicted corners against the EPnP pose's projections
    /// \[window px\]: how well one rigid box explains them.
    pub reprojection_rmse_win_px: f64,
    /// Intersection over union (0–1) of the box of the pose's silhouette
    /// (the mesh's vertices projected) and the located box: whether the
    /// pose has the size and place the segmentation found.
    pub box_iou: f64,
    /// [`RenderAgreement::edge_support`] (0 when too little outline is
    /// rendered): higher when the window has an edge along the pose's
    /// outline (over the shipped set's candidates on its verifier frames, a
    /// mean of 1.05 for the right ones and 0.49 for the others).
    pub edge_support: f64,
    /// The logit of the set's candidate verifier net on the window and the
    /// pose's rendering ([`VERIFIER_NET_CHANNELS`]; 0 for a set without one).
    pub net_logit: f64,
}

impl CandidateFeatures {
    /// The values in [`FEATURE_NAMES`] order.
    pub fn to_array(&self) -> [f64; FEATURE_COUNT] {
        [
            self.seg_score,
            self.rank,
            self.coverage,
            self.color_agreement,
            self.gray_agreement,
            self.reprojection_rmse_win_px,
            self.box_iou,
            self.edge_support,
            self.net_logit,
        ]
    }
}

/// A logistic model over [`CandidateFeatures`]: `P(object) = σ(bias + Σ wᵢ fᵢ)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Verifier {
    /// Feature names, [`FEATURE_NAMES`] (checked at load).
    pub features: Vec<String>,
    /// One weight per feature.
    pub weights: Vec<f64>,
    /// The intercept.
    pub bias: f64,
    /// How it was fitted (data, label rule, samples, accuracy).
    #[serde(default)]
    pub provenance: serde_json::Value,
}

impl Verifier {
    /// Checks the feature list (all of [`FEATURE_NAMES`], or the first
    /// [`OLDEST_FEATURE_COUNT`] or more of them, in order), one weight per
    /// feature and that every coefficient is finite.
    pub fn validate(&self) -> Result<()> {
        let names: Vec<&str> = self.features.iter().map(String::as_str).collect();
        let n = names.len();
        if !(OLDEST_FEATURE_COUNT..=FEATURE_COUNT).contains(&n) || names != FEATURE_NAMES[..n] {
            return Err(Error::input(format!(
                "verifier features {names:?}; this build computes {FEATURE_NAMES:?} (or their \
                 first {OLDEST_FEATURE_COUNT} or more)"
            )));
        }
        if self.weights.len() != n {
            return Err(Error::input(format!(
                "verifier has {} weights for {n} features",
                self.weights.len()
            )));
        }
        if !(self.bias.is_finite() && self.weights.iter().all(|w| w.is_finite())) {
            return Err(Error::input("verifier coefficients are not all finite"));
        }
        Ok(())
    }

    /// A verifier with these coefficients over [`FEATURE_NAMES`].
    pub fn new(weights: [f64; FEATURE_COUNT], bias: f64, provenance: serde_json::Value) -> Self {
        Self {
            features: FEATURE_NAMES.iter().map(|s| (*s).to_string()).collect(),
            weights: weights.to_vec(),
            bias,
            provenance,
        }
    }

    /// The model's log-odds that the candidate is the object (over the
    /// features it was fitted on).
    pub fn logit(&self, f: &CandidateFeatures) -> f64 {
        self.bias
            + self
                .weights
                .iter()
                .zip(f.to_array())
                .map(|(w, x)| w * x)
                .sum::<f64>()
    }

    /// The probability (0–1) that the candidate is the object.
    pub fn probability(&self, f: &CandidateFeatures) -> f64 {
        1.0 / (1.0 + (-self.logit(f)).exp())
    }

    /// Whether it scores `net_logit`, so that the set needs its
    /// `verifier_net`.
    pub fn uses_net(&self) -> bool {
        self.features.len() > NET_LOGIT_INDEX
    }
}

/// Reusable buffers of [`render_features`] (grown, never shrunk).
#[derive(Debug, Default)]
pub struct AgreementScratch {
    mask: Vec<u8>,
    depth_mm: Vec<f32>,
    rgb: Vec<u8>,
    vertices: Vec<VertexScratch>,
    edge: EdgeScratch,
    net_input: Vec<u8>,
    /// Whether the pipeline keeps each candidate's verifier net input (for
    /// [`crate::Bb8::candidate_poses`]).
    pub(crate) keep_net_input: bool,
}

impl AgreementScratch {
    /// The candidate verifier net's input ([`VERIFIER_NET_CHANNELS`] planes
    /// of bytes, channel-major) from the window `window_rgb` (`size_px² × 3`,
    /// RGB8, unmirrored) and the rendering the last [`render_features`] call
    /// left here, in a buffer of the scratch (valid until the next call).
    /// Errors when the sizes disagree with it.
    pub fn verifier_net_input(&mut self, window_rgb: &[u8], size_px: usize) -> Result<&[u8]> {
        let n = size_px * size_px;
        if window_rgb.len() != 3 * n || self.rgb.len() < 3 * n || self.mask.len() < n {
            return Err(Error::input(format!(
                "verifier net input: a {size_px}x{size_px} window of {} bytes against a \
                 rendering of {} pixels",
                window_rgb.len(),
                self.mask.len()
            )));
        }
        let out = &mut self.net_input;
        out.clear();
        out.resize(VERIFIER_NET_CHANNELS * n, 0);
        let (pixels, silhouette) = out.split_at_mut(6 * n);
        for (i, (w, r)) in window_rgb
            .chunks_exact(3)
            .zip(self.rgb.chunks_exact(3))
            .enumerate()
        {
            for c in 0..3 {
                pixels[c * n + i] = w[c];
                pixels[(3 + c) * n + i] = r[c];
            }
        }
        for (o, &m) in silhouette.iter_mut().zip(&self.mask[..n]) {
            *o = if m > 0 { 255 } else { 0 };
        }
        Ok(out)
    }
}

/// What the rendering of a pose says about a window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderAgreement {
    /// Pixels the rendering covers.
    pub covered_px: usize,
    /// Pearson correlation (−1–1) of rendering and window over the covered
    /// pixels, the three channels pooled; `None` when fewer than
    /// [`MIN_AGREEMENT_PIXELS`] are covered or a side is flat there.
    pub color: Option<f32>,
    /// The same on grey levels (the mean of the channels).
    pub gray: Option<f32>,
    /// How strongly the window's grey levels change across the outline of
    /// the rendered silhouette: the mean, over the outline pixels (where
    /// the silhouette mask's Sobel gradient is not zero, inside the window's
    /// one-pixel border), of the window's Sobel gradient projected on the
    /// outline's normal, over 1 plus the mean gradient magnitude of the
    /// whole window (both in grey levels per pixel). `None` with fewer than
    /// [`MIN_OUTLINE_PIXELS`] outline pixels.
    pub edge_support: Option<f32>,
}

/// Renders `mesh` at `pose` in colour through the window intrinsics `k_win`
/// into a `size_px × size_px` window and compares it with the window's
/// pixels `window_rgb` (`size_px² × 3`, RGB8, unmirrored). The correlation
/// is invariant to the exposure's gain and offset; pooled over channels it
/// rewards the object's own colours, on grey levels its shading. A mesh
/// without vertex colours is rendered in the renderer's base colour.
///
/// Errors: a `window_rgb` of the wrong length, or what the renderer rejects
/// (a bad mesh or intrinsics).
pub fn render_features(
    mesh: &ObjectMesh,
    pose: &ObjToCam,
    k_win: &Intrinsics,
    window_rgb: &[u8],
    size_px: usize,
    scratch: &mut AgreementScratch,
) -> Result<RenderAgreement> {
    let n = size_px * size_px;
    if window_rgb.len() != 3 * n {
        return Err(Error::input(format!(
            "window of {} bytes; {size_px}x{size_px} RGB needs {}",
            window_rgb.len(),
            3 * n
        )));
    }
    let sc = scratch;
    sc.mask.resize(n, 0);
    sc.depth_mm.resize(n, 0.0);
    sc.rgb.resize(3 * n, 0);
    sc.vertices
        .resize(mesh.positions_mm().len(), VertexScratch::default());
    let mesh_ref = mesh.mesh_ref()?;
    let mut t = RenderTarget::new(size_px, size_px)
        .with_mask(&mut sc.mask)
        .with_depth(&mut sc.depth_mm)
        .with_rgb(&mut sc.rgb)
        .with_vertex_scratch(&mut sc.vertices);
    t.clear([0, 0, 0]);
    render(&mesh_ref, pose, k_win, &mut t, &RenderConfig::default())?;
    let covered = || sc.mask.iter().enumerate().filter(|(_, &m)| m > 0);
    let color = pearson(
        covered().flat_map(|(i, _)| (3 * i..3 * i + 3).map(|j| (sc.rgb[j], window_rgb[j]))),
        3 * MIN_AGREEMENT_PIXELS,
    );
    let gray = |b: &[u8], i: usize| {
        let sum = u16::from(b[3 * i]) + u16::from(b[3 * i + 1]) + u16::from(b[3 * i + 2]);
        // At most 255 after the division by 3.
        (sum / 3) as u8
    };
    let gray = pearson(
        covered().map(|(i, _)| (gray(&sc.rgb, i), gray(window_rgb, i))),
        MIN_AGREEMENT_PIXELS,
    );
    let edge_support = edge_support(&sc.mask, window_rgb, size_px, &mut sc.edge);
    Ok(RenderAgreement {
        covered_px: covered().count(),
        color,
        gray,
        edge_support,
    })
}

/// [`RenderAgreement::edge_support`] of the silhouette `mask` (non-zero:
/// covered) over the `size_px × size_px` RGB8 window `window_rgb`, with
/// the window's grey levels and gradient in `sc`.
fn edge_support(
    mask: &[u8],
    window_rgb: &[u8],
    size_px: usize,
    sc: &mut EdgeScratch,
) -> Option<f32> {
    if size_px < 3 {
        return None;
    }
    gray_levels(window_rgb, &mut sc.gray);
    sobel_field(&sc.gray, size_px, &mut sc.gx, &mut sc.gy);
    let mut all = 0.0f64;
    for v in 1..size_px - 1 {
        for u in 1..size_px - 1 {
            let i = v * size_px + u;
            all += f64::from(sc.gx[i].hypot(sc.gy[i]));
        }
    }
    let (along, outline) = outline_sum(mask, &sc.gx, &sc.gy, size_px)?;
    if outline < MIN_OUTLINE_PIXELS {
        return None;
    }
    let mean_all = all / ((size_px - 2) * (size_px - 2)) as f64;
    Some((along / outline as f64 / (1.0 + mean_all)) as f32)
}

/// The window's grey levels and their Sobel gradient, for [`edge_support`].
#[derive(Debug, Default)]
struct EdgeScratch {
    gray: Vec<f32>,
    gx: Vec<f32>,
    gy: Vec<f32>,
}

/// Pearson correlation of the pairs `(x, y)`; `None` for fewer than
/// `min_pairs` pairs or a side without variance.
fn pearson(pairs: impl Iterator<Item = (u8, u8)>, min_pairs: usize) -> Option<f32> {
    let (mut n, mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0usize, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (x, y) in pairs {
        let (x, y) = (f64::from(x), f64::from(y));
        n += 1;
        sx += x;
        sy += y;
        sxx += x * x;
        syy += y * y;
        sxy += x * y;
    }
    if n < min_pairs.max(2) {
        return None;
    }
    let nf = n as f64;
    let var_x = sxx - sx * sx / nf;
    let var_y = syy - sy * sy / nf;
    let cov = sxy - sx * sy / nf;
    // Integer-valued samples: a variance under one grey level squared over
    // all pairs is a flat side, not rounding.
    if var_x < 1.0 || var_y < 1.0 {
        return None;
    }
    Some((cov / (var_x * var_y).sqrt()).clamp(-1.0, 1.0) as f32)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn pearson_of_exact_linear_relations_and_flat_sides() {
        let up: Vec<(u8, u8)> = (0..50u8).map(|x| (x, 2 * x + 10)).collect();
        assert!((pearson(up.iter().copied(), 10).unwrap() - 1.0).abs() < 1e-6);
        let down: Vec<(u8, u8)> = (0..50u8).map(|x| (x, 200 - 3 * x)).collect();
        assert!((pearson(down.iter().copied(), 10).unwrap() + 1.0).abs() < 1e-6);
        let flat: Vec<(u8, u8)> = (0..50u8).map(|x| (x, 7)).collect();
        assert_eq!(pearson(flat.iter().copied(), 10), None);
        assert_eq!(pearson(up.iter().copied().take(5), 10), None);
        // Independent coordinates of a grid: zero.
        let grid: Vec<(u8, u8)> = (0..100u8).map(|i| (i % 10 * 20, i / 10 * 20)).collect();
        assert!(pearson(grid.iter().copied(), 10).unwrap().abs() < 1e-6);
    }

    /// A `size × size` window, grey 40 with a 200 square at `[lo, hi)` in
    /// both axes, and a mask of the square `[mlo, mhi)`.
    fn square(
        size: usize,
        (lo, hi): (usize, usize),
        (mlo, mhi): (usize, usize),
    ) -> (Vec<u8>, Vec<u8>) {
        let inside =
            |u: usize, v: usize, a: usize, b: usize| (a..b).contains(&u) && (a..b).contains(&v);
        let mut rgb = vec![0u8; 3 * size * size];
        let mut mask = vec![0u8; size * size];
        for v in 0..size {
            for u in 0..size {
                let g = if inside(u, v, lo, hi) { 200 } else { 40 };
                rgb[3 * (v * size + u)..3 * (v * size + u) + 3].fill(g);
                mask[v * size + u] = u8::from(inside(u, v, mlo, mhi));
            }
        }
        (rgb, mask)
    }

    #[test]
    fn edge_support_is_high_on_the_outline_and_low_off_it() {
        let (rgb, mask) = square(64, (16, 48), (16, 48));
        let on = edge_support(&mask, &rgb, 64, &mut EdgeScratch::default()).unwrap();
        // The outline straddles a 160-level step; the window's mean gradient
        // is far smaller, as only the square's rim has any.
        assert!(on > 10.0, "{on}");
        let (_, off_mask) = square(64, (16, 48), (4, 12));
        let off = edge_support(&off_mask, &rgb, 64, &mut EdgeScratch::default()).unwrap();
        assert!(off < 0.1 * on, "{off} {on}");
        // A flat window: no edge anywhere.
        let flat = vec![90u8; 3 * 64 * 64];
        assert_eq!(
            edge_support(&mask, &flat, 64, &mut EdgeScratch::default()),
            Some(0.0)
        );
        // Too little outline (one pixel's is the 3x3 around it) or window.
        let (_, tiny) = square(64, (16, 48), (30, 31));
        assert_eq!(
            edge_support(&tiny, &rgb, 64, &mut EdgeScratch::default()),
            None
        );
        assert_eq!(
            edge_support(&[1; 4], &[0; 12], 2, &mut EdgeScratch::default()),
            None
        );
        // Half the contrast: a ratio, so about the same (the 1 added to the
        // window's mean gradient makes it a little lower).
        let bright: Vec<u8> = rgb.iter().map(|&x| x / 2 + 100).collect();
        let half = edge_support(&mask, &bright, 64, &mut EdgeScratch::default()).unwrap();
        assert!(half > 10.0 && half < on, "{half} {on}");
    }

    #[test]
    fn verifier_checks_its_features_and_scores_monotonically() {
        let v = Verifier::new(
            [2.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            -1.0,
            serde_json::Value::Null,
        );
        v.validate().unwrap();
        let f = |seg_score, rank| CandidateFeatures {
            seg_score,
            rank,
            ..CandidateFeatures::default()
        };
        assert!((v.probability(&f(0.5, 0.0)) - 0.5).abs() < 1e-12);
        assert!(v.probability(&f(0.9, 0.0)) > v.probability(&f(0.6, 0.0)));
        assert!(v.probability(&f(0.9, 0.0)) > v.probability(&f(0.9, 1.0)));
        let mut bad = v.clone();
        bad.features[0] = "area".into();
        assert!(bad.validate().is_err());
        let mut short = v.clone();
        short.weights.pop();
        assert!(short.validate().is_err());
        let mut nan = v.clone();
        nan.bias = f64::NAN;
        assert!(nan.validate().is_err());
        // A file from before `box_iou` holds the first six features: it
        // loads and scores over them; five, or a gap, do not load.
        let mut old = v.clone();
        old.features.truncate(OLDEST_FEATURE_COUNT);
        old.weights.truncate(OLDEST_FEATURE_COUNT);
        old.validate().unwrap();
        let g = CandidateFeatures {
            box_iou: 1.0,
            ..f(0.9, 0.0)
        };
        assert_eq!(old.probability(&g), old.probability(&f(0.9, 0.0)));
        let mut iou = v.clone();
        iou.weights[6] = 1.0;
        assert!(iou.probability(&g) > iou.probability(&f(0.9, 0.0)));
        // One from before `edge_support` holds the first seven.
        let mut seven = v.clone();
        seven.features.truncate(7);
        seven.weights.truncate(7);
        seven.validate().unwrap();
        let e = CandidateFeatures {
            edge_support: 3.0,
            ..g
        };
        assert_eq!(seven.probability(&e), seven.probability(&g));
        // One from before `net_logit` holds the first eight and needs no net.
        let mut eight = v.clone();
        eight.features.truncate(NET_LOGIT_INDEX);
        eight.weights.truncate(NET_LOGIT_INDEX);
        eight.validate().unwrap();
        assert!(!eight.uses_net() && v.uses_net());
        let n = CandidateFeatures {
            net_logit: 4.0,
            ..e
        };
        assert_eq!(eight.probability(&n), eight.probability(&e));
        let mut five = old.clone();
        five.features.pop();
        five.weights.pop();
        assert!(five.validate().is_err());
        let mut gap = v;
        gap.features.remove(2);
        gap.weights.remove(2);
        assert!(gap.validate().is_err());
    }

    #[test]
    fn the_verifier_net_input_is_the_window_the_rendering_and_the_silhouette() {
        // A 20 mm square facing the camera at 400 mm: 4 px in an 8 px window.
        let s = 8;
        let corners = vec![
            [-10.0, -10.0, 0.0],
            [10.0, -10.0, 0.0],
            [10.0, 10.0, 0.0],
            [-10.0, 10.0, 0.0],
        ];
        let faces = vec![[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]];
        let mesh = ObjectMesh::new(1, corners, faces, Some(vec![[200, 100, 50]; 4])).unwrap();
        let pose = ObjToCam::new(
            bb8_core::nalgebra::Rotation3::identity(),
            bb8_core::nalgebra::Vector3::new(0.0, 0.0, 400.0),
        );
        let k = Intrinsics::new(80.0, 80.0, 4.0, 4.0).unwrap();
        let window: Vec<u8> = (0..3 * s * s).map(|i| i as u8).collect();
        let mut sc = AgreementScratch::default();
        render_features(&mesh, &pose, &k, &window, s, &mut sc).unwrap();
        let input = sc.verifier_net_input(&window, s).unwrap().to_vec();
        assert_eq!(input.len(), VERIFIER_NET_CHANNELS * s * s);
        for i in 0..s * s {
            for c in 0..3 {
                assert_eq!(input[c * s * s + i], window[3 * i + c]);
                assert_eq!(input[(3 + c) * s * s + i], sc.rgb[3 * i + c]);
            }
            assert_eq!(input[6 * s * s + i], if sc.mask[i] > 0 { 255 } else { 0 });
        }
        // The cube covers the window's middle, not all of it.
        let covered = input[6 * s * s..].iter().filter(|&&m| m == 255).count();
        assert!(covered > 0 && covered < s * s, "{covered}");
        assert!(sc.verifier_net_input(&window[..3], s).is_err());
    }
}
