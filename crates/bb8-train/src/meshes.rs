//! The render meshes of a weights set: each object's mesh simplified by
//! vertex clustering (`bb8_data::synth::objects::cluster_vertices`) to at most
//! [`MAX_RENDER_TRIANGLES`] triangles. The refiners are trained on renders of
//! exactly these meshes (rounded to the f32 values the file stores) and the
//! pipeline renders them from the weights file, so both see the same pixels.

use std::collections::BTreeMap;

use bb8_candle::mesh::ObjectMesh;
use bb8_data::synth::objects::cluster_vertices;
use bb8_data::synth::{SceneGenerator, SynthObject};
use candle_core::{Error, Result};

/// Most triangles of a render mesh: a 64×64 refiner window shows about 2000
/// pixels of an object, so finer detail is invisible, and the refinement
/// iteration's 2 ms budget (issue 4) leaves well under a millisecond for the
/// render (LM-O ape, 11 678 triangles: 0.58 ms at 128×128).
pub const MAX_RENDER_TRIANGLES: usize = 3000;

/// The first clustering cell is the diameter over this (about 1 mm for the
/// LM-O objects); it then grows by [`CELL_GROWTH`] until the mesh is small
/// enough.
const START_CELLS_PER_DIAMETER: f64 = 200.0;
/// Growth of the clustering cell per try.
const CELL_GROWTH: f64 = 1.15;
/// Tries before giving up (the cell then spans the whole object many times over).
const MAX_TRIES: usize = 64;

/// The render mesh of `obj`: its mesh when already small enough, else the
/// finest vertex clustering with at most [`MAX_RENDER_TRIANGLES`] triangles.
/// Normals are dropped (the rasterizer lights each face with its normal).
pub fn render_mesh(obj: &SynthObject) -> Result<ObjectMesh> {
    let err = |e: bb8_candle::Error| Error::msg(format!("object {}: {e}", obj.obj_id));
    let m = &obj.mesh;
    if m.faces.len() <= MAX_RENDER_TRIANGLES {
        return ObjectMesh::from_f64(
            obj.obj_id,
            &m.positions_mm,
            m.faces.clone(),
            m.colors_rgb.clone(),
        )
        .map_err(err);
    }
    let mut cell_mm = obj.diameter_mm / START_CELLS_PER_DIAMETER;
    for _ in 0..MAX_TRIES {
        let s = cluster_vertices(m, cell_mm);
        if s.faces.len() <= MAX_RENDER_TRIANGLES && !s.faces.is_empty() {
            return ObjectMesh::from_f64(obj.obj_id, &s.positions_mm, s.faces, s.colors_rgb)
                .map_err(err);
        }
        cell_mm *= CELL_GROWTH;
    }
    Err(Error::msg(format!(
        "object {}: no clustering of its {} triangles gives 1..={MAX_RENDER_TRIANGLES}",
        obj.obj_id,
        m.faces.len()
    )))
}

/// The render meshes of every object of `gen`, by BOP id.
pub fn render_meshes(gen: &SceneGenerator) -> Result<BTreeMap<u32, ObjectMesh>> {
    gen.objects()
        .iter()
        .map(|o| Ok((o.obj_id, render_mesh(o)?)))
        .collect()
}
