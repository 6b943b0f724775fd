//! Training batches for each net, drawn from the synthetic scene generator.
//! Each batch is a pure function of `(seed, step)`.

use std::collections::BTreeMap;

use bb8_candle::mesh::ObjectMesh;
use bb8_candle::pipeline::normalise;
use bb8_candle::preprocess::{rgb8_to_planes, window_to_planes};
use bb8_candle::refine::{corner_offsets, refiner_input_planes, RefineKind};
use bb8_candle::weights::InputSpec;
use bb8_core::resample::{resample_rgb8, ResampleSpec};
use bb8_data::synth::{Perturbation, SceneGenerator, WindowSample};
use candle_core::{Device, Result, Tensor};

use crate::trainer::Batch;

/// Re-draws of a sample whose object fell out of view.
const SAMPLE_RETRIES: u64 = 8;
/// Index offset between re-draws, far beyond any run's sample count.
const RETRY_STRIDE: u64 = 1 << 40;

fn err(e: impl std::fmt::Display) -> candle_core::Error {
    candle_core::Error::msg(e.to_string())
}

/// Draws a sample, re-drawing with another index when the object is not visible.
fn retry<T>(
    index: u64,
    mut f: impl FnMut(u64) -> std::result::Result<T, bb8_core::GeomError>,
) -> Result<T> {
    let mut last = None;
    for r in 0..SAMPLE_RETRIES {
        match f(index + r * RETRY_STRIDE) {
            Ok(v) => return Ok(v),
            Err(e) => last = Some(e),
        }
    }
    Err(err(format!(
        "no usable sample after {SAMPLE_RETRIES} draws: {last:?}"
    )))
}

/// Normalised corner targets (16 values) of a window sample.
pub fn corner_targets(s: &WindowSample) -> [f32; 16] {
    let n = s.window.size_px;
    let mut t = [0.0f32; 16];
    for (i, c) in s.corners_win.iter().enumerate() {
        t[2 * i] = normalise(c.x, n);
        t[2 * i + 1] = normalise(c.y, n);
    }
    t
}

/// Corner-net batch (Eq. 4): windows of objects `objs` (generator indices,
/// cycled), targets `[b, 16·n_objects]` with weight 1 on the sample's
/// object slice.
pub fn corners(
    gen: &SceneGenerator,
    seed: u64,
    step: u64,
    batch: usize,
    spec: &InputSpec,
) -> Result<Batch> {
    let n_obj = gen.objects().len();
    let mut input = Vec::new();
    let mut target = vec![0.0f32; batch * 16 * n_obj];
    let mut weight = vec![0.0f32; batch * 16 * n_obj];
    let mut s_px = 0;
    for b in 0..batch {
        let idx = step * batch as u64 + b as u64;
        let oi = (idx % n_obj as u64) as usize;
        let s = retry(idx, |i| gen.window(seed, i, oi))?;
        s_px = s.window.size_px;
        input.extend(window_to_planes(&s.rgb, s_px, spec).map_err(err)?);
        let off = b * 16 * n_obj + 16 * oi;
        target[off..off + 16].copy_from_slice(&corner_targets(&s));
        weight[off..off + 16].fill(1.0);
    }
    let dev = Device::Cpu;
    Ok(Batch {
        input: Tensor::from_vec(input, (batch, 3, s_px, s_px), &dev)?,
        target: Tensor::from_vec(target, (batch, 16 * n_obj), &dev)?,
        weight: Some(Tensor::from_vec(weight, (batch, 16 * n_obj), &dev)?),
    })
}

/// Range-classifier batch (§3.3): unmirrored windows of object `oi`,
/// u32 range labels.
pub fn classifier(
    gen: &SceneGenerator,
    seed: u64,
    step: u64,
    batch: usize,
    oi: usize,
    spec: &InputSpec,
) -> Result<Batch> {
    let mut input = Vec::new();
    let mut labels = Vec::with_capacity(batch);
    let mut s_px = 0;
    for b in 0..batch {
        let idx = step * batch as u64 + b as u64;
        let s = retry(idx, |i| gen.classifier_window(seed, i, oi))?;
        s_px = s.window.size_px;
        input.extend(window_to_planes(&s.rgb, s_px, spec).map_err(err)?);
        labels.push(u32::from(s.range.index()));
    }
    let dev = Device::Cpu;
    Ok(Batch {
        input: Tensor::from_vec(input, (batch, 3, s_px, s_px), &dev)?,
        target: Tensor::from_vec(labels, batch, &dev)?,
        weight: None,
    })
}

/// Refiner batch (Eq. 5): window + rendering of a perturbed pose (mask: 4
/// channels, colour: 6), target the corner offsets (normalised) from the
/// perturbed to the true corners. The rendering is of the object's render
/// mesh (`meshes`, the one written into the weights file) and goes through
/// the pipeline's own input builder, so run time sees the same input.
#[allow(clippy::too_many_arguments)]
pub fn refiner(
    gen: &SceneGenerator,
    seed: u64,
    step: u64,
    batch: usize,
    oi: usize,
    color: bool,
    p: &Perturbation,
    meshes: &BTreeMap<u32, ObjectMesh>,
    spec: &InputSpec,
) -> Result<Batch> {
    let obj_id = gen
        .objects()
        .get(oi)
        .map(|o| o.obj_id)
        .ok_or_else(|| err("no such object"))?;
    let mesh = meshes
        .get(&obj_id)
        .ok_or_else(|| err(format!("no render mesh for object {obj_id}")))?;
    let kind = if color {
        RefineKind::Color
    } else {
        RefineKind::Mask
    };
    let k = gen.config().k;
    let mut input = Vec::new();
    let mut target = Vec::with_capacity(batch * 16);
    let mut s_px = 0;
    for b in 0..batch {
        let idx = step * batch as u64 + b as u64;
        let r = retry(idx, |i| gen.refiner(seed, i, oi, p))?;
        s_px = r.base.window.size_px;
        let kw = r.base.window.intrinsics(&k).map_err(err)?;
        input.extend(
            refiner_input_planes(&r.base.rgb, mesh, &r.perturbed, &kw, s_px, kind, spec)
                .map_err(err)?,
        );
        target.extend(corner_offsets(
            &r.perturbed_corners_win,
            &r.base.corners_win,
            s_px,
        ));
    }
    let dev = Device::Cpu;
    Ok(Batch {
        input: Tensor::from_vec(input, (batch, kind.in_channels(), s_px, s_px), &dev)?,
        target: Tensor::from_vec(target, (batch, 16), &dev)?,
        weight: None,
    })
}

/// How many objects a segmentation frame shows (at most).
const SEG_MAX_OBJECTS_PER_FRAME: usize = 6;

/// Segmentation batches (§3.1): frames resized to `seg_wh`, coverage
/// targets at the coarse grid (`stride` 16) or, for the fine net (`crop` =
/// `Some(side)`), on `side × side` crops around a visible object at stride 8.
pub fn segmentation(
    gen: &SceneGenerator,
    seed: u64,
    step: u64,
    batch: usize,
    stride: usize,
    crop: Option<usize>,
    spec: &InputSpec,
) -> Result<Batch> {
    let n_obj = gen.objects().len();
    let (fw, fh) = (gen.config().width, gen.config().height);
    let [sw, sh] = spec.seg_input_wh;
    let (gw, gh) = (sw / stride, sh / stride);
    let (iw, ih) = crop.map_or((sw, sh), |c| (c, c));
    let (tw, th) = (iw / stride, ih / stride);
    let mut input = Vec::with_capacity(batch * 3 * iw * ih);
    let mut target = vec![0.0f32; batch * n_obj * tw * th];
    let mut seg_rgb = vec![0u8; sw * sh * 3];
    for b in 0..batch {
        let idx = step * batch as u64 + b as u64;
        let mut rng = bb8_data::synth::Pcg32::new(seed ^ idx, 11);
        let k = 1 + rng.below(SEG_MAX_OBJECTS_PER_FRAME.min(n_obj));
        let start = rng.below(n_obj);
        let which: Vec<usize> = (0..k).map(|j| (start + j) % n_obj).collect();
        let f = gen.frame(seed, idx, &which).map_err(err)?;
        let rs = ResampleSpec::whole_image(fw, fh, sw, sh);
        resample_rgb8(&f.rgb, fw, fh, &rs, &mut seg_rgb).map_err(err)?;
        let planes = rgb8_to_planes(&seg_rgb, sw, sh, spec).map_err(err)?;
        let covs: Vec<(usize, Vec<f32>)> = f
            .instances
            .iter()
            .enumerate()
            .map(|(n, inst)| (inst.object_index, f.coverage(n, fw, fh, gw, gh)))
            .collect();
        // Crop origin in grid cells (fine net): around a visible object.
        let (cx0, cy0) = match crop {
            None => (0, 0),
            Some(_) => {
                let (_, cov) = &covs[rng.below(covs.len())];
                let hits: Vec<usize> = (0..cov.len()).filter(|&i| cov[i] > 0.0).collect();
                let c = if hits.is_empty() {
                    rng.below(cov.len())
                } else {
                    hits[rng.below(hits.len())]
                };
                let (x, y) = (c % gw, c / gw);
                let jx = rng.below(tw);
                let jy = rng.below(th);
                (
                    (x + jx).saturating_sub(tw).min(gw - tw),
                    (y + jy).saturating_sub(th).min(gh - th),
                )
            }
        };
        let (px0, py0) = (cx0 * stride, cy0 * stride);
        for c in 0..3 {
            let plane = &planes[c * sw * sh..(c + 1) * sw * sh];
            for y in 0..ih {
                let row = (py0 + y) * sw + px0;
                input.extend_from_slice(&plane[row..row + iw]);
            }
        }
        for (oi, cov) in &covs {
            for y in 0..th {
                for x in 0..tw {
                    let t = &mut target[((b * n_obj + oi) * th + y) * tw + x];
                    *t = t.max(cov[(cy0 + y) * gw + cx0 + x]);
                }
            }
        }
    }
    let dev = Device::Cpu;
    Ok(Batch {
        input: Tensor::from_vec(input, (batch, 3, ih, iw), &dev)?,
        target: Tensor::from_vec(target, (batch, n_obj, th, tw), &dev)?,
        weight: None,
    })
}
