//! `bb8 eval --overlays`: chosen images with the ground-truth poses in green
//! and the estimates in blue (the paper's Fig. 1; objects of revolution as
//! cylinders, Fig. 7), drawn by [`bb8_data::viz`].

use std::collections::BTreeMap;
use std::path::Path;

use bb8_candle::Bb8;
use bb8_core::{Bbox3, Intrinsics, ObjToCam, Symmetry};
use bb8_data::bop::GtInstance;
use bb8_data::viz::{draw_pose, ESTIMATE_BLUE, GT_GREEN};
use image::RgbImage;

use crate::error::CliError;

/// What an overlay needs of an object: its 3D box and symmetry.
#[derive(Debug, Clone, Copy)]
pub struct OverlayObject {
    /// The 3D box \[mm, object frame\].
    pub bbox: Bbox3,
    /// The symmetry (a cylinder is drawn for objects of revolution).
    pub symmetry: Symmetry,
}

/// The boxes and symmetries of the objects a weights set knows, from its
/// metadata.
pub fn objects_of(net: &Bb8) -> Result<BTreeMap<u32, OverlayObject>, CliError> {
    let bad = |id: u32, e: &dyn std::fmt::Display| {
        CliError::input(format!("weights metadata, object {id}: {e}"))
    };
    net.meta()
        .objects
        .iter()
        .map(|o| {
            let bbox = Bbox3::from_extents(o.bbox_min_mm, o.bbox_size_mm)
                .map_err(|e| bad(o.obj_id, &e))?;
            let symmetry = o.symmetry().map_err(|e| bad(o.obj_id, &e))?;
            Ok((o.obj_id, OverlayObject { bbox, symmetry }))
        })
        .collect()
}

/// JPEG quality (1-100) of JPEG overlays: lines stay sharp enough to read,
/// at about a quarter of a PNG's size for a photo (LM-O frames: 115-160 KB
/// against 480-560 KB).
pub const JPEG_QUALITY: u8 = 90;

/// The file format of overlay pictures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum OverlayFormat {
    /// PNG: lossless.
    #[default]
    Png,
    /// JPEG at [`JPEG_QUALITY`]: far smaller for a photo (what docs/ keeps).
    Jpg,
}

impl OverlayFormat {
    /// The file extension, without the dot.
    pub fn extension(self) -> &'static str {
        match self {
            Self::Png => "png",
            Self::Jpg => "jpg",
        }
    }

    /// The format a file name asks for: JPEG for `.jpg` / `.jpeg` (any
    /// case), PNG otherwise.
    pub fn of_path(path: &Path) -> Self {
        match path.extension().and_then(|e| e.to_str()) {
            Some(e) if e.eq_ignore_ascii_case("jpg") || e.eq_ignore_ascii_case("jpeg") => Self::Jpg,
            _ => Self::Png,
        }
    }

    /// `img` encoded in this format.
    pub fn encode(self, img: &RgbImage) -> Result<Vec<u8>, image::ImageError> {
        let mut bytes = Vec::new();
        match self {
            Self::Png => img.write_to(
                &mut std::io::Cursor::new(&mut bytes),
                image::ImageFormat::Png,
            )?,
            Self::Jpg => {
                image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, JPEG_QUALITY)
                    .encode_image(img)?
            }
        }
        Ok(bytes)
    }
}

/// File name of the overlay of one image.
pub fn file_name(scene_id: u32, im_id: u32, format: OverlayFormat) -> String {
    format!("overlay_{scene_id:06}_{im_id:06}.{}", format.extension())
}

/// Draws on `img` the ground-truth instances of the objects in `objects`
/// (green), then the estimates (blue, on top).
pub fn draw(
    img: &mut RgbImage,
    k: &Intrinsics,
    gts: &[GtInstance],
    estimates: &[(u32, ObjToCam)],
    objects: &BTreeMap<u32, OverlayObject>,
) -> Result<(), CliError> {
    let geom = |e: bb8_core::GeomError| CliError::input(format!("drawing an overlay: {e}"));
    for gt in gts {
        if let Some(o) = objects.get(&gt.obj_id) {
            draw_pose(img, k, &gt.pose(), &o.bbox, &o.symmetry, GT_GREEN).map_err(geom)?;
        }
    }
    for (obj_id, pose) in estimates {
        if let Some(o) = objects.get(obj_id) {
            draw_pose(img, k, pose, &o.bbox, &o.symmetry, ESTIMATE_BLUE).map_err(geom)?;
        }
    }
    Ok(())
}

/// `img` in `format`; an error names `what` (the image drawn on).
pub fn encode(img: &RgbImage, format: OverlayFormat, what: &Path) -> Result<Vec<u8>, CliError> {
    format
        .encode(img)
        .map_err(|e| CliError::input(format!("{}: encoding the overlay: {e}", what.display())))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use bb8_core::nalgebra::{Rotation3, Vector3};

    #[test]
    fn estimates_are_blue_over_green_ground_truth() {
        let k = Intrinsics::new(572.4, 573.6, 325.3, 242.0).unwrap();
        let bbox = Bbox3::from_extents([-40.0, -40.0, -40.0], [80.0, 80.0, 80.0]).unwrap();
        let mut objects = BTreeMap::new();
        objects.insert(
            1,
            OverlayObject {
                bbox,
                symmetry: Symmetry::None,
            },
        );
        let gt_pose = ObjToCam::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 800.0));
        let gts = vec![GtInstance {
            obj_id: 1,
            cam_r_m2c: gt_pose.r_row_major(),
            cam_t_m2c_mm: [0.0, 0.0, 800.0],
        }];
        // The estimate shifted 60 mm right: its box does not cover the gt's.
        let est = ObjToCam::new(Rotation3::identity(), Vector3::new(60.0, 0.0, 800.0));
        let mut img = RgbImage::new(640, 480);
        // An object the weights do not know (7) is not drawn.
        draw(&mut img, &k, &gts, &[(1, est), (7, gt_pose)], &objects).unwrap();
        let n = |c| img.pixels().filter(|p| **p == c).count();
        assert!(n(GT_GREEN) > 100 && n(ESTIMATE_BLUE) > 100);
        let png = encode(&img, OverlayFormat::Png, Path::new("x.png")).unwrap();
        let back = image::load_from_memory(&png).unwrap().to_rgb8();
        assert_eq!(back, img);
        assert_eq!(
            file_name(2, 61, OverlayFormat::Png),
            "overlay_000002_000061.png"
        );
        // JPEG: smaller, decodes to the same size, close to the drawing.
        let jpg = encode(&img, OverlayFormat::Jpg, Path::new("x.png")).unwrap();
        assert_eq!(&jpg[..3], &[0xFF, 0xD8, 0xFF]);
        let back = image::load_from_memory(&jpg).unwrap().to_rgb8();
        assert_eq!(back.dimensions(), img.dimensions());
        let err: f64 = back
            .as_raw()
            .iter()
            .zip(img.as_raw())
            .map(|(a, b)| f64::from(a.abs_diff(*b)))
            .sum::<f64>()
            / img.as_raw().len() as f64;
        assert!(err < 4.0, "mean error {err}");
        assert_eq!(
            file_name(2, 61, OverlayFormat::Jpg),
            "overlay_000002_000061.jpg"
        );
    }

    #[test]
    fn the_format_follows_the_file_name() {
        for (name, f) in [
            ("a.jpg", OverlayFormat::Jpg),
            ("dir/b.JPEG", OverlayFormat::Jpg),
            ("c.png", OverlayFormat::Png),
            ("d", OverlayFormat::Png),
            ("e.jpg.png", OverlayFormat::Png),
        ] {
            assert_eq!(OverlayFormat::of_path(Path::new(name)), f, "{name}");
        }
    }
}
