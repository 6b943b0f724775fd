//! The repository's bundled assets (LM-O models, background photos, occluder
//! meshes), the defaults of `bb8 synth` and `bb8 train`.

use std::path::{Path, PathBuf};

use crate::error::CliError;

/// The `assets/` folder of the source tree this binary was built from.
pub fn assets_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets")
}

/// The models folder to use: `given`, or the bundled LM-O models; an error
/// when it is not a folder.
pub fn models_dir(given: Option<&Path>) -> Result<PathBuf, CliError> {
    let models = given.map_or_else(|| assets_dir().join("lmo/models"), Path::to_path_buf);
    if models.is_dir() {
        Ok(models)
    } else {
        Err(CliError::input(format!(
            "{}: models folder not found",
            models.display()
        )))
    }
}
