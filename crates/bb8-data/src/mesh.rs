//! A triangle mesh as read from a PLY file: vertex positions and optional
//! per-vertex normals, colours and texture coordinates, and index triples.
//!
//! Units: positions are in the file's unit. The project's meshes (BOP models,
//! `fuze_mm.ply`) are in millimetres, which is what the `_mm` names assume;
//! unitless meshes (the Stanford bunny, the Utah teapot, Spot) must be
//! brought to millimetres with [`Mesh::scale`] before use.
//! Frame: the object frame of the model (BOP: origin at the centre of the 3D
//! bounding box), as stored; nothing is re-centred.

use std::path::Path;

use bb8_core::nalgebra::{Point3, Vector3};
use bb8_core::{Bbox3, GeomError};

use crate::{DataError, Result};

/// A triangle mesh with optional per-vertex attributes.
///
/// Every `Some` attribute vector has one entry per vertex; [`Mesh::validate`]
/// checks this and the other invariants that the readers guarantee.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Mesh {
    /// Vertex positions in the object frame \[mm\] (see the module doc on units).
    pub positions_mm: Vec<Point3<f64>>,
    /// Per-vertex normals in the object frame (unit length as stored; not
    /// re-normalised).
    pub normals: Option<Vec<Vector3<f64>>>,
    /// Per-vertex colours, 8-bit sRGB as stored.
    pub colors_rgb: Option<Vec<[u8; 3]>>,
    /// Per-vertex alpha, when the file has an `alpha` property.
    pub alpha: Option<Vec<u8>>,
    /// Per-vertex texture coordinates `[u, v]`, OpenGL convention (v = 0 at
    /// the bottom row of the image).
    pub uvs: Option<Vec<[f32; 2]>>,
    /// Triangles as vertex index triples; polygons are split into fans.
    pub faces: Vec<[u32; 3]>,
    /// Per-triangle-corner texture coordinates (PLY face `texcoord` lists),
    /// one entry per face, same convention as `uvs`.
    pub face_uvs: Option<Vec<[[f32; 2]; 3]>>,
    /// The texture image named by a `comment TextureFile NAME` header line,
    /// relative to the PLY file's folder.
    pub texture_file: Option<String>,
}

impl Mesh {
    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.positions_mm.len()
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.faces.len()
    }

    /// The tight axis-aligned box of the vertices \[mm\].
    pub fn bbox_mm(&self) -> std::result::Result<Bbox3, GeomError> {
        Bbox3::from_points(&self.positions_mm)
    }

    /// Multiplies every position by `factor` (for instance metres → mm with
    /// 1000). Errors with [`GeomError::OutOfRange`] unless `factor` is finite
    /// and > 0, so the orientation of the triangles is kept.
    pub fn scale(&mut self, factor: f64) -> std::result::Result<(), GeomError> {
        if !(factor.is_finite() && factor > 0.0) {
            return Err(GeomError::OutOfRange);
        }
        for p in &mut self.positions_mm {
            p.coords *= factor;
        }
        Ok(())
    }

    /// Checks the invariants: at least one vertex and one face, every index
    /// in range, finite positions, normals and texture coordinates, and one
    /// attribute entry per vertex (per face for `face_uvs`). `path` names the
    /// file in the error.
    pub fn validate(&self, path: &Path) -> Result<()> {
        let n = self.positions_mm.len();
        if n == 0 {
            return Err(DataError::format(path, "mesh has no vertices"));
        }
        if self.faces.is_empty() {
            return Err(DataError::format(path, "mesh has no faces"));
        }
        if let Some(i) = self
            .positions_mm
            .iter()
            .position(|p| !p.coords.iter().all(|c| c.is_finite()))
        {
            return Err(DataError::format(
                path,
                format!("vertex {i} has a NaN or infinite coordinate"),
            ));
        }
        check_len(path, "normals", self.normals.as_ref().map(Vec::len), n)?;
        check_len(path, "colours", self.colors_rgb.as_ref().map(Vec::len), n)?;
        check_len(path, "alpha", self.alpha.as_ref().map(Vec::len), n)?;
        check_len(
            path,
            "texture coordinates",
            self.uvs.as_ref().map(Vec::len),
            n,
        )?;
        check_len(
            path,
            "face texture coordinates",
            self.face_uvs.as_ref().map(Vec::len),
            self.faces.len(),
        )?;
        if let Some(normals) = &self.normals {
            if let Some(i) = normals
                .iter()
                .position(|v| !v.iter().all(|c| c.is_finite()))
            {
                return Err(DataError::format(
                    path,
                    format!("normal {i} is NaN or infinite"),
                ));
            }
        }
        let uv_ok = |uv: &[f32; 2]| uv[0].is_finite() && uv[1].is_finite();
        if self.uvs.iter().flatten().any(|uv| !uv_ok(uv))
            || self
                .face_uvs
                .iter()
                .flatten()
                .flatten()
                .any(|uv| !uv_ok(uv))
        {
            return Err(DataError::format(
                path,
                "a texture coordinate is NaN or infinite",
            ));
        }
        if let Some((f, v)) = self
            .faces
            .iter()
            .enumerate()
            .find_map(|(f, tri)| tri.iter().find(|&&v| v as usize >= n).map(|&v| (f, v)))
        {
            return Err(DataError::format(
                path,
                format!("face {f} indexes vertex {v}, but there are {n} vertices"),
            ));
        }
        Ok(())
    }
}

fn check_len(path: &Path, what: &str, got: Option<usize>, expected: usize) -> Result<()> {
    match got {
        Some(len) if len != expected => Err(DataError::format(
            path,
            format!("{len} {what} for {expected} entries"),
        )),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetra() -> Mesh {
        Mesh {
            positions_mm: vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
                Point3::new(0.0, 0.0, 1.0),
            ],
            faces: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
            ..Mesh::default()
        }
    }

    #[test]
    fn validate_accepts_a_good_mesh_and_names_each_defect() {
        let p = Path::new("t.ply");
        tetra().validate(p).unwrap();
        let mut m = tetra();
        m.faces[2][1] = 4;
        let e = m.validate(p).unwrap_err().to_string();
        assert!(
            e.contains("t.ply") && e.contains("face 2 indexes vertex 4"),
            "{e}"
        );
        let mut m = tetra();
        m.positions_mm[1].y = f64::NAN;
        assert!(m.validate(p).unwrap_err().to_string().contains("vertex 1"));
        let mut m = tetra();
        m.colors_rgb = Some(vec![[0, 0, 0]; 3]);
        assert!(m.validate(p).unwrap_err().to_string().contains("3 colours"));
        let mut m = tetra();
        m.faces.clear();
        assert!(m.validate(p).unwrap_err().to_string().contains("no faces"));
    }

    #[test]
    fn scale_and_bbox() {
        let mut m = tetra();
        m.scale(1000.0).unwrap();
        let b = m.bbox_mm().unwrap();
        assert_eq!(b.max_mm, Point3::new(1000.0, 1000.0, 1000.0));
        assert_eq!(m.scale(0.0), Err(GeomError::OutOfRange));
        assert_eq!(m.scale(f64::NAN), Err(GeomError::OutOfRange));
    }
}
