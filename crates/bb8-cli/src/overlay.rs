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

/// File name of the overlay of one image.
pub fn file_name(scene_id: u32, im_id: u32) -> String {
    format!("overlay_{scene_id:06}_{im_id:06}.png")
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

/// `img` as PNG bytes.
pub fn encode_png(img: &RgbImage, what: &Path) -> Result<Vec<u8>, CliError> {
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| CliError::input(format!("{}: encoding the overlay: {e}", what.display())))?;
    Ok(png)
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
        let png = encode_png(&img, Path::new("x.png")).unwrap();
        let back = image::load_from_memory(&png).unwrap().to_rgb8();
        assert_eq!(back, img);
        assert_eq!(file_name(2, 61), "overlay_000002_000061.png");
    }
}
