//! Polygon clipping in the camera frame (Sutherland–Hodgman against one
//! plane at a time), before projection.
//!
//! Reference: I. Sutherland and G. Hodgman, "Reentrant polygon clipping",
//! CACM 17(1), 1974.

/// A vertex in the camera frame [mm] with its shaded colour (0–255 floats).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CamVertex {
    /// Camera-frame position [mm].
    pub(crate) p: [f64; 3],
    /// Shaded colour, 0–255 per channel (unused when no colour is rendered).
    pub(crate) rgb: [f64; 3],
}

/// Room for a triangle clipped by the near plane and four guard-band planes:
/// each plane adds at most one vertex.
pub(crate) const MAX_POLY: usize = 3 + 5;

/// A convex polygon of at most [`MAX_POLY`] vertices, on the stack.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Poly {
    pub(crate) v: [CamVertex; MAX_POLY],
    pub(crate) n: usize,
}

impl Poly {
    pub(crate) fn triangle(a: CamVertex, b: CamVertex, c: CamVertex) -> Self {
        let mut v = [a; MAX_POLY];
        v[1] = b;
        v[2] = c;
        Self { v, n: 3 }
    }

    /// The vertices in use.
    pub(crate) fn vertices(&self) -> &[CamVertex] {
        &self.v[..self.n]
    }
}

/// A plane `d(p) = a·p + offset`, with `d ≥ 0` the kept side.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Plane {
    pub(crate) a: [f64; 3],
    pub(crate) offset: f64,
}

impl Plane {
    #[inline]
    pub(crate) fn distance(&self, p: &[f64; 3]) -> f64 {
        self.a[0] * p[0] + self.a[1] * p[1] + self.a[2] * p[2] + self.offset
    }
}

/// Clips `poly` to the kept side of `plane`; the result may be empty.
///
/// A crossing point is always computed from the kept endpoint towards the
/// dropped one, so two triangles that share an edge get bit-identical new
/// vertices on it and the fill rule still sees one common edge.
pub(crate) fn clip(poly: &Poly, plane: &Plane) -> Poly {
    let mut out = Poly { v: poly.v, n: 0 };
    let verts = poly.vertices();
    for (i, cur) in verts.iter().enumerate() {
        let next = &verts[(i + 1) % verts.len()];
        let (dc, dn) = (plane.distance(&cur.p), plane.distance(&next.p));
        let (keep_cur, keep_next) = (dc >= 0.0, dn >= 0.0);
        if keep_cur {
            push(&mut out, *cur);
        }
        if keep_cur != keep_next {
            let (inside, outside, di, d_o) = if keep_cur {
                (cur, next, dc, dn)
            } else {
                (next, cur, dn, dc)
            };
            push(&mut out, lerp(inside, outside, di / (di - d_o)));
        }
    }
    out
}

fn push(poly: &mut Poly, v: CamVertex) {
    // Convex input and one plane add at most one vertex, so this never
    // overflows for the ≤ 5 planes used; the guard keeps it panic-free.
    if let Some(slot) = poly.v.get_mut(poly.n) {
        *slot = v;
        poly.n += 1;
    }
}

fn lerp(a: &CamVertex, b: &CamVertex, t: f64) -> CamVertex {
    let mix = |x: f64, y: f64| x + (y - x) * t;
    CamVertex {
        p: [
            mix(a.p[0], b.p[0]),
            mix(a.p[1], b.p[1]),
            mix(a.p[2], b.p[2]),
        ],
        rgb: [
            mix(a.rgb[0], b.rgb[0]),
            mix(a.rgb[1], b.rgb[1]),
            mix(a.rgb[2], b.rgb[2]),
        ],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64, z: f64) -> CamVertex {
        CamVertex {
            p: [x, y, z],
            rgb: [z, 0.0, 0.0],
        }
    }

    #[test]
    fn near_plane_cuts_a_corner_into_a_quad() {
        let near = Plane {
            a: [0.0, 0.0, 1.0],
            offset: -10.0,
        };
        let t = Poly::triangle(v(0.0, 0.0, 0.0), v(1.0, 0.0, 20.0), v(0.0, 1.0, 20.0));
        let c = clip(&t, &near);
        assert_eq!(c.n, 4);
        for p in c.vertices() {
            assert!(p.p[2] >= 10.0 - 1e-12);
            // The colour is interpolated with the position (rgb[0] = z).
            assert!((p.rgb[0] - p.p[2]).abs() < 1e-12);
        }
        let all_out = Poly::triangle(v(0.0, 0.0, 1.0), v(1.0, 0.0, 2.0), v(0.0, 1.0, 3.0));
        assert_eq!(clip(&all_out, &near).n, 0);
        let all_in = Poly::triangle(v(0.0, 0.0, 11.0), v(1.0, 0.0, 12.0), v(0.0, 1.0, 13.0));
        assert_eq!(clip(&all_in, &near).vertices(), all_in.vertices());
    }

    #[test]
    fn shared_edge_crossings_are_bit_identical() {
        let near = Plane {
            a: [0.0, 0.0, 1.0],
            offset: -10.0,
        };
        let (a, b) = (v(0.3, -7.1, 3.3), v(-1.7, 2.9, 977.0));
        let t1 = clip(&Poly::triangle(a, b, v(5.0, 5.0, 50.0)), &near);
        let t2 = clip(&Poly::triangle(b, a, v(-5.0, 5.0, 60.0)), &near);
        // Each clip has two new vertices; exactly one (on edge ab) is common
        // to both, and it must be bitwise equal.
        let common = t1
            .vertices()
            .iter()
            .filter(|p| p.p[2] < 10.0 + 1e-9)
            .filter(|p| t2.vertices().iter().any(|q| q == *p))
            .count();
        assert_eq!(common, 1);
    }
}
