//! Segmentation post-processing on the paper's grids (§3.1): threshold the
//! fine net's 64×48 score map, label its components and take the largest
//! (with its centroid in pixels), and the same on the 32×24 coarse grid.
//!
//! The score map is a realistic object mask: an occluded, soft-edged ellipse
//! of about 18×12 cells, per-cell noise, and a small false-positive blob,
//! generated from a fixed seed so every run times the same input.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use bb8_core::components::{
    label_components, threshold, Connectivity, GridSize, COARSE_GRID, FINE_GRID,
};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use std::hint::black_box;

/// The paper's fine threshold τ2 is not published; 0.5 is the midpoint of a
/// sigmoid output.
const TAU: f64 = 0.5;

/// PCG32 (O'Neill 2014, XSH-RR output), enough for reproducible noise.
struct Pcg32(u64);

impl Pcg32 {
    fn next_f32(&mut self) -> f32 {
        let old = self.0;
        self.0 = old
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        let rot = (old >> 59) as u32;
        let x = xorshifted.rotate_right(rot);
        (x >> 8) as f32 / (1u32 << 24) as f32
    }
}

/// Scores of a soft ellipse centred at (cx, cy) with semi-axes (ax, ay)
/// [cells], a vertical occluder stripe, noise, and a 2×2 false positive.
fn score_map(grid: GridSize, scale: f64, seed: u64) -> Vec<f32> {
    let mut rng = Pcg32(seed);
    let (cx, cy, ax, ay) = (30.0 * scale, 22.0 * scale, 9.0 * scale, 6.0 * scale);
    let mut s = vec![0.0f32; grid.width * grid.height];
    for y in 0..grid.height {
        for x in 0..grid.width {
            let dx = (x as f64 - cx) / ax;
            let dy = (y as f64 - cy) / ay;
            let r = (dx * dx + dy * dy).sqrt();
            // Logistic edge, one cell wide.
            let inside = 1.0 / (1.0 + ((r - 1.0) * ax).exp());
            let occluded = (x as f64 - (cx + 3.0 * scale)).abs() < 1.5 * scale;
            let base = if occluded { 0.1 * inside } else { inside };
            let noise = 0.3 * (rng.next_f32() - 0.5);
            s[y * grid.width + x] = (base as f32 + noise).clamp(0.0, 1.0);
        }
    }
    let (fx, fy) = ((52.0 * scale) as usize, (8.0 * scale) as usize);
    for (x, y) in [(fx, fy), (fx + 1, fy), (fx, fy + 1), (fx + 1, fy + 1)] {
        s[y * grid.width + x] = 0.9;
    }
    s
}

fn bench_components(c: &mut Criterion) {
    let mut group = c.benchmark_group("components");
    for (name, grid, scale) in [
        ("fine_64x48", FINE_GRID, 1.0),
        ("coarse_32x24", COARSE_GRID, 0.5),
    ] {
        let scores = score_map(grid, scale, 0x5eed_bb08);
        let n = grid.width * grid.height;
        let mut mask = vec![false; n];
        let mut labels = vec![0u32; n];
        let mut stack = vec![0u32; n];
        // Sanity: the ellipse is the largest component, split by the stripe
        // or not, plus the false positive and noise specks.
        threshold(&scores, grid, TAU, &mut mask).unwrap();
        let l =
            label_components(&mask, grid, Connectivity::Eight, &mut labels, &mut stack).unwrap();
        assert!(l.num_components >= 2);
        assert!(l.largest.unwrap().cell_count > n / 40);

        group.bench_function(BenchmarkId::new("threshold_label_largest", name), |b| {
            b.iter(|| {
                threshold(black_box(&scores), grid, TAU, &mut mask).unwrap();
                let l = label_components(&mask, grid, Connectivity::Eight, &mut labels, &mut stack)
                    .unwrap();
                let big = l.largest.unwrap();
                black_box(big.centroid_px(grid, 640, 480).unwrap())
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = components;
    config = Criterion::default().sample_size(100).noise_threshold(0.03);
    targets = bench_components
}
criterion_main!(components);
