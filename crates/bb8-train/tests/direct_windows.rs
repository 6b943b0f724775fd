//! The Direct head's targets on real generator windows of the LM-O ape and
//! the symmetric eggbox: decoding them in the window the net sees (mirrored
//! when the sample is) and undoing the symmetry reduction as the run time
//! does (`Symmetry::restore_from_window`) gives back the sample's true pose,
//! up to a symmetry of the object.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use bb8_core::rotation_error_deg;
use bb8_data::synth::{load_bop_objects, BackgroundBank, SceneConfig, SceneGenerator};
use bb8_train::direct;

#[test]
fn decoded_targets_restore_the_true_pose() {
    let models = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets/lmo/models");
    let objects = load_bop_objects(&models, Some(&[1, 10])).unwrap();
    let gen = SceneGenerator::new(
        objects,
        vec![],
        BackgroundBank::default(),
        SceneConfig::lmo(),
    )
    .unwrap();
    let k = gen.config().k;
    let mut mirrored = 0;
    for (oi, o) in gen.objects().iter().enumerate() {
        // The symmetries to compare modulo: identity, and for the eggbox the
        // rotation by its angle of symmetry.
        let mut syms = vec![bb8_core::ObjToCam::identity()];
        if let (Some(axis), Some(alpha)) = (o.symmetry.axis(), o.symmetry.angle_of_symmetry_rad()) {
            syms.push(axis.rotation(alpha));
        }
        for i in 0..24 {
            let s = gen.window(5, i, oi).unwrap();
            mirrored += usize::from(s.mirrored);
            let t = direct::targets(&s, &k, o.diameter_mm).unwrap();
            let kw = direct::window_intrinsics(&s.window, &k, s.mirrored).unwrap();
            let pose_w = direct::decode(&t, &kw, s.window.size_px, o.diameter_mm).unwrap();
            let pose = o.symmetry.restore_from_window(&pose_w, s.range).unwrap();
            let best = syms
                .iter()
                .map(|sym| {
                    let g = s.pose.compose(sym);
                    (
                        rotation_error_deg(&pose.cam_r_obj, &g.cam_r_obj),
                        (pose.cam_t_obj - g.cam_t_obj).norm(),
                    )
                })
                .fold((f64::INFINITY, f64::INFINITY), |a, b| {
                    if b.0 < a.0 {
                        b
                    } else {
                        a
                    }
                });
            // f32 targets: about 1e-7 relative.
            assert!(
                best.0 < 1e-3 && best.1 < 0.05 * o.diameter_mm * 1e-2,
                "object {} sample {i}: {best:?}",
                o.obj_id
            );
        }
    }
    assert!(mirrored > 0, "no mirrored eggbox window among the samples");
}
