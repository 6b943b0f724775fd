//! The nets of BB8, compact single-object presets with multi-object heads.

pub mod fold;
pub mod seg;
pub mod trunk;
pub mod window_net;

pub use fold::fold_batch_norms;
pub use seg::{SegNet, SegNetConfig};
pub use trunk::{ConvSpec, Trunk};
pub use window_net::{WindowNet, WindowNetConfig, WindowNetKind};
