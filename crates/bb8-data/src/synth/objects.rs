//! Loading training objects and occluders from a BOP models folder and
//! other meshes.

use std::path::Path;

use bb8_core::mirror::MirrorPlane;
use bb8_core::nalgebra::Point3;
use bb8_core::symmetry::ContinuousSymmetry as CoreContinuous;
use bb8_core::Symmetry;

use super::scene::{Occluder, SynthObject};
use crate::bop::{read_models_info, ModelInfo};
use crate::mesh::Mesh;
use crate::ply::read_ply;
use crate::{DataError, Result};

/// Names of the LM-O objects (BOP ids).
pub const LMO_NAMES: [(u32, &str); 8] = [
    (1, "ape"),
    (5, "can"),
    (6, "cat"),
    (8, "driller"),
    (9, "duck"),
    (10, "eggbox"),
    (11, "glue"),
    (12, "holepuncher"),
];

/// The name of an LM-O object, or `obj_<id>`.
pub fn object_name(obj_id: u32) -> String {
    LMO_NAMES
        .iter()
        .find(|(id, _)| *id == obj_id)
        .map_or_else(|| format!("obj_{obj_id:06}"), |(_, n)| (*n).to_string())
}

/// Vertices sampled when choosing a mirror plane (brute-force nearest neighbours).
const MIRROR_PROBE_VERTICES: usize = 400;

/// The path of object `obj_id`'s mesh in a BOP models folder.
pub fn model_path(models_dir: &Path, obj_id: u32) -> std::path::PathBuf {
    models_dir.join(format!("obj_{obj_id:06}.ply"))
}

/// Loads the objects `ids` (all when `None`) of a BOP models folder
/// (`models_info.json` and `obj_XXXXXX.ply`), with their symmetry.
pub fn load_bop_objects(models_dir: &Path, ids: Option<&[u32]>) -> Result<Vec<SynthObject>> {
    let info_path = models_dir.join("models_info.json");
    let infos = read_models_info(&info_path)?;
    let ids: Vec<u32> = match ids {
        Some(ids) => ids.to_vec(),
        None => infos.keys().copied().collect(),
    };
    let mut out = Vec::with_capacity(ids.len());
    for id in ids {
        let info = infos.get(&id).ok_or_else(|| {
            DataError::format(&info_path, format!("no object {id} in models_info.json"))
        })?;
        let path = model_path(models_dir, id);
        let mesh = read_ply(&path)?;
        let symmetry = symmetry_of(info, &mesh)
            .map_err(|e| DataError::geom(&info_path, format!("object {id} symmetry"), e))?;
        out.push(SynthObject {
            obj_id: id,
            mesh,
            bbox: info.bbox,
            diameter_mm: info.diameter_mm,
            symmetry,
        });
    }
    Ok(out)
}

/// The symmetry of a BOP object, with the mirror plane that best matches the
/// mesh (paper §3.3 mirrors the window; that needs a mirror plane of the
/// object containing its symmetry axis).
pub fn symmetry_of(
    info: &ModelInfo,
    mesh: &Mesh,
) -> std::result::Result<Symmetry, bb8_core::GeomError> {
    if !info.is_symmetric() {
        return Ok(Symmetry::None);
    }
    let cont: Vec<CoreContinuous> = info
        .symmetries_continuous
        .iter()
        .map(|c| CoreContinuous {
            axis: c.axis,
            offset_mm: c.offset_mm,
        })
        .collect();
    let mut best: Option<(f64, Symmetry)> = None;
    for plane in [MirrorPlane::X, MirrorPlane::Y, MirrorPlane::Z] {
        // Planes that do not contain the axis are rejected by the constructor.
        let Ok(s) = Symmetry::from_bop(&info.symmetries_discrete, &cont, plane) else {
            continue;
        };
        let err = mirror_error_mm(mesh, plane);
        if best.as_ref().is_none_or(|(e, _)| err < *e) {
            best = Some((err, s));
        }
    }
    best.map(|(_, s)| s).ok_or(bb8_core::GeomError::BadSymmetry)
}

/// Mean distance \[mm\] from reflected sample vertices to their nearest vertex.
pub fn mirror_error_mm(mesh: &Mesh, plane: MirrorPlane) -> f64 {
    let v = &mesh.positions_mm;
    if v.is_empty() {
        return f64::INFINITY;
    }
    let step = (v.len() / MIRROR_PROBE_VERTICES).max(1);
    let a = plane.axis_index();
    let mut sum = 0.0;
    let mut n = 0usize;
    for p in v.iter().step_by(step) {
        let mut q: Point3<f64> = *p;
        q[a] = -q[a];
        let d2 = v
            .iter()
            .map(|w| (w - q).norm_squared())
            .fold(f64::INFINITY, f64::min);
        sum += d2.sqrt();
        n += 1;
    }
    sum / n as f64
}

/// Grid cells across an occluder's box diagonal when it is simplified: an
/// occluder only needs its silhouette and rough shading, not 40k triangles.
pub const OCCLUDER_GRID_CELLS: f64 = 24.0;

/// Simplifies a mesh by vertex clustering: vertices in the same cube of side
/// `cell_mm` merge into their mean (colours averaged), triangles that
/// collapse are dropped. Normals are dropped (the renderer uses face normals).
pub fn cluster_vertices(mesh: &Mesh, cell_mm: f64) -> Mesh {
    use std::collections::HashMap;
    if !(cell_mm.is_finite() && cell_mm > 0.0) || mesh.positions_mm.is_empty() {
        return mesh.clone();
    }
    let key = |p: &Point3<f64>| {
        (
            (p.x / cell_mm).floor() as i64,
            (p.y / cell_mm).floor() as i64,
            (p.z / cell_mm).floor() as i64,
        )
    };
    let mut cell_of: HashMap<(i64, i64, i64), u32> = HashMap::new();
    let mut remap = Vec::with_capacity(mesh.positions_mm.len());
    let mut sums: Vec<([f64; 3], [f64; 3], u32)> = Vec::new();
    for (i, p) in mesh.positions_mm.iter().enumerate() {
        let next = sums.len() as u32;
        let c = *cell_of.entry(key(p)).or_insert(next);
        if c == next {
            sums.push(([0.0; 3], [0.0; 3], 0));
        }
        let e = &mut sums[c as usize];
        for a in 0..3 {
            e.0[a] += p[a];
        }
        if let Some(col) = mesh.colors_rgb.as_ref().and_then(|cs| cs.get(i)) {
            for (acc, v) in e.1.iter_mut().zip(col) {
                *acc += f64::from(*v);
            }
        }
        e.2 += 1;
        remap.push(c);
    }
    let positions_mm = sums
        .iter()
        .map(|(p, _, n)| Point3::new(p[0], p[1], p[2]) / f64::from(*n))
        .collect();
    let colors_rgb = mesh.colors_rgb.as_ref().map(|_| {
        sums.iter()
            .map(|(_, c, n)| c.map(|v| (v / f64::from(*n)).round().clamp(0.0, 255.0) as u8))
            .collect()
    });
    let mut seen = std::collections::HashSet::new();
    let faces = mesh
        .faces
        .iter()
        .map(|f| f.map(|v| remap[v as usize]))
        .filter(|f| f[0] != f[1] && f[1] != f[2] && f[0] != f[2])
        .filter(|f| {
            let mut k = *f;
            k.sort_unstable();
            seen.insert(k)
        })
        .collect();
    Mesh {
        positions_mm,
        colors_rgb,
        faces,
        ..Default::default()
    }
}

/// Occluders: every mesh of `paths` with its size (`None` keeps a mesh in
/// mm, `Some(d)` scales a unitless mesh to a box diagonal of `d` mm).
pub fn load_occluders(paths: &[(std::path::PathBuf, Option<f64>)]) -> Result<Vec<Occluder>> {
    paths
        .iter()
        .map(|(p, d)| {
            let occ =
                Occluder::new(read_ply(p)?, *d).map_err(|e| DataError::geom(p, "occluder", e))?;
            let simple = cluster_vertices(&occ.mesh, 2.0 * occ.radius_mm / OCCLUDER_GRID_CELLS);
            Occluder::new(simple, None).map_err(|e| DataError::geom(p, "simplified occluder", e))
        })
        .collect()
}

/// The bundled occluders: the extra meshes of `assets/meshes` at
/// LM-O-like sizes, plus the LM-O objects other than `exclude`.
pub fn default_occluders(
    assets_dir: &Path,
    lmo_models: &Path,
    exclude: &[u32],
) -> Result<Vec<Occluder>> {
    let m = assets_dir.join("meshes");
    let mut list = vec![
        (m.join("bunny.ply"), Some(150.0)),
        (m.join("teapot.ply"), Some(180.0)),
        (m.join("fuze_mm.ply"), None),
        (m.join("spot.ply"), Some(160.0)),
    ];
    for (id, _) in LMO_NAMES {
        if !exclude.contains(&id) {
            list.push((model_path(lmo_models, id), None));
        }
    }
    load_occluders(&list)
}

/// Procedural distractors in the default set (see [`default_distractors`]).
pub const DEFAULT_PRIMITIVE_DISTRACTORS: usize = 24;
/// Seed of the default procedural distractors.
const PRIMITIVE_SEED: u64 = 0x00bb_8d15;

/// The default unlabelled clutter: the `occluders` (other meshes, LM-O
/// objects that are not targets) plus [`DEFAULT_PRIMITIVE_DISTRACTORS`]
/// procedural boxes, cylinders and ellipsoids.
pub fn default_distractors(occluders: &[Occluder]) -> Result<Vec<Occluder>> {
    let mut list = occluders.to_vec();
    let prims =
        super::primitives::primitive_distractors(DEFAULT_PRIMITIVE_DISTRACTORS, PRIMITIVE_SEED)
            .map_err(|e| DataError::geom(Path::new("<procedural distractors>"), "distractor", e))?;
    list.extend(prims);
    Ok(list)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assets() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets")
    }

    #[test]
    fn loads_lmo_objects_with_their_symmetries() {
        let objs = load_bop_objects(&assets().join("lmo/models"), Some(&[1, 10, 11])).unwrap();
        assert_eq!(objs.len(), 3);
        assert_eq!(objs[0].symmetry, Symmetry::None);
        for o in &objs[1..] {
            let axis = o.symmetry.axis().expect("eggbox and glue are symmetric");
            assert!(axis.axis_obj.z.abs() > 0.99);
            assert_eq!(
                o.symmetry
                    .angle_of_symmetry_rad()
                    .map(|a| (a - core::f64::consts::PI).abs() < 1e-9),
                Some(true)
            );
        }
        assert_eq!(object_name(10), "eggbox");
        assert_eq!(object_name(42), "obj_000042");
    }

    #[test]
    fn missing_objects_are_errors() {
        let err = load_bop_objects(&assets().join("lmo/models"), Some(&[77])).unwrap_err();
        assert!(err.to_string().contains("77"), "{err}");
    }

    #[test]
    fn clustering_keeps_the_shape_and_cuts_triangles() {
        let mesh = read_ply(assets().join("lmo/models/obj_000005.ply")).unwrap();
        let b = mesh.bbox_mm().unwrap();
        let simple = cluster_vertices(&mesh, b.diagonal_mm() / OCCLUDER_GRID_CELLS);
        assert!(
            simple.faces.len() * 5 < mesh.faces.len(),
            "{} -> {}",
            mesh.faces.len(),
            simple.faces.len()
        );
        let sb = simple.bbox_mm().unwrap();
        assert!((sb.size_mm() - b.size_mm()).amax() < b.diagonal_mm() / OCCLUDER_GRID_CELLS * 2.0);
        assert!(simple.validate(Path::new("simple")).is_ok());
    }

    #[test]
    fn default_occluders_load() {
        let occ = default_occluders(&assets(), &assets().join("lmo/models"), &[1]).unwrap();
        assert_eq!(occ.len(), 4 + 7);
        assert!(occ
            .iter()
            .all(|o| o.radius_mm > 20.0 && o.radius_mm < 200.0));
    }
}
