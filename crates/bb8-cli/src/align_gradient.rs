//! The contour alignment's gradients as the command line spells them (`colour`, `grey`).

use bb8_candle::align::AlignGradient;

/// An alignment gradient on the command line ([`AlignGradient`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AlignGradientArg {
    /// Each colour channel's gradient, the one that changes most across the outline at each pixel.
    Colour,
    /// The grey levels' gradient (sessions 25 to 28's alignment).
    Grey,
}

impl From<AlignGradientArg> for AlignGradient {
    fn from(a: AlignGradientArg) -> Self {
        match a {
            AlignGradientArg::Colour => Self::Colour,
            AlignGradientArg::Grey => Self::Grey,
        }
    }
}
