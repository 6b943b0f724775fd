//! bb8-core's zero-allocation guarantee, measured: every run-time function
//! is called under a counting global allocator ([`counting_alloc`]) and must
//! make exactly 0 heap operations (no alloc, realloc or free).
//!
//! Inputs are built and meshes loaded *before* measuring; only the bb8-core
//! calls run inside [`heap_ops`]. Each result is also checked to be the
//! success path (an early error return would be trivially allocation-free).
//! Counting is per thread, so the harness's threads and the other tests,
//! which run in parallel, do not disturb the count.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod counting_alloc;

use std::hint::black_box;
use std::path::PathBuf;

use bb8_core::components::{
    active_cells, component_mask, CellIndex, COARSE_GRID, FINE_GRID, SEG_INPUT_H_PX, SEG_INPUT_W_PX,
};
use bb8_core::metrics::{add, adi, adi_with_scratch, cm_deg, mspd, mssd, proj, re, te};
use bb8_core::mirror::mirrored_intrinsics;
use bb8_core::nalgebra::{Point2, Point3, Rotation3, Vector3};
use bb8_core::render::{
    face_neighbours, render_silhouette, HalfEdge, SilhouetteTarget, VertexScratch,
};
use bb8_core::resample::grid::GridPlan;
use bb8_core::symmetry::ContinuousSymmetry;
use bb8_core::window::{window_for_box, Window};
use bb8_core::{
    bop_symmetry_transforms, epnp, epnp_corners, label_components, mirror_corners, mirror_pose,
    project_corners, project_into, project_points, render, resample::resample_rgb8,
    rotation_error_deg, threshold, translation_error_mm, unmirror_corners, Bbox3, Box2,
    Connectivity, Culling, EpnpConfig, GridSize, Intrinsics, MeshRef, MirrorPlane, ObjToCam,
    PoseRange, RenderConfig, RenderTarget, Symmetry, SymmetryAxis,
};
use counting_alloc::heap_ops;

/// The ape's (LM-O object 1) box: `min_*` and `size_*` of `"1"` in
/// `assets/lmo/models/models_info.json` \[mm\].
const APE_MIN_MM: [f64; 3] = [-37.9343, -38.7996, -45.8845];
const APE_SIZE_MM: [f64; 3] = [75.8686, 77.5992, 91.769];

/// LM-O camera (`testdata/lmo/camera.json`) \[px\].
const LMO_K: [f64; 4] = [572.4114, 573.57043, 325.2611, 242.04899];
const LMO_W_PX: u32 = 640;
const LMO_H_PX: usize = 480;

/// Side of the refiner's render window \[px\].
const RENDER_PX: usize = 128;

/// EPnP on exact correspondences must recover the pose to this \[deg\].
const EXACT_ROT_TOL_DEG: f64 = 1e-6;

fn k_lmo() -> Intrinsics {
    Intrinsics::new(LMO_K[0], LMO_K[1], LMO_K[2], LMO_K[3]).unwrap()
}

fn ape_box() -> Bbox3 {
    Bbox3::from_extents(APE_MIN_MM, APE_SIZE_MM).unwrap()
}

/// A few oblique views at LM-O distances.
fn poses() -> [ObjToCam; 3] {
    [
        ObjToCam::new(
            Rotation3::from_euler_angles(2.1, -0.4, 0.7),
            Vector3::new(-45.0, 30.0, 800.0),
        ),
        ObjToCam::new(
            Rotation3::from_euler_angles(-0.3, 1.2, -2.5),
            Vector3::new(60.0, -20.0, 650.0),
        ),
        ObjToCam::new(
            Rotation3::from_euler_angles(0.9, 0.1, 3.0),
            Vector3::new(0.0, 10.0, 1100.0),
        ),
    ]
}

/// Deterministic pseudo-random numbers in [0, 1) (64-bit LCG, Knuth's MMIX
/// constants), so the inputs are the same on every run.
struct Lcg(u64);

impl Lcg {
    fn next_unit(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// `n` points spread through the ape's box \[mm\].
fn points_in_box(n: usize, seed: u64) -> Vec<Point3<f64>> {
    let mut rng = Lcg(seed);
    (0..n)
        .map(|_| {
            Point3::from(core::array::from_fn(|a| {
                APE_MIN_MM[a] + APE_SIZE_MM[a] * rng.next_unit()
            }))
        })
        .collect()
}

fn repo_path(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(rel)
}

/// Asserts that `f` made no heap operation and returns its result.
fn assert_no_heap<R>(what: &str, f: impl FnOnce() -> R) -> R {
    let (out, ops) = heap_ops(f);
    assert_eq!(ops, 0, "{what}: {ops} heap operations");
    out
}

#[test]
fn counter_counts_this_threads_allocations() {
    let (v, ops) = heap_ops(|| black_box(Vec::<u64>::with_capacity(16)));
    assert!(ops >= 1, "a Vec allocation was not counted");
    drop(v);
    let (_, ops) = heap_ops(|| {
        let mut v: Vec<u8> = Vec::new();
        v.extend_from_slice(black_box(&[1, 2, 3]));
        v.extend_from_slice(black_box(&[0; 64]));
        black_box(&v);
    });
    // One alloc, at least one realloc, one free.
    assert!(ops >= 3, "alloc + realloc + free counted as {ops}");
    let (_, ops) = heap_ops(|| black_box(1.0f64 + black_box(2.0)));
    assert_eq!(ops, 0);
}

#[test]
fn counter_ignores_other_threads() {
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
    use std::sync::Arc;
    use std::time::{Duration, Instant};
    /// Allocations the other thread must make while this one measures.
    const OVERLAP_ALLOCS: u64 = 1000;
    let stop = Arc::new(AtomicBool::new(false));
    let churned = Arc::new(AtomicU64::new(0));
    let (stop2, churned2) = (stop.clone(), churned.clone());
    let churn = std::thread::spawn(move || {
        while !stop2.load(Ordering::Relaxed) {
            black_box(vec![0u8; 256]);
            churned2.fetch_add(1, Ordering::Relaxed);
        }
    });
    while churned.load(Ordering::Relaxed) == 0 {
        std::thread::yield_now();
    }
    // Measure until the other thread has allocated OVERLAP_ALLOCS more times
    // (or 30 s pass on a starved machine): atomics and Instant do not allocate.
    let (overlap, ops) = heap_ops(|| {
        let start = churned.load(Ordering::Relaxed);
        let t0 = Instant::now();
        loop {
            let done = churned.load(Ordering::Relaxed) - start;
            if done >= OVERLAP_ALLOCS || t0.elapsed() > Duration::from_secs(30) {
                break done;
            }
            std::hint::spin_loop();
        }
    });
    stop.store(true, Ordering::Relaxed);
    churn.join().unwrap();
    assert!(overlap >= OVERLAP_ALLOCS, "the other thread did not run");
    assert_eq!(ops, 0, "another thread's allocations leaked into the count");
}

/// A named PnP problem: object points \[mm\] and their pixels \[px\].
type Problem<'a> = (&'static str, &'a [Point3<f64>], &'a [Point2<f64>]);

#[test]
fn epnp_on_8_4_and_100_points() {
    let k = k_lmo();
    let bbox = ape_box();
    let corners = bbox.corners();
    let cloud = points_in_box(100, 7);
    // A non-coplanar 4-point set (a tetrahedron of box corners: the P3P path)
    // and a coplanar one (the z = min face: the planar path).
    let tetra = [corners[0], corners[3], corners[5], corners[6]];
    let face = [corners[0], corners[2], corners[4], corners[6]];
    let configs = [EpnpConfig::default(), EpnpConfig::default().refine(false)];
    for gt in poses() {
        let uv8 = project_corners(&bbox, &gt, &k).unwrap();
        let mut uv100 = vec![Point2::origin(); cloud.len()];
        project_into(&cloud, &gt, &k, &mut uv100).unwrap();
        let mut uv_tetra = [Point2::origin(); 4];
        project_into(&tetra, &gt, &k, &mut uv_tetra).unwrap();
        let mut uv_face = [Point2::origin(); 4];
        project_into(&face, &gt, &k, &mut uv_face).unwrap();
        for cfg in &configs {
            let problems: [Problem<'_>; 4] = [
                ("epnp 8 corners", &corners, &uv8),
                ("epnp 100 points", &cloud, &uv100),
                ("epnp 4 points", &tetra, &uv_tetra),
                ("epnp 4 coplanar points", &face, &uv_face),
            ];
            for (what, p, uv) in problems {
                let sol = assert_no_heap(what, || epnp(black_box(p), black_box(uv), &k, cfg));
                let sol = sol.unwrap();
                let err = rotation_error_deg(&sol.pose.cam_r_obj, &gt.cam_r_obj);
                // The closed form alone is exact only up to its conditioning.
                let tol = if cfg.refine { EXACT_ROT_TOL_DEG } else { 1e-2 };
                assert!(err < tol, "{what}: rotation error {err}°");
            }
            let sol = assert_no_heap("epnp_corners", || {
                epnp_corners(black_box(&corners), black_box(&uv8), &k, cfg)
            })
            .unwrap();
            assert!(translation_error_mm(&sol.pose.cam_t_obj, &gt.cam_t_obj) < 1e-3);
        }
    }
}

#[test]
fn projection() {
    let k = k_lmo();
    let bbox = ape_box();
    let corners = bbox.corners();
    let cloud = points_in_box(100, 11);
    let mut out = vec![Point2::origin(); cloud.len()];
    for pose in poses() {
        let uv = assert_no_heap("project_corners", || {
            project_corners(black_box(&bbox), &pose, &k)
        })
        .unwrap();
        let uv2 = assert_no_heap("project_points", || {
            project_points(black_box(&corners), &pose, &k)
        })
        .unwrap();
        assert_eq!(uv, uv2);
        assert_no_heap("project_into", || {
            project_into(black_box(&cloud), &pose, &k, &mut out)
        })
        .unwrap();
        assert!(out.iter().all(|p| p.x > 0.0 && p.x < f64::from(LMO_W_PX)));
        let b = assert_no_heap("Box2::from_points", || Box2::from_points(black_box(&uv))).unwrap();
        assert!(b.width() > 0.0);
        let b3 = assert_no_heap("Bbox3::from_points", || {
            Bbox3::from_points(black_box(&cloud))
        })
        .unwrap();
        assert!(b3.diagonal_mm() <= bbox.diagonal_mm());
    }
}

#[test]
fn mirroring() {
    let k = k_lmo();
    let bbox = ape_box();
    for pose in poses() {
        let uv = project_corners(&bbox, &pose, &k).unwrap();
        for plane in [MirrorPlane::X, MirrorPlane::Y, MirrorPlane::Z] {
            let m = assert_no_heap("mirror_corners", || {
                mirror_corners(black_box(&uv), LMO_W_PX, plane)
            })
            .unwrap();
            let back = assert_no_heap("unmirror_corners", || {
                unmirror_corners(black_box(&m), LMO_W_PX, plane)
            })
            .unwrap();
            // W − 1 − (W − 1 − u) is u up to rounding.
            assert!(back.iter().zip(&uv).all(|(a, b)| (a - b).norm() < 1e-9));
            let mp = assert_no_heap("mirror_pose", || mirror_pose(black_box(&pose), plane));
            assert!((mp.cam_t_obj.x + pose.cam_t_obj.x).abs() < 1e-12);
        }
        let km = assert_no_heap("mirrored_intrinsics", || {
            mirrored_intrinsics(black_box(&k), LMO_W_PX)
        })
        .unwrap();
        assert!((km.cx - (f64::from(LMO_W_PX) - 1.0 - k.cx)).abs() < 1e-12);
    }
}

#[test]
fn symmetry_reduce_and_range() {
    // LM-O eggbox (obj 10): one ≈180° rotation about ≈z (models_info.json).
    let eggbox = [[
        -0.999964,
        -0.00333777,
        -0.0077452,
        0.232611,
        0.00321462,
        -0.999869,
        0.0158593,
        0.694388,
        -0.00779712,
        0.0158338,
        0.999844,
        -0.0792063,
        0.0,
        0.0,
        0.0,
        1.0,
    ]];
    let revolution = [ContinuousSymmetry {
        axis: [0.0, 0.0, 1.0],
        offset_mm: [0.0, 0.0, 0.0],
    }];
    let (from_bop, from_bop_rev) = assert_no_heap("Symmetry::from_bop", || {
        (
            Symmetry::from_bop(black_box(&eggbox), &[], MirrorPlane::X),
            Symmetry::from_bop(&[], black_box(&revolution), MirrorPlane::X),
        )
    });
    let (discrete, revolution) = (from_bop.unwrap(), from_bop_rev.unwrap());
    let axis = SymmetryAxis::new(Vector3::z(), Point3::origin(), MirrorPlane::X).unwrap();
    let order4 = Symmetry::discrete(axis, 4).unwrap();
    let nearly = discrete.into_nearly_symmetric().unwrap();
    let symmetries = [Symmetry::None, discrete, order4, revolution, nearly];
    let mut ranges_seen = [false; 4];
    for s in &symmetries {
        for pose in poses() {
            let reduced =
                assert_no_heap("Symmetry::reduce", || s.reduce(black_box(&pose))).unwrap();
            let range =
                assert_no_heap("Symmetry::range_of", || s.range_of(black_box(&pose))).unwrap();
            assert_eq!(range, reduced.range);
            ranges_seen[usize::from(range.index())] = true;
            let beta = assert_no_heap("Symmetry::angle_rad", || s.angle_rad(&reduced.pose));
            assert!(beta.unwrap().is_finite());
            let restored = assert_no_heap("Symmetry::restore_from_window", || {
                s.restore_from_window(black_box(&reduced.pose), range)
            })
            .unwrap();
            assert!(restored.is_finite());
        }
    }
    // The poses reach the plain and the mirrored ranges.
    assert!(ranges_seen[usize::from(PoseRange::R1.index())]);
    assert!(ranges_seen[usize::from(PoseRange::R2.index())]);
}

/// Two blobs of scores (the larger one first in raster order is not the
/// larger one) on `grid`, row-major.
fn two_blob_scores(grid: GridSize) -> Vec<f32> {
    let (w, h) = (grid.width, grid.height);
    let mut s = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let small = x < w / 8 && y < h / 6;
            let (dx, dy) = (x as f64 - 0.6 * w as f64, y as f64 - 0.5 * h as f64);
            let big = dx * dx + dy * dy < (0.2 * h as f64).powi(2);
            s[y * w + x] = if small || big { 0.9 } else { 0.1 };
        }
    }
    s
}

#[test]
fn components_on_32x24_and_64x48() {
    assert_eq!((COARSE_GRID.width, COARSE_GRID.height), (32, 24));
    assert_eq!((FINE_GRID.width, FINE_GRID.height), (64, 48));
    let n_max = FINE_GRID.width * FINE_GRID.height;
    let mut mask = vec![false; n_max];
    let mut labels = vec![0u32; n_max];
    let mut stack = vec![0u32; n_max];
    let mut cells = vec![CellIndex { x: 0, y: 0 }; n_max];
    let mut largest_mask = vec![false; n_max];
    for grid in [COARSE_GRID, FINE_GRID] {
        let n = grid.width * grid.height;
        let scores = two_blob_scores(grid);
        for connectivity in [Connectivity::Four, Connectivity::Eight] {
            let active = assert_no_heap("threshold", || {
                threshold(black_box(&scores), grid, 0.5, &mut mask[..n])
            })
            .unwrap();
            let lab = assert_no_heap("label_components", || {
                label_components(&mask[..n], grid, connectivity, &mut labels, &mut stack)
            })
            .unwrap();
            assert_eq!(lab.num_components, 2);
            let big = lab.largest.unwrap();
            let count = assert_no_heap("active_cells", || {
                active_cells(&labels, grid, big.label, &mut cells)
            })
            .unwrap();
            assert_eq!(count, big.cell_count);
            assert!(count < active);
            let kept = assert_no_heap("component_mask", || {
                component_mask(&labels, grid, big.label, &mut largest_mask)
            })
            .unwrap();
            assert_eq!(kept, count);
            let c = assert_no_heap("Component::centroid_px", || {
                big.centroid_px(grid, SEG_INPUT_W_PX, SEG_INPUT_H_PX)
            })
            .unwrap();
            assert!(c.x > 0.5 * SEG_INPUT_W_PX as f64);
        }
    }
}

#[test]
fn resampling_and_windows() {
    let (w, h) = (LMO_W_PX as usize, LMO_H_PX);
    let src: Vec<u8> = (0..w * h * 3).map(|i| (i * 7 % 251) as u8).collect();
    let mut seg = vec![0u8; SEG_INPUT_W_PX * SEG_INPUT_H_PX * 3];
    let mut win = vec![0u8; RENDER_PX * RENDER_PX * 3];
    let k = k_lmo();
    let uv = project_corners(&ape_box(), &poses()[0], &k).unwrap();
    let b = Box2::from_points(&uv).unwrap();
    // The segmentation input: the whole frame shrunk to 512 × 384.
    let full = Window {
        origin_px: Point2::new(-0.5, -0.5),
        scale: SEG_INPUT_W_PX as f64 / w as f64,
        size_px: SEG_INPUT_W_PX,
    };
    let mut seg_spec = full.resample_spec(false);
    seg_spec.out_h = SEG_INPUT_H_PX;
    assert_no_heap("resample_rgb8 (frame to 512x384)", || {
        resample_rgb8(black_box(&src), w, h, &seg_spec, &mut seg)
    })
    .unwrap();
    // The same in integers (bb8-core's exact path for this size), into planes.
    let plan = assert_no_heap("GridPlan::new (frame to 512x384)", || {
        GridPlan::new(black_box(&seg_spec), w, h)
    })
    .expect("the frame's resize has an integer plan");
    let mut scratch = vec![0u16; plan.scratch_len()];
    let mut planes = vec![0u8; seg.len()];
    let (r, rest) = planes.split_at_mut(SEG_INPUT_W_PX * SEG_INPUT_H_PX);
    let (g, bl) = rest.split_at_mut(SEG_INPUT_W_PX * SEG_INPUT_H_PX);
    assert_no_heap("GridPlan::run (frame to 512x384)", || {
        plan.run(black_box(&src), &mut scratch, [&mut *r, &mut *g, &mut *bl])
    })
    .unwrap();
    assert_eq!(
        (r[1000], g[1000], bl[1000]),
        (seg[3000], seg[3001], seg[3002])
    );
    for (margin, mirror) in [(1.2, false), (1.2, true), (0.3, false)] {
        let window = assert_no_heap("window_for_box", || {
            window_for_box(black_box(&b), margin, RENDER_PX)
        })
        .unwrap();
        let spec = window.resample_spec(mirror);
        assert_no_heap("resample_rgb8 (window)", || {
            resample_rgb8(black_box(&src), w, h, &spec, &mut win)
        })
        .unwrap();
        let kw = assert_no_heap("Window::intrinsics", || window.intrinsics(black_box(&k))).unwrap();
        assert!(kw.fx > 0.0);
        let in_win = assert_no_heap("Window::corners_to_window", || {
            window.corners_to_window(&uv)
        });
        assert!(in_win.iter().all(|p| p.x.is_finite()));
    }
}

#[test]
fn render_lmo_ape_into_128x128_buffers() {
    let mesh = bb8_data::read_ply(repo_path("assets/lmo/models/obj_000001.ply")).unwrap();
    let colors = mesh.colors_rgb.as_deref().unwrap();
    let normals = mesh.normals.as_deref().unwrap();
    let k = k_lmo();
    let n_px = RENDER_PX * RENDER_PX;
    let mut mask = vec![0u8; n_px];
    let mut depth = vec![0f32; n_px];
    let mut rgb = vec![0u8; 3 * n_px];
    let mut ids = vec![0u16; n_px];
    let mut scratch = vec![VertexScratch::default(); mesh.vertex_count()];
    for pose in poses() {
        let uv = project_corners(&ape_box(), &pose, &k).unwrap();
        let window = window_for_box(&Box2::from_points(&uv).unwrap(), 1.2, RENDER_PX).unwrap();
        let kw = window.intrinsics(&k).unwrap();
        for (culling, with_scratch) in [(Culling::None, false), (Culling::Back, true)] {
            let stats = assert_no_heap("render", || {
                let m = MeshRef::new(&mesh.positions_mm, &mesh.faces)?
                    .with_colors(colors)?
                    .with_normals(normals)?;
                let mut target = RenderTarget::new(RENDER_PX, RENDER_PX)
                    .with_mask(&mut mask)
                    .with_depth(&mut depth)
                    .with_rgb(&mut rgb)
                    .with_ids(&mut ids);
                if with_scratch {
                    target = target.with_vertex_scratch(&mut scratch);
                }
                target.clear([0, 0, 0]);
                let cfg = RenderConfig::default().culling(culling).object_id(1);
                render(&m, black_box(&pose), &kw, &mut target, &cfg)
            })
            .unwrap();
            assert!(stats.pixels_covered > 0);
            let covered = mask.iter().filter(|&&m| m != 0).count();
            // The window is 1.2 × the box's projection: the ape fills a good
            // part of it.
            assert!(covered > n_px / 10, "{covered} pixels covered");
            assert_eq!(ids.iter().filter(|&&i| i == 1).count(), covered);
        }
    }
}

#[test]
fn contour_silhouette_of_the_lmo_ape() {
    let mesh = bb8_data::read_ply(repo_path("assets/lmo/models/obj_000001.ply")).unwrap();
    let m = MeshRef::new(&mesh.positions_mm, &mesh.faces).unwrap();
    let faces = mesh.faces.len();
    let mut half_edges = vec![HalfEdge::default(); 3 * faces];
    let mut neighbours = vec![[0u32; 3]; faces];
    assert_no_heap("face_neighbours", || {
        face_neighbours(&m, &mut half_edges, &mut neighbours)
    })
    .unwrap();
    let k = k_lmo();
    let n_px = RENDER_PX * RENDER_PX;
    let (mut mask, mut winding) = (vec![0u8; n_px], vec![0i32; n_px]);
    let mut screen = vec![[0i32; 2]; mesh.vertex_count()];
    let mut front = vec![false; faces];
    for pose in poses() {
        let uv = project_corners(&ape_box(), &pose, &k).unwrap();
        let window = window_for_box(&Box2::from_points(&uv).unwrap(), 1.2, RENDER_PX).unwrap();
        let kw = window.intrinsics(&k).unwrap();
        let stats = assert_no_heap("render_silhouette", || {
            let mut t = SilhouetteTarget::new(
                RENDER_PX,
                RENDER_PX,
                &mut mask,
                &mut screen,
                &mut front,
                &mut winding,
            );
            let cfg = RenderConfig::default();
            render_silhouette(&m, &neighbours, black_box(&pose), &kw, &mut t, &cfg)
        })
        .unwrap();
        assert!(stats.pixels as usize > n_px / 10, "{stats:?}");
    }
}

#[test]
fn metrics_on_the_lmo_ape() {
    let mesh = bb8_data::read_ply(repo_path("assets/lmo/models/obj_000001.ply")).unwrap();
    let pts = &mesh.positions_mm;
    let k = k_lmo();
    let gt = poses()[0];
    let est = ObjToCam::new(
        Rotation3::from_euler_angles(0.01, -0.02, 0.015) * gt.cam_r_obj,
        gt.cam_t_obj + Vector3::new(2.0, -1.0, 5.0),
    );
    let (r_e, t_e, r_g, t_g) = (&est.cam_r_obj, &est.cam_t_obj, &gt.cam_r_obj, &gt.cam_t_obj);
    let revolution = [ContinuousSymmetry {
        axis: [0.0, 0.0, 1.0],
        offset_mm: [0.0, 0.0, 0.0],
    }];
    let mut syms = vec![ObjToCam::identity(); 400];
    let n_syms = assert_no_heap("bop_symmetry_transforms", || {
        bop_symmetry_transforms(&[], black_box(&revolution), 0.01, &mut syms)
    })
    .unwrap();
    assert_eq!(n_syms, 315);
    let mut scratch = vec![Point3::origin(); pts.len()];
    let e_add = assert_no_heap("add", || add(r_e, t_e, r_g, black_box(t_g), pts)).unwrap();
    let e_adi = assert_no_heap("adi", || adi(r_e, t_e, r_g, black_box(t_g), pts)).unwrap();
    let e_adi2 = assert_no_heap("adi_with_scratch", || {
        adi_with_scratch(r_e, t_e, r_g, black_box(t_g), pts, &mut scratch)
    })
    .unwrap();
    let e_mssd = assert_no_heap("mssd", || {
        mssd(r_e, t_e, r_g, black_box(t_g), pts, &syms[..n_syms])
    })
    .unwrap();
    let e_mspd = assert_no_heap("mspd", || {
        mspd(r_e, t_e, r_g, black_box(t_g), &k, pts, &syms[..n_syms])
    })
    .unwrap();
    let e_proj = assert_no_heap("proj", || proj(r_e, t_e, r_g, black_box(t_g), &k, pts)).unwrap();
    let (e_re, e_te, ok) = assert_no_heap("re, te, cm_deg", || {
        (
            re(r_e, black_box(r_g)),
            te(t_e, black_box(t_g)),
            cm_deg(r_e, t_e, r_g, t_g, 5.0, 50.0),
        )
    });
    assert!(e_add > 0.0 && e_adi <= e_add && (e_adi - e_adi2).abs() < 1e-9);
    assert!(e_mssd > 0.0 && e_mspd > 0.0 && e_proj > 0.0);
    assert!(e_re.unwrap() > 0.0 && e_te.unwrap() > 5.0 && ok.unwrap());
}
