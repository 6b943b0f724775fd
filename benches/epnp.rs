//! EPnP latency (criterion).
//!
//! - `epnp_bbox8_sigma1/{closed_form,refined}`: the 8 box corners of the 480
//!   `bbox` problems of `testdata/pnp/problems.csv` at 1 px noise, one
//!   problem per iteration, cycling through all of them.
//! - `epnp_cloud_sigma1/{closed_form,refined}/n`: n = 4, 32, 128, 512, 2048
//!   random points in a 120 mm cube at a random pose, 1 px noise (seeded
//!   SplitMix64; 64 problems per n, cycled).
//!
//! ```bash
//! cargo bench -p bb8-benches --bench epnp
//! ```
//! OpenCV's times on the same 480 problems: `python3 benches/opencv_pnp.py`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

#[path = "../crates/bb8-core/tests/support/pnp_problems.rs"]
mod pnp_problems;

use std::hint::black_box;
use std::path::Path;

use bb8_core::epnp::{epnp, EpnpConfig};
use bb8_core::nalgebra::{Point2, Point3, Rotation3, Vector3};
use bb8_core::{project_into, ObjToCam};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use pnp_problems::{k_linemod, load, PROBLEMS_CSV};

/// Problems per synthetic size.
const SYNTH_PROBLEMS: usize = 64;
/// Synthetic sizes.
const SYNTH_N: [usize; 5] = [4, 32, 128, 512, 2048];
/// Pixel noise of the synthetic problems [px].
const SYNTH_SIGMA_PX: f64 = 1.0;

type Problem = (Vec<Point3<f64>>, Vec<Point2<f64>>);

/// SplitMix64 → uniform [lo, hi) and standard normal (Box-Muller).
struct Rng(u64);
impl Rng {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        lo + (hi - lo) * ((z >> 11) as f64 / (1u64 << 53) as f64)
    }
    fn normal(&mut self) -> f64 {
        let u1 = self.uniform(f64::MIN_POSITIVE, 1.0);
        let u2 = self.uniform(0.0, 1.0);
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

fn bbox_problems_sigma1() -> Vec<Problem> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(PROBLEMS_CSV);
    let v: Vec<Problem> = load(&path)
        .into_iter()
        .filter(|p| p.group() == "bbox" && p.sigma_px == 1.0)
        .map(|p| (p.p_obj, p.uv))
        .collect();
    assert_eq!(v.len(), 480);
    v
}

fn synthetic(n: usize, rng: &mut Rng) -> Vec<Problem> {
    let k = k_linemod();
    (0..SYNTH_PROBLEMS)
        .map(|_| {
            let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal());
            let gt = ObjToCam::new(
                Rotation3::from_scaled_axis(axis.normalize() * rng.uniform(0.0, 3.1)),
                Vector3::new(
                    rng.uniform(-150.0, 150.0),
                    rng.uniform(-120.0, 120.0),
                    rng.uniform(350.0, 1500.0),
                ),
            );
            let p: Vec<Point3<f64>> = (0..n)
                .map(|_| {
                    Point3::new(
                        rng.uniform(-60.0, 60.0),
                        rng.uniform(-60.0, 60.0),
                        rng.uniform(-60.0, 60.0),
                    )
                })
                .collect();
            let mut uv = vec![Point2::origin(); n];
            project_into(&p, &gt, &k, &mut uv).unwrap();
            for m in &mut uv {
                m.x += SYNTH_SIGMA_PX * rng.normal();
                m.y += SYNTH_SIGMA_PX * rng.normal();
            }
            (p, uv)
        })
        .collect()
}

fn configs() -> [(&'static str, EpnpConfig); 2] {
    [
        ("closed_form", EpnpConfig::default().refine(false)),
        ("refined", EpnpConfig::default()),
    ]
}

fn bench_problems(
    c: &mut Criterion,
    group: &str,
    id: impl Fn(&str) -> BenchmarkId,
    problems: &[Problem],
) {
    let k = k_linemod();
    let mut g = c.benchmark_group(group);
    for (name, cfg) in configs() {
        g.bench_function(id(name), |b| {
            let mut i = 0;
            b.iter(|| {
                let (p, uv) = &problems[i];
                i = (i + 1) % problems.len();
                black_box(epnp(black_box(p), black_box(uv), &k, &cfg).ok())
            });
        });
    }
    g.finish();
}

fn bench_bbox(c: &mut Criterion) {
    let problems = bbox_problems_sigma1();
    bench_problems(
        c,
        "epnp_bbox8_sigma1",
        |name| BenchmarkId::from_parameter(name),
        &problems,
    );
}

fn bench_synthetic(c: &mut Criterion) {
    let mut rng = Rng(0x5eed);
    for n in SYNTH_N {
        let problems = synthetic(n, &mut rng);
        bench_problems(
            c,
            "epnp_cloud_sigma1",
            |name| BenchmarkId::new(name, n),
            &problems,
        );
    }
}

criterion_group! {
    name = epnp_benches;
    config = Criterion::default().sample_size(100).noise_threshold(0.03);
    targets = bench_bbox, bench_synthetic
}
criterion_main!(epnp_benches);
