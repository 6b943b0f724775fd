//! Synthetic training images (paper §3.5, §4.4): random poses, lighting,
//! backgrounds, occluders and photometric noise, rendered through
//! `bb8-core`'s rasterizer.

pub mod augment;
pub mod background;
pub mod rng;
pub mod sampler;

pub use augment::{augment, AugmentConfig};
pub use background::BackgroundBank;
pub use rng::Pcg32;
pub use sampler::{PoseSampler, PoseSamplerConfig, ViewSphere};
