//! Nets that look at the image window W around an object (paper §3.2–3.4):
//! the corner net g (Eq. 4), the 'Direct' baseline head (exponential map and
//! translation, Table 1), the range classifier k (§3.3), the refiner h
//! (Eq. 5–6), which also sees a rendering of the current estimate, and the
//! candidate verifier's net (not in the paper), which sees the window and a
//! rendering of a candidate's pose and scores whether they are one object.
//!
//! All are a conv trunk, a flatten and fully connected layers; they differ in
//! input channels and output size.

use candle_core::{Module, Result, Tensor};
use candle_nn::{Linear, VarBuilder};
use serde::{Deserialize, Serialize};

use super::trunk::{trunk_flops, trunk_out, validate_specs, ConvSpec, Trunk};

/// What a window net predicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WindowNetKind {
    /// The 2D projections of the 8 box corners, 16 numbers per object (Eq. 4).
    Corners,
    /// The 'Direct' baseline: exponential map (3) and translation (3) per object.
    Direct,
    /// The pose-range classifier: one logit per range (2 or 4).
    RangeClassifier,
    /// The refiner with a binary mask rendering: 4 input channels, 16 corner offsets.
    RefinerMask,
    /// The refiner with a colour rendering: 6 input channels, 16 corner offsets.
    RefinerColor,
    /// The candidate verifier's net: the window, the colour rendering of a
    /// candidate's pose and its silhouette (7 input channels,
    /// [`crate::verify::VERIFIER_NET_CHANNELS`]); one logit, "this pose is
    /// the object".
    CandidateVerifier,
}

impl WindowNetKind {
    /// Input channels: the RGB window, plus the rendering for refiners.
    pub const fn in_channels(self) -> usize {
        match self {
            Self::RefinerMask => 4,
            Self::RefinerColor => 6,
            Self::CandidateVerifier => 7,
            _ => 3,
        }
    }
}

/// Architecture of a window net.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct WindowNetConfig {
    /// What it predicts.
    pub kind: WindowNetKind,
    /// Side of the square input window \[px\].
    pub input_px: usize,
    /// The trunk's layers.
    pub layers: Vec<ConvSpec>,
    /// Hidden sizes of the fully connected layers after the trunk.
    pub hidden: Vec<usize>,
    /// Output size (16 × objects for corners and refiners, 6 × objects for
    /// Direct, the number of ranges for the classifier).
    pub out_dim: usize,
}

impl WindowNetConfig {
    /// The compact trunk shared by the presets, for a 64×64 window.
    #[rustfmt::skip]
    fn tiny_layers() -> Vec<ConvSpec> {
        vec![
            ConvSpec::c3(16, 2),
            ConvSpec::c3(32, 1),
            ConvSpec::c3(64, 2),
            ConvSpec::c3(64, 1),
            ConvSpec::c3(128, 2),
            ConvSpec::c3(128, 1),
            ConvSpec::c3(128, 2),
        ]
    }

    /// The compact corner net g for `n_objects` objects on a 64×64 window.
    pub fn corners_tiny(n_objects: usize) -> Self {
        Self {
            kind: WindowNetKind::Corners,
            input_px: 64,
            layers: Self::tiny_layers(),
            hidden: vec![256],
            out_dim: 16 * n_objects,
        }
    }

    /// A wider corner net for a set of several objects: 32–256 channels and a
    /// 512-wide hidden layer, about 1.8× the FLOPs of [`Self::corners_tiny`]
    /// (133.5 against 72.7 MFLOP for 8 objects on a 64×64 window).
    #[rustfmt::skip]
    pub fn corners_wide(n_objects: usize) -> Self {
        Self {
            layers: vec![
                ConvSpec::c3(32, 2),
                ConvSpec::c3(48, 1),
                ConvSpec::c3(64, 2),
                ConvSpec::c3(96, 1),
                ConvSpec::c3(128, 2),
                ConvSpec::c3(192, 1),
                ConvSpec::c3(256, 2),
            ],
            hidden: vec![512],
            ..Self::corners_tiny(n_objects)
        }
    }

    /// The 'Direct' baseline with the same trunk.
    pub fn direct_tiny(n_objects: usize) -> Self {
        Self {
            kind: WindowNetKind::Direct,
            out_dim: 6 * n_objects,
            ..Self::corners_tiny(n_objects)
        }
    }

    /// The range classifier k (2 or 4 ranges), a narrower trunk.
    #[rustfmt::skip]
    pub fn classifier_tiny(n_ranges: usize) -> Self {
        Self {
            kind: WindowNetKind::RangeClassifier,
            input_px: 64,
            layers: vec![
                ConvSpec::c3(16, 2),
                ConvSpec::c3(32, 2),
                ConvSpec::c3(64, 2),
                ConvSpec::c3(64, 2),
            ],
            hidden: vec![64],
            out_dim: n_ranges,
        }
    }

    /// The candidate verifier's net: the range classifier's narrow trunk on
    /// 7 channels, one logit.
    pub fn verifier_tiny() -> Self {
        Self {
            kind: WindowNetKind::CandidateVerifier,
            out_dim: 1,
            ..Self::classifier_tiny(1)
        }
    }

    /// The refiner h with a mask (4 channels) or colour (6 channels) rendering.
    pub fn refiner_tiny(color: bool) -> Self {
        Self {
            kind: if color {
                WindowNetKind::RefinerColor
            } else {
                WindowNetKind::RefinerMask
            },
            input_px: 64,
            layers: Self::tiny_layers(),
            hidden: vec![256],
            out_dim: 16,
        }
    }

    /// Checks sizes: the trunk leaves at least a 1×1 map, outputs are non-empty.
    pub fn validate(&self) -> std::result::Result<(), String> {
        validate_specs(&self.layers)?;
        if self.input_px == 0 || self.out_dim == 0 || self.hidden.contains(&0) {
            return Err("input size, output size and hidden sizes must be > 0".into());
        }
        let (_, h, w) = trunk_out(
            &self.layers,
            self.kind.in_channels(),
            self.input_px,
            self.input_px,
        );
        if h == 0 || w == 0 {
            return Err(format!(
                "a {0}x{0} window is too small for the trunk",
                self.input_px
            ));
        }
        Ok(())
    }

    /// Length of the flattened trunk output.
    pub fn flat_len(&self) -> usize {
        let (c, h, w) = trunk_out(
            &self.layers,
            self.kind.in_channels(),
            self.input_px,
            self.input_px,
        );
        c * h * w
    }

    /// FLOPs of one forward pass at batch 1.
    pub fn flops(&self) -> u64 {
        let c_in = self.kind.in_channels();
        let mut total = trunk_flops(&self.layers, c_in, self.input_px, self.input_px);
        let mut prev = self.flat_len();
        for &h in self.hidden.iter().chain(std::iter::once(&self.out_dim)) {
            total += 2 * (prev * h) as u64;
            prev = h;
        }
        total
    }
}

/// A window net. Tensors: `trunk.{i}.weight|bias`, `fc.{j}.weight|bias`.
#[derive(Debug, Clone)]
pub struct WindowNet {
    trunk: Trunk,
    fc: Vec<Linear>,
    cfg: WindowNetConfig,
}

impl WindowNet {
    /// Loads (or creates) the net under `vb`.
    pub fn load(vb: VarBuilder<'_>, cfg: &WindowNetConfig) -> Result<Self> {
        Self::build(vb, cfg, false)
    }

    /// Creates the net with training-time batch norms in its trunk (see
    /// [`Trunk::load_for_training`]).
    pub fn load_for_training(vb: VarBuilder<'_>, cfg: &WindowNetConfig) -> Result<Self> {
        Self::build(vb, cfg, true)
    }

    fn build(vb: VarBuilder<'_>, cfg: &WindowNetConfig, norm: bool) -> Result<Self> {
        cfg.validate().map_err(candle_core::Error::msg)?;
        let c_in = cfg.kind.in_channels();
        let trunk = Trunk::build(vb.pp("trunk"), c_in, &cfg.layers, norm)?;
        let mut fc = Vec::with_capacity(cfg.hidden.len() + 1);
        let mut prev = cfg.flat_len();
        for (j, &h) in cfg
            .hidden
            .iter()
            .chain(std::iter::once(&cfg.out_dim))
            .enumerate()
        {
            fc.push(candle_nn::linear(prev, h, vb.pp(format!("fc.{j}")))?);
            prev = h;
        }
        Ok(Self {
            trunk,
            fc,
            cfg: cfg.clone(),
        })
    }

    /// The architecture.
    pub fn config(&self) -> &WindowNetConfig {
        &self.cfg
    }
}

impl WindowNet {
    /// `[n, c, s, s]` normalised window (and rendering) → `[n, out_dim]`;
    /// `train` puts the training-time norms in batch-statistics mode.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let mut x = self.trunk.forward_t(x, train)?.flatten_from(1)?;
        let last = self.fc.len().saturating_sub(1);
        for (j, l) in self.fc.iter().enumerate() {
            x = l.forward(&x)?;
            if j < last {
                x = x.relu()?;
            }
        }
        Ok(x)
    }
}

impl Module for WindowNet {
    /// `[n, c, s, s]` normalised window (and rendering) → `[n, out_dim]`.
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_t(x, false)
    }
}
