//! # bb8-candle
//!
//! Tensors, nets and weights for bb8 on [candle](https://github.com/huggingface/candle).
//!
//! # Use from an app
//!
//! Load a weights file once, then call [`Bb8::estimate`] on each frame: an
//! interleaved RGB8 buffer (decode PNG or JPEG with any decoder, as
//! `examples/library.rs` does with the `image` crate) and the camera's
//! pinhole intrinsics \[px\]. Each [`Estimate`] holds the object-to-camera
//! pose (translation in mm), the 2D corners, a score and per-stage times.
//!
//! ```no_run
//! use bb8_candle::bb8_core::Intrinsics;
//! use bb8_candle::{Bb8, EstimateOptions, ImageRgb8};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let net = Bb8::from_bytes(&std::fs::read("assets/weights/bb8-lmo.safetensors")?)?;
//! let (width, height) = (640, 480);
//! let rgb: Vec<u8> = vec![0; width * height * 3]; // a decoded frame from the camera
//! let frame = ImageRgb8::new(&rgb, width, height)?;
//! let k = Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899)?;
//! for e in net.estimate(&frame, &k, &EstimateOptions::default())? {
//!     let t_mm = e.pose.cam_t_obj;
//!     println!("object {} at {t_mm:?} mm, score {:.2}", e.obj_id, e.score);
//! }
//! # Ok(())
//! # }
//! ```
#![warn(missing_docs)]

pub mod align;
pub mod error;
pub mod grades;
mod gradient;
pub mod json;
pub mod mesh;
pub mod nets;
pub mod ops;
pub mod pipeline;
pub mod preprocess;
pub mod range_choice;
pub mod refine;
mod simd;
pub mod verify;
pub mod weights;

pub use error::{Error, Result};
pub use pipeline::{Bb8, Estimate, EstimateOptions, StageTimings};
pub use preprocess::ImageRgb8;
pub use refine::{RefineKind, Refined};

/// Re-export of the geometry crate.
pub use bb8_core;
