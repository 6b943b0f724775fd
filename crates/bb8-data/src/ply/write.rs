//! Writing a [`Mesh`] as ascii or binary little-endian PLY.
//!
//! Positions and normals are written as `float` when every value survives an
//! f32 round trip (always true for meshes read from `float` files) and as
//! `double` otherwise, so writing never loses precision.

use std::fmt::Write as _;
use std::path::Path;

use super::header::{PlyFormat, Scalar};
use crate::{DataError, Mesh, Result};

/// Encodes `mesh` in `format`. The mesh is validated first; `path` names the
/// destination in errors. Big-endian output is not offered: nothing in the
/// project reads it, and the reader covers it.
pub fn encode_ply(mesh: &Mesh, format: PlyFormat, path: &Path) -> Result<Vec<u8>> {
    mesh.validate(path)?;
    if format == PlyFormat::BinaryBigEndian {
        return Err(DataError::format(
            path,
            "writing binary_big_endian is not supported; use binary_little_endian",
        ));
    }
    let fits_f32 = |v: f64| (v as f32) as f64 == v;
    let pos_ty = if mesh
        .positions_mm
        .iter()
        .all(|p| p.coords.iter().all(|&c| fits_f32(c)))
    {
        Scalar::F32
    } else {
        Scalar::F64
    };
    let normal_ty = match &mesh.normals {
        Some(n) if !n.iter().all(|v| v.iter().all(|&c| fits_f32(c))) => Scalar::F64,
        _ => Scalar::F32,
    };
    let index_ty = if mesh.positions_mm.len() <= i32::MAX as usize {
        Scalar::I32
    } else {
        Scalar::U32
    };

    let mut head = String::new();
    // Writing to a String cannot fail; the results are ignored on purpose.
    let _ = writeln!(head, "ply\nformat {} 1.0", format.keyword());
    let _ = writeln!(head, "comment written by bb8-data");
    if let Some(t) = &mesh.texture_file {
        let _ = writeln!(head, "comment TextureFile {t}");
    }
    let _ = writeln!(head, "element vertex {}", mesh.positions_mm.len());
    for axis in ["x", "y", "z"] {
        let _ = writeln!(head, "property {} {axis}", pos_ty.name());
    }
    if mesh.normals.is_some() {
        for axis in ["nx", "ny", "nz"] {
            let _ = writeln!(head, "property {} {axis}", normal_ty.name());
        }
    }
    if mesh.colors_rgb.is_some() {
        for c in ["red", "green", "blue"] {
            let _ = writeln!(head, "property uchar {c}");
        }
        if mesh.alpha.is_some() {
            let _ = writeln!(head, "property uchar alpha");
        }
    }
    if mesh.uvs.is_some() {
        let _ = writeln!(head, "property float texture_u\nproperty float texture_v");
    }
    let _ = writeln!(head, "element face {}", mesh.faces.len());
    let _ = writeln!(
        head,
        "property list uchar {} vertex_indices",
        index_ty.name()
    );
    if mesh.face_uvs.is_some() {
        let _ = writeln!(head, "property list uchar float texcoord");
    }
    let _ = writeln!(head, "end_header");

    let mut out = head.into_bytes();
    let mut enc = Encoder {
        out: &mut out,
        ascii: format == PlyFormat::Ascii,
        line_start: true,
    };
    for i in 0..mesh.positions_mm.len() {
        for &c in mesh.positions_mm[i].coords.iter() {
            enc.float(c, pos_ty);
        }
        if let Some(n) = &mesh.normals {
            for &c in n[i].iter() {
                enc.float(c, normal_ty);
            }
        }
        if let Some(colors) = &mesh.colors_rgb {
            for &c in &colors[i] {
                enc.u8(c);
            }
            if let Some(alpha) = &mesh.alpha {
                enc.u8(alpha[i]);
            }
        }
        if let Some(uvs) = &mesh.uvs {
            enc.float(uvs[i][0] as f64, Scalar::F32);
            enc.float(uvs[i][1] as f64, Scalar::F32);
        }
        enc.end_line();
    }
    for (f, tri) in mesh.faces.iter().enumerate() {
        enc.u8(3);
        for &v in tri {
            enc.index(v, index_ty);
        }
        if let Some(face_uvs) = &mesh.face_uvs {
            enc.u8(6);
            for uv in &face_uvs[f] {
                enc.float(uv[0] as f64, Scalar::F32);
                enc.float(uv[1] as f64, Scalar::F32);
            }
        }
        enc.end_line();
    }
    Ok(out)
}

/// Writes `mesh` to `path` in `format` (see [`encode_ply`]).
pub fn write_ply(path: impl AsRef<Path>, mesh: &Mesh, format: PlyFormat) -> Result<()> {
    let path = path.as_ref();
    let bytes = encode_ply(mesh, format, path)?;
    std::fs::write(path, bytes).map_err(|e| DataError::io(path, e))
}

/// Appends values in ascii (space separated, one element per line) or
/// binary little endian.
struct Encoder<'a> {
    out: &'a mut Vec<u8>,
    ascii: bool,
    line_start: bool,
}

impl Encoder<'_> {
    fn sep(&mut self) {
        if !self.line_start {
            self.out.push(b' ');
        }
        self.line_start = false;
    }

    fn float(&mut self, v: f64, ty: Scalar) {
        if self.ascii {
            self.sep();
            // Display prints the shortest text that parses back to the same
            // value, so ascii output round-trips exactly.
            let _ = if ty == Scalar::F32 {
                write!(Text(self.out), "{}", v as f32)
            } else {
                write!(Text(self.out), "{v}")
            };
        } else if ty == Scalar::F32 {
            self.out.extend_from_slice(&(v as f32).to_le_bytes());
        } else {
            self.out.extend_from_slice(&v.to_le_bytes());
        }
    }

    fn u8(&mut self, v: u8) {
        if self.ascii {
            self.sep();
            let _ = write!(Text(self.out), "{v}");
        } else {
            self.out.push(v);
        }
    }

    fn index(&mut self, v: u32, ty: Scalar) {
        if self.ascii {
            self.sep();
            let _ = write!(Text(self.out), "{v}");
        } else if ty == Scalar::I32 {
            // `encode_ply` picks I32 only when every index fits.
            self.out.extend_from_slice(&(v as i32).to_le_bytes());
        } else {
            self.out.extend_from_slice(&v.to_le_bytes());
        }
    }

    fn end_line(&mut self) {
        if self.ascii {
            self.out.push(b'\n');
        }
        self.line_start = true;
    }
}

/// `fmt::Write` into a byte vector.
struct Text<'a>(&'a mut Vec<u8>);

impl std::fmt::Write for Text<'_> {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        self.0.extend_from_slice(s.as_bytes());
        Ok(())
    }
}
