//! The pose-range rules for symmetric objects as the command line spells
//! them (`classifier`, `verifier`).

use bb8_candle::range_choice::RangeChoice;

/// A range rule on the command line ([`RangeChoice`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RangeChoiceArg {
    /// The set's range classifier (the paper's rule).
    Classifier,
    /// Both mirrorings posed; the candidate verifier keeps the more probable pose.
    Verifier,
}

impl From<RangeChoiceArg> for RangeChoice {
    fn from(a: RangeChoiceArg) -> Self {
        match a {
            RangeChoiceArg::Classifier => Self::Classifier,
            RangeChoiceArg::Verifier => Self::Verifier,
        }
    }
}
