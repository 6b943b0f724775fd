//! The 'Direct' baseline of the paper's Table 1: the window net predicts the
//! pose itself (exponential map and translation) instead of the box corners.
//!
//! # Encoding (6 numbers per object)
//! For a window sample with target pose `(R, t)` (the pose reduced into the
//! restricted range and, when the window is mirrored, in the mirrored
//! window's frame, exactly the pose the corner net's targets project):
//! - `e = log(R)`, the exponential map \[rad\] (3 numbers);
//! - `u, v`: the projection of the object origin into the window, normalised
//!   to [-1, 1] as the corner outputs are (SPEC "Corner outputs");
//! - `d = ln(z · s / (f_w · D))`: the log of the object's depth relative to
//!   the depth at which its diameter `D` would span the whole window (`s`
//!   window pixels, `f_w` the window's focal length), so that the
//!   translation terms are O(1) like the rotation's.
//!
//! Without this normalisation the translation in mm would dwarf the
//! rotation in the loss: the paper's Table 1 notes the weight balancing the
//! two terms as the method's weakness; here it is [`DIRECT_TRANSLATION_WEIGHT`].
//!
//! At run time [`decode`] inverts the encoding in the same window (mirrored
//! when the range classifier says so) and
//! [`bb8_core::Symmetry::restore_from_window`] maps the pose back to the
//! image.

use bb8_candle::pipeline::{denormalise, normalise};
use bb8_candle::preprocess::window_to_planes;
use bb8_candle::weights::InputSpec;
use bb8_core::mirror::mirrored_intrinsics;
use bb8_core::nalgebra::{Point2, Vector3};
use bb8_core::window::Window;
use bb8_core::{GeomError, Intrinsics, ObjToCam};
use bb8_data::synth::{SceneGenerator, WindowSample};
use candle_core::{Device, Result, Tensor};

use crate::trainer::Batch;

/// Outputs per object of the Direct head.
pub const DIRECT_OUTPUTS: usize = 6;

/// Weight of the translation terms against the rotation terms in the loss
/// (the paper's balancing weight, Table 1). With the normalised encoding
/// both are O(1); 1 is not tuned on any test data.
pub const DIRECT_TRANSLATION_WEIGHT: f64 = 1.0;

/// Re-draws of a sample whose object fell out of view (as the other batches).
const SAMPLE_RETRIES: u64 = 8;
/// Index offset between re-draws, far beyond any run's sample count.
const RETRY_STRIDE: u64 = 1 << 40;

fn err(e: impl std::fmt::Display) -> candle_core::Error {
    candle_core::Error::msg(e.to_string())
}

/// The intrinsics of the window the net sees: the window's, mirrored left to
/// right when the window is.
pub fn window_intrinsics(
    window: &Window,
    k: &Intrinsics,
    mirrored: bool,
) -> std::result::Result<Intrinsics, GeomError> {
    let kw = window.intrinsics(k)?;
    if mirrored {
        mirrored_intrinsics(&kw, window.size_px as u32)
    } else {
        Ok(kw)
    }
}

/// The 6 targets of a pose `target` seen in a window with intrinsics `kw`
/// (side `size_px`), for an object of diameter `diameter_mm`.
pub fn encode(
    target: &ObjToCam,
    kw: &Intrinsics,
    size_px: usize,
    diameter_mm: f64,
) -> std::result::Result<[f32; DIRECT_OUTPUTS], GeomError> {
    let t = target.cam_t_obj;
    if t.z.is_nan() || t.z <= 0.0 {
        return Err(GeomError::BehindCamera);
    }
    if !(diameter_mm > 0.0 && diameter_mm.is_finite()) {
        return Err(GeomError::OutOfRange);
    }
    let e = target.exp_map();
    let (u, v) = (kw.fx * t.x / t.z + kw.cx, kw.fy * t.y / t.z + kw.cy);
    let d = (t.z * size_px as f64 / (kw.fx * diameter_mm)).ln();
    let out = [
        e.x as f32,
        e.y as f32,
        e.z as f32,
        normalise(u, size_px),
        normalise(v, size_px),
        d as f32,
    ];
    if out.iter().all(|x| x.is_finite()) {
        Ok(out)
    } else {
        Err(GeomError::NonFinite)
    }
}

/// The pose (in the frame of the window with intrinsics `kw`) of 6 Direct
/// outputs: the inverse of [`encode`].
pub fn decode(
    out: &[f32],
    kw: &Intrinsics,
    size_px: usize,
    diameter_mm: f64,
) -> std::result::Result<ObjToCam, GeomError> {
    let [ex, ey, ez, un, vn, d] = <[f32; DIRECT_OUTPUTS]>::try_from(out)
        .map_err(|_| GeomError::OutOfRange)?
        .map(f64::from);
    let z = d.exp() * kw.fx * diameter_mm / size_px as f64;
    let uv = Point2::new(
        denormalise(un as f32, size_px),
        denormalise(vn as f32, size_px),
    );
    let t = Vector3::new((uv.x - kw.cx) / kw.fx * z, (uv.y - kw.cy) / kw.fy * z, z);
    ObjToCam::from_exp_map(&Vector3::new(ex, ey, ez), &t)
}

/// The targets of a window sample of an object of diameter `diameter_mm`,
/// taken with image intrinsics `k`.
pub fn targets(
    s: &WindowSample,
    k: &Intrinsics,
    diameter_mm: f64,
) -> std::result::Result<[f32; DIRECT_OUTPUTS], GeomError> {
    let kw = window_intrinsics(&s.window, k, s.mirrored)?;
    encode(&s.target_pose, &kw, s.window.size_px, diameter_mm)
}

/// Direct-head batch: windows of the generator's objects (cycled, the same
/// samples as the corner net's), targets `[b, 6·n_objects]`, weight 1 on
/// the rotation and √[`DIRECT_TRANSLATION_WEIGHT`] on the translation of the
/// sample's object slice, 0 elsewhere (see [`direct_loss_weighted`]).
pub fn batch(
    gen: &SceneGenerator,
    seed: u64,
    step: u64,
    batch: usize,
    spec: &InputSpec,
) -> Result<Batch> {
    let n_obj = gen.objects().len();
    let w = DIRECT_OUTPUTS * n_obj;
    let k = gen.config().k;
    let mut input = Vec::new();
    let mut target = vec![0.0f32; batch * w];
    let mut weight = vec![0.0f32; batch * w];
    let tw = DIRECT_TRANSLATION_WEIGHT.sqrt() as f32;
    let mut s_px = 0;
    for b in 0..batch {
        let idx = step * batch as u64 + b as u64;
        let oi = (idx % n_obj as u64) as usize;
        let d = gen.objects()[oi].diameter_mm;
        let mut last = None;
        let mut drawn = None;
        for r in 0..SAMPLE_RETRIES {
            match gen
                .window(seed, idx + r * RETRY_STRIDE, oi)
                .and_then(|s| targets(&s, &k, d).map(|t| (s, t)))
            {
                Ok(v) => {
                    drawn = Some(v);
                    break;
                }
                Err(e) => last = Some(e),
            }
        }
        let (s, t) = drawn.ok_or_else(|| {
            err(format!(
                "no usable sample after {SAMPLE_RETRIES} draws: {last:?}"
            ))
        })?;
        s_px = s.window.size_px;
        input.extend(window_to_planes(&s.rgb, s_px, spec).map_err(err)?);
        let off = b * w + DIRECT_OUTPUTS * oi;
        target[off..off + DIRECT_OUTPUTS].copy_from_slice(&t);
        weight[off..off + 3].fill(1.0);
        weight[off + 3..off + DIRECT_OUTPUTS].fill(tw);
    }
    let dev = Device::Cpu;
    Ok(Batch {
        input: Tensor::from_vec(input, (batch, 3, s_px, s_px), &dev)?,
        target: Tensor::from_vec(target, (batch, w), &dev)?,
        weight: Some(Tensor::from_vec(weight, (batch, w), &dev)?),
    })
}

/// [`crate::losses::direct_loss`] on the sample's object slice only: the
/// weights of [`batch`] select the slice and carry the translation weight,
/// so for one object this equals `direct_loss(pred, target,
/// DIRECT_TRANSLATION_WEIGHT)`.
pub fn direct_loss_weighted(pred: &Tensor, b: &Batch) -> Result<Tensor> {
    match &b.weight {
        None => crate::losses::direct_loss(pred, &b.target, DIRECT_TRANSLATION_WEIGHT),
        Some(w) => {
            let d = ((pred - &b.target)? * w)?;
            d.sqr()?.sum_all()? / b.target.dims()[0] as f64
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use bb8_core::nalgebra::Rotation3;

    fn k() -> Intrinsics {
        Intrinsics::new(572.4, 573.6, 325.3, 242.0).unwrap()
    }

    #[test]
    fn decode_inverts_encode_in_plain_and_mirrored_windows() {
        let window = Window::centered(&Point2::new(300.0, 200.0), 150.0, 64).unwrap();
        let pose = ObjToCam::new(
            Rotation3::from_euler_angles(0.3, -1.1, 2.0),
            Vector3::new(-30.0, -60.0, 700.0),
        );
        for mirrored in [false, true] {
            let kw = window_intrinsics(&window, &k(), mirrored).unwrap();
            let t = encode(&pose, &kw, 64, 100.0).unwrap();
            let back = decode(&t, &kw, 64, 100.0).unwrap();
            assert!((back.cam_t_obj - pose.cam_t_obj).norm() < 1e-3, "{back:?}");
            assert!(bb8_core::rotation_error_deg(&back.cam_r_obj, &pose.cam_r_obj) < 1e-4);
            // The origin's window position is in [-1, 1]; the log depth O(1).
            assert!(
                t[3].abs() < 1.0 && t[4].abs() < 1.0 && t[5].abs() < 2.0,
                "{t:?}"
            );
        }
    }

    #[test]
    fn bad_poses_and_sizes_are_errors() {
        let kw = k();
        let behind = ObjToCam::new(Rotation3::identity(), Vector3::new(0.0, 0.0, -5.0));
        assert_eq!(encode(&behind, &kw, 64, 10.0), Err(GeomError::BehindCamera));
        let ok = ObjToCam::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 500.0));
        assert_eq!(encode(&ok, &kw, 64, 0.0), Err(GeomError::OutOfRange));
        assert_eq!(decode(&[0.0; 5], &kw, 64, 10.0), Err(GeomError::OutOfRange));
        assert_eq!(
            decode(&[f32::NAN, 0.0, 0.0, 0.0, 0.0, 0.0], &kw, 64, 10.0),
            Err(GeomError::NonFinite)
        );
    }

    #[test]
    fn weighted_loss_equals_direct_loss_for_one_object() {
        let dev = Device::Cpu;
        let pred = Tensor::new(&[[0.1f32, 0.2, 0.3, 0.4, 0.5, 0.6]], &dev).unwrap();
        let target = Tensor::new(&[[0.0f32, 0.0, 1.0, 0.0, 1.0, 0.0]], &dev).unwrap();
        let tw = DIRECT_TRANSLATION_WEIGHT.sqrt() as f32;
        let weight = Tensor::new(&[[1.0f32, 1.0, 1.0, tw, tw, tw]], &dev).unwrap();
        let b = Batch {
            input: pred.clone(),
            target: target.clone(),
            weight: Some(weight),
        };
        let a = direct_loss_weighted(&pred, &b)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        let e = crate::losses::direct_loss(&pred, &target, DIRECT_TRANSLATION_WEIGHT)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!((a - e).abs() < 1e-6, "{a} vs {e}");
    }
}
