//! Instruction counts of the geometry hot paths, for `valgrind --tool=callgrind`
//! (a noise-free complement to the criterion medians of the `epnp` and
//! `render` benches on a shared machine).
//!
//! `geometry_ir <op> <calls>` loads the inputs of the bench, then runs `op`
//! `calls` times: `epnp_closed` / `epnp_refined` (the 480 `bbox` problems of
//! `testdata/pnp/problems.csv` at 1 px noise, cycled, as `epnp_bbox8_sigma1`)
//! or `render_mask` / `render_mask_depth` / `render_colour` (LM-O obj_000001
//! into its 128×128 window, as `render/obj_000001_128x128`); with more
//! calls than a batch it also prints a rough wall-clock figure (the best
//! mean over batches), for A/B runs of two builds in turn. `epnp_fingerprint`
//! hashes every output of EPnP on the 2900 problems (closed form and
//! refined), to show that a change leaves them bit for bit. Instructions
//! per call = (Ir(calls) − Ir(0)) / calls:
//!
//! ```bash
//! cargo build --release -p bb8-tests --example geometry_ir
//! for n in 0 4800; do valgrind --tool=callgrind --callgrind-out-file=/dev/null \
//!   target/release/examples/geometry_ir epnp_refined $n 2>&1 | grep refs; done
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

#[path = "../crates/bb8-core/tests/support/pnp_problems.rs"]
mod pnp_problems;

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use bb8_core::epnp::{epnp, EpnpConfig};
use bb8_core::nalgebra::{Rotation3, Vector3};
use bb8_core::window::window_for_box;
use bb8_core::VertexScratch;
use bb8_core::{render, Box2, Intrinsics, MeshRef, ObjToCam, RenderConfig, RenderTarget};
use pnp_problems::{k_linemod, load, PROBLEMS_CSV};

/// The pose net's input side [px] (as the render bench).
const WINDOW_PX: usize = 128;
/// Window side over the object's 2D box side (as the render bench).
const WINDOW_MARGIN: f64 = 1.4;
/// Renders per batch of the wall-clock figure.
const BATCH: usize = 50;

/// FNV-1a, 64 bit: a fingerprint of the rendered buffers, to check that an
/// optimisation leaves every pixel as it was.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let op = args.get(1).map_or("epnp_refined", String::as_str);
    let calls: usize = args.get(2).map_or(1000, |s| s.parse().unwrap());
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    match op {
        "epnp_closed" | "epnp_refined" => {
            let cfg = EpnpConfig::default().refine(op == "epnp_refined");
            let problems: Vec<_> = load(&root.join(PROBLEMS_CSV))
                .into_iter()
                .filter(|p| p.group() == "bbox" && p.sigma_px == 1.0)
                .collect();
            let k = k_linemod();
            let mut acc = 0.0;
            let (mut best_s, mut t0) = (f64::INFINITY, Instant::now());
            for i in 0..calls {
                if i % problems.len() == 0 && i > 0 {
                    best_s = best_s.min(t0.elapsed().as_secs_f64() / problems.len() as f64);
                    t0 = Instant::now();
                }
                let p = &problems[i % problems.len()];
                let s = epnp(black_box(&p.p_obj), black_box(&p.uv), &k, &cfg).unwrap();
                acc += s.reprojection_rmse_px;
            }
            if calls > problems.len() {
                println!(
                    "best pass over the {} problems: {:.3} µs per call",
                    problems.len(),
                    best_s * 1e6
                );
            }
            println!(
                "{op} x{calls}: mean rmse {:.4} px",
                acc / calls.max(1) as f64
            );
        }
        "render_mask" | "render_mask_depth" | "render_colour" => {
            let mesh = bb8_data::read_ply(root.join("assets/lmo/models/obj_000001.ply")).unwrap();
            let colors = mesh.colors_rgb.clone().unwrap();
            let normals = mesh.normals.clone().unwrap();
            let mref = MeshRef::new(&mesh.positions_mm, &mesh.faces)
                .unwrap()
                .with_colors(&colors)
                .unwrap()
                .with_normals(&normals)
                .unwrap();
            let k = Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899).unwrap();
            let pose = ObjToCam::new(
                Rotation3::from_euler_angles(2.1, -0.4, 0.7),
                Vector3::new(-60.0, 40.0, 800.0),
            );
            let uv: Vec<_> = mesh
                .positions_mm
                .iter()
                .map(|p| k.project(&pose.transform_point(p)).unwrap())
                .collect();
            let window =
                window_for_box(&Box2::from_points(&uv).unwrap(), WINDOW_MARGIN, WINDOW_PX).unwrap();
            let kw = window.intrinsics(&k).unwrap();
            let n = WINDOW_PX * WINDOW_PX;
            let (mut mask, mut depth, mut rgb) = (vec![0u8; n], vec![0f32; n], vec![0u8; 3 * n]);
            let mut scratch = vec![VertexScratch::default(); mesh.positions_mm.len()];
            let cfg = RenderConfig::default();
            let (mut covered, mut scanned) = (0u64, 0u64);
            // Wall clock, as a quick A/B check between two builds run in
            // turn: the best mean over batches of `BATCH` calls (the
            // figures quoted come from criterion).
            let (mut best_s, mut t0) = (f64::INFINITY, Instant::now());
            for it in 0..calls {
                if it % BATCH == 0 && it > 0 {
                    best_s = best_s.min(t0.elapsed().as_secs_f64() / BATCH as f64);
                    t0 = Instant::now();
                }
                let mut t = RenderTarget::new(WINDOW_PX, WINDOW_PX)
                    .with_mask(&mut mask)
                    .with_vertex_scratch(&mut scratch);
                if op != "render_mask" {
                    t = t.with_depth(&mut depth);
                }
                if op == "render_colour" {
                    t = t.with_rgb(&mut rgb);
                }
                t.clear([0, 0, 0]);
                let stats = render(&mref, black_box(&pose), &kw, &mut t, &cfg).unwrap();
                covered += u64::from(stats.pixels_covered);
                scanned += u64::from(stats.scanned);
            }
            if calls > BATCH {
                println!("best batch of {BATCH}: {:.1} µs per call", best_s * 1e6);
            }
            let set = mask.iter().filter(|&&m| m != 0).count();
            let depth_bytes: Vec<u8> = depth.iter().flat_map(|d| d.to_le_bytes()).collect();
            println!(
                "{op} x{calls}: {set} mask pixels; in all {scanned} triangles scanned, {covered} pixels covered; \
                 FNV-1a of mask {:016x}, depth {:016x}, colour {:016x}",
                fnv1a(&mask),
                fnv1a(&depth_bytes),
                fnv1a(&rgb)
            );
        }
        "epnp_fingerprint" => {
            // Every output bit of `epnp` on the 2900 problems, closed form
            // and refined: an optimisation that claims to change nothing
            // must leave these two hashes as they were.
            let k = k_linemod();
            let problems = load(&root.join(PROBLEMS_CSV));
            for refine in [false, true] {
                let cfg = EpnpConfig::default().refine(refine);
                let mut bytes = Vec::new();
                for p in &problems {
                    match epnp(&p.p_obj, &p.uv, &k, &cfg) {
                        Ok(s) => {
                            let r = s.pose.cam_r_obj.matrix();
                            let t = s.pose.cam_t_obj;
                            let values = r.iter().chain(t.iter()).copied().chain([
                                s.reprojection_rmse_px,
                                s.closed_form_rmse_px,
                                f64::from(s.lm_iterations),
                            ]);
                            for v in values {
                                bytes.extend_from_slice(&v.to_bits().to_le_bytes());
                            }
                        }
                        Err(e) => bytes.extend_from_slice(format!("{e:?}").as_bytes()),
                    }
                }
                let what = if refine { "refined" } else { "closed form" };
                println!(
                    "epnp {what} on the {} problems: FNV-1a {:016x}",
                    problems.len(),
                    fnv1a(&bytes)
                );
            }
        }
        _ => panic!("unknown op {op}"),
    }
}
