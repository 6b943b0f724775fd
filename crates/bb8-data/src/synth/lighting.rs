//! Random lighting for synthetic renders: an ambient term plus one
//! directional light whose colour follows a black-body colour temperature,
//! optionally with a Blinn–Phong highlight (`bb8_core::render::Lighting`).

use bb8_core::nalgebra::Vector3;
use bb8_core::render::Lighting;

use super::rng::Pcg32;

/// sRGB colour of a black body at a few temperatures \[K\], normalised so the
/// largest channel is 1 (values from Mitchell Charity's black-body colour
/// table, CIE 1964 10° observer, rounded).
const BLACKBODY_RGB: [(f64, [f64; 3]); 7] = [
    (2000.0, [1.000, 0.541, 0.071]),
    (3000.0, [1.000, 0.706, 0.420]),
    (4000.0, [1.000, 0.820, 0.639]),
    (5000.0, [1.000, 0.894, 0.808]),
    (6500.0, [1.000, 0.976, 0.992]),
    (8000.0, [0.890, 0.914, 1.000]),
    (10000.0, [0.788, 0.855, 1.000]),
];

/// RGB colour (largest channel 1) of a black body at `kelvin`, linearly
/// interpolated in the table and clamped to its 2000–10000 K range.
pub fn blackbody_rgb(kelvin: f64) -> [f64; 3] {
    let first = BLACKBODY_RGB[0];
    let last = BLACKBODY_RGB[BLACKBODY_RGB.len() - 1];
    if kelvin.is_nan() || kelvin <= first.0 {
        return first.1;
    }
    if kelvin >= last.0 {
        return last.1;
    }
    for w in BLACKBODY_RGB.windows(2) {
        let ((k0, c0), (k1, c1)) = (w[0], w[1]);
        if kelvin <= k1 {
            let a = (kelvin - k0) / (k1 - k0);
            return [
                c0[0] + a * (c1[0] - c0[0]),
                c0[1] + a * (c1[1] - c0[1]),
                c0[2] + a * (c1[2] - c0[2]),
            ];
        }
    }
    last.1
}

/// Ranges for random lights.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct LightConfig {
    /// Ambient intensity range.
    pub ambient: (f64, f64),
    /// Directional intensity range.
    pub diffuse: (f64, f64),
    /// Colour temperature range \[K\].
    pub kelvin: (f64, f64),
    /// Largest angle between the light direction and the direction back to the
    /// camera \[deg\]; lights from behind the object are not drawn.
    pub max_angle_from_camera_deg: f64,
    /// Highlight intensity range (fraction of 255, tinted like the light);
    /// `(0, 0)`, the default, renders no highlights and draws nothing more
    /// from the random stream, so frames stay as they were without them.
    pub specular: (f64, f64),
    /// Blinn–Phong exponent range of the highlights (drawn log-uniformly).
    pub shininess: (f64, f64),
    /// Largest relative change of each colour channel of a target's
    /// surface, drawn for each object of each sample ([`Self::tint_object`]):
    /// a camera's colour response and a scan's vertex colours never match
    /// exactly, and a net must not tell a white object by its exact shade
    /// of white. `0`, the default, changes nothing and draws nothing from
    /// the random stream; at most [`MAX_OBJECT_TINT`].
    pub object_tint: f64,
    /// Largest relative change of the light's green channel, drawn once per
    /// light (so everything rendered in a sample shares it): a white
    /// balance's tint, the green–magenta axis off the black-body locus that
    /// fluorescent and LED light and a camera's colour response add and that
    /// [`Self::kelvin`] alone never gives (in the black-body table green is
    /// never above the mean of red and blue). `0`, the default, changes
    /// nothing and draws nothing from the random stream; at most
    /// [`MAX_GREEN_TINT`].
    pub green_tint: f64,
    /// The camera's automatic white balance, when there is one: `None`, the
    /// default, renders the light in the black body's own colour (a camera
    /// whose white balance is fixed at about 6500 K, so a 3000 K light makes a
    /// white surface amber), and draws nothing from the random stream.
    /// `Some(e)` divides the light's colour by that of a black body at the
    /// temperature the camera estimated, the light's own times a factor
    /// drawn log-uniformly in `1 / (1 + e)` to `1 + e` ([`white_balanced`]):
    /// `Some(0.0)` is a perfect white balance (white light), larger `e`
    /// leaves warm and cold casts of up to that error. At most
    /// [`MAX_WHITE_BALANCE_ERROR`].
    pub white_balance: Option<f64>,
    /// The share of lights (0–1) a [`Self::white_balance`] camera records;
    /// the others are the black body's own colour, so one generator gives
    /// both cameras' whites. `1`, the default, balances every light and
    /// draws nothing more from the random stream (frames stay as they were
    /// without it); below 1 needs a white balance.
    pub white_balance_prob: f64,
}

impl Default for LightConfig {
    /// Ambient 0.25–0.6 plus directional 0.3–0.9 at 3000–8000 K (the shipped
    /// LM-O set's; a brighter range, 0.3–0.8 and 0.3–1.0, trained in
    /// session 6, did no better on synthetic or real images).
    fn default() -> Self {
        Self {
            ambient: (0.25, 0.6),
            diffuse: (0.3, 0.9),
            kelvin: (3000.0, 8000.0),
            max_angle_from_camera_deg: 75.0,
            specular: (0.0, 0.0),
            shininess: DEFAULT_SHININESS_RANGE,
            object_tint: 0.0,
            green_tint: 0.0,
            white_balance: None,
            white_balance_prob: 1.0,
        }
    }
}

/// Default exponent range of highlights: broad sheens (4) to tight glints (64).
pub const DEFAULT_SHININESS_RANGE: (f64, f64) = (4.0, 64.0);

/// Largest highlight exponent [`LightConfig::validate`] accepts.
pub const MAX_SHININESS: f64 = 1000.0;

/// Largest [`LightConfig::object_tint`] [`LightConfig::validate`] accepts
/// (a channel may then go from half to one and a half of its colour).
pub const MAX_OBJECT_TINT: f64 = 0.5;

/// Largest [`LightConfig::green_tint`] [`LightConfig::validate`] accepts.
pub const MAX_GREEN_TINT: f64 = 0.3;

/// Largest [`LightConfig::white_balance`] error [`LightConfig::validate`]
/// accepts: the camera's estimate within a factor 2 of the light's
/// temperature.
pub const MAX_WHITE_BALANCE_ERROR: f64 = 1.0;

/// The colour (largest channel 1) of a black-body light at `kelvin` as a
/// camera white-balanced for `kelvin_balanced` records it: the light's colour
/// divided per channel by that of the black body the camera balanced for.
/// Equal temperatures give white, `[1, 1, 1]`; a camera balanced for a warmer
/// (lower) temperature than the light's sees it cold (blue), one balanced for
/// a colder one sees it warm.
pub fn white_balanced(kelvin: f64, kelvin_balanced: f64) -> [f64; 3] {
    let light = blackbody_rgb(kelvin);
    let balance = blackbody_rgb(kelvin_balanced);
    let ratio = [
        light[0] / balance[0],
        light[1] / balance[1],
        light[2] / balance[2],
    ];
    let max = ratio[0].max(ratio[1]).max(ratio[2]);
    [ratio[0] / max, ratio[1] / max, ratio[2] / max]
}

/// Largest ambient or directional intensity [`LightConfig::validate`]
/// accepts: 4 saturates any surface colour but the darkest.
pub const MAX_LIGHT_INTENSITY: f64 = 4.0;

impl LightConfig {
    /// Checks the ranges: intensities (ambient, diffuse, specular) finite
    /// with `0 ≤ lo ≤ hi ≤` [`MAX_LIGHT_INTENSITY`], temperatures
    /// `0 < lo ≤ hi`, exponents `1 ≤ lo ≤ hi ≤` [`MAX_SHININESS`], the angle
    /// in 0–90°, the object tint in 0–[`MAX_OBJECT_TINT`], the green tint in
    /// 0–[`MAX_GREEN_TINT`], a white-balance error in
    /// 0–[`MAX_WHITE_BALANCE_ERROR`], its share of lights in 0–1 (below 1
    /// only with a white balance).
    pub fn validate(&self) -> Result<(), String> {
        // Each bounded range: its name, (low, high), and the bounds it must keep.
        for (name, (lo, hi), min, max) in [
            ("ambient light", self.ambient, 0.0, MAX_LIGHT_INTENSITY),
            ("diffuse light", self.diffuse, 0.0, MAX_LIGHT_INTENSITY),
            ("specular light", self.specular, 0.0, MAX_LIGHT_INTENSITY),
            ("highlight exponent", self.shininess, 1.0, MAX_SHININESS),
        ] {
            if !(lo.is_finite() && hi.is_finite() && min <= lo && lo <= hi && hi <= max) {
                return Err(format!(
                    "{name} range {lo},{hi}: needs {min} <= low <= high <= {max}"
                ));
            }
        }
        let (k0, k1) = self.kelvin;
        if !(k0.is_finite() && k1.is_finite() && 0.0 < k0 && k0 <= k1) {
            return Err(format!(
                "colour temperature range {k0},{k1} K: needs 0 < low <= high"
            ));
        }
        let a = self.max_angle_from_camera_deg;
        if !(0.0..=90.0).contains(&a) {
            return Err(format!("light angle {a} deg: needs 0-90"));
        }
        let t = self.object_tint;
        if !(0.0..=MAX_OBJECT_TINT).contains(&t) {
            return Err(format!("object tint {t}: needs 0-{MAX_OBJECT_TINT}"));
        }
        let g = self.green_tint;
        if !(0.0..=MAX_GREEN_TINT).contains(&g) {
            return Err(format!("green tint {g}: needs 0-{MAX_GREEN_TINT}"));
        }
        if let Some(e) = self.white_balance {
            if !(0.0..=MAX_WHITE_BALANCE_ERROR).contains(&e) {
                return Err(format!(
                    "white-balance error {e}: needs 0-{MAX_WHITE_BALANCE_ERROR}"
                ));
            }
        }
        let p = self.white_balance_prob;
        if !(0.0..=1.0).contains(&p) {
            return Err(format!("white-balance share {p}: needs 0-1"));
        }
        if p < 1.0 && self.white_balance.is_none() {
            return Err(format!(
                "white-balance share {p}: needs a white-balance error"
            ));
        }
        Ok(())
    }

    /// `light` as one target object sees it: its ambient and directional
    /// colours (which multiply the surface colour) scaled per channel by
    /// factors drawn uniformly in `1 ± object_tint`, the same as tinting the
    /// object's vertex colours; the highlight, the light's own colour, is
    /// kept. With no tint, `light` itself, and nothing is drawn.
    pub fn tint_object(&self, light: Lighting, rng: &mut Pcg32) -> Lighting {
        if self.object_tint <= 0.0 {
            return light;
        }
        let mut tinted = light;
        for c in 0..3 {
            let g = 1.0 + rng.uniform(-self.object_tint, self.object_tint);
            tinted.ambient_rgb[c] *= g;
            tinted.diffuse_rgb[c] *= g;
        }
        tinted
    }

    /// Whether these ranges draw highlights.
    pub fn has_highlights(&self) -> bool {
        self.specular.1 > 0.0
    }

    /// Draws a light.
    pub fn sample(&self, rng: &mut Pcg32) -> Lighting {
        // Uniform on the spherical cap around the direction back to the camera (−z).
        let cos_max = self.max_angle_from_camera_deg.to_radians().cos();
        let cos_t = rng.uniform(cos_max, 1.0);
        let sin_t = (1.0 - cos_t * cos_t).max(0.0).sqrt();
        let phi = rng.uniform(0.0, core::f64::consts::TAU);
        let dir_cam = Vector3::new(sin_t * phi.cos(), sin_t * phi.sin(), -cos_t);
        let kelvin = rng.uniform(self.kelvin.0, self.kelvin.1);
        let balance = self
            .white_balance
            .filter(|_| self.white_balance_prob >= 1.0 || rng.chance(self.white_balance_prob));
        let mut tint = match balance {
            None => blackbody_rgb(kelvin),
            Some(e) => {
                let log_error = (1.0 + e).ln();
                let balanced = kelvin * rng.uniform(-log_error, log_error).exp();
                white_balanced(kelvin, balanced)
            }
        };
        if self.green_tint > 0.0 {
            tint[1] *= 1.0 + rng.uniform(-self.green_tint, self.green_tint);
        }
        let a = rng.uniform(self.ambient.0, self.ambient.1);
        let d = rng.uniform(self.diffuse.0, self.diffuse.1);
        let lighting = Lighting::new(
            dir_cam,
            [a * tint[0], a * tint[1], a * tint[2]],
            [d * tint[0], d * tint[1], d * tint[2]],
        );
        if !self.has_highlights() {
            return lighting;
        }
        let sp = rng.uniform(self.specular.0, self.specular.1);
        let (ln0, ln1) = (self.shininess.0.ln(), self.shininess.1.ln());
        let shininess = rng.uniform(ln0, ln1).exp();
        lighting.with_specular([sp * tint[0], sp * tint[1], sp * tint[2]], shininess)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blackbody_is_warm_to_cold() {
        let warm = blackbody_rgb(2500.0);
        let cold = blackbody_rgb(9000.0);
        assert!(warm[2] < warm[0] && cold[2] > cold[0]);
        assert_eq!(blackbody_rgb(100.0), BLACKBODY_RGB[0].1);
        assert_eq!(blackbody_rgb(f64::NAN), BLACKBODY_RGB[0].1);
        assert_eq!(blackbody_rgb(1e6), BLACKBODY_RGB[6].1);
    }

    #[test]
    fn bad_ranges_are_refused() {
        assert!(LightConfig::default().validate().is_ok());
        let bad = [
            LightConfig {
                ambient: (0.6, 0.3),
                ..LightConfig::default()
            },
            LightConfig {
                diffuse: (-0.1, 0.5),
                ..LightConfig::default()
            },
            LightConfig {
                diffuse: (0.1, f64::NAN),
                ..LightConfig::default()
            },
            LightConfig {
                ambient: (0.1, MAX_LIGHT_INTENSITY + 1.0),
                ..LightConfig::default()
            },
            LightConfig {
                kelvin: (0.0, 5000.0),
                ..LightConfig::default()
            },
            LightConfig {
                max_angle_from_camera_deg: 120.0,
                ..LightConfig::default()
            },
            LightConfig {
                specular: (0.5, 0.2),
                ..LightConfig::default()
            },
            LightConfig {
                shininess: (0.5, 8.0),
                ..LightConfig::default()
            },
            LightConfig {
                shininess: (8.0, f64::INFINITY),
                ..LightConfig::default()
            },
            LightConfig {
                object_tint: MAX_OBJECT_TINT + 0.1,
                ..LightConfig::default()
            },
            LightConfig {
                object_tint: f64::NAN,
                ..LightConfig::default()
            },
            LightConfig {
                green_tint: MAX_GREEN_TINT + 0.01,
                ..LightConfig::default()
            },
            LightConfig {
                green_tint: -0.1,
                ..LightConfig::default()
            },
        ];
        for cfg in bad {
            assert!(cfg.validate().is_err(), "{cfg:?}");
        }
    }

    #[test]
    fn lights_face_the_camera_within_the_cap() {
        let cfg = LightConfig::default();
        let mut rng = Pcg32::new(3, 3);
        let cos_max = cfg.max_angle_from_camera_deg.to_radians().cos();
        for _ in 0..1000 {
            let l = cfg.sample(&mut rng);
            assert!((l.dir_cam.norm() - 1.0).abs() < 1e-12);
            assert!(-l.dir_cam.z >= cos_max - 1e-12);
            assert!(l
                .ambient_rgb
                .iter()
                .all(|&v| (0.0..=cfg.ambient.1).contains(&v)));
            assert_eq!(l.specular_rgb, [0.0; 3]);
        }
    }

    #[test]
    fn highlights_are_drawn_only_when_asked_for() {
        let plain = LightConfig::default();
        let shiny = LightConfig {
            specular: (0.2, 0.8),
            shininess: (4.0, 64.0),
            ..plain
        };
        assert!(shiny.validate().is_ok() && shiny.has_highlights() && !plain.has_highlights());
        let (mut r0, mut r1) = (Pcg32::new(5, 1), Pcg32::new(5, 1));
        for _ in 0..200 {
            let (a, b) = (plain.sample(&mut r0), shiny.sample(&mut r1));
            // The same Lambert part; the highlight in range, tinted like the light.
            assert_eq!((a.dir_cam, a.ambient_rgb), (b.dir_cam, b.ambient_rgb));
            let sp = b.specular_rgb.iter().copied().fold(0.0, f64::max);
            assert!((0.2..=0.8).contains(&sp), "{sp}");
            assert!((4.0..=64.0).contains(&b.shininess), "{}", b.shininess);
            // Without highlights nothing more is drawn; with them, two uniforms.
            r0.next_f64();
            r0.next_f64();
        }
    }

    #[test]
    fn object_tints_scale_the_surface_colour_only_when_asked_for() {
        let plain = LightConfig::default();
        let tinted = LightConfig {
            object_tint: 0.2,
            ..plain
        };
        assert!(tinted.validate().is_ok());
        let mut rng = Pcg32::new(9, 2);
        let light = plain.sample(&mut rng).with_specular([0.3; 3], 16.0);
        let mut before = rng.clone();
        assert_eq!(plain.tint_object(light, &mut rng), light);
        // Nothing drawn without a tint.
        assert_eq!(rng.next_f64(), before.next_f64());
        let mut spread = [0.0f64; 2];
        for _ in 0..500 {
            let t = tinted.tint_object(light, &mut rng);
            for c in 0..3 {
                let g = t.ambient_rgb[c] / light.ambient_rgb[c];
                assert!((0.8..=1.2).contains(&g), "{g}");
                assert!((t.diffuse_rgb[c] / light.diffuse_rgb[c] - g).abs() < 1e-12);
                spread = [spread[0].min(g - 1.0), spread[1].max(g - 1.0)];
            }
            assert_eq!(
                (t.specular_rgb, t.dir_cam),
                (light.specular_rgb, light.dir_cam)
            );
        }
        assert!(spread[0] < -0.15 && spread[1] > 0.15, "{spread:?}");
    }

    /// The green tint scales the light's green (ambient, directional and
    /// highlight alike) by one factor in 1 ± the tint per light and leaves
    /// red, blue and the direction as the black body gave them.
    #[test]
    fn green_tints_scale_the_lights_green_only_when_asked_for() {
        let plain = LightConfig {
            specular: (0.1, 0.5),
            ..LightConfig::default()
        };
        let tinted = LightConfig {
            green_tint: 0.1,
            ..plain
        };
        assert!(tinted.validate().is_ok());
        let mut spread = [0.0f64; 2];
        for seed in 0..300 {
            let mut r = Pcg32::new(seed, 7);
            let t = tinted.sample(&mut r);
            // The same draws but one: red and blue keep their ratio to each other.
            let g_ratio = t.ambient_rgb[1] / t.ambient_rgb[0];
            let rb = t.ambient_rgb[2] / t.ambient_rgb[0];
            let mut r0 = Pcg32::new(seed, 7);
            let p = plain.sample(&mut r0);
            assert!(rb.is_finite() && g_ratio.is_finite());
            let f = t.diffuse_rgb[1] / t.diffuse_rgb[0] / (p.diffuse_rgb[1] / p.diffuse_rgb[0]);
            let fa = g_ratio / (p.ambient_rgb[1] / p.ambient_rgb[0]);
            assert!((0.9..=1.1).contains(&f), "{f}");
            assert!((f - fa).abs() < 1e-12);
            let fs =
                t.specular_rgb[1] / t.specular_rgb[0] / (p.specular_rgb[1] / p.specular_rgb[0]);
            assert!((f - fs).abs() < 1e-12);
            assert!((rb - p.ambient_rgb[2] / p.ambient_rgb[0]).abs() < 1e-12);
            spread = [spread[0].min(f - 1.0), spread[1].max(f - 1.0)];
        }
        assert!(spread[0] < -0.08 && spread[1] > 0.08, "{spread:?}");
    }

    /// White balance: equal temperatures give white light; a camera balanced
    /// for a lower temperature sees the light cold, for a higher one warm;
    /// the drawn casts stay within the error's temperatures and reach both
    /// sides; without it the light is the black body's own colour.
    #[test]
    fn white_balance_neutralises_the_light_up_to_its_error() {
        for k in [2500.0, 3000.0, 4500.0, 6500.0, 9000.0] {
            let w = white_balanced(k, k);
            assert!(w.iter().all(|c| (c - 1.0).abs() < 1e-12), "{k}: {w:?}");
        }
        let cold = white_balanced(5000.0, 4000.0);
        let warm = white_balanced(5000.0, 6500.0);
        assert_eq!(cold[2], 1.0);
        assert!(cold[0] < cold[1] && cold[1] < 1.0, "{cold:?}");
        assert_eq!(warm[0], 1.0);
        assert!(warm[2] < warm[1] && warm[1] < 1.0, "{warm:?}");

        let balanced = LightConfig {
            white_balance: Some(0.2),
            ..LightConfig::default()
        };
        assert!(balanced.validate().is_ok());
        let perfect = LightConfig {
            white_balance: Some(0.0),
            ..LightConfig::default()
        };
        let (mut bluest, mut reddest) = (1.0f64, 1.0f64);
        for seed in 0..400 {
            let l = balanced.sample(&mut Pcg32::new(seed, 3));
            let c = l.ambient_rgb;
            let b_over_r = c[2] / c[0];
            assert!(b_over_r.is_finite() && b_over_r > 0.0);
            bluest = bluest.max(b_over_r);
            reddest = reddest.min(b_over_r);
            let p = perfect.sample(&mut Pcg32::new(seed, 3));
            let a = p.ambient_rgb;
            assert!((a[0] - a[1]).abs() < 1e-12 && (a[1] - a[2]).abs() < 1e-12);
        }
        // The largest casts: a light at 3000-8000 K balanced 1.2x off either way.
        let (mut lo, mut hi) = (f64::MAX, 0.0f64);
        for i in 0..=500 {
            let k = 3000.0 + 10.0 * f64::from(i);
            for f in [1.2, 1.0 / 1.2] {
                let c = white_balanced(k, k * f);
                lo = lo.min(c[2] / c[0]);
                hi = hi.max(c[2] / c[0]);
            }
        }
        assert!(
            reddest >= lo - 1e-9 && bluest <= hi + 1e-9,
            "{reddest} {bluest}"
        );
        assert!(reddest < 0.85 && bluest > 1.15, "{reddest} {bluest}");
        assert_eq!(LightConfig::default().white_balance, None);
        for bad in [-0.1, MAX_WHITE_BALANCE_ERROR + 0.1, f64::NAN] {
            let cfg = LightConfig {
                white_balance: Some(bad),
                ..LightConfig::default()
            };
            assert!(cfg.validate().is_err(), "{bad}");
        }
    }

    /// A white-balance share: about that share of lights balanced (white
    /// with a perfect balance), the others the black body's own colour; a
    /// share of 1 draws exactly the lights of a white balance alone; bad
    /// shares, and a share without a white balance, are refused.
    #[test]
    fn white_balance_share_mixes_both_cameras() {
        let all = LightConfig {
            white_balance: Some(0.2),
            ..LightConfig::default()
        };
        let every = LightConfig {
            white_balance_prob: 1.0,
            ..all
        };
        let half = LightConfig {
            white_balance: Some(0.0),
            white_balance_prob: 0.5,
            ..LightConfig::default()
        };
        assert!(half.validate().is_ok());
        let mut white = 0;
        let n = 2000;
        for seed in 0..n {
            let a = all.sample(&mut Pcg32::new(seed, 5));
            let e = every.sample(&mut Pcg32::new(seed, 5));
            assert_eq!(a.ambient_rgb, e.ambient_rgb);
            assert_eq!(a.dir_cam, e.dir_cam);
            let c = half.sample(&mut Pcg32::new(seed, 5)).ambient_rgb;
            if (c[0] - c[2]).abs() < 1e-12 {
                white += 1;
            } else {
                // Unbalanced: the black body's own colour, between its
                // warmest (3000 K) and coldest (8000 K) blue-to-red ratios.
                let b_over_r = |k: f64| blackbody_rgb(k)[2] / blackbody_rgb(k)[0];
                let r = c[2] / c[0];
                assert!(b_over_r(3000.0) - 1e-9 <= r && r <= b_over_r(8000.0) + 1e-9);
            }
        }
        assert!((850..1150).contains(&white), "{white} of {n}");
        for bad in [-0.1, 1.1, f64::NAN] {
            let cfg = LightConfig {
                white_balance_prob: bad,
                ..all
            };
            assert!(cfg.validate().is_err(), "{bad}");
        }
        let without = LightConfig {
            white_balance_prob: 0.5,
            ..LightConfig::default()
        };
        let err = without.validate().unwrap_err();
        assert!(err.contains("needs a white-balance error"), "{err}");
    }
}
