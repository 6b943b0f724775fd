//! The lighting options that `bb8 train` and `bb8 synth` share.

use bb8_data::synth::LightConfig;
use clap::Args;

use crate::error::CliError;

/// Ranges of the random light of synthetic renders (see
/// `bb8_data::synth::LightConfig`; a surface's colour is its vertex colour
/// times ambient + diffuse · cos(angle to the light), plus 255 · specular ·
/// cos(angle to the half-way vector)^shininess, clamped to 255).
#[derive(Debug, Args)]
pub struct LightArgs {
    /// Range of the ambient light intensity, LOW,HIGH [default: 0.25,0.6]
    #[arg(long, value_name = "LOW,HIGH", value_parser = parse_range)]
    light_ambient: Option<(f64, f64)>,
    /// Range of the directional light intensity, LOW,HIGH [default: 0.3,0.9]
    #[arg(long, value_name = "LOW,HIGH", value_parser = parse_range)]
    light_diffuse: Option<(f64, f64)>,
    /// Range of the highlight intensity (fraction of 255, Blinn-Phong),
    /// LOW,HIGH [default: 0,0: no highlights]
    #[arg(long, value_name = "LOW,HIGH", value_parser = parse_range)]
    light_specular: Option<(f64, f64)>,
    /// Range of the highlight exponent, drawn log-uniformly (larger is
    /// sharper), LOW,HIGH [default: 4,64]
    #[arg(long, value_name = "LOW,HIGH", value_parser = parse_range)]
    light_shininess: Option<(f64, f64)>,
    /// Largest relative change of each colour channel of a target's surface, drawn per
    /// object, 0-0.5 [default: 0: none]
    #[arg(long, value_name = "FRACTION")]
    object_tint: Option<f64>,
    /// Largest relative change of the light's green channel, drawn per sample: a white
    /// balance's green-magenta tint, which the colour temperature alone never gives, 0-0.3
    /// [default: 0: none]
    #[arg(long, value_name = "FRACTION")]
    light_green_tint: Option<f64>,
    /// The camera's automatic white balance: the light's colour divided by that of a black
    /// body at the temperature the camera estimated, within this relative error of the light's
    /// own (0: white light; 0.2: casts of a camera up to 1.2x off), 0-1 [default: none: the
    /// black body's own colour, amber at 3000 K]
    #[arg(long, value_name = "ERROR")]
    white_balance: Option<f64>,
    /// The share of samples whose light --white-balance balances; the others keep the
    /// black body's own colour, so both cameras' whites are trained, 0-1 [default: 1: all]
    #[arg(long, value_name = "SHARE", requires = "white_balance")]
    white_balance_prob: Option<f64>,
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
        if let Some(r) = self.light_specular {
            cfg.specular = r;
        }
        if let Some(r) = self.light_shininess {
            cfg.shininess = r;
        }
        if let Some(t) = self.object_tint {
            cfg.object_tint = t;
        }
        if let Some(t) = self.light_green_tint {
            cfg.green_tint = t;
        }
        cfg.white_balance = self.white_balance;
        if let Some(p) = self.white_balance_prob {
            cfg.white_balance_prob = p;
        }
        cfg.validate()
            .map_err(|e| CliError::input(format!("light options: {e}")))?;
        Ok(cfg)
    }
}

/// Parses `LOW,HIGH` (two numbers; the range itself is checked by
/// [`LightConfig::validate`] or by the config that takes it).
pub(crate) fn parse_range(text: &str) -> Result<(f64, f64), String> {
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
        let none = LightArgs {
            light_ambient: None,
            light_diffuse: None,
            light_specular: None,
            light_shininess: None,
            object_tint: None,
            light_green_tint: None,
            white_balance: None,
            white_balance_prob: None,
        };
        assert_eq!(none.config().unwrap(), LightConfig::default());
        for bad in [
            LightArgs {
                light_ambient: Some((0.9, 0.2)),
                ..none
            },
            LightArgs {
                light_specular: Some((0.0, 5.0)),
                ..none
            },
            LightArgs {
                light_shininess: Some((0.0, 8.0)),
                ..none
            },
            LightArgs {
                object_tint: Some(0.7),
                ..none
            },
            LightArgs {
                light_green_tint: Some(0.4),
                ..none
            },
            LightArgs {
                white_balance: Some(1.5),
                ..none
            },
            LightArgs {
                white_balance: Some(0.2),
                white_balance_prob: Some(1.5),
                ..none
            },
        ] {
            assert!(bad.config().is_err(), "{bad:?}");
        }
        let args = LightArgs {
            light_ambient: Some((0.3, 0.9)),
            light_diffuse: Some((0.2, 1.0)),
            light_specular: Some((0.1, 0.5)),
            light_shininess: Some((8.0, 32.0)),
            object_tint: Some(0.2),
            light_green_tint: Some(0.08),
            white_balance: Some(0.2),
            white_balance_prob: Some(0.5),
        };
        let cfg = args.config().unwrap();
        assert_eq!((cfg.ambient, cfg.diffuse), ((0.3, 0.9), (0.2, 1.0)));
        assert_eq!((cfg.object_tint, cfg.green_tint), (0.2, 0.08));
        assert_eq!(
            (cfg.white_balance, cfg.white_balance_prob),
            (Some(0.2), 0.5)
        );
        assert_eq!((cfg.specular, cfg.shininess), ((0.1, 0.5), (8.0, 32.0)));
    }
}
