//! Procedural distractor meshes: boxes, cylinders and ellipsoids in random
//! sizes and colours.
//!
//! Real test scenes are cluttered with objects the nets were never told
//! about (LM-O's tabletop holds the other LINEMOD objects, cups, bowls).
//! If every rendered thing in a training frame is a target, a net can learn
//! "rendered-looking surface = target" instead of the object's identity;
//! pasting unlabelled rendered clutter removes that shortcut (a domain
//! randomisation step in the spirit of paper §3.5's silhouettes on real
//! photos).

use bb8_core::nalgebra::Point3;
use bb8_core::GeomError;

use super::rng::Pcg32;
use super::scene::Occluder;
use crate::mesh::Mesh;

/// Smallest distractor box diagonal \[mm\].
pub const MIN_DIAGONAL_MM: f64 = 50.0;
/// Largest distractor box diagonal \[mm\].
pub const MAX_DIAGONAL_MM: f64 = 300.0;
/// Segments around a cylinder or an ellipsoid.
const ROUND_SEGMENTS: usize = 16;
/// Rings from pole to pole of an ellipsoid.
const ELLIPSOID_RINGS: usize = 8;

/// The three primitive shapes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Shape {
    Cuboid,
    Cylinder,
    Ellipsoid,
}

/// `count` distractors, cycling through cuboid, cylinder and ellipsoid, each
/// with random proportions, a box diagonal in
/// \[[`MIN_DIAGONAL_MM`], [`MAX_DIAGONAL_MM`]\] and random colours (one or two
/// tones with per-face variation); a pure function of `seed`.
pub fn primitive_distractors(count: usize, seed: u64) -> Result<Vec<Occluder>, GeomError> {
    let mut rng = Pcg32::new(seed, 21);
    (0..count)
        .map(|i| {
            let shape = [Shape::Cuboid, Shape::Cylinder, Shape::Ellipsoid][i % 3];
            let mesh = primitive(shape, &mut rng);
            let diagonal = rng.uniform(MIN_DIAGONAL_MM, MAX_DIAGONAL_MM);
            Occluder::new(mesh, Some(diagonal))
        })
        .collect()
}

/// A random colour, saturated or grey-ish.
fn random_rgb(rng: &mut Pcg32) -> [u8; 3] {
    let grey = rng.uniform(20.0, 235.0);
    let sat = if rng.chance(0.3) {
        0.1
    } else {
        rng.uniform(0.3, 1.0)
    };
    let mut c = [0u8; 3];
    for v in &mut c {
        let hue = rng.uniform(0.0, 255.0);
        *v = (grey * (1.0 - sat) + hue * sat).clamp(0.0, 255.0) as u8;
    }
    c
}

/// A colour near `base` (per-face variation).
fn near(rng: &mut Pcg32, base: [u8; 3]) -> [u8; 3] {
    let d = rng.uniform(-25.0, 25.0);
    base.map(|v| (f64::from(v) + d).clamp(0.0, 255.0) as u8)
}

/// A unit-ish primitive with random proportions and colours.
fn primitive(shape: Shape, rng: &mut Pcg32) -> Mesh {
    let half = [
        rng.uniform(0.2, 1.0),
        rng.uniform(0.2, 1.0),
        rng.uniform(0.2, 1.0),
    ];
    let tones = [random_rgb(rng), random_rgb(rng)];
    let two_tone = rng.chance(0.4);
    let mut m = Mesh::default();
    let mut colours = Vec::new();
    match shape {
        Shape::Cuboid => {
            // Six faces of four own vertices each: flat colour per face.
            for axis in 0..3 {
                for sign in [-1.0, 1.0] {
                    let tone = tones[usize::from(two_tone && sign > 0.0)];
                    let c = near(rng, tone);
                    let (a, b) = ((axis + 1) % 3, (axis + 2) % 3);
                    let base = m.positions_mm.len() as u32;
                    for (sa, sb) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                        let mut p = [0.0; 3];
                        p[axis] = sign * half[axis];
                        p[a] = sa * half[a];
                        p[b] = sb * half[b];
                        m.positions_mm.push(Point3::new(p[0], p[1], p[2]));
                        colours.push(c);
                    }
                    m.faces.push([base, base + 1, base + 2]);
                    m.faces.push([base, base + 2, base + 3]);
                }
            }
        }
        Shape::Cylinder => {
            // Axis z; side quads then two capped fans.
            let n = ROUND_SEGMENTS as u32;
            let ring = |k: u32, z: f64| {
                let a = f64::from(k) / f64::from(n) * core::f64::consts::TAU;
                Point3::new(half[0] * a.cos(), half[1] * a.sin(), z)
            };
            for (z, tone) in [
                (-half[2], tones[0]),
                (half[2], tones[usize::from(two_tone)]),
            ] {
                let c = near(rng, tone);
                for k in 0..n {
                    m.positions_mm.push(ring(k, z));
                    colours.push(c);
                }
            }
            for k in 0..n {
                let k1 = (k + 1) % n;
                m.faces.push([k, k1, n + k1]);
                m.faces.push([k, n + k1, n + k]);
            }
            for (z, first) in [(-half[2], 0u32), (half[2], n)] {
                let centre = m.positions_mm.len() as u32;
                m.positions_mm.push(Point3::new(0.0, 0.0, z));
                colours.push(near(rng, tones[usize::from(two_tone && first > 0)]));
                for k in 0..n {
                    m.faces.push([centre, first + k, first + (k + 1) % n]);
                }
            }
        }
        Shape::Ellipsoid => {
            let (n, r) = (ROUND_SEGMENTS as u32, ELLIPSOID_RINGS as u32);
            for i in 0..=r {
                let polar = f64::from(i) / f64::from(r) * core::f64::consts::PI;
                let tone = tones[usize::from(two_tone && 2 * i > r)];
                let c = near(rng, tone);
                for k in 0..n {
                    let a = f64::from(k) / f64::from(n) * core::f64::consts::TAU;
                    m.positions_mm.push(Point3::new(
                        half[0] * polar.sin() * a.cos(),
                        half[1] * polar.sin() * a.sin(),
                        half[2] * polar.cos(),
                    ));
                    colours.push(c);
                }
            }
            for i in 0..r {
                for k in 0..n {
                    let k1 = (k + 1) % n;
                    let (a, b) = (i * n, (i + 1) * n);
                    m.faces.push([a + k, a + k1, b + k1]);
                    m.faces.push([a + k, b + k1, b + k]);
                }
            }
        }
    }
    m.colors_rgb = Some(colours);
    m
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn sizes_colours_and_determinism() {
        let a = primitive_distractors(9, 3).unwrap();
        let b = primitive_distractors(9, 3).unwrap();
        assert_eq!(a.len(), 9);
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.mesh.positions_mm, y.mesh.positions_mm);
            assert_eq!(x.mesh.colors_rgb, y.mesh.colors_rgb);
            let d = x.mesh.bbox_mm().unwrap().diagonal_mm();
            assert!((MIN_DIAGONAL_MM - 1e-9..=MAX_DIAGONAL_MM + 1e-9).contains(&d));
            // Centred on the box centre, every face index in range.
            let c = x.mesh.bbox_mm().unwrap().center_mm();
            assert!(c.coords.norm() < 1e-9);
            let nv = x.mesh.positions_mm.len() as u32;
            assert!(x.mesh.faces.iter().flatten().all(|&i| i < nv));
            assert_eq!(x.mesh.colors_rgb.as_ref().unwrap().len(), nv as usize);
        }
        let c = primitive_distractors(9, 4).unwrap();
        assert_ne!(a[0].mesh.positions_mm, c[0].mesh.positions_mm);
    }
}
