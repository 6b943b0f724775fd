//! # bb8-data
//!
//! Files and synthetic training images for bb8: PLY meshes, BOP datasets
//! (camera, models_info, scene ground truth, targets), the BOP19 results CSV,
//! and the synthetic scene generator that renders through `bb8-core`.
//!
//! Every reader checks its input and returns a [`DataError`] that names the
//! file and what is wrong; none panics on bad data.
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod bop;
pub mod error;
pub mod mesh;
pub mod ply;
pub mod results;
pub mod synth;
pub mod viz;

pub use bop::BopDataset;
pub use error::{DataError, Result};
pub use mesh::Mesh;
pub use ply::{
    encode_ply, parse_ply, read_ply, read_ply_with, write_ply, PlyFormat, PlyReadOptions,
    TextureColors,
};
pub use results::{read_results, write_results, BopEstimate};
