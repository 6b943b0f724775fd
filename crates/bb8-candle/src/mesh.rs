//! The object meshes of a weights set (format 1.1, `weights_format/SPEC.md`):
//! per object, the simplified mesh that the refiners were trained on and that
//! run time renders at the current pose estimate (paper §3.4, Eq. 5–6).
//!
//! Tensors `mesh.<obj_id>.vertices_mm` `[n, 3]` F32, `mesh.<obj_id>.faces`
//! `[m, 3]` U32 and, optionally, `mesh.<obj_id>.colors` `[n, 3]` U8. Vertex
//! positions are kept as the f32 values of the file and widened to f64 once,
//! so training (which builds the mesh with [`ObjectMesh::from_f64`]) and run
//! time (which reads it back) render exactly the same numbers.

use bb8_core::nalgebra::Point3;
use bb8_core::render::{face_neighbours, HalfEdge, MeshRef};
use bb8_core::Bbox3;

use crate::{Error, Result};

/// Prefix of every mesh tensor name.
pub const MESH_PREFIX: &str = "mesh.";
/// Name suffix of the vertex positions \[mm\], `[n, 3]` F32.
pub const VERTICES_PART: &str = "vertices_mm";
/// Name suffix of the triangles, `[m, 3]` U32 vertex indices.
pub const FACES_PART: &str = "faces";
/// Name suffix of the optional vertex colours, `[n, 3]` U8 RGB.
pub const COLORS_PART: &str = "colors";

/// How far a vertex may lie outside its object's 3D box, as a fraction of the
/// object's diameter: vertex clustering keeps vertices inside the convex hull
/// of the original ones, so only the f32 rounding and BOP's rounding of the
/// box remain; a mesh in metres or of another object fails by far.
pub const MESH_BOX_TOL_FRACTION: f64 = 0.01;

/// The tensor name of part `part` of object `obj_id`'s mesh.
pub fn tensor_name(obj_id: u32, part: &str) -> String {
    format!("{MESH_PREFIX}{obj_id}.{part}")
}

/// A checked triangle mesh of one object, in the object frame \[mm\].
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectMesh {
    vertices_mm: Vec<[f32; 3]>,
    positions_mm: Vec<Point3<f64>>,
    faces: Vec<[u32; 3]>,
    colors_rgb: Option<Vec<[u8; 3]>>,
    /// The faces across each face's edges, for contour silhouettes
    /// ([`bb8_core::face_neighbours`]).
    neighbours: Vec<[u32; 3]>,
}

impl ObjectMesh {
    /// A mesh from stored values: at least one vertex and one face, every
    /// index below the vertex count, finite positions, one colour per vertex.
    /// Errors name the problem ([`Error::BadMesh`] with `obj_id`).
    pub fn new(
        obj_id: u32,
        vertices_mm: Vec<[f32; 3]>,
        faces: Vec<[u32; 3]>,
        colors_rgb: Option<Vec<[u8; 3]>>,
    ) -> Result<Self> {
        let bad = |what: String| Error::BadMesh { obj_id, what };
        if vertices_mm.is_empty() || faces.is_empty() {
            return Err(bad(format!(
                "{} vertices and {} faces; a mesh needs at least one of each",
                vertices_mm.len(),
                faces.len()
            )));
        }
        let n = vertices_mm.len();
        if u32::try_from(n).is_err() {
            return Err(bad(format!("{n} vertices do not fit u32 indices")));
        }
        if let Some((f, i)) = faces
            .iter()
            .enumerate()
            .find_map(|(f, t)| t.iter().find(|&&i| i as usize >= n).map(|&i| (f, i)))
        {
            return Err(bad(format!(
                "face {f} uses vertex {i}, but there are only {n} vertices"
            )));
        }
        if let Some(v) = vertices_mm
            .iter()
            .position(|p| !p.iter().all(|c| c.is_finite()))
        {
            return Err(bad(format!("vertex {v} is not finite")));
        }
        if let Some(c) = &colors_rgb {
            if c.len() != n {
                return Err(bad(format!("{} colours for {n} vertices", c.len())));
            }
        }
        let positions_mm: Vec<Point3<f64>> = vertices_mm
            .iter()
            .map(|p| Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
            .collect();
        let mut neighbours = vec![[0; 3]; faces.len()];
        let mut half_edges = vec![HalfEdge::default(); 3 * faces.len()];
        let mesh = MeshRef::new(&positions_mm, &faces)?;
        face_neighbours(&mesh, &mut half_edges, &mut neighbours)?;
        Ok(Self {
            vertices_mm,
            positions_mm,
            faces,
            colors_rgb,
            neighbours,
        })
    }

    /// A mesh from f64 positions \[mm\] (rounded to the f32 values a file
    /// stores, so that what is rendered before and after writing is the same).
    pub fn from_f64(
        obj_id: u32,
        positions_mm: &[Point3<f64>],
        faces: Vec<[u32; 3]>,
        colors_rgb: Option<Vec<[u8; 3]>>,
    ) -> Result<Self> {
        let v = positions_mm
            .iter()
            .map(|p| [p.x as f32, p.y as f32, p.z as f32])
            .collect();
        Self::new(obj_id, v, faces, colors_rgb)
    }

    /// Vertex positions as stored (f32) \[mm\].
    pub fn vertices_mm(&self) -> &[[f32; 3]] {
        &self.vertices_mm
    }

    /// Vertex positions widened to f64 \[mm\], what the rasterizer uses.
    pub fn positions_mm(&self) -> &[Point3<f64>] {
        &self.positions_mm
    }

    /// Triangles (vertex index triples).
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }

    /// For each face, the face across each of its edges, or
    /// [`bb8_core::render::NO_NEIGHBOUR`] ([`bb8_core::face_neighbours`]):
    /// the table [`bb8_core::render_silhouette`] takes.
    pub fn face_neighbours(&self) -> &[[u32; 3]] {
        &self.neighbours
    }

    /// Vertex colours (8-bit RGB), if the mesh has them.
    pub fn colors_rgb(&self) -> Option<&[[u8; 3]]> {
        self.colors_rgb.as_deref()
    }

    /// The mesh as bb8-core's renderer input (no normals: the rasterizer
    /// lights each triangle with its face normal).
    pub fn mesh_ref(&self) -> Result<MeshRef<'_>> {
        let m = MeshRef::new(&self.positions_mm, &self.faces)?;
        Ok(match &self.colors_rgb {
            Some(c) => m.with_colors(c)?,
            None => m,
        })
    }

    /// Checks that every vertex lies in `bbox` grown by
    /// [`MESH_BOX_TOL_FRACTION`] × `diameter_mm` (catches a mesh in other
    /// units or of another object).
    pub fn check_inside(&self, obj_id: u32, bbox: &Bbox3, diameter_mm: f64) -> Result<()> {
        let tol = MESH_BOX_TOL_FRACTION * diameter_mm;
        let (lo, hi) = (bbox.min_mm, bbox.max_mm);
        for (i, p) in self.positions_mm.iter().enumerate() {
            let out = (0..3)
                .map(|a| (lo[a] - p[a]).max(p[a] - hi[a]))
                .fold(0.0, f64::max);
            if out > tol {
                return Err(Error::BadMesh {
                    obj_id,
                    what: format!(
                        "vertex {i} lies {out:.3} mm outside the object's box (tolerance {tol:.3} mm): \
                         wrong units or another object's mesh?"
                    ),
                });
            }
        }
        Ok(())
    }

    /// The tensors of this mesh, named as the format says, for writing.
    pub fn to_tensors(&self, obj_id: u32) -> Result<Vec<(String, candle_core::Tensor)>> {
        use candle_core::{Device, Tensor};
        let dev = Device::Cpu;
        let (n, m) = (self.vertices_mm.len(), self.faces.len());
        let mut out = vec![
            (
                tensor_name(obj_id, VERTICES_PART),
                Tensor::from_vec(self.vertices_mm.concat(), (n, 3), &dev)?,
            ),
            (
                tensor_name(obj_id, FACES_PART),
                Tensor::from_vec(self.faces.concat(), (m, 3), &dev)?,
            ),
        ];
        if let Some(c) = &self.colors_rgb {
            out.push((
                tensor_name(obj_id, COLORS_PART),
                Tensor::from_vec(c.concat(), (n, 3), &dev)?,
            ));
        }
        Ok(out)
    }
}

/// The stored parts of one mesh, as found in a file.
#[derive(Default)]
pub(crate) struct MeshViews<'a> {
    pub vertices: Option<(String, safetensors::tensor::TensorView<'a>)>,
    pub faces: Option<(String, safetensors::tensor::TensorView<'a>)>,
    pub colors: Option<(String, safetensors::tensor::TensorView<'a>)>,
}

/// Checks a stored part's dtype and `[rows, 3]` shape (`rows` fixed when
/// given) and returns its rows.
fn part_rows(
    obj_id: u32,
    name: &str,
    view: &safetensors::tensor::TensorView<'_>,
    dtype: safetensors::Dtype,
    rows: Option<usize>,
) -> Result<usize> {
    if view.dtype() != dtype {
        return Err(Error::BadMesh {
            obj_id,
            what: format!(
                "`{name}` has dtype {:?}; it must be {dtype:?}",
                view.dtype()
            ),
        });
    }
    let shape = view.shape();
    let want = rows.unwrap_or_else(|| shape.first().copied().unwrap_or(0));
    if shape != [want, 3] {
        return Err(Error::BadShape {
            name: name.into(),
            expected: vec![want, 3],
            got: shape.to_vec(),
        });
    }
    Ok(want)
}

impl MeshViews<'_> {
    /// Decodes and checks the mesh of object `obj_id`.
    pub(crate) fn decode(&self, obj_id: u32) -> Result<ObjectMesh> {
        use safetensors::Dtype;
        let missing = |part: &str| Error::MissingTensor {
            name: tensor_name(obj_id, part),
        };
        let (vn, v) = self
            .vertices
            .as_ref()
            .ok_or_else(|| missing(VERTICES_PART))?;
        let (fname, f) = self.faces.as_ref().ok_or_else(|| missing(FACES_PART))?;
        let n = part_rows(obj_id, vn, v, Dtype::F32, None)?;
        part_rows(obj_id, fname, f, Dtype::U32, None)?;
        let words = |b: &[u8]| -> Vec<[u8; 4]> {
            b.chunks_exact(4)
                .map(|c| [c[0], c[1], c[2], c[3]])
                .collect()
        };
        let vf: Vec<f32> = words(v.data())
            .into_iter()
            .map(f32::from_le_bytes)
            .collect();
        let fi: Vec<u32> = words(f.data())
            .into_iter()
            .map(u32::from_le_bytes)
            .collect();
        let vertices = vf.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let faces = fi.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let colors = match &self.colors {
            None => None,
            Some((cn, c)) => {
                part_rows(obj_id, cn, c, Dtype::U8, Some(n))?;
                Some(
                    c.data()
                        .chunks_exact(3)
                        .map(|c| [c[0], c[1], c[2]])
                        .collect(),
                )
            }
        };
        ObjectMesh::new(obj_id, vertices, faces, colors)
    }
}

/// Splits a mesh tensor name into its object id and part, or `None` when the
/// name is not a mesh tensor.
pub fn parse_tensor_name(name: &str) -> Option<(Option<u32>, &str)> {
    let rest = name.strip_prefix(MESH_PREFIX)?;
    let (id, part) = rest.split_once('.').unwrap_or((rest, ""));
    Some((id.parse().ok(), part))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tri() -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        (
            vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            vec![[0, 1, 2]],
        )
    }

    #[test]
    fn checks_indices_finiteness_and_colours() {
        let (v, f) = tri();
        assert!(ObjectMesh::new(1, v.clone(), f.clone(), None).is_ok());
        let e = ObjectMesh::new(1, v.clone(), vec![[0, 1, 3]], None).unwrap_err();
        assert!(e.to_string().contains("vertex 3"), "{e}");
        let mut nan = v.clone();
        nan[1][2] = f32::NAN;
        let e = ObjectMesh::new(1, nan, f.clone(), None).unwrap_err();
        assert!(e.to_string().contains("vertex 1 is not finite"), "{e}");
        let e = ObjectMesh::new(1, v.clone(), vec![], None).unwrap_err();
        assert!(e.to_string().contains("0 faces"), "{e}");
        let e = ObjectMesh::new(1, v, f, Some(vec![[0; 3]; 2])).unwrap_err();
        assert!(e.to_string().contains("2 colours for 3 vertices"), "{e}");
    }

    #[test]
    fn f64_positions_are_rounded_once() {
        let p = [
            Point3::new(0.1, 0.2, 0.3),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
        ];
        let m = ObjectMesh::from_f64(1, &p, vec![[0, 1, 2]], None).unwrap();
        assert_eq!(m.positions_mm()[0].x, f64::from(0.1f32));
        let again = ObjectMesh::new(1, m.vertices_mm().to_vec(), m.faces().to_vec(), None).unwrap();
        assert_eq!(again, m);
    }

    #[test]
    fn names_round_trip() {
        assert_eq!(tensor_name(12, FACES_PART), "mesh.12.faces");
        assert_eq!(
            parse_tensor_name("mesh.12.faces"),
            Some((Some(12), "faces"))
        );
        assert_eq!(parse_tensor_name("mesh.x.faces"), Some((None, "faces")));
        assert_eq!(parse_tensor_name("corners.fc.0.weight"), None);
    }
}
