//! The PLY body: decoding the elements declared in the header into a [`Mesh`].
//!
//! One generic loop reads every element through a [`Source`] (ascii lines or
//! packed binary of either byte order), so unknown elements and properties
//! are skipped with exactly the bytes or tokens they occupy.

use bb8_core::nalgebra::{Point3, Vector3};

use super::header::{Element, Header, PlyFormat, PropKind, Scalar};
use crate::Mesh;

/// Names accepted for each vertex attribute (PLY has no standard; these are
/// the spellings of VCG/MeshLab, rply, trimesh, Open3D and Blender).
const VERTEX_NAMES: [&[&str]; SLOT_COUNT] = [
    &["x"],
    &["y"],
    &["z"],
    &["nx"],
    &["ny"],
    &["nz"],
    &["red", "diffuse_red", "r"],
    &["green", "diffuse_green", "g"],
    &["blue", "diffuse_blue", "b"],
    &["alpha", "diffuse_alpha", "a"],
    &["texture_u", "u", "s", "texture_s"],
    &["texture_v", "v", "t", "texture_t"],
];

/// Names of the face index list.
const FACE_INDEX_NAMES: &[&str] = &["vertex_indices", "vertex_index"];
/// Names of the per-face texture coordinate list (2 floats per corner).
const FACE_TEXCOORD_NAMES: &[&str] = &["texcoord", "texture_coordinates"];

const SLOT_COUNT: usize = 12;
const X: usize = 0;
const NX: usize = 3;
const RED: usize = 6;
const ALPHA: usize = 9;
const TEX_U: usize = 10;

/// Reads the body after `header` into a mesh (not yet validated as a whole).
pub(crate) fn read_body(bytes: &[u8], header: &Header) -> Result<Mesh, String> {
    let body = &bytes[header.body_offset..];
    match header.format {
        PlyFormat::Ascii => read_elements(&mut Ascii::new(body, header), header),
        PlyFormat::BinaryLittleEndian => read_elements(&mut Binary::<false>::new(body), header),
        PlyFormat::BinaryBigEndian => read_elements(&mut Binary::<true>::new(body), header),
    }
}

/// Where values come from: one element instance at a time.
trait Source {
    /// Starts an element instance (ascii: the next non-blank line).
    fn begin(&mut self) -> Result<(), String>;
    /// Reads one value of type `ty`, exactly (every PLY type fits an f64).
    fn value(&mut self, ty: Scalar) -> Result<f64, String>;
    /// Ends an instance (ascii: the line must have no values left).
    fn end(&mut self) -> Result<(), String>;
    /// Checks that nothing but whitespace follows the last element.
    fn finish(&mut self) -> Result<(), String>;
    /// Whether `n` values of type `item` can still fit in the bytes left
    /// (bounds list lengths before any work is done for them).
    fn fits(&self, n: usize, item: Scalar) -> bool;
}

fn read_elements<S: Source>(src: &mut S, header: &Header) -> Result<Mesh, String> {
    let mut mesh = Mesh {
        texture_file: header.texture_file.clone(),
        ..Mesh::default()
    };
    let mut saw_vertex = false;
    let mut saw_face = false;
    for element in &header.elements {
        let result = match element.name.as_str() {
            "vertex" => {
                saw_vertex = true;
                read_vertices(src, element, &mut mesh)
            }
            "face" => {
                saw_face = true;
                read_faces(src, element, &mut mesh)
            }
            _ => skip_element(src, element),
        };
        result.map_err(|e| format!("element {:?}: {e}", element.name))?;
    }
    src.finish()?;
    if !saw_vertex || mesh.positions_mm.is_empty() {
        return Err("mesh has no vertices".into());
    }
    if !saw_face || mesh.faces.is_empty() {
        return Err("mesh has no faces".into());
    }
    Ok(mesh)
}

fn skip_element<S: Source>(src: &mut S, element: &Element) -> Result<(), String> {
    for i in 0..element.count {
        src.begin().map_err(|e| at(i, e))?;
        for p in &element.props {
            match p.kind {
                PropKind::Scalar(ty) => {
                    src.value(ty).map_err(|e| at(i, e))?;
                }
                PropKind::List { count, item } => {
                    let n = list_len(src, count, item).map_err(|e| at(i, e))?;
                    for _ in 0..n {
                        src.value(item).map_err(|e| at(i, e))?;
                    }
                }
            }
        }
        src.end().map_err(|e| at(i, e))?;
    }
    Ok(())
}

fn at(i: usize, e: String) -> String {
    format!("instance {i}: {e}")
}

/// Reads a list count and bounds it by the bytes left.
fn list_len<S: Source>(src: &mut S, count: Scalar, item: Scalar) -> Result<usize, String> {
    let n = src.value(count)?;
    if n < 0.0 {
        return Err(format!("negative list length {n}"));
    }
    let n = n as usize;
    if !src.fits(n, item) {
        return Err(format!(
            "truncated body: list length {n} exceeds the bytes left in the file"
        ));
    }
    Ok(n)
}

fn read_vertices<S: Source>(src: &mut S, element: &Element, mesh: &mut Mesh) -> Result<(), String> {
    // Which attribute slot each property feeds, if any.
    let mut slot_of: Vec<Option<usize>> = vec![None; element.props.len()];
    let mut have = [false; SLOT_COUNT];
    for (slot, names) in VERTEX_NAMES.iter().enumerate() {
        if let Some(i) = element.find(names) {
            if matches!(element.props[i].kind, PropKind::Scalar(_)) {
                slot_of[i] = Some(slot);
                have[slot] = true;
            }
        }
    }
    if !(have[X] && have[X + 1] && have[X + 2]) {
        return Err("vertices need scalar properties x, y and z".into());
    }
    let all = |s: usize, n: usize| (s..s + n).all(|k| have[k]);
    let n = element.count;
    mesh.positions_mm = Vec::with_capacity(n);
    let mut normals = all(NX, 3).then(|| Vec::with_capacity(n));
    let mut colors = all(RED, 3).then(|| Vec::with_capacity(n));
    let mut alpha = (all(RED, 3) && have[ALPHA]).then(|| Vec::with_capacity(n));
    let mut uvs = all(TEX_U, 2).then(|| Vec::with_capacity(n));
    let prop_types: Vec<Scalar> = element
        .props
        .iter()
        .map(|p| match p.kind {
            PropKind::Scalar(t) | PropKind::List { item: t, .. } => t,
        })
        .collect();
    let mut v = [0.0f64; SLOT_COUNT];
    let mut ty_of = [Scalar::F32; SLOT_COUNT];
    for (i, slot) in slot_of.iter().enumerate() {
        if let Some(s) = slot {
            ty_of[*s] = prop_types[i];
        }
    }
    for i in 0..n {
        src.begin().map_err(|e| at(i, e))?;
        for (p, slot) in element.props.iter().zip(&slot_of) {
            match (p.kind, slot) {
                (PropKind::Scalar(ty), Some(s)) => v[*s] = src.value(ty).map_err(|e| at(i, e))?,
                (PropKind::Scalar(ty), None) => {
                    src.value(ty).map_err(|e| at(i, e))?;
                }
                (PropKind::List { count, item }, _) => {
                    let len = list_len(src, count, item).map_err(|e| at(i, e))?;
                    for _ in 0..len {
                        src.value(item).map_err(|e| at(i, e))?;
                    }
                }
            }
        }
        src.end().map_err(|e| at(i, e))?;
        if !(v[X].is_finite() && v[X + 1].is_finite() && v[X + 2].is_finite()) {
            return Err(format!("vertex {i} has a NaN or infinite coordinate"));
        }
        mesh.positions_mm
            .push(Point3::new(v[X], v[X + 1], v[X + 2]));
        if let Some(normals) = &mut normals {
            if !(v[NX].is_finite() && v[NX + 1].is_finite() && v[NX + 2].is_finite()) {
                return Err(format!("vertex {i} has a NaN or infinite normal"));
            }
            normals.push(Vector3::new(v[NX], v[NX + 1], v[NX + 2]));
        }
        if let Some(colors) = &mut colors {
            let c = |k: usize| to_u8(v[k], ty_of[k]).map_err(|e| format!("vertex {i}: {e}"));
            colors.push([c(RED)?, c(RED + 1)?, c(RED + 2)?]);
            if let Some(alpha) = &mut alpha {
                alpha.push(c(ALPHA)?);
            }
        }
        if let Some(uvs) = &mut uvs {
            let uv = [v[TEX_U] as f32, v[TEX_U + 1] as f32];
            if !(uv[0].is_finite() && uv[1].is_finite()) {
                return Err(format!(
                    "vertex {i} has a NaN or infinite texture coordinate"
                ));
            }
            uvs.push(uv);
        }
    }
    mesh.normals = normals;
    mesh.colors_rgb = colors;
    mesh.alpha = alpha;
    mesh.uvs = uvs;
    Ok(())
}

/// A colour channel as 8 bits: integer types must hold 0..=255; float types
/// hold 0..=1 and are scaled by 255 and rounded (clamped).
fn to_u8(value: f64, ty: Scalar) -> Result<u8, String> {
    if ty.is_float() {
        if !value.is_finite() {
            return Err("colour is NaN or infinite".into());
        }
        Ok((value * 255.0).round().clamp(0.0, 255.0) as u8)
    } else if (0.0..=255.0).contains(&value) {
        Ok(value as u8)
    } else {
        Err(format!("colour value {value} outside 0..=255"))
    }
}

fn read_faces<S: Source>(src: &mut S, element: &Element, mesh: &mut Mesh) -> Result<(), String> {
    let index_prop = element
        .find(FACE_INDEX_NAMES)
        .ok_or("faces need a vertex_indices list")?;
    let PropKind::List { item, .. } = element.props[index_prop].kind else {
        return Err("vertex_indices is not a list".into());
    };
    if item.is_float() {
        return Err("vertex_indices items must have an integer type".into());
    }
    let uv_prop = element
        .find(FACE_TEXCOORD_NAMES)
        .filter(|&i| matches!(element.props[i].kind, PropKind::List { .. }));
    // Most faces are triangles; polygons add more.
    mesh.faces = Vec::with_capacity(element.count);
    let mut face_uvs = uv_prop.map(|_| Vec::with_capacity(element.count));
    let mut polygon: Vec<u32> = Vec::new();
    let mut corner_uvs: Vec<f32> = Vec::new();
    for i in 0..element.count {
        src.begin().map_err(|e| at(i, e))?;
        polygon.clear();
        corner_uvs.clear();
        for (k, p) in element.props.iter().enumerate() {
            match p.kind {
                PropKind::Scalar(ty) => {
                    src.value(ty).map_err(|e| at(i, e))?;
                }
                PropKind::List { count, item } => {
                    let len = list_len(src, count, item).map_err(|e| at(i, e))?;
                    for _ in 0..len {
                        let x = src.value(item).map_err(|e| at(i, e))?;
                        if k == index_prop {
                            if !(0.0..=u32::MAX as f64).contains(&x) {
                                return Err(format!(
                                    "face {i}: vertex index {x} is negative or too large"
                                ));
                            }
                            polygon.push(x as u32);
                        } else if Some(k) == uv_prop {
                            corner_uvs.push(x as f32);
                        }
                    }
                }
            }
        }
        src.end().map_err(|e| at(i, e))?;
        if polygon.len() < 3 {
            return Err(format!(
                "face {i} has {} vertices; a face needs at least 3",
                polygon.len()
            ));
        }
        if face_uvs.is_some() {
            if corner_uvs.len() != 2 * polygon.len() {
                return Err(format!(
                    "face {i}: {} texcoord values for {} corners",
                    corner_uvs.len(),
                    polygon.len()
                ));
            }
            if corner_uvs.iter().any(|c| !c.is_finite()) {
                return Err(format!("face {i} has a NaN or infinite texture coordinate"));
            }
        }
        // Fan triangulation around the first corner keeps the winding.
        for j in 1..polygon.len() - 1 {
            mesh.faces.push([polygon[0], polygon[j], polygon[j + 1]]);
            if let Some(face_uvs) = &mut face_uvs {
                let uv = |c: usize| [corner_uvs[2 * c], corner_uvs[2 * c + 1]];
                face_uvs.push([uv(0), uv(j), uv(j + 1)]);
            }
        }
    }
    mesh.face_uvs = face_uvs;
    Ok(())
}

/// Ascii body: one element instance per line, values separated by spaces.
struct Ascii<'a> {
    body: &'a [u8],
    /// Start of the next unread line.
    next_line: usize,
    /// Cursor and end of the current line.
    pos: usize,
    line_end: usize,
    /// 1-based line number of the current line in the file.
    line_no: usize,
}

impl<'a> Ascii<'a> {
    fn new(body: &'a [u8], header: &Header) -> Self {
        Self {
            body,
            next_line: 0,
            pos: 0,
            line_end: 0,
            line_no: header.header_lines,
        }
    }

    fn token(&mut self) -> Option<&'a [u8]> {
        let line = &self.body[..self.line_end];
        while self.pos < self.line_end && is_space(line[self.pos]) {
            self.pos += 1;
        }
        if self.pos == self.line_end {
            return None;
        }
        let start = self.pos;
        while self.pos < self.line_end && !is_space(line[self.pos]) {
            self.pos += 1;
        }
        Some(&line[start..self.pos])
    }
}

fn is_space(b: u8) -> bool {
    matches!(b, b' ' | b'\t' | b'\r' | b'\n' | b'\x0b' | b'\x0c')
}

impl Source for Ascii<'_> {
    fn begin(&mut self) -> Result<(), String> {
        loop {
            if self.next_line >= self.body.len() {
                return Err("truncated body: the file ends early".into());
            }
            let rest = &self.body[self.next_line..];
            let len = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
            self.pos = self.next_line;
            self.line_end = self.next_line + len;
            self.next_line = self.line_end + 1;
            self.line_no += 1;
            if rest[..len].iter().any(|&b| !is_space(b)) {
                return Ok(());
            }
        }
    }

    fn value(&mut self, ty: Scalar) -> Result<f64, String> {
        let line_no = self.line_no;
        let tok = self
            .token()
            .ok_or_else(|| format!("line {line_no}: too few values"))?;
        let text = std::str::from_utf8(tok).map_err(|_| format!("line {line_no}: not text"))?;
        let bad = || format!("line {line_no}: {text:?} is not a {}", ty.name());
        let v = match ty {
            Scalar::F32 => text.parse::<f32>().map_err(|_| bad())? as f64,
            Scalar::F64 => text.parse::<f64>().map_err(|_| bad())?,
            _ => {
                let i = text.parse::<i64>().map_err(|_| bad())? as f64;
                let (lo, hi) = ty.int_range();
                if !(lo..=hi).contains(&i) {
                    return Err(format!(
                        "line {line_no}: {text} is outside the range of {}",
                        ty.name()
                    ));
                }
                i
            }
        };
        Ok(v)
    }

    fn end(&mut self) -> Result<(), String> {
        let line_no = self.line_no;
        let mut extra = 0usize;
        while self.token().is_some() {
            extra += 1;
        }
        if extra > 0 {
            return Err(format!(
                "line {line_no}: {extra} more values than the header declares"
            ));
        }
        Ok(())
    }

    fn finish(&mut self) -> Result<(), String> {
        let start = self.next_line.min(self.body.len());
        if self.body[start..].iter().any(|&b| !is_space(b)) {
            return Err(format!(
                "after line {}: more data than the header's element counts declare",
                self.line_no
            ));
        }
        Ok(())
    }

    fn fits(&self, n: usize, _item: Scalar) -> bool {
        // A value takes at least one character and one separator, except the
        // last of the file.
        n.saturating_mul(2) <= self.body.len().saturating_sub(self.pos) + 1
    }
}

/// Binary body of either byte order (`BE` = big endian).
struct Binary<'a, const BE: bool> {
    body: &'a [u8],
    pos: usize,
}

impl<'a, const BE: bool> Binary<'a, BE> {
    fn new(body: &'a [u8]) -> Self {
        Self { body, pos: 0 }
    }

    #[inline]
    fn take<const N: usize>(&mut self) -> Result<[u8; N], String> {
        let bytes = self
            .body
            .get(self.pos..self.pos + N)
            .ok_or_else(|| format!("truncated body at byte {} of {}", self.pos, self.body.len()))?;
        self.pos += N;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        if BE != cfg!(target_endian = "big") {
            out.reverse();
        }
        Ok(out)
    }
}

impl<const BE: bool> Source for Binary<'_, BE> {
    fn begin(&mut self) -> Result<(), String> {
        Ok(())
    }

    #[inline]
    fn value(&mut self, ty: Scalar) -> Result<f64, String> {
        // `take` returns the bytes in native order.
        Ok(match ty {
            Scalar::I8 => i8::from_ne_bytes(self.take()?) as f64,
            Scalar::U8 => u8::from_ne_bytes(self.take()?) as f64,
            Scalar::I16 => i16::from_ne_bytes(self.take()?) as f64,
            Scalar::U16 => u16::from_ne_bytes(self.take()?) as f64,
            Scalar::I32 => i32::from_ne_bytes(self.take()?) as f64,
            Scalar::U32 => u32::from_ne_bytes(self.take()?) as f64,
            Scalar::F32 => f32::from_ne_bytes(self.take()?) as f64,
            Scalar::F64 => f64::from_ne_bytes(self.take()?),
        })
    }

    fn end(&mut self) -> Result<(), String> {
        Ok(())
    }

    fn finish(&mut self) -> Result<(), String> {
        // Some writers end the file with a newline; anything else is data the
        // header does not account for.
        let rest = &self.body[self.pos..];
        if rest.iter().any(|&b| !is_space(b)) {
            return Err(format!(
                "{} bytes after the last element: the header's element counts do not match the body",
                rest.len()
            ));
        }
        Ok(())
    }

    fn fits(&self, n: usize, item: Scalar) -> bool {
        n.saturating_mul(item.size()) <= self.body.len() - self.pos
    }
}
