//! Synthetic training images (paper §3.5, §4.4): random poses, lighting,
//! backgrounds, occluders and photometric noise, rendered through
//! `bb8-core`'s rasterizer.

pub mod augment;
pub mod background;
pub mod lighting;
pub mod objects;
pub mod primitives;
pub mod recolor;
pub mod rng;
pub mod sampler;
pub mod scene;
pub mod shadow;
pub mod window;

pub use augment::{augment, AugmentConfig};
pub use background::BackgroundBank;
pub use lighting::{
    white_balanced, LightConfig, DEFAULT_SHININESS_RANGE, MAX_LIGHT_INTENSITY, MAX_OBJECT_TINT,
    MAX_SHININESS, MAX_WHITE_BALANCE_ERROR,
};
pub use objects::{default_distractors, default_occluders, load_bop_objects, object_name};
pub use primitives::primitive_distractors;
pub use recolor::{RecolorConfig, TargetPalette};
pub use rng::Pcg32;
pub use sampler::{DistanceLaw, PoseSampler, PoseSamplerConfig, ViewSphere};
pub use scene::{
    FrameSample, Occluder, Perturbation, RefinerSample, SceneConfig, SceneGenerator, SynthObject,
    WindowSample,
};
pub use shadow::{ShadowConfig, MAX_SHADOW_OPACITY};
pub use window::WindowRule;
