//! # bb8-core
//!
//! Allocation-free, `no_std` geometry for BB8 (Rad & Lepetit, ICCV 2017):
//! everything of the method that is not a network.
//!
//! ```text
//! RGB frame ─► segmentation nets ─► [components] largest blob, centroid
//!           ─► window W ─► [symmetry] range, mirror ─► pose net ─► 8 corners (px)
//!           ─► [mirror] un-mirror ─► [epnp] pose ─► [render] mask/colour ─► refiner
//!           ─► [metrics] ADD(-S), 2D projection, 5cm5°, MSSD, MSPD
//! ```
//!
//! Conventions (BOP): lengths in millimetres, poses map the object frame to
//! the camera frame (`x_cam = R x_obj + t`), intrinsics are OpenCV's pinhole
//! model (camera looks along +z, u right, v down). The 8 box corners come in
//! the order documented in [`bbox`].
//!
//! The crate never allocates: every buffer is fixed-size or provided by the
//! caller, so it links into bare-metal firmware (see `examples/bare-metal`).
#![no_std]
#![forbid(unsafe_code)]
#![deny(missing_docs)]
#![cfg_attr(docsrs, feature(doc_cfg))]
#[cfg(feature = "std")]
extern crate std;

pub mod bbox;
pub mod box_depth;
pub mod camera;
pub mod components;
pub mod epnp;
pub mod error;
pub mod math;
pub mod metrics;
pub mod mirror;
pub mod pose;
pub mod render;
pub mod resample;
pub mod symmetry;
pub mod window;

pub use bbox::{project_corners, project_into, project_points, Bbox3, Box2, Corners2, Corners3};
pub use camera::Intrinsics;
pub use components::{
    label_components, largest_components, threshold, Component, Connectivity, GridSize, Labelling,
};
pub use epnp::{epnp, epnp_corners, EpnpConfig, PnpSolution};
pub use error::GeomError;
pub use mirror::{mirror_corners, mirror_pose, mirror_u, unmirror_corners, MirrorPlane};
pub use pose::{
    nearest_rotation, rotation_error_deg, rotation_from_matrix, rotation_to_exp_map,
    translation_error_mm, ObjToCam,
};
pub use render::{
    face_neighbours, render, render_silhouette, Culling, HalfEdge, Lighting, MeshRef, RenderConfig,
    RenderStats, RenderTarget, SilhouetteStats, SilhouetteTarget, VertexScratch, NEAR_PLANE_MM,
};
pub use symmetry::{bop_symmetry_transforms, PoseRange, Reduced, Symmetry, SymmetryAxis};

/// Re-export of the linear-algebra crate used in the public API.
pub use nalgebra;
