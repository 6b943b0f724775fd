//! The refiner kinds as the command line spells them (`mask`, `color`).

use bb8_candle::RefineKind;

/// A refiner kind on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, clap::ValueEnum)]
pub enum RefineKindArg {
    /// The mask refiner (the window plus a binary mask of the estimate).
    Mask,
    /// The colour refiner (the window plus a colour rendering of the estimate).
    Color,
}

impl From<RefineKindArg> for RefineKind {
    fn from(k: RefineKindArg) -> Self {
        match k {
            RefineKindArg::Mask => Self::Mask,
            RefineKindArg::Color => Self::Color,
        }
    }
}
