//! The occlusion, clutter and shadow options that `bb8 train` and `bb8 synth` share.

use bb8_data::synth::SceneConfig;
use clap::Args;

use crate::error::CliError;
use crate::light::parse_range;

/// How much of the objects other things hide in synthetic samples, and the
/// shadows they cast (see `bb8_data::synth::SceneConfig`).
#[derive(Debug, Args)]
pub struct OcclusionArgs {
    /// Largest fraction of a pose-net window's object that occluders may hide, 0-0.95
    /// [default: 0.6]
    #[arg(long, value_name = "FRACTION")]
    max_occlusion: Option<f64>,
    /// Largest number of occluders pasted in front of an object, 0-8 [default: 2]
    #[arg(long, value_name = "N")]
    max_occluders: Option<usize>,
    /// Probability that a sample has occluders, 0-1 [default: 0.6]
    #[arg(long, value_name = "P")]
    occluder_prob: Option<f64>,
    /// Probability that a segmentation frame's objects stand close together and hide each
    /// other, as on a cluttered table, 0-1 [default: 0]
    #[arg(long, value_name = "P")]
    cluster_prob: Option<f64>,
    /// Largest number of unlabelled clutter meshes per sample (anywhere in a frame, behind
    /// the object in a window), 0-32 [default: 4]
    #[arg(long, value_name = "N")]
    max_distractors: Option<usize>,
    /// Probability that a sample has clutter, 0-1 [default: 0.8]
    #[arg(long, value_name = "P")]
    distractor_prob: Option<f64>,
    /// Probability that a sample's objects cast soft shadows on the background photo
    /// (one light direction per sample), 0-1 [default: 0]
    #[arg(long, value_name = "P")]
    shadow_prob: Option<f64>,
    /// Range of a shadow's darkening at its middle (the photo times 1 - opacity), within
    /// 0-0.9 [default: 0.3,0.7]
    #[arg(long, value_name = "LOW,HIGH", value_parser = parse_range)]
    shadow_opacity: Option<(f64, f64)>,
}

impl OcclusionArgs {
    /// `cfg` with these options applied, checked.
    pub fn apply(&self, mut cfg: SceneConfig) -> Result<SceneConfig, CliError> {
        if let Some(v) = self.max_occlusion {
            cfg.max_occlusion = v;
        }
        if let Some(v) = self.max_occluders {
            cfg.max_occluders = v;
        }
        if let Some(v) = self.occluder_prob {
            cfg.occluder_prob = v;
        }
        if let Some(v) = self.cluster_prob {
            cfg.cluster_prob = v;
        }
        if let Some(v) = self.max_distractors {
            cfg.max_distractors = v;
        }
        if let Some(v) = self.distractor_prob {
            cfg.distractor_prob = v;
        }
        if let Some(v) = self.shadow_prob {
            cfg.shadow.prob = v;
        }
        if let Some(v) = self.shadow_opacity {
            cfg.shadow.opacity = v;
        }
        cfg.shadow
            .validate()
            .map_err(|e| CliError::input(format!("--shadow-prob / --shadow-opacity: {e}")))?;
        cfg.validate().map_err(|e| {
            CliError::input(format!(
                "--max-occlusion / --max-occluders / --occluder-prob / --cluster-prob / \
                 --max-distractors / --distractor-prob: {e}"
            ))
        })?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn args(max_occlusion: f64, cluster_prob: f64) -> OcclusionArgs {
        OcclusionArgs {
            max_occlusion: Some(max_occlusion),
            max_occluders: Some(3),
            occluder_prob: None,
            cluster_prob: Some(cluster_prob),
            max_distractors: Some(12),
            distractor_prob: None,
            shadow_prob: None,
            shadow_opacity: None,
        }
    }

    #[test]
    fn options_set_the_config_and_bad_ones_say_which() {
        let cfg = args(0.85, 0.5).apply(SceneConfig::lmo()).unwrap();
        assert_eq!(
            (cfg.max_occlusion, cfg.max_occluders, cfg.cluster_prob),
            (0.85, 3, 0.5)
        );
        assert_eq!(cfg.occluder_prob, SceneConfig::lmo().occluder_prob);
        assert_eq!(
            (cfg.max_distractors, cfg.distractor_prob),
            (12, SceneConfig::lmo().distractor_prob)
        );
        let e = args(0.99, 0.5).apply(SceneConfig::lmo()).unwrap_err();
        assert!(e.to_string().contains("largest occlusion 0.99"), "{e}");
        let e = args(0.5, f64::NAN).apply(SceneConfig::lmo()).unwrap_err();
        assert!(e.to_string().contains("cluster probability"), "{e}");
        let mut crowded = args(0.5, 0.5);
        crowded.max_distractors = Some(33);
        let e = crowded.apply(SceneConfig::lmo()).unwrap_err();
        assert!(e.to_string().contains("33 distractors per sample"), "{e}");
        crowded.max_distractors = None;
        crowded.distractor_prob = Some(-0.1);
        let e = crowded.apply(SceneConfig::lmo()).unwrap_err();
        assert!(e.to_string().contains("distractor probability"), "{e}");
    }

    #[test]
    fn shadow_options_set_the_config_and_bad_ones_say_which() {
        let mut a = args(0.5, 0.0);
        assert!(!a.apply(SceneConfig::lmo()).unwrap().shadow.enabled());
        a.shadow_prob = Some(0.4);
        a.shadow_opacity = Some((0.2, 0.6));
        let cfg = a.apply(SceneConfig::lmo()).unwrap();
        assert_eq!((cfg.shadow.prob, cfg.shadow.opacity), (0.4, (0.2, 0.6)));
        a.shadow_opacity = Some((0.2, 0.95));
        let e = a.apply(SceneConfig::lmo()).unwrap_err().to_string();
        assert!(
            e.starts_with("--shadow-prob / --shadow-opacity: shadow opacity"),
            "{e}"
        );
        a.shadow_opacity = None;
        a.shadow_prob = Some(2.0);
        let e = a.apply(SceneConfig::lmo()).unwrap_err().to_string();
        assert!(e.contains("shadow probability 2 is not in 0-1"), "{e}");
    }
}
