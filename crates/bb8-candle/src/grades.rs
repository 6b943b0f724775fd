//! Colour grades of the frame for the segmentation (not in the paper).
//!
//! The segmentation nets learn their objects' colours from renders, and a
//! real camera's white balance moves those colours: a white object that reads
//! a little green through the camera may give the coarse net almost nothing
//! (README, "What limits us"). With [`crate::EstimateOptions::colour_grades`]
//! the coarse net also runs on copies of the frame graded per channel, and
//! each copy's components add candidate locations at places that the frame's
//! own candidates have not taken. The candidate verifier chooses among them
//! all, as it does among the frame's own.

use crate::{Error, Result};

/// Per-channel gains `[red, green, blue]` of a graded frame: each byte of the
/// frame times its channel's gain, capped at 255 (unitless factors, 1 keeps
/// the channel).
pub type ColourGrade = [f32; 3];

/// Most colour grades per call ([`crate::EstimateOptions::colour_grades`]).
pub const MAX_COLOUR_GRADES: usize = 4;

/// Smallest and largest gain of a grade's channel.
pub const COLOUR_GRADE_GAIN_RANGE: (f32, f32) = (0.5, 2.0);

/// The frame's green times 0.9 and times 1.1: the green–magenta axis of a
/// white balance, which the training light's colour temperature never
/// covers. Of the three pairs tried on the held-out synthetic tuning frames
/// (±5, ±10 and ±15 %) it scored best, but on the twelve held-out columns it
/// stayed within noise of no grades, so it is not a default (README, "Colour
/// grades").
pub const GREEN_MAGENTA_GRADES: [ColourGrade; 2] = [[1.0, 0.9, 1.0], [1.0, 1.1, 1.0]];

/// An error unless `grades` holds at most [`MAX_COLOUR_GRADES`] grades whose
/// gains are finite and within [`COLOUR_GRADE_GAIN_RANGE`].
pub fn check_colour_grades(grades: &[ColourGrade]) -> Result<()> {
    if grades.len() > MAX_COLOUR_GRADES {
        return Err(Error::input(format!(
            "{} colour grades asked; at most {MAX_COLOUR_GRADES}",
            grades.len()
        )));
    }
    let (lo, hi) = COLOUR_GRADE_GAIN_RANGE;
    for g in grades {
        if let Some(gain) = g.iter().find(|x| !(lo..=hi).contains(*x)) {
            return Err(Error::input(format!(
                "colour grade {g:?}: gain {gain} is outside {lo} to {hi}"
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn grades_are_checked() {
        check_colour_grades(&[]).unwrap();
        check_colour_grades(&GREEN_MAGENTA_GRADES).unwrap();
        check_colour_grades(&[[0.5, 1.0, 2.0]; MAX_COLOUR_GRADES]).unwrap();
        let err = |g: &[ColourGrade]| check_colour_grades(g).unwrap_err().to_string();
        assert!(
            err(&[[1.0; 3]; MAX_COLOUR_GRADES + 1]).contains("5 colour grades asked; at most 4")
        );
        assert!(err(&[[1.0, 0.49, 1.0]]).contains("gain 0.49 is outside 0.5 to 2"));
        assert!(err(&[[1.0, 1.0, 2.01]]).contains("gain 2.01 is outside"));
        assert!(err(&[[f32::NAN, 1.0, 1.0]]).contains("gain NaN"));
        assert!(err(&[[1.0, f32::INFINITY, 1.0]]).contains("gain inf"));
    }
}
