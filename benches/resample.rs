//! bb8-core `resample_rgb8` alone (criterion), on one core.
//!
//! - `resample/frame_640x480_to_512x384`: the whole frame to the segmentation
//!   input (scale 0.8, 2 × 2 bilinear samples per output pixel);
//! - `resample/window_150px_to_64x64/{plain,mirror}`: a pose window inside the
//!   frame (scale 0.43, 3 × 3 samples), without and with left-right mirroring;
//! - `resample/window_150px_to_64x64_edge`: the same window half outside the
//!   frame (grey samples);
//! - `resample/window_40px_to_64x64`: a small object's window, upscaled 1.6×
//!   (one sample per output pixel).
//!
//! ```bash
//! cargo bench -p bb8-benches --bench resample
//! BB8_BENCH_CLOCK=thread_cpu cargo bench -p bb8-benches --bench resample
//! python3 benches/resample_peer.py   # right after: OpenCV's cv2.resize on the same sizes
//! ```
//! With `BB8_BENCH_CLOCK=thread_cpu` (Linux) criterion measures the CPU time
//! of the benchmarking thread (`CLOCK_THREAD_CPUTIME_ID`) instead of wall
//! time, so that the time other processes take on a shared machine does not
//! count (their cache traffic still does); the ids are then `resample_cpu/...`.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::hint::black_box;

use bb8_core::nalgebra::Point2;
use bb8_core::resample::{resample_rgb8, ResampleSpec};
use criterion::measurement::Measurement;
use criterion::Criterion;

#[macro_use]
#[path = "clock.rs"]
mod clock;

/// Frame size \[px\] (LM-O).
const FRAME_W_PX: usize = 640;
/// Frame height \[px\].
const FRAME_H_PX: usize = 480;
/// Segmentation input size \[px\].
const SEG_WH_PX: (usize, usize) = (512, 384);
/// Pose window size \[px\].
const WINDOW_PX: usize = 64;

/// A textured frame (smooth gradients plus a hashed pattern), deterministic.
fn frame() -> Vec<u8> {
    let mut v = Vec::with_capacity(FRAME_W_PX * FRAME_H_PX * 3);
    for y in 0..FRAME_H_PX {
        for x in 0..FRAME_W_PX {
            let hsh = (x as u32).wrapping_mul(2_654_435_761) ^ (y as u32).wrapping_mul(40_503);
            v.push((x * 255 / FRAME_W_PX) as u8 ^ (hsh >> 27) as u8);
            v.push((y * 255 / FRAME_H_PX) as u8);
            v.push((hsh >> 13) as u8);
        }
    }
    v
}

fn window_spec(x0_px: f64, y0_px: f64, side_px: f64, mirror: bool) -> ResampleSpec {
    let s = WINDOW_PX as f64 / side_px;
    ResampleSpec {
        origin_px: Point2::new(x0_px, y0_px),
        scale_u: s,
        scale_v: s,
        out_w: WINDOW_PX,
        out_h: WINDOW_PX,
        mirror,
    }
}

fn bench_resample<M: Measurement>(c: &mut Criterion<M>, group: &str) {
    let rgb = frame();
    let (w, h) = (FRAME_W_PX, FRAME_H_PX);
    let mut g = c.benchmark_group(group);
    let (sw, sh) = SEG_WH_PX;
    let seg = ResampleSpec::whole_image(w, h, sw, sh);
    let mut seg_rgb = vec![0u8; sw * sh * 3];
    g.bench_function("frame_640x480_to_512x384", |b| {
        b.iter(|| resample_rgb8(black_box(&rgb), w, h, &seg, black_box(&mut seg_rgb)).unwrap())
    });
    let mut win = vec![0u8; WINDOW_PX * WINDOW_PX * 3];
    let cases = [
        (
            "window_150px_to_64x64/plain",
            window_spec(245.3, 165.7, 150.0, false),
        ),
        (
            "window_150px_to_64x64/mirror",
            window_spec(245.3, 165.7, 150.0, true),
        ),
        (
            "window_150px_to_64x64_edge",
            window_spec(-75.2, 390.4, 150.0, false),
        ),
        (
            "window_40px_to_64x64",
            window_spec(300.2, 200.6, 40.0, false),
        ),
    ];
    for (name, spec) in cases {
        g.bench_function(name, |b| {
            b.iter(|| resample_rgb8(black_box(&rgb), w, h, &spec, black_box(&mut win)).unwrap())
        });
    }
    g.finish();
}

clocked_main!("resample", bench_resample, config);

fn config<M: Measurement>(c: Criterion<M>) -> Criterion<M> {
    c.sample_size(50)
        .noise_threshold(0.03)
        .configure_from_args()
}
