//! Tests of the PLY reader and writer: inline fixtures for every feature and
//! defect, round trips, and the project's real meshes (the copies bundled in the repository).

use std::path::{Path, PathBuf};

use bb8_core::nalgebra::{Point3, Vector3};
use proptest::prelude::*;

use super::*;

const P: &str = "fixture.ply";

fn parse(bytes: &[u8]) -> Result<Mesh> {
    parse_ply(bytes, Path::new(P))
}

fn err(bytes: &[u8]) -> String {
    let e = parse(bytes).unwrap_err().to_string();
    assert!(e.starts_with(P), "error does not name the file: {e}");
    e
}

const ASCII_QUAD: &str = "ply
format ascii 1.0
comment a unit square in z = 0 as one quad, plus a stray element
element vertex 4
property float x
property float y
property float z
property float nx
property float ny
property float nz
property uchar red
property uchar green
property uchar blue
property uchar alpha
element face 1
property list uchar int vertex_indices
element material 2
property list uchar float params
property int id
end_header
0 0 0 0 0 1 255 0 0 255
1 0 0 0 0 1 0 255 0 128

1 1 0 0 0 1 0 0 255 0
0 1 0 0 0 1 10 20 30 40
4 0 1 2 3
2 0.5 0.25 7
0 8
";

#[test]
fn ascii_with_normals_colours_polygon_and_unknown_element() {
    let m = parse(ASCII_QUAD.as_bytes()).unwrap();
    assert_eq!(m.positions_mm.len(), 4);
    assert_eq!(m.positions_mm[2], Point3::new(1.0, 1.0, 0.0));
    assert_eq!(m.normals.as_ref().unwrap()[3], Vector3::new(0.0, 0.0, 1.0));
    assert_eq!(m.colors_rgb.as_ref().unwrap()[3], [10, 20, 30]);
    assert_eq!(m.alpha.as_ref().unwrap(), &vec![255, 128, 0, 40]);
    // The quad becomes a fan around corner 0, keeping the winding.
    assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
    assert!(m.uvs.is_none() && m.face_uvs.is_none() && m.texture_file.is_none());
}

/// Builds a binary body value by value.
struct Bin {
    be: bool,
    out: Vec<u8>,
}

impl Bin {
    fn f32(&mut self, v: f32) -> &mut Self {
        let b = if self.be {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        };
        self.out.extend_from_slice(&b);
        self
    }
    fn f64(&mut self, v: f64) -> &mut Self {
        let b = if self.be {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        };
        self.out.extend_from_slice(&b);
        self
    }
    fn i16(&mut self, v: i16) -> &mut Self {
        let b = if self.be {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        };
        self.out.extend_from_slice(&b);
        self
    }
    fn u16(&mut self, v: u16) -> &mut Self {
        let b = if self.be {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        };
        self.out.extend_from_slice(&b);
        self
    }
    fn u32(&mut self, v: u32) -> &mut Self {
        let b = if self.be {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        };
        self.out.extend_from_slice(&b);
        self
    }
    fn i8(&mut self, v: i8) -> &mut Self {
        self.out.push(v as u8);
        self
    }
    fn u8(&mut self, v: u8) -> &mut Self {
        self.out.push(v);
        self
    }
}

/// A binary file exercising every scalar type, skipped scalar and list
/// properties inside the vertex and face elements, an unknown element
/// between them, float colours and `s t` texture coordinates.
fn binary_fixture(be: bool) -> Vec<u8> {
    let fmt = if be {
        "binary_big_endian"
    } else {
        "binary_little_endian"
    };
    let header = format!(
        "ply\nformat {fmt} 1.0\ncomment TextureFile tex.png\n\
         element vertex 3\nproperty double x\nproperty float32 y\nproperty int16 z\n\
         property int8 junk\nproperty list uint16 uint8 tags\n\
         property float red\nproperty float green\nproperty float blue\n\
         property float s\nproperty float t\n\
         element edge 2\nproperty uint v1\nproperty uint v2\nproperty list uchar double w\n\
         element face 1\nproperty ushort flags\nproperty list uint uint vertex_index\n\
         end_header\n"
    );
    let mut b = Bin {
        be,
        out: header.into_bytes(),
    };
    let verts: [(f64, f32, i16); 3] = [(0.25, -1.5, 3), (10.0, 2.0, -4), (-7.5, 0.0, 100)];
    for (k, (x, y, z)) in verts.into_iter().enumerate() {
        b.f64(x).f32(y).i16(z).i8(-1).u16(k as u16);
        for t in 0..k {
            b.u8(t as u8);
        }
        b.f32(1.0)
            .f32(0.5)
            .f32(0.0)
            .f32(k as f32 * 0.25)
            .f32(1.0 - k as f32 * 0.25);
    }
    b.u32(0).u32(1).u8(1).f64(2.0);
    b.u32(1).u32(2).u8(0);
    b.u16(0xffff).u32(3).u32(2).u32(1).u32(0);
    b.out
}

#[test]
fn binary_both_byte_orders_all_types_and_skips() {
    let le = parse(&binary_fixture(false)).unwrap();
    let be = parse(&binary_fixture(true)).unwrap();
    assert_eq!(le, be);
    assert_eq!(le.positions_mm[0], Point3::new(0.25, -1.5, 3.0));
    assert_eq!(le.positions_mm[1], Point3::new(10.0, 2.0, -4.0));
    assert_eq!(le.positions_mm[2], Point3::new(-7.5, 0.0, 100.0));
    // Float colours 1, 0.5, 0 scale to 255, 128, 0.
    assert_eq!(le.colors_rgb.as_ref().unwrap()[1], [255, 128, 0]);
    assert_eq!(le.uvs.as_ref().unwrap()[2], [0.5, 0.5]);
    assert_eq!(le.faces, vec![[2, 1, 0]]);
    assert_eq!(le.texture_file.as_deref(), Some("tex.png"));
}

#[test]
fn face_texcoord_lists_follow_the_fan() {
    let src = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n\
               property float z\nelement face 1\nproperty list uchar uint vertex_indices\n\
               property list uchar float texcoord\nend_header\n\
               0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3 8 0 0 1 0 1 1 0 1\n";
    let m = parse(src.as_bytes()).unwrap();
    assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
    let fu = m.face_uvs.unwrap();
    assert_eq!(fu[1], [[0.0, 0.0], [1.0, 1.0], [0.0, 1.0]]);
}

fn vertex_header(format: &str, nv: usize, nf: usize) -> String {
    format!(
        "ply\nformat {format} 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\n\
         property float z\nelement face {nf}\nproperty list uchar int vertex_indices\nend_header\n"
    )
}

#[test]
fn defects_are_errors_naming_the_file() {
    let h = |nv, nf| vertex_header("ascii", nv, nf);
    let cases: Vec<(String, &str)> = vec![
        ("PLY\n".to_string() + &h(3, 1)[4..], "bad magic"),
        (h(3, 1).replace("end_header\n", ""), "truncated header"),
        (
            h(3, 1).replace("ascii", "binary_middle_endian"),
            "unknown format",
        ),
        (h(3, 1) + "0 0 0\n1 0 0\n", "truncated body"),
        (
            h(3, 1) + "0.0000 0.0000 0\n1.0000 0 0\n",
            "the file ends early",
        ),
        (
            h(3, 1) + "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n9 9 9\n",
            "more data",
        ),
        (h(3, 1) + "0 0 0\n1 0 0\n0 1 0 5\n3 0 1 2\n", "more values"),
        (h(3, 1) + "0 0 0\n1 0\n0 1 0\n3 0 1 2\n", "too few values"),
        (
            h(3, 1) + "0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n",
            "face 0 indexes vertex 3",
        ),
        (h(3, 1) + "0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n", "negative"),
        (h(3, 1) + "0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n", "NaN"),
        (
            h(3, 1) + "0 0 0\n1 inf 0\n0 1 0\n3 0 1 2\n",
            "NaN or infinite",
        ),
        (h(3, 1) + "0 0 0\n1 x 0\n0 1 0\n3 0 1 2\n", "is not a float"),
        (h(3, 1) + "0 0 0\n1 0 0\n0 1 0\n2 0 1\n", "at least 3"),
        (
            h(3, 1) + "0 0 0\n1 0 0\n0 1 0\n300 0 1 2\n",
            "outside the range of uchar",
        ),
        (h(0, 0), "no vertices"),
        (h(3, 0) + "0 0 0\n1 0 0\n0 1 0\n", "no faces"),
        (
            h(1_000_000_000_000, 1) + "0 0 0\n",
            "claiming 1000000000000 instances",
        ),
        (
            h(3, 1).replace("property float z\n", "") + "0 0\n1 0\n0 1\n3 0 1 2\n",
            "need scalar properties x, y and z",
        ),
    ];
    for (bytes, needle) in cases {
        let e = err(bytes.as_bytes());
        assert!(e.contains(needle), "{e:?} lacks {needle:?}");
    }
}

#[test]
fn binary_defects_are_errors() {
    let good = binary_fixture(false);
    // Cut anywhere inside the body: truncated.
    let header_len = good.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    for cut in [header_len, header_len + 1, good.len() - 1] {
        let e = err(&good[..cut]);
        assert!(e.contains("truncated body"), "{e}");
    }
    let mut extra = good.clone();
    extra.extend_from_slice(&[1, 2, 3, 4]);
    assert!(err(&extra).contains("4 bytes after the last element"));
    // A trailing newline is tolerated.
    let mut nl = good.clone();
    nl.push(b'\n');
    parse(&nl).unwrap();
    // A list claiming 2^32-1 items is rejected before reading them.
    let h = "ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\n\
             property float y\nproperty float z\nproperty list uint float w\n\
             element face 1\nproperty list uchar int vertex_indices\nend_header\n";
    let mut b = h.as_bytes().to_vec();
    b.extend_from_slice(&[0; 12]);
    b.extend_from_slice(&u32::MAX.to_le_bytes());
    assert!(err(&b).contains("list length 4294967295 exceeds the bytes left"));
}

fn textured_mesh() -> Mesh {
    Mesh {
        positions_mm: vec![
            Point3::new(0.1, -2.5, 1e-3),
            Point3::new(1.0 / 3.0, 7.0, 123456.789),
            Point3::new(-4.0, 0.0, 9.5),
            Point3::new(2.0, 2.0, 2.0),
        ],
        normals: Some(vec![
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(0.6, 0.8, 0.0),
            Vector3::new(-1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
        ]),
        colors_rgb: Some(vec![[1, 2, 3], [255, 0, 7], [9, 9, 9], [0, 0, 0]]),
        alpha: Some(vec![0, 1, 254, 255]),
        uvs: Some(vec![[0.0, 0.0], [1.0, 0.5], [0.125, 0.75], [0.3, 0.7]]),
        faces: vec![[0, 1, 2], [2, 1, 3]],
        face_uvs: Some(vec![
            [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
            [[0.5, 0.5], [0.25, 0.75], [0.1, 0.2]],
        ]),
        texture_file: Some("tex file.png".into()),
    }
}

#[test]
fn write_read_round_trip_ascii_and_binary() {
    let mut f32_mesh = textured_mesh();
    for p in &mut f32_mesh.positions_mm {
        p.coords = p.coords.map(|c| c as f32 as f64);
    }
    for n in f32_mesh.normals.iter_mut().flatten() {
        *n = n.map(|c| c as f32 as f64);
    }
    for mesh in [textured_mesh(), f32_mesh.clone()] {
        for format in [PlyFormat::Ascii, PlyFormat::BinaryLittleEndian] {
            let bytes = encode_ply(&mesh, format, Path::new(P)).unwrap();
            let back = parse(&bytes).unwrap();
            assert_eq!(back, mesh, "{format:?}");
        }
    }
    // f32-exact positions are written as float, others as double.
    let text = |m: &Mesh| String::from_utf8(encode_ply(m, PlyFormat::Ascii, Path::new(P)).unwrap());
    assert!(text(&f32_mesh).unwrap().contains("property float x"));
    assert!(text(&textured_mesh())
        .unwrap()
        .contains("property double x"));
    // A bare mesh round-trips too, through a real file.
    let bare = Mesh {
        positions_mm: f32_mesh.positions_mm.clone(),
        faces: f32_mesh.faces.clone(),
        ..Mesh::default()
    };
    let dir = scratch_dir("round_trip");
    let path = dir.join("bare.ply");
    write_ply(&path, &bare, PlyFormat::BinaryLittleEndian).unwrap();
    assert_eq!(read_ply(&path).unwrap(), bare);
    // Invalid meshes are refused, naming the destination.
    let mut bad = bare.clone();
    bad.faces[0][0] = 99;
    let e = write_ply(&path, &bad, PlyFormat::Ascii)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("bare.ply") && e.contains("indexes vertex 99"),
        "{e}"
    );
    assert!(encode_ply(&bare, PlyFormat::BinaryBigEndian, &path).is_err());
}

fn scratch_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bb8-ply-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn texture_file_is_sampled_into_vertex_colours() {
    let dir = scratch_dir("texture");
    // 2×1 texture: left red, right blue.
    let mut img = image::RgbImage::new(2, 1);
    img.put_pixel(0, 0, image::Rgb([255, 0, 0]));
    img.put_pixel(1, 0, image::Rgb([0, 0, 255]));
    img.save(dir.join("tex.png")).unwrap();
    let mut mesh = Mesh {
        positions_mm: vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
        ],
        uvs: Some(vec![[0.25, 0.5], [0.75, 0.5], [0.5, 0.5]]),
        faces: vec![[0, 1, 2]],
        texture_file: Some("tex.png".into()),
        ..Mesh::default()
    };
    let path = dir.join("m.ply");
    write_ply(&path, &mesh, PlyFormat::Ascii).unwrap();
    let read = read_ply(&path).unwrap();
    assert_eq!(
        read.colors_rgb.as_deref(),
        Some(&[[255, 0, 0], [0, 0, 255], [128, 0, 128]][..])
    );
    // Stored colours are kept by default, replaced on request.
    mesh.colors_rgb = Some(vec![[7, 7, 7]; 3]);
    write_ply(&path, &mesh, PlyFormat::Ascii).unwrap();
    assert_eq!(read_ply(&path).unwrap().colors_rgb.unwrap()[0], [7, 7, 7]);
    let replace = PlyReadOptions::default().texture(TextureColors::Replace);
    assert_eq!(
        read_ply_with(&path, &replace).unwrap().colors_rgb.unwrap()[0],
        [255, 0, 0]
    );
    // Per-face texcoords: vertex 0 is used at u = 0.25 and u = 0.75 → mean.
    mesh.uvs = None;
    mesh.colors_rgb = None;
    mesh.faces = vec![[0, 1, 2], [0, 2, 1]];
    mesh.face_uvs = Some(vec![
        [[0.25, 0.5], [0.75, 0.5], [0.25, 0.5]],
        [[0.75, 0.5], [0.25, 0.5], [0.75, 0.5]],
    ]);
    write_ply(&path, &mesh, PlyFormat::BinaryLittleEndian).unwrap();
    let c = read_ply(&path).unwrap().colors_rgb.unwrap();
    assert_eq!(c[0], [128, 0, 128]);
    // A missing texture is an error naming the texture.
    mesh.texture_file = Some("missing.jpg".into());
    write_ply(&path, &mesh, PlyFormat::Ascii).unwrap();
    let e = read_ply(&path).unwrap_err().to_string();
    assert!(e.contains("missing.jpg"), "{e}");
    let ignore = PlyReadOptions::default().texture(TextureColors::Ignore);
    assert!(read_ply_with(&path, &ignore).unwrap().colors_rgb.is_none());
}

/// A folder of the repository (the bundled copies of the LM-O models and
/// the extra meshes, so these tests run on a fresh clone).
fn repo(sub: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(sub)
}

#[test]
fn lmo_models_ascii_and_eval_binary() {
    let models = repo("assets/lmo/models");
    let models_eval = repo("testdata/lmo/models_eval");
    // (id, vertices, faces) from the headers.
    let counts = [
        (1, 5841, 11678),
        (5, 22831, 45666),
        (6, 15736, 31468),
        (8, 12655, 25306),
        (9, 7912, 15820),
        (10, 18473, 36942),
        (11, 7479, 14954),
        (12, 15972, 31952),
    ];
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(models.join("models_info.json")).unwrap())
            .unwrap();
    for (id, nv, nf) in counts {
        let m = read_ply(models.join(format!("obj_{id:06}.ply"))).unwrap();
        assert_eq!((m.vertex_count(), m.triangle_count()), (nv, nf), "obj {id}");
        assert!(m.normals.is_some() && m.colors_rgb.is_some());
        // The tight box matches models_info.json (stored to ~1e-6 mm).
        let b = m.bbox_mm().unwrap();
        let e = &info[id.to_string()];
        for (a, key) in ["x", "y", "z"].iter().enumerate() {
            let min = e[format!("min_{key}")].as_f64().unwrap();
            let size = e[format!("size_{key}")].as_f64().unwrap();
            assert!((b.min_mm[a] - min).abs() < 1e-3, "obj {id} min_{key}");
            assert!((b.size_mm()[a] - size).abs() < 1e-3, "obj {id} size_{key}");
        }
        let eval = read_ply(models_eval.join(format!("obj_{id:06}.ply"))).unwrap();
        assert!(eval.normals.is_none() && eval.colors_rgb.is_none());
        let eb = eval.bbox_mm().unwrap();
        assert!((eb.diagonal_mm() - b.diagonal_mm()).abs() < 0.02 * b.diagonal_mm());
        // Ascii → binary → parse is lossless on real data.
        let bytes = encode_ply(&m, PlyFormat::BinaryLittleEndian, Path::new(P)).unwrap();
        assert_eq!(parse(&bytes).unwrap(), m);
    }
}

#[test]
fn extra_meshes_and_their_textures() {
    let dir = repo("assets/meshes");
    for (name, nv, nf) in [("bunny", 1839, 3674), ("teapot", 792, 992)] {
        let m = read_ply(dir.join(format!("{name}.ply"))).unwrap();
        assert_eq!((m.vertex_count(), m.triangle_count()), (nv, nf), "{name}");
    }
    for (name, tex, nv, nf) in [
        ("fuze_mm", "fuze_uv.jpg", 664, 1000),
        ("spot", "spot_texture.png", 3225, 5856),
    ] {
        let path = dir.join(format!("{name}.ply"));
        let stored = read_ply(&path).unwrap();
        assert_eq!((stored.vertex_count(), stored.triangle_count()), (nv, nf));
        assert_eq!(stored.texture_file.as_deref(), Some(tex));
        // The stored colours were sampled from the same texture by the
        // converter: our sampling convention (v up, texel centres) must
        // reproduce them closely.
        let replace = PlyReadOptions::default().texture(TextureColors::Replace);
        let baked = read_ply_with(&path, &replace).unwrap();
        let (a, b) = (stored.colors_rgb.unwrap(), baked.colors_rgb.unwrap());
        let mean_abs = a
            .iter()
            .zip(&b)
            .flat_map(|(x, y)| (0..3).map(move |k| (x[k] as f64 - y[k] as f64).abs()))
            .sum::<f64>()
            / (3 * a.len()) as f64;
        println!("{name}: mean |stored - sampled| = {mean_abs:.2} / 255");
        assert!(mean_abs < MAX_MEAN_TEXTURE_DIFF, "{name}: {mean_abs}");
    }
}

/// Tolerance for the colour check above [8-bit levels]. Measured: 3.7 for
/// fuze (JPEG; decoders and the converter's lookup differ by a few levels),
/// 0.6 for spot (PNG). A wrong convention (v not flipped, texel corners
/// instead of centres on these small textures) gives tens of levels.
const MAX_MEAN_TEXTURE_DIFF: f64 = 8.0;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// Random bytes after a valid magic never panic.
    #[test]
    fn random_bytes_never_panic(tail in proptest::collection::vec(any::<u8>(), 0..512)) {
        let mut bytes = b"ply\n".to_vec();
        bytes.extend_from_slice(&tail);
        let _ = parse(&bytes);
    }

    /// Mutations of valid files (byte flips, cuts, insertions) never panic.
    #[test]
    fn mutated_files_never_panic(
        which in 0usize..3,
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>(), 0u8..3), 1..8),
    ) {
        let mut bytes = match which {
            0 => ASCII_QUAD.as_bytes().to_vec(),
            1 => binary_fixture(false),
            _ => binary_fixture(true),
        };
        for (at, byte, op) in edits {
            if bytes.is_empty() { break; }
            let i = at.index(bytes.len());
            match op {
                0 => bytes[i] = byte,
                1 => bytes.truncate(i),
                _ => bytes.insert(i, byte),
            }
        }
        let _ = parse(&bytes);
    }
}

#[test]
fn fuzz_seed_corpus_is_valid() {
    // The cargo-fuzz seeds must parse, or fuzzing starts from error paths only.
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz/corpus_seed");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let m = read_ply_with(
            &path,
            &PlyReadOptions::default().texture(TextureColors::Ignore),
        )
        .unwrap();
        assert!(m.triangle_count() >= 1);
        n += 1;
    }
    assert!(n >= 3, "{n} seeds in {}", dir.display());
}
