//! Per-instance recolouring of unlabelled clutter.
//!
//! On real LM-O frames the shipped segmentation fired on any patch of a
//! target's colour (yellow toys for the duck, red ones for the ape and the
//! cat): with a fixed set of distractor colours the nets can tell targets
//! from clutter by colour alone. Giving each pasted distractor a new tone,
//! often one taken from a target's own surface, leaves shape and shading as
//! the only cues that separate a target from clutter of its colour.

use super::rng::Pcg32;

/// Colours sampled from each target's vertex colours for the palette.
pub const PALETTE_COLOURS_PER_OBJECT: usize = 32;

/// How often clutter gets a new tone, and which.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct RecolorConfig {
    /// Probability that a pasted distractor is recoloured at all.
    pub prob: f64,
    /// Of the recoloured ones, the fraction whose tone is a target's colour
    /// (the rest get a random colour).
    pub target_tone_prob: f64,
}

impl Default for RecolorConfig {
    fn default() -> Self {
        Self {
            prob: 0.6,
            target_tone_prob: 0.5,
        }
    }
}

impl RecolorConfig {
    /// No recolouring: every distractor keeps its own colours.
    pub fn off() -> Self {
        Self {
            prob: 0.0,
            target_tone_prob: 0.0,
        }
    }
}

/// Colours taken from the targets' surfaces.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TargetPalette {
    colours_rgb: Vec<[u8; 3]>,
}

impl TargetPalette {
    /// Up to [`PALETTE_COLOURS_PER_OBJECT`] vertex colours of each mesh,
    /// evenly spaced through its vertex list (meshes without colours add
    /// none).
    pub fn from_vertex_colours<'a>(meshes: impl IntoIterator<Item = &'a [[u8; 3]]>) -> Self {
        let mut colours_rgb = Vec::new();
        for c in meshes {
            let take = c.len().min(PALETTE_COLOURS_PER_OBJECT);
            colours_rgb.extend((0..take).map(|i| c[i * c.len() / take]));
        }
        Self { colours_rgb }
    }

    /// Number of colours.
    pub fn len(&self) -> usize {
        self.colours_rgb.len()
    }

    /// True when no target has vertex colours.
    pub fn is_empty(&self) -> bool {
        self.colours_rgb.is_empty()
    }

    /// The tone of one distractor: `None` (keep its colours) or a new one.
    /// Draws the same number of values from `rng` whatever the outcome, so
    /// the rest of a sample's stream does not depend on it.
    pub fn draw_tone(&self, rng: &mut Pcg32, cfg: &RecolorConfig) -> Option<[u8; 3]> {
        let recolour = rng.chance(cfg.prob);
        let from_target = rng.chance(cfg.target_tone_prob);
        let pick = rng.below(self.colours_rgb.len().max(1));
        let random = [0u8; 3].map(|_| rng.uniform(0.0, 255.99) as u8);
        if !recolour {
            return None;
        }
        match self.colours_rgb.get(pick) {
            Some(&c) if from_target => Some(c),
            _ => Some(random),
        }
    }
}

/// Fills `out` with `n_vertices` colours of a mesh recoloured to `tone`:
/// each vertex keeps its offset from the mesh's mean colour (so stripes
/// and per-face variation survive) around the new tone; a mesh without
/// colours becomes plain `tone`.
pub fn recolour_into(
    colours_rgb: Option<&[[u8; 3]]>,
    n_vertices: usize,
    tone: [u8; 3],
    out: &mut Vec<[u8; 3]>,
) {
    out.clear();
    match colours_rgb.filter(|c| c.len() == n_vertices && !c.is_empty()) {
        None => out.resize(n_vertices, tone),
        Some(c) => {
            let mut sum = [0u64; 3];
            for v in c {
                for (s, &x) in sum.iter_mut().zip(v) {
                    *s += u64::from(x);
                }
            }
            let mean = sum.map(|s| (s / c.len() as u64) as i32);
            out.extend(c.iter().map(|v| {
                let mut r = [0u8; 3];
                for ((r, (&t, &x)), m) in r.iter_mut().zip(tone.iter().zip(v)).zip(mean) {
                    *r = (i32::from(t) + i32::from(x) - m).clamp(0, 255) as u8;
                }
                r
            }));
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn recolouring_keeps_offsets_around_the_new_tone() {
        let c = [[100, 100, 100], [120, 80, 100], [80, 120, 100]];
        let mut out = Vec::new();
        recolour_into(Some(&c), 3, [200, 10, 250], &mut out);
        assert_eq!(out, vec![[200, 10, 250], [220, 0, 250], [180, 30, 250]]);
        recolour_into(None, 2, [1, 2, 3], &mut out);
        assert_eq!(out, vec![[1, 2, 3]; 2]);
        // Colours of the wrong length are ignored, not indexed out of range.
        recolour_into(Some(&c[..2]), 3, [9, 9, 9], &mut out);
        assert_eq!(out, vec![[9, 9, 9]; 3]);
    }

    #[test]
    fn palette_samples_each_mesh_and_tones_follow_the_config() {
        let a: Vec<[u8; 3]> = (0..100).map(|i| [i as u8, 0, 0]).collect();
        let b = [[0u8, 255, 0]; 5];
        let p = TargetPalette::from_vertex_colours([&a[..], &b[..]]);
        assert_eq!(p.len(), PALETTE_COLOURS_PER_OBJECT + 5);
        let mut rng = Pcg32::new(3, 4);
        let off = RecolorConfig::off();
        assert!((0..50).all(|_| p.draw_tone(&mut rng, &off).is_none()));
        let always_target = RecolorConfig {
            prob: 1.0,
            target_tone_prob: 1.0,
        };
        for _ in 0..50 {
            let t = p.draw_tone(&mut rng, &always_target).unwrap();
            assert!(p.colours_rgb.contains(&t), "{t:?}");
        }
        // An empty palette falls back to random tones.
        let empty = TargetPalette::default();
        assert!(empty.draw_tone(&mut rng, &always_target).is_some());
    }

    #[test]
    fn a_draw_takes_the_same_values_from_the_stream_whatever_it_gives() {
        let p = TargetPalette::from_vertex_colours([&[[1, 2, 3]; 4][..]]);
        let mut a = Pcg32::new(9, 1);
        let mut b = Pcg32::new(9, 1);
        p.draw_tone(&mut a, &RecolorConfig::off());
        p.draw_tone(&mut b, &RecolorConfig::default());
        assert_eq!(a.below(1 << 30), b.below(1 << 30));
    }
}
