//! Lambert shading at the vertices (Gouraud): colour × (ambient + diffuse ·
//! max(0, n·l)) per channel, in the camera frame.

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
}

/// Default ambient intensity: a neutral head light, the same split as
/// `bb8_data::synth::Light::default`.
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
        }
    }
}

impl Lighting {
    /// Builds a lighting from a direction towards the light (camera frame)
    /// and per-channel ambient and diffuse intensities.
    pub fn new(dir_cam: Vector3<f64>, ambient_rgb: [f64; 3], diffuse_rgb: [f64; 3]) -> Self {
        Self {
            dir_cam,
            ambient_rgb,
            diffuse_rgb,
        }
    }

    /// Unlit: the vertex colours as they are (ambient 1, diffuse 0).
    pub fn unlit() -> Self {
        Self::new(Vector3::new(0.0, 0.0, -1.0), [1.0; 3], [0.0; 3])
    }

    /// Whether every number is finite and the direction is not zero.
    pub(crate) fn is_valid(&self) -> bool {
        self.dir_cam.iter().all(|c| c.is_finite())
            && self.dir_cam.norm_squared() > 0.0
            && self
                .ambient_rgb
                .iter()
                .chain(self.diffuse_rgb.iter())
                .all(|c| c.is_finite())
    }
}

/// The light direction normalised, with the intensities, ready per vertex.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Shader {
    l: Vector3<f64>,
    ambient: [f64; 3],
    diffuse: [f64; 3],
}

impl Shader {
    /// `lighting` must be valid ([`Lighting::is_valid`]).
    pub(crate) fn new(lighting: &Lighting) -> Self {
        Self {
            l: lighting.dir_cam / math::sqrt(lighting.dir_cam.norm_squared()),
            ambient: lighting.ambient_rgb,
            diffuse: lighting.diffuse_rgb,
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
        if n_cam.dot(p_cam) > 0.0 {
            cos = -cos;
        }
        let cos = cos.max(0.0);
        let mut out = [0.0; 3];
        for c in 0..3 {
            out[c] = rgb[c] as f64 * (self.ambient[c] + self.diffuse[c] * cos);
        }
        out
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
}
