//! PLY meshes: reading (ascii, binary little and big endian) and writing
//! (ascii, binary little endian).
//!
//! Reference: Greg Turk, "The PLY Polygon File Format" (1994). What is read:
//! - `vertex`: `x y z` (required), `nx ny nz`, `red green blue [alpha]`
//!   (integer types 0–255, or float types 0–1), `texture_u texture_v` (also
//!   `u v`, `s t`), of any scalar type, in any order;
//! - `face`: `vertex_indices` (or `vertex_index`) lists of any integer
//!   types; polygons are split into triangle fans; an optional `texcoord`
//!   list (2 floats per corner);
//! - `comment TextureFile NAME`: the texture is decoded (PNG, JPEG) and
//!   sampled into vertex colours when asked ([`TextureColors`]);
//! - every other element and property is skipped by its declared type.
//!
//! Every defect is a [`DataError`] naming the file: bad magic, unknown
//! format, truncated header or body, counts that do not match the body, face
//! indices past the vertices, an empty mesh, NaN or infinite values. Counts
//! are bounded by the file size before anything is allocated.

mod body;
mod header;
mod texture;
mod write;

use std::path::Path;

pub use header::PlyFormat;
pub use texture::{bake_texture_colors, load_texture, sample_bilinear};
pub use write::{encode_ply, write_ply};

use crate::{DataError, Mesh, Result};

/// When a `TextureFile` texture is sampled into the vertex colours.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum TextureColors {
    /// Only when the file has a texture and texture coordinates but no
    /// vertex colours (the texture is then loaded; a missing file is an error).
    #[default]
    FillMissing,
    /// Always when the file has a texture, replacing stored vertex colours.
    Replace,
    /// Never: the texture is not loaded (`Mesh::texture_file` still names it).
    Ignore,
}

/// Options of [`read_ply_with`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub struct PlyReadOptions {
    /// Texture handling; default [`TextureColors::FillMissing`].
    pub texture: TextureColors,
}

impl PlyReadOptions {
    /// Sets the texture handling.
    #[must_use]
    pub fn texture(mut self, texture: TextureColors) -> Self {
        self.texture = texture;
        self
    }
}

/// Decodes a PLY file held in memory. `path` only names the file in errors;
/// no texture is loaded (see [`read_ply_with`]).
pub fn parse_ply(bytes: &[u8], path: &Path) -> Result<Mesh> {
    let header = header::parse_header(bytes).map_err(|e| DataError::format(path, e))?;
    let mesh = body::read_body(bytes, &header).map_err(|e| DataError::format(path, e))?;
    mesh.validate(path)?;
    Ok(mesh)
}

/// Reads a PLY file with the default options (texture sampled only into a
/// mesh without vertex colours).
pub fn read_ply(path: impl AsRef<Path>) -> Result<Mesh> {
    read_ply_with(path, &PlyReadOptions::default())
}

/// Reads a PLY file; a `TextureFile` is resolved relative to the file's
/// folder.
pub fn read_ply_with(path: impl AsRef<Path>, options: &PlyReadOptions) -> Result<Mesh> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    let mut mesh = parse_ply(&bytes, path)?;
    let has_uvs = mesh.uvs.is_some() || mesh.face_uvs.is_some();
    let wanted = match options.texture {
        TextureColors::FillMissing => mesh.colors_rgb.is_none() && has_uvs,
        TextureColors::Replace => true,
        TextureColors::Ignore => false,
    };
    if let (true, Some(name)) = (wanted, mesh.texture_file.clone()) {
        let tex_path = path.parent().unwrap_or(Path::new("")).join(name);
        let img = load_texture(&tex_path)?;
        bake_texture_colors(&mut mesh, &img, &tex_path)?;
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests;
