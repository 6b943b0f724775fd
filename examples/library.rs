//! The shortest app that links bb8: encoded image bytes in, poses out.
//!
//! ```text
//! cargo run --release --example library -- WEIGHTS IMAGE.png
//! cargo run --release --example library -- weights_format/fixtures/valid.safetensors assets/lmo-dev/rgb/000102.png
//! ```
//!
//! An app depends on `bb8-candle` (which re-exports `bb8_core`) and on any
//! decoder for its pictures; here the bytes come from files, in an app they
//! come from a camera, an asset or the network.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use bb8_candle::bb8_core::Intrinsics;
use bb8_candle::{Bb8, EstimateOptions, ImageRgb8};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let [_, weights_path, image_path] = args.as_slice() else {
        return Err("usage: library WEIGHTS IMAGE".into());
    };
    // Load the nets once (from bytes: a file, an app asset, `include_bytes!`).
    let net = Bb8::from_bytes(&std::fs::read(weights_path)?)?;
    // Decode the picture to interleaved RGB8.
    let rgb = image::load_from_memory(&std::fs::read(image_path)?)?.to_rgb8();
    let frame = ImageRgb8::new(rgb.as_raw(), rgb.width() as usize, rgb.height() as usize)?;
    // The camera's pinhole intrinsics [px] (here LINEMOD's).
    let k = Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899)?;
    for e in net.estimate(&frame, &k, &EstimateOptions::default())? {
        let t = e.pose.cam_t_obj;
        println!(
            "object {}: t = ({:.1}, {:.1}, {:.1}) mm, R = {:?} (row-major), score {:.2}",
            e.obj_id,
            t.x,
            t.y,
            t.z,
            e.pose.r_row_major(),
            e.score
        );
    }
    Ok(())
}
