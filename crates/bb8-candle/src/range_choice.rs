//! How the pipeline picks the pose range of a symmetric object (paper §3.3).
//!
//! The corner net of a symmetric object is trained on the first range only;
//! a view from the second range is mirrored before the net sees it, so that
//! it looks like a view from the first. The paper picks the range with a
//! classifier k on the window ([`RangeChoice::Classifier`]). Ours stay at
//! chance on held-out windows (README, "Train"): telling an r1 view from an
//! r2 view of the LM-O eggbox or glue needs the handedness of a 64-px view.
//!
//! [`RangeChoice::Verifier`] tries both instead: the window and its mirror
//! image each go through the corner net and EPnP, each pose is rendered
//! and compared with the (unmirrored) window as the candidate verifier
//! compares candidate locations ([`crate::verify`]), and the more probable
//! one is kept. Not in the paper. For an object with four ranges (nearly
//! symmetric: the π shift of r3 and r4 does not change the window) this
//! decides the mirroring only; the classifier, when the set has one, picks
//! between the two ranges with that mirroring, else the unshifted one is
//! taken.
//!
//! On held-out synthetic LM-O frames (seeds 993 and 995, 60 frames of 8
//! objects each) with the shipped set, the verifier's choice raised the
//! pooled AR_MSPD by 0.003–0.020 over the classifier in all four runs
//! (segmentation and known boxes) and AR_MSSD by 0.003–0.017; the lower EPnP
//! reprojection RMSE alone as the rule gained less and lost once (README,
//! "Symmetric objects").

use bb8_core::symmetry::PoseRange;

/// The rule that picks a symmetric object's pose range at run time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RangeChoice {
    /// The set's range classifier k (the paper's rule); an object without
    /// one is taken to be in r1.
    #[default]
    Classifier,
    /// The window and its mirror image both through the corner net and
    /// EPnP; the pose the candidate verifier finds more probable is kept
    /// (module docs). Needs the set's verifier and the object's mesh; costs
    /// one more corner-net window, EPnP and two renders per symmetric object.
    Verifier,
}

/// The ranges with a given mirroring among an object's `num_ranges` (2 or
/// 4): `[r1]` or `[r1, r3]` unmirrored, `[r2]` or `[r2, r4]` mirrored.
pub fn ranges_with_mirroring(num_ranges: u8, mirrored: bool) -> &'static [PoseRange] {
    match (num_ranges >= 4, mirrored) {
        (false, false) => &[PoseRange::R1],
        (false, true) => &[PoseRange::R2],
        (true, false) => &[PoseRange::R1, PoseRange::R3],
        (true, true) => &[PoseRange::R2, PoseRange::R4],
    }
}

/// The range of `candidates` (from [`ranges_with_mirroring`]) with the
/// largest classifier logit, or the first without logits. A logit the
/// classifier does not give (fewer outputs than ranges) counts as −∞.
pub fn best_range(candidates: &[PoseRange], logits: Option<&[f32]>) -> PoseRange {
    let first = candidates.first().copied().unwrap_or(PoseRange::R1);
    let Some(logits) = logits else {
        return first;
    };
    let score = |r: &PoseRange| {
        logits
            .get(usize::from(r.index()))
            .copied()
            .filter(|v| v.is_finite())
            .unwrap_or(f32::NEG_INFINITY)
    };
    candidates.iter().copied().fold(
        first,
        |best, r| {
            if score(&r) > score(&best) {
                r
            } else {
                best
            }
        },
    )
}

/// Index of the hypothesis to keep among `probability` (the verifier's,
/// `None` where no pose explains its corners): the highest finite one, the
/// first on a tie; `None` when no hypothesis has one.
pub fn most_probable(probability: &[Option<f64>]) -> Option<usize> {
    probability
        .iter()
        .enumerate()
        .filter_map(|(i, p)| p.filter(|v| v.is_finite()).map(|v| (i, v)))
        .fold(None, |best: Option<(usize, f64)>, (i, v)| match best {
            Some((_, b)) if b >= v => best,
            _ => Some((i, v)),
        })
        .map(|(i, _)| i)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn two_ranges_split_by_mirroring() {
        assert_eq!(ranges_with_mirroring(2, false), &[PoseRange::R1]);
        assert_eq!(ranges_with_mirroring(2, true), &[PoseRange::R2]);
        for mirrored in [false, true] {
            for r in ranges_with_mirroring(4, mirrored) {
                assert_eq!(r.mirrored(), mirrored);
            }
        }
        assert_eq!(
            ranges_with_mirroring(4, true),
            &[PoseRange::R2, PoseRange::R4]
        );
    }

    #[test]
    fn the_classifier_breaks_the_pi_tie() {
        let c = ranges_with_mirroring(4, false);
        assert_eq!(best_range(c, None), PoseRange::R1);
        assert_eq!(best_range(c, Some(&[0.1, 5.0, 0.3, 9.0])), PoseRange::R3);
        assert_eq!(best_range(c, Some(&[0.4, 5.0, 0.3, 9.0])), PoseRange::R1);
        // Too few outputs or a NaN never wins.
        assert_eq!(best_range(c, Some(&[0.4, 5.0])), PoseRange::R1);
        assert_eq!(best_range(c, Some(&[f32::NAN, 5.0, 0.3])), PoseRange::R3);
    }

    #[test]
    fn the_most_probable_finite_hypothesis_is_kept() {
        assert_eq!(most_probable(&[Some(0.2), Some(0.7)]), Some(1));
        assert_eq!(most_probable(&[Some(0.5), Some(0.5)]), Some(0));
        assert_eq!(most_probable(&[None, Some(0.1)]), Some(1));
        assert_eq!(most_probable(&[Some(f64::NAN), Some(0.1)]), Some(1));
        assert_eq!(most_probable(&[None, None]), None);
        assert_eq!(most_probable(&[]), None);
    }
}
