//! The lighting options that `bb8 train` and `bb8 synth` share.

use bb8_data::synth::LightConfig;
use clap::Args;

use crate::error::CliError;

/// Ranges of the random light of synthetic renders (see
/// `bb8_data::synth::LightConfig`; a surface's colour is its vertex colour
/// times ambient + diffuse · cos(angle to the light), clamped to 255).
#[derive(Debug, Args)]
pub struct LightArgs {
    /// Range of the ambient light intensity, LOW,HIGH [default: 0.25,0.6]
    #[arg(long, value_name = "LOW,HIGH", value_parser = parse_range)]
    light_ambient: Option<(f64, f64)>,
    /// Range of the directional light intensity, LOW,HIGH [default: 0.3,0.9]
    #[arg(long, value_name = "LOW,HIGH", value_parser = parse_range)]
    light_diffuse: Option<(f64, f64)>,
}

impl LightArgs {
    /// The light ranges these options give, checked.
    pub fn config(&self) -> Result<LightConfig, CliError> {
        let mut cfg = LightConfig::default();
        if let Some(r) = self.light_ambient {
            cfg.ambient = r;
        }
        if let Some(r) = self.light_diffuse {
            cfg.diffuse = r;
        }
        cfg.validate()
            .map_err(|e| CliError::input(format!("--light-ambient / --light-diffuse: {e}")))?;
        Ok(cfg)
    }
}

/// Parses `LOW,HIGH` (two numbers; the range itself is checked by
/// [`LightConfig::validate`]).
fn parse_range(text: &str) -> Result<(f64, f64), String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let [lo, hi] = parts.as_slice() else {
        return Err(format!("`{text}`: expected two numbers LOW,HIGH"));
    };
    let num = |t: &str| {
        t.parse::<f64>()
            .map_err(|_| format!("`{text}`: `{t}` is not a number"))
    };
    Ok((num(lo)?, num(hi)?))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn ranges_parse_and_bad_ones_say_why() {
        assert_eq!(parse_range("0.3, 0.9").unwrap(), (0.3, 0.9));
        assert!(parse_range("0.3").unwrap_err().contains("two numbers"));
        assert!(parse_range("0.3,a")
            .unwrap_err()
            .contains("`a` is not a number"));
        let args = LightArgs {
            light_ambient: Some((0.9, 0.2)),
            light_diffuse: None,
        };
        assert!(args.config().is_err());
        let args = LightArgs {
            light_ambient: Some((0.3, 0.9)),
            light_diffuse: Some((0.2, 1.0)),
        };
        let cfg = args.config().unwrap();
        assert_eq!((cfg.ambient, cfg.diffuse), ((0.3, 0.9), (0.2, 1.0)));
    }
}
