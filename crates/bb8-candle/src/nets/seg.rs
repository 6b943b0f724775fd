//! The two segmentation nets of paper §3.1, run fully convolutionally.
//!
//! - **Coarse** f¹ (Eq. 1–2): the image resized to 512×384 gives one logit per
//!   object for every 16×16 cell, i.e. an 8×8 mask per 128×128 region and a
//!   32×24 map for the image. The paper applies a VGG-based net to each
//!   region; here one compact trunk with output stride 16 and a large
//!   receptive field computes all regions at once.
//! - **Fine** f² (Eq. 3): a net with 2 conv and 2 pool layers (as in the paper)
//!   and a stride-2 head gives one logit per object for every 8×8 cell of the
//!   512×384 image (the 64×48 mask). It runs only on the image region covered
//!   by the active coarse cells (the 16×16 patches of the paper), again fully
//!   convolutionally.

use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

use super::trunk::{trunk_flops, trunk_out, validate_specs, ConvSpec, Trunk};
use crate::ops::{Conv2dLayer, ConvParams};

/// Width and height of the image the segmentation nets see \[px\] (paper §3.1).
pub const SEG_INPUT_WH: (usize, usize) = (512, 384);

/// Output stride of the coarse net: 128 px regions / 8 cells.
pub const COARSE_STRIDE_PX: usize = 16;

/// Output stride of the fine net: 512 px / 64 cells.
pub const FINE_STRIDE_PX: usize = 8;

/// Architecture of a segmentation net.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SegNetConfig {
    /// Number of objects (output channels).
    pub n_objects: usize,
    /// The trunk's layers.
    pub layers: Vec<ConvSpec>,
    /// Output stride \[px\]: input px per output cell.
    pub stride_px: usize,
}

impl SegNetConfig {
    /// The compact coarse net f¹ (output stride 16).
    pub fn coarse_tiny(n_objects: usize) -> Self {
        Self::coarse(n_objects, [8, 16, 32, 48])
    }

    /// A wider coarse net for sets of several objects, which share one trunk:
    /// the same layers as [`Self::coarse_tiny`] with 16–64 channels instead of
    /// 8–48, about 2× its FLOPs. Each of its layers is at least as wide as the
    /// tiny net's, so a tiny net can be grown into it with the same function
    /// (`scripts/widen_coarse.py`).
    pub fn coarse_wide(n_objects: usize) -> Self {
        Self::coarse(n_objects, [16, 24, 40, 64])
    }

    /// The coarse presets' layers: four stride-2 3×3 convs of `widths`
    /// channels (output stride 16), then two dilated 3×3 convs (dilation 2
    /// and 4) as wide as the last, for the receptive field.
    #[rustfmt::skip]
    fn coarse(n_objects: usize, widths: [usize; 4]) -> Self {
        let [c1, c2, c3, c4] = widths;
        Self {
            n_objects,
            layers: vec![
                ConvSpec::c3(c1, 2),
                ConvSpec::c3(c2, 2),
                ConvSpec::c3(c3, 2),
                ConvSpec::c3(c4, 2),
                ConvSpec::c3_dilated(c4, 2),
                ConvSpec::c3_dilated(c4, 4),
            ],
            stride_px: COARSE_STRIDE_PX,
        }
    }

    /// The fine net f²: 2 conv + 2 pool layers and a stride-2 head (output stride 8).
    #[rustfmt::skip]
    pub fn fine_tiny(n_objects: usize) -> Self {
        Self {
            n_objects,
            layers: vec![
                ConvSpec::c3_pool(16),
                ConvSpec::c3_pool(24),
                ConvSpec::c3(32, 2),
            ],
            stride_px: FINE_STRIDE_PX,
        }
    }

    /// Checks the layer table and that the layers' strides multiply to `stride_px`.
    pub fn validate(&self) -> std::result::Result<(), String> {
        validate_specs(&self.layers)?;
        if self.n_objects == 0 {
            return Err("a segmentation net needs at least one object".into());
        }
        let s: usize = self
            .layers
            .iter()
            .map(|l| l.stride * if l.pool { 2 } else { 1 })
            .product();
        if s != self.stride_px {
            return Err(format!(
                "layers give output stride {s}, config says {}",
                self.stride_px
            ));
        }
        Ok(())
    }

    /// Output map size (h, w) for an input of `h × w` px.
    pub fn out_hw(&self, h: usize, w: usize) -> (usize, usize) {
        let (_, oh, ow) = trunk_out(&self.layers, 3, h, w);
        (oh, ow)
    }

    /// FLOPs for an input of `h × w` px.
    pub fn flops(&self, h: usize, w: usize) -> u64 {
        let (c, oh, ow) = trunk_out(&self.layers, 3, h, w);
        trunk_flops(&self.layers, 3, h, w) + 2 * (oh * ow * c * self.n_objects) as u64
    }
}

/// A segmentation net: trunk, then a 1×1 conv to one logit per object.
/// Tensors: `trunk.{i}.weight|bias`, `head.weight|bias`.
#[derive(Debug, Clone)]
pub struct SegNet {
    trunk: Trunk,
    head: Conv2dLayer,
    cfg: SegNetConfig,
}

impl SegNet {
    /// Loads (or creates) the net under `vb`.
    pub fn load(vb: VarBuilder<'_>, cfg: &SegNetConfig) -> Result<Self> {
        Self::build(vb, cfg, false)
    }

    /// Creates the net with training-time batch norms in its trunk (see
    /// [`Trunk::load_for_training`]).
    pub fn load_for_training(vb: VarBuilder<'_>, cfg: &SegNetConfig) -> Result<Self> {
        Self::build(vb, cfg, true)
    }

    fn build(vb: VarBuilder<'_>, cfg: &SegNetConfig, norm: bool) -> Result<Self> {
        cfg.validate().map_err(candle_core::Error::msg)?;
        let trunk = Trunk::build(vb.pp("trunk"), 3, &cfg.layers, norm)?;
        let c = cfg.layers.last().map_or(3, |l| l.c_out);
        let head = Conv2dLayer::load(vb.pp("head"), c, cfg.n_objects, 1, ConvParams::new())?;
        Ok(Self {
            trunk,
            head,
            cfg: cfg.clone(),
        })
    }

    /// The architecture.
    pub fn config(&self) -> &SegNetConfig {
        &self.cfg
    }
}

impl SegNet {
    /// `[n, 3, h, w]` normalised image → `[n, n_objects, h / s, w / s]`
    /// logits; `train` puts the training-time norms in batch-statistics mode.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.head.forward(&self.trunk.forward_t(x, train)?)
    }
}

impl Module for SegNet {
    /// `[n, 3, h, w]` normalised image → `[n, n_objects, h / s, w / s]` logits.
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_t(x, false)
    }
}
