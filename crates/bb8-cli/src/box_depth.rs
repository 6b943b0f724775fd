//! The depth step's rules as the command line spells them (`off`, `cover`, `match`).

use bb8_candle::bb8_core::box_depth::BoxDepth;

/// A depth-step rule on the command line ([`BoxDepth`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BoxDepthArg {
    /// The pose as EPnP (and refinement) gave it: the paper's method.
    Off,
    /// Move the estimate nearer until its silhouette's box covers the located box.
    Cover,
    /// Move it nearer or farther until its silhouette's box matches the located box.
    Match,
}

impl From<BoxDepthArg> for BoxDepth {
    fn from(a: BoxDepthArg) -> Self {
        match a {
            BoxDepthArg::Off => Self::Off,
            BoxDepthArg::Cover => Self::Cover,
            BoxDepthArg::Match => Self::Match,
        }
    }
}
