//! Shading at the vertices (Gouraud), in the camera frame: per channel,
//! colour × (ambient + diffuse · max(0, n·l)) (Lambert) plus an optional
//! Blinn–Phong highlight 255 · specular · max(0, n·h)^shininess, where h is
//! the unit half-way vector between the light and the direction back to the
//! camera. The highlight has the light's colour, not the surface's, as on
//! plastics and other dielectrics.

use nalgebra::Vector3;

use crate::math;

/// Ambient and directional light, camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct Lighting {
    /// Direction from the surface towards the light, camera frame (need not
    /// be unit length; must not be zero).
    pub dir_cam: Vector3<f64>,
    /// Ambient intensity per channel (multiplies the vertex colour).
    pub ambient_rgb: [f64; 3],
    /// Directional intensity per channel (multiplies colour × max(0, n·l)).
    pub diffuse_rgb: [f64; 3],
    /// Highlight intensity per channel, as a fraction of 255 (0 = no
    /// highlight, the default).
    pub specular_rgb: [f64; 3],
    /// Blinn–Phong exponent of the highlight (larger = smaller, sharper
    /// highlight); must be positive.
    pub shininess: f64,
}

/// Default Blinn–Phong exponent; it only matters once a highlight is set
/// ([`Lighting::with_specular`]).
pub const DEFAULT_SHININESS: f64 = 16.0;

/// Default ambient intensity of a neutral head light (with
/// [`DEFAULT_DIFFUSE`], a surface facing it shows its own colour).
pub const DEFAULT_AMBIENT: f64 = 0.4;
/// Default directional intensity.
pub const DEFAULT_DIFFUSE: f64 = 0.6;

impl Default for Lighting {
    /// A white head light (from the camera): ambient 0.4, diffuse 0.6.
    fn default() -> Self {
        Self {
            dir_cam: Vector3::new(0.0, 0.0, -1.0),
            ambient_rgb: [DEFAULT_AMBIENT; 3],
            diffuse_rgb: [DEFAULT_DIFFUSE; 3],
            specular_rgb: [0.0; 3],
            shininess: DEFAULT_SHININESS,
        }
    }
}

impl Lighting {
    /// Builds a lighting from a direction towards the light (camera frame)
    /// and per-channel ambient and diffuse intensities, without highlights.
    pub fn new(dir_cam: Vector3<f64>, ambient_rgb: [f64; 3], diffuse_rgb: [f64; 3]) -> Self {
        Self {
            dir_cam,
            ambient_rgb,
            diffuse_rgb,
            specular_rgb: [0.0; 3],
            shininess: DEFAULT_SHININESS,
        }
    }

    /// Adds a Blinn–Phong highlight: per-channel intensity (fraction of 255)
    /// and exponent.
    pub fn with_specular(mut self, specular_rgb: [f64; 3], shininess: f64) -> Self {
        self.specular_rgb = specular_rgb;
        self.shininess = shininess;
        self
    }

    /// Unlit: the vertex colours as they are (ambient 1, diffuse 0).
    pub fn unlit() -> Self {
        Self::new(Vector3::new(0.0, 0.0, -1.0), [1.0; 3], [0.0; 3])
    }

    /// Whether every number is finite, the direction is not zero and the
    /// exponent is positive.
    pub(crate) fn is_valid(&self) -> bool {
        self.dir_cam.iter().all(|c| c.is_finite())
            && self.dir_cam.norm_squared() > 0.0
            && self
                .ambient_rgb
                .iter()
                .chain(self.diffuse_rgb.iter())
                .chain(self.specular_rgb.iter())
                .all(|c| c.is_finite())
            && self.shininess.is_finite()
            && self.shininess > 0.0
    }
}

/// The light direction normalised, with the intensities, ready per vertex.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Shader {
    l: Vector3<f64>,
    ambient: [f64; 3],
    diffuse: [f64; 3],
    /// Highlight intensity in 8-bit levels; `None` when there is none.
    specular_255: Option<[f64; 3]>,
    shininess: f64,
}

impl Shader {
    /// `lighting` must be valid ([`Lighting::is_valid`]).
    pub(crate) fn new(lighting: &Lighting) -> Self {
        Self {
            l: lighting.dir_cam / math::sqrt(lighting.dir_cam.norm_squared()),
            ambient: lighting.ambient_rgb,
            diffuse: lighting.diffuse_rgb,
            specular_255: if lighting.specular_rgb.iter().any(|&c| c != 0.0) {
                Some(lighting.specular_rgb.map(|c| 255.0 * c))
            } else {
                None
            },
            shininess: lighting.shininess,
        }
    }

    /// Shaded colour (0–255 floats, unclamped) of a vertex with colour
    /// `rgb`, normal `n_cam` (any length; zero gives ambient only) at
    /// `p_cam`. Two-sided: the normal is turned towards the camera first,
    /// since scanned meshes are not consistently oriented.
    #[inline]
    pub(crate) fn shade(
        &self,
        rgb: [u8; 3],
        n_cam: &Vector3<f64>,
        p_cam: &Vector3<f64>,
    ) -> [f64; 3] {
        let len2 = n_cam.norm_squared();
        let mut cos = if len2 > 0.0 {
            n_cam.dot(&self.l) / math::sqrt(len2)
        } else {
            0.0
        };
        let towards_camera = n_cam.dot(p_cam) <= 0.0;
        if !towards_camera {
            cos = -cos;
        }
        let cos = cos.max(0.0);
        let mut out = [0.0; 3];
        for c in 0..3 {
            out[c] = rgb[c] as f64 * (self.ambient[c] + self.diffuse[c] * cos);
        }
        if let Some(spec) = self.specular_255 {
            if cos > 0.0 {
                // cos > 0 implies a non-zero normal.
                let n = if towards_camera { *n_cam } else { -n_cam } / math::sqrt(len2);
                let k = math::powf(n.dot(&self.half_vector(p_cam)).max(0.0), self.shininess);
                for c in 0..3 {
                    out[c] += spec[c] * k;
                }
            }
        }
        out
    }

    /// Unit half-way vector between the light direction and the direction
    /// from `p_cam` back to the camera (the light's when `p_cam` is the
    /// camera centre).
    #[inline]
    fn half_vector(&self, p_cam: &Vector3<f64>) -> Vector3<f64> {
        let d2 = p_cam.norm_squared();
        let v = if d2 > 0.0 {
            -p_cam / math::sqrt(d2)
        } else {
            self.l
        };
        let h = self.l + v;
        let h2 = h.norm_squared();
        if h2 > 0.0 {
            h / math::sqrt(h2)
        } else {
            self.l
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lambert_with_two_sided_normals() {
        let s = Shader::new(&Lighting::default());
        let p = Vector3::new(0.0, 0.0, 500.0);
        // Facing the head light: ambient + diffuse = 1.
        let facing = s.shade([100, 200, 50], &Vector3::new(0.0, 0.0, -1.0), &p);
        assert!((facing[0] - 100.0).abs() < 1e-9 && (facing[1] - 200.0).abs() < 1e-9);
        // The same normal flipped (inconsistent orientation): same result.
        let flipped = s.shade([100, 200, 50], &Vector3::new(0.0, 0.0, 2.0), &p);
        assert!((flipped[0] - facing[0]).abs() < 1e-9);
        // Grazing: ambient only.
        let grazing = s.shade([100, 200, 50], &Vector3::new(1.0, 0.0, 0.0), &p);
        assert!((grazing[0] - 40.0).abs() < 1e-9);
        // 60° from the light: ambient + diffuse / 2.
        let n = Vector3::new(libm::sin(1.047_197_551_196_597_7), 0.0, -0.5);
        let tilted = s.shade([100, 100, 100], &n, &p);
        assert!((tilted[2] - 70.0).abs() < 1e-6, "{tilted:?}");
    }

    #[test]
    fn blinn_phong_highlight_is_white_and_peaks_at_the_mirror_direction() {
        let lit = Lighting::new(Vector3::new(0.0, 0.0, -1.0), [0.2; 3], [0.5; 3])
            .with_specular([0.6, 0.6, 0.3], 20.0);
        assert!(lit.is_valid());
        let s = Shader::new(&lit);
        let p = Vector3::new(0.0, 0.0, 500.0);
        // Head light, normal towards the camera: h = n, full highlight on top
        // of Lambert, in the light's colour whatever the surface colour.
        let top = s.shade([0, 100, 200], &Vector3::new(0.0, 0.0, -1.0), &p);
        assert!((top[0] - 0.6 * 255.0).abs() < 1e-9, "{top:?}");
        assert!((top[1] - (100.0 * 0.7 + 0.6 * 255.0)).abs() < 1e-9);
        assert!((top[2] - (200.0 * 0.7 + 0.3 * 255.0)).abs() < 1e-9);
        // 30° off: Lambert cos 30°, highlight (cos 30°)^20 (h = the light here).
        let (sn, cs) = (0.5, libm::sqrt(3.0) / 2.0);
        let off = s.shade([0, 0, 0], &Vector3::new(sn, 0.0, -cs), &p);
        assert!(
            (off[0] - 0.6 * 255.0 * libm::pow(cs, 20.0)).abs() < 1e-9,
            "{off:?}"
        );
        // Light from the side (+x), camera along -z: h bisects them, so the
        // normal along h gets the full highlight, the one along -z less.
        let side = Lighting::new(Vector3::new(1.0, 0.0, -1.0), [0.0; 3], [0.0; 3])
            .with_specular([1.0; 3], 50.0);
        let s = Shader::new(&side);
        let p0 = Vector3::new(0.0, 0.0, 1.0);
        let l = Vector3::new(1.0, 0.0, -1.0).normalize();
        let h = (l + Vector3::new(0.0, 0.0, -1.0)).normalize();
        let peak = s.shade([0; 3], &h, &p0)[0];
        assert!((peak - 255.0).abs() < 1e-9, "{peak}");
        assert!(s.shade([0; 3], &Vector3::new(0.0, 0.0, -1.0), &p0)[0] < 0.5 * peak);
        // Facing away from the light: no highlight.
        assert_eq!(s.shade([0; 3], &Vector3::new(-1.0, 0.0, 0.0), &p0)[0], 0.0);
        // Bad exponents and intensities are refused.
        assert!(!lit.with_specular([0.5; 3], 0.0).is_valid());
        assert!(!lit.with_specular([f64::NAN, 0.0, 0.0], 8.0).is_valid());
    }

    #[test]
    fn no_highlight_means_lambert_exactly() {
        let plain = Lighting::new(Vector3::new(0.3, -0.2, -1.0), [0.3; 3], [0.6; 3]);
        let zero = plain.with_specular([0.0; 3], 3.0);
        let (a, b) = (Shader::new(&plain), Shader::new(&zero));
        let p = Vector3::new(10.0, -5.0, 700.0);
        for n in [Vector3::new(0.1, 0.2, -1.0), Vector3::new(-0.7, 0.1, 0.4)] {
            assert_eq!(
                a.shade([90, 180, 30], &n, &p),
                b.shade([90, 180, 30], &n, &p)
            );
        }
    }
}
