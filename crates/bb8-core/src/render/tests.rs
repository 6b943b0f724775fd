//! Tests of the rasteriser against analytic shapes.

extern crate std;

use std::vec;
use std::vec::Vec;

use nalgebra::{Point2, Point3, Rotation3, Vector3};

use super::*;

/// Pixel centres closer than this to an analytic edge [px] may go either
/// way: snapping moves vertices by up to 1/512 px.
const EDGE_MARGIN_PX: f64 = 0.01;

struct Out {
    mask: Vec<u8>,
    depth: Vec<f32>,
    rgb: Vec<u8>,
    ids: Vec<u16>,
    stats: RenderStats,
}

fn render_all(
    mesh: &MeshRef<'_>,
    pose: &ObjToCam,
    k: &Intrinsics,
    (w, h): (usize, usize),
    cfg: &RenderConfig,
) -> Out {
    let mut o = Out {
        mask: vec![0; w * h],
        depth: vec![0.0; w * h],
        rgb: vec![0; 3 * w * h],
        ids: vec![0; w * h],
        stats: RenderStats::default(),
    };
    let mut t = RenderTarget::new(w, h)
        .with_mask(&mut o.mask)
        .with_depth(&mut o.depth)
        .with_rgb(&mut o.rgb)
        .with_ids(&mut o.ids);
    o.stats = render(mesh, pose, k, &mut t, cfg).unwrap();
    o
}

fn mask_only(mesh: &MeshRef<'_>, pose: &ObjToCam, k: &Intrinsics, size: (usize, usize)) -> Vec<u8> {
    mask_with(mesh, pose, k, size, &RenderConfig::default())
}

/// A cleared mask alone, rendered with `cfg`.
pub(super) fn mask_with(
    mesh: &MeshRef<'_>,
    pose: &ObjToCam,
    k: &Intrinsics,
    (w, h): (usize, usize),
    cfg: &RenderConfig,
) -> Vec<u8> {
    let mut mask = vec![0; w * h];
    let mut t = RenderTarget::new(w, h).with_mask(&mut mask);
    render(mesh, pose, k, &mut t, cfg).unwrap();
    mask
}

fn pose(rx_deg: f64, ry_deg: f64, rz_deg: f64, t: [f64; 3]) -> ObjToCam {
    let d = core::f64::consts::PI / 180.0;
    ObjToCam::new(
        Rotation3::from_euler_angles(rx_deg * d, ry_deg * d, rz_deg * d),
        Vector3::from(t),
    )
}

/// A closed cube of side `s` [mm] centred at the origin, triangles
/// counter-clockwise seen from outside.
fn cube(s: f64) -> ([Point3<f64>; 8], [[u32; 3]; 12]) {
    let h = s / 2.0;
    let corners = core::array::from_fn(|i| {
        let b = |bit: usize| if (i >> bit) & 1 == 1 { h } else { -h };
        Point3::new(b(2), b(1), b(0))
    });
    // Faces as corner cycles; orientation fixed below.
    let quads = [
        [0, 1, 3, 2],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 3, 7, 6],
        [0, 2, 6, 4],
        [1, 3, 7, 5],
    ];
    let mut tris = [[0u32; 3]; 12];
    for (f, q) in quads.iter().enumerate() {
        for (j, t) in [[q[0], q[1], q[2]], [q[0], q[2], q[3]]].iter().enumerate() {
            let p = |i: usize| corners[t[i] as usize];
            let n = (p(1) - p(0)).cross(&(p(2) - p(0)));
            let centroid = (p(0).coords + p(1).coords + p(2).coords) / 3.0;
            tris[2 * f + j] = if n.dot(&centroid) > 0.0 {
                *t
            } else {
                [t[0], t[2], t[1]]
            };
        }
    }
    (corners, tris)
}

/// Convex hull (counter-clockwise in u-right, v-down pixel coordinates seen
/// as a math plane) by Andrew's monotone chain.
fn convex_hull(mut pts: Vec<Point2<f64>>) -> Vec<Point2<f64>> {
    pts.sort_by(|a, b| {
        a.x.partial_cmp(&b.x)
            .unwrap()
            .then(a.y.partial_cmp(&b.y).unwrap())
    });
    let cross = |o: &Point2<f64>, a: &Point2<f64>, b: &Point2<f64>| {
        (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
    };
    let mut hull: Vec<Point2<f64>> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Vec<Point2<f64>> = if pass == 0 {
            pts.clone()
        } else {
            pts.iter().rev().copied().collect()
        };
        for p in iter {
            while hull.len() >= start + 2
                && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], &p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// Signed distance [px] of `p` inside a convex polygon (positive inside),
/// the minimum over its edges.
fn inside_distance(poly: &[Point2<f64>], p: &Point2<f64>) -> f64 {
    let mut best = f64::INFINITY;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        let e = b - a;
        let d = (e.x * (p.y - a.y) - e.y * (p.x - a.x)) / e.norm();
        best = best.min(d);
    }
    best
}

fn count(mask: &[u8]) -> usize {
    mask.iter().filter(|&&m| m != 0).count()
}

#[test]
fn cube_silhouette_is_its_projected_hull() {
    let (p, tris) = cube(60.0);
    let mesh = MeshRef::new(&p, &tris).unwrap();
    let k = Intrinsics::new(572.4, 573.6, 325.3, 242.0).unwrap();
    let (w, h) = (640, 480);
    for (i, pose) in [
        pose(30.0, 20.0, 10.0, [5.0, -3.0, 400.0]),
        pose(-50.0, 70.0, 125.0, [-40.0, 25.0, 700.0]),
        pose(0.0, 0.0, 0.0, [0.0, 0.0, 300.0]),
    ]
    .iter()
    .enumerate()
    {
        let hull = convex_hull(
            p.iter()
                .map(|q| k.project(&pose.transform_point(q)).unwrap())
                .collect(),
        );
        for culling in [Culling::None, Culling::Back] {
            let mut mask = vec![0u8; w * h];
            let mut t = RenderTarget::new(w, h).with_mask(&mut mask);
            render(
                &mesh,
                pose,
                &k,
                &mut t,
                &RenderConfig::default().culling(culling),
            )
            .unwrap();
            let mut inside = 0;
            for v in 0..h {
                for u in 0..w {
                    let d = inside_distance(&hull, &Point2::new(u as f64, v as f64));
                    let m = mask[v * w + u] != 0;
                    if d.abs() >= EDGE_MARGIN_PX {
                        assert_eq!(m, d > 0.0, "pose {i} {culling:?} pixel ({u}, {v}) d {d}");
                        inside += usize::from(m);
                    }
                }
            }
            assert!(inside > 2000, "{inside}");
        }
        // Front culling of a closed convex mesh leaves the back faces: the
        // same silhouette.
        let mut front = vec![0u8; w * h];
        let mut t = RenderTarget::new(w, h).with_mask(&mut front);
        render(
            &mesh,
            pose,
            &k,
            &mut t,
            &RenderConfig::default().culling(Culling::Front),
        )
        .unwrap();
        assert_eq!(front, mask_only(&mesh, pose, &k, (w, h)));
    }
}

/// A square of half-side `s` [mm] in the object plane z = 0 with per-corner
/// colours red = 255 at x = +s, 0 at x = −s.
type Square = ([Point3<f64>; 4], [[u32; 3]; 2], [[u8; 3]; 4]);

fn square(s: f64) -> Square {
    (
        [
            Point3::new(-s, -s, 0.0),
            Point3::new(s, -s, 0.0),
            Point3::new(s, s, 0.0),
            Point3::new(-s, s, 0.0),
        ],
        [[0, 1, 2], [0, 2, 3]],
        [[0, 50, 0], [255, 50, 0], [255, 50, 0], [0, 50, 0]],
    )
}

/// The object-frame point where the ray through pixel (u, v) meets the
/// object plane z = 0, with its camera depth, if in front.
fn hit_on_plane(k: &Intrinsics, pose: &ObjToCam, u: f64, v: f64) -> Option<(Point3<f64>, f64)> {
    let d = Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
    let n = pose.cam_r_obj * Vector3::z();
    let denom = n.dot(&d);
    if denom.abs() < 1e-12 {
        return None;
    }
    let z = n.dot(&pose.cam_t_obj) / denom;
    let x_cam = Point3::from(d * z);
    (z > 0.0).then(|| (pose.inverse().transform_point(&x_cam), z))
}

#[test]
fn plane_depth_is_the_ray_plane_intersection() {
    let (p, tris, _) = square(150.0);
    let mesh = MeshRef::new(&p, &tris).unwrap();
    let k = Intrinsics::new(500.0, 500.0, 63.5, 47.5).unwrap();
    let pose = pose(40.0, -25.0, 5.0, [10.0, -5.0, 600.0]);
    let o = render_all(&mesh, &pose, &k, (128, 96), &RenderConfig::default());
    let mut checked = 0;
    for v in 0..96 {
        for u in 0..128 {
            let (x_obj, z) = hit_on_plane(&k, &pose, u as f64, v as f64).unwrap();
            let inside = 150.0 - x_obj.x.abs().max(x_obj.y.abs());
            let i = v * 128 + u;
            if inside > 0.5 {
                assert_eq!(o.mask[i], 1);
                let rel = (o.depth[i] as f64 - z).abs() / z;
                assert!(rel < 1e-5, "({u}, {v}): {} vs {z}", o.depth[i]);
                checked += 1;
            } else if inside < -0.5 {
                assert_eq!(o.mask[i], 0);
            }
        }
    }
    assert!(checked > 5000, "{checked}");
}

#[test]
fn colour_is_perspective_correct_on_a_tilted_quad() {
    let (p, tris, colors) = square(100.0);
    let mesh = MeshRef::new(&p, &tris)
        .unwrap()
        .with_colors(&colors)
        .unwrap();
    let k = Intrinsics::new(300.0, 300.0, 63.5, 63.5).unwrap();
    // Steeply tilted about y: the near side is much larger on screen.
    let pose = pose(0.0, 65.0, 0.0, [0.0, 0.0, 250.0]);
    let cfg = RenderConfig::default().lighting(Lighting::unlit());
    let o = render_all(&mesh, &pose, &k, (128, 128), &cfg);
    let mut checked = 0;
    let mut max_affine_gap: f64 = 0.0;
    // Screen-space (affine) interpolation along the row through the centre,
    // for comparison: red would go linearly in u between the quad's edges.
    let u_left = k
        .project(&pose.transform_point(&Point3::new(-100.0, 0.0, 0.0)))
        .unwrap()
        .x;
    let u_right = k
        .project(&pose.transform_point(&Point3::new(100.0, 0.0, 0.0)))
        .unwrap()
        .x;
    for v in 0..128 {
        for u in 0..128 {
            let Some((x_obj, _)) = hit_on_plane(&k, &pose, u as f64, v as f64) else {
                continue;
            };
            if 100.0 - x_obj.x.abs().max(x_obj.y.abs()) < 1.0 {
                continue;
            }
            let i = v * 128 + u;
            assert_eq!(o.mask[i], 1);
            let expected = 255.0 * (x_obj.x + 100.0) / 200.0;
            let got = o.rgb[3 * i] as f64;
            assert!(
                (got - expected).abs() <= 1.0,
                "({u}, {v}): {got} vs {expected}"
            );
            assert_eq!(o.rgb[3 * i + 1], 50);
            if v == 64 {
                let affine = 255.0 * (u as f64 - u_left) / (u_right - u_left);
                max_affine_gap = max_affine_gap.max((affine - expected).abs());
            }
            checked += 1;
        }
    }
    assert!(checked > 2000, "{checked}");
    // The test can tell: affine interpolation would be far off.
    assert!(max_affine_gap > 20.0, "{max_affine_gap}");
}

#[test]
fn triangle_crossing_the_near_plane_is_clipped_there() {
    // Camera frame = object frame. One vertex behind the camera.
    let p = [
        Point3::new(-80.0, -60.0, 300.0),
        Point3::new(90.0, -40.0, 250.0),
        Point3::new(10.0, 70.0, -100.0),
    ];
    let tris = [[0, 1, 2]];
    let mesh = MeshRef::new(&p, &tris).unwrap();
    let k = Intrinsics::new(200.0, 200.0, 64.0, 64.0).unwrap();
    let near = 40.0;
    let cfg = RenderConfig::default().near_mm(near);
    let o = render_all(&mesh, &ObjToCam::identity(), &k, (128, 128), &cfg);
    assert_eq!(o.stats.clipped, 1);
    let n = (p[1] - p[0]).cross(&(p[2] - p[0]));
    let mut covered = 0;
    for v in 0..128 {
        for u in 0..128 {
            let d = Vector3::new((u as f64 - 64.0) / 200.0, (v as f64 - 64.0) / 200.0, 1.0);
            let z = n.dot(&p[0].coords) / n.dot(&d);
            let x = Point3::from(d * z);
            // Barycentric-style inside test in 3D: the hit is on the inner
            // side of each edge, by at least a safe margin [mm].
            let margin = |a: &Point3<f64>, b: &Point3<f64>| {
                (b - a).cross(&(x - a)).dot(&n) / (n.norm() * (b - a).norm())
            };
            let inside = margin(&p[0], &p[1])
                .min(margin(&p[1], &p[2]))
                .min(margin(&p[2], &p[0]));
            let i = v * 128 + u;
            // 0.05 mm at ≤ 300 mm and f = 200 is ≤ 0.03 px.
            if inside > 0.05 && z > near + 0.05 {
                assert_eq!(o.mask[i], 1, "({u}, {v})");
                assert!((o.depth[i] as f64 - z).abs() / z < 1e-5);
                covered += 1;
            } else if inside < -0.05 || z < near - 0.05 {
                assert_eq!(o.mask[i], 0, "({u}, {v}) z {z}");
            }
        }
    }
    assert!(covered > 1000, "{covered}");
    // Entirely behind the near plane: nothing.
    let behind = render_all(
        &mesh,
        &ObjToCam::identity(),
        &k,
        (128, 128),
        &cfg.near_mm(400.0),
    );
    assert_eq!(count(&behind.mask), 0);
    assert_eq!(behind.stats.behind_near, 1);
}

/// Identity pose at z = 1000 mm with f = 1000 px and centre 0: pixel (u, v)
/// shows object point (u, v, 1000) mm exactly.
fn pixel_exact() -> (Intrinsics, ObjToCam) {
    (
        Intrinsics::new(1000.0, 1000.0, 0.0, 0.0).unwrap(),
        ObjToCam::identity(),
    )
}

#[test]
fn top_left_rule_on_pixel_centres() {
    let (k, pose) = pixel_exact();
    // Right triangle with corners on pixel centres (0,0), (4,0), (0,4): the
    // top and left edges are in, the hypotenuse out: 4 + 3 + 2 + 1 pixels.
    let p = [
        Point3::new(1.0, 1.0, 1000.0),
        Point3::new(5.0, 1.0, 1000.0),
        Point3::new(1.0, 5.0, 1000.0),
    ];
    for tris in [[[0, 1, 2]], [[0, 2, 1]]] {
        let mesh = MeshRef::new(&p, &tris).unwrap();
        let mask = mask_only(&mesh, &pose, &k, (8, 8));
        assert_eq!(count(&mask), 10);
        assert_eq!(mask[8 + 1], 1);
        assert_eq!(mask[8 + 4], 1);
        assert_eq!(mask[8 + 5], 0);
        assert_eq!(mask[4 * 8 + 1], 1);
        assert_eq!(mask[5 * 8 + 1], 0);
        assert_eq!(mask[2 * 8 + 4], 0, "on the hypotenuse");
    }
}

/// The mask-only path (loop-free for boxes of at most 2 × 2 pixel centres,
/// the case of most triangles of a detailed mesh in a small window) against
/// the general scan of a render with depth, and both against the fill rule
/// evaluated directly, on 20 000 random triangles of up to 6 px: vertices
/// on the 1/256 px grid or on half pixels (edges through pixel centres),
/// both windings, across the window's borders, drawn over a mask that
/// already holds another value.
#[test]
fn pixel_sized_triangles_follow_the_fill_rule_on_every_path() {
    let (k, pose) = pixel_exact();
    let (w, h) = (7usize, 5usize);
    let cfg = RenderConfig::default().mask_value(3);
    let mut state = 0x5eed_u64;
    let mut next = move |n: i64| {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) % n as u64) as i64
    };
    let (mut small_boxes, mut covered) = (0, 0);
    for case in 0..20_000 {
        // Positions in 1/256 px; every fourth case on half pixels.
        let step = if case % 4 == 0 { 128 } else { 1 };
        let (cx, cy) = (
            next(w as i64 + 2) * 256 - 256,
            next(h as i64 + 2) * 256 - 256,
        );
        // Half the cases within ±1.5 px of a centre, half within ±3 px.
        let span = if case % 2 == 0 { 384 } else { 768 } / step;
        let v: [(i64, i64); 3] = core::array::from_fn(|_| {
            (
                cx + (next(2 * span + 1) - span) * step,
                cy + (next(2 * span + 1) - span) * step,
            )
        });
        let p = v.map(|(x, y)| Point3::new(x as f64 / 256.0, y as f64 / 256.0, 1000.0));
        let tris = [[0, 1, 2]];
        let mesh = MeshRef::new(&p, &tris).unwrap();
        let mut fast = vec![7u8; w * h];
        let mut t = RenderTarget::new(w, h).with_mask(&mut fast);
        let stats_fast = render(&mesh, &pose, &k, &mut t, &cfg).unwrap();
        let (mut general, mut depth) = (vec![7u8; w * h], vec![0f32; w * h]);
        let mut t = RenderTarget::new(w, h)
            .with_mask(&mut general)
            .with_depth(&mut depth);
        let stats_general = render(&mesh, &pose, &k, &mut t, &cfg).unwrap();
        // The fill rule: clockwise on screen (v down), edge functions ≥ 0
        // on top and left edges, > 0 on the others.
        let mut o = v;
        let area = (o[1].0 - o[0].0) * (o[2].1 - o[0].1) - (o[1].1 - o[0].1) * (o[2].0 - o[0].0);
        if area < 0 {
            o.swap(1, 2);
        }
        let mut want = vec![7u8; w * h];
        let (mut xs, mut ys) = (Vec::new(), Vec::new());
        for py in 0..h as i64 {
            for px in 0..w as i64 {
                let inside = area != 0
                    && (0..3).all(|i| {
                        let (a, b) = (o[(i + 1) % 3], o[(i + 2) % 3]);
                        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
                        let e = dx * (py * 256 - a.1) - dy * (px * 256 - a.0);
                        let top_left = dy < 0 || (dy == 0 && dx > 0);
                        if top_left {
                            e >= 0
                        } else {
                            e > 0
                        }
                    });
                if inside {
                    want[py as usize * w + px as usize] = 3;
                    xs.push(px);
                    ys.push(py);
                }
            }
        }
        assert_eq!(fast, want, "case {case}: {v:?}");
        assert_eq!(general, want, "case {case}: {v:?}");
        let n = xs.len() as u32;
        assert_eq!(
            (stats_fast.pixels_covered, stats_general.pixels_covered),
            (n, n)
        );
        covered += n;
        // Pixel centres in the bounding box, inside the window.
        let centres = |lo: i64, hi: i64, n: usize| {
            let first = (-((-lo).div_euclid(256))).max(0);
            let last = hi.div_euclid(256).min(n as i64 - 1);
            (last - first + 1).max(0)
        };
        let (xs_v, ys_v) = (v.map(|q| q.0), v.map(|q| q.1));
        let bw = centres(*xs_v.iter().min().unwrap(), *xs_v.iter().max().unwrap(), w);
        let bh = centres(*ys_v.iter().min().unwrap(), *ys_v.iter().max().unwrap(), h);
        if area != 0 && (1..=2).contains(&bw) && (1..=2).contains(&bh) {
            small_boxes += 1;
        }
    }
    // Both paths were exercised (measured: 7344 of the 20 000 boxes are
    // small), and the cases cover pixels (18 563 in all).
    assert!(
        (4000..16_000).contains(&small_boxes),
        "{small_boxes} small boxes"
    );
    assert!(covered > 10_000, "{covered} pixels");
}

#[test]
fn shared_edges_are_filled_exactly_once() {
    let (k, pose) = pixel_exact();
    let (w, h) = (48, 40);
    // A fan around a centre on a pixel centre, with rim vertices on pixel
    // centres (edges through many pixel centres) and off them.
    let rim: [(f64, f64); 8] = [
        (2.0, 2.0),
        (20.0, 1.0),
        (45.0, 3.0),
        (46.0, 20.0),
        (40.5, 38.25),
        (24.0, 38.0),
        (3.0, 37.0),
        (1.0, 19.7),
    ];
    let mut p: Vec<Point3<f64>> = vec![Point3::new(24.0, 20.0, 1000.0)];
    p.extend(rim.iter().map(|&(u, v)| Point3::new(u, v, 1000.0)));
    let tris: Vec<[u32; 3]> = (0..8).map(|i| [0, 1 + i, 1 + (i + 1) % 8]).collect();
    let mut sum = vec![0u32; w * h];
    for tri in &tris {
        let one = [*tri];
        let mesh = MeshRef::new(&p, &one).unwrap();
        for (s, m) in sum.iter_mut().zip(mask_only(&mesh, &pose, &k, (w, h))) {
            *s += m as u32;
        }
    }
    let mesh = MeshRef::new(&p, &tris).unwrap();
    let all = mask_only(&mesh, &pose, &k, (w, h));
    let hull: Vec<Point2<f64>> = convex_hull(rim.iter().map(|&(u, v)| Point2::new(u, v)).collect());
    assert_eq!(hull.len(), rim.len(), "the rim must be convex");
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            assert!(sum[i] <= 1, "({u}, {v}) drawn {} times", sum[i]);
            assert_eq!(sum[i] as u8, all[i]);
            let d = inside_distance(&hull, &Point2::new(u as f64, v as f64));
            if d > 1e-9 {
                assert_eq!(sum[i], 1, "({u}, {v}) missing");
            } else if d < -1e-9 {
                assert_eq!(sum[i], 0, "({u}, {v}) outside");
            }
        }
    }
    // The stats count each covered pixel once per triangle.
    let o = render_all(&mesh, &pose, &k, (w, h), &RenderConfig::default());
    assert_eq!(o.stats.pixels_covered as usize, count(&all));
}

#[test]
fn crop_window_shows_the_full_render_shifted() {
    let (p, tris) = cube(80.0);
    let colors: Vec<[u8; 3]> = (0..8)
        .map(|i| [30 * i as u8, 255 - 20 * i as u8, 100])
        .collect();
    let normals: Vec<Vector3<f64>> = p.iter().map(|q| q.coords).collect();
    let mesh = MeshRef::new(&p, &tris)
        .unwrap()
        .with_colors(&colors)
        .unwrap()
        .with_normals(&normals)
        .unwrap();
    let k = Intrinsics::new(572.4, 573.6, 325.3, 242.0).unwrap();
    let pose = pose(25.0, -35.0, 60.0, [30.0, 10.0, 500.0]);
    let cfg = RenderConfig::default().object_id(7);
    let full = render_all(&mesh, &pose, &k, (640, 480), &cfg);
    let (u0, v0, cw, ch) = (300usize, 190usize, 128usize, 112usize);
    let kc = k.crop(u0 as f64, v0 as f64, 1.0).unwrap();
    let crop = render_all(&mesh, &pose, &kc, (cw, ch), &cfg);
    assert!(count(&crop.mask) > 1000);
    for v in 0..ch {
        for u in 0..cw {
            let (i, j) = (v * cw + u, (v + v0) * 640 + u + u0);
            assert_eq!(crop.mask[i], full.mask[j], "({u}, {v})");
            assert_eq!(crop.ids[i], full.ids[j]);
            let (a, b) = (crop.depth[i] as f64, full.depth[j] as f64);
            assert!((a - b).abs() <= 1e-5 * b, "({u}, {v}) {a} {b}");
            for c in 0..3 {
                let (x, y) = (crop.rgb[3 * i + c] as i32, full.rgb[3 * j + c] as i32);
                assert!((x - y).abs() <= 1, "({u}, {v}) {x} {y}");
            }
        }
    }
    // Scale 2: the same silhouette at twice the resolution, ~4× the area.
    let k2 = k.crop(u0 as f64, v0 as f64, 2.0).unwrap();
    let big = render_all(&mesh, &pose, &k2, (2 * cw, 2 * ch), &cfg);
    let ratio = count(&big.mask) as f64 / count(&crop.mask) as f64;
    assert!((ratio - 4.0).abs() < 0.1, "{ratio}");
}

#[test]
fn nearer_surface_wins_and_ids_tell_which() {
    let (p, tris, _) = square(40.0);
    let mesh = MeshRef::new(&p, &tris).unwrap();
    let k = Intrinsics::new(400.0, 400.0, 32.0, 32.0).unwrap();
    let near_pose = pose(0.0, 0.0, 0.0, [-20.0, 0.0, 500.0]);
    let far_pose = pose(0.0, 0.0, 0.0, [20.0, 0.0, 800.0]);
    let mut results = Vec::new();
    for order in [[0, 1], [1, 0]] {
        let (mut mask, mut depth, mut rgb, mut ids) = (
            vec![9u8; 64 * 64],
            vec![5f32; 64 * 64],
            vec![9u8; 3 * 64 * 64],
            vec![9u16; 64 * 64],
        );
        let mut t = RenderTarget::new(64, 64)
            .with_mask(&mut mask)
            .with_depth(&mut depth)
            .with_rgb(&mut rgb)
            .with_ids(&mut ids);
        t.clear([1, 2, 3]);
        for which in order {
            let (pz, id) = if which == 0 {
                (&near_pose, 1)
            } else {
                (&far_pose, 2)
            };
            render(
                &mesh,
                pz,
                &k,
                &mut t,
                &RenderConfig::default().object_id(id),
            )
            .unwrap();
        }
        let empty = 3 * (2 * 64 + 63);
        assert_eq!(&rgb[empty..empty + 3], &[1, 2, 3]);
        assert_eq!(mask[2 * 64 + 63], 0);
        results.push((depth, ids));
    }
    assert_eq!(results[0].1, results[1].1);
    assert_eq!(results[0].0, results[1].0);
    let ids = &results[0].1;
    // Left square (nearer) in front; the far one shows to its right.
    assert_eq!(ids[32 * 64 + 16], 1);
    assert_eq!(ids[32 * 64 + 40], 1, "overlap: near wins");
    assert_eq!(ids[32 * 64 + 50], 2);
    assert_eq!(ids[2 * 64 + 63], 0);
    assert!((results[0].0[32 * 64 + 40] - 500.0).abs() < 1e-3);
    assert!((results[0].0[32 * 64 + 50] - 800.0).abs() < 1e-3);
    assert_eq!(results[0].0[2 * 64 + 63], 0.0);
}

#[test]
fn culling_follows_the_winding() {
    let (k, pose) = pixel_exact();
    // Counter-clockwise seen from the camera (v down): (1,1) → (1,6) → (6,1).
    let p = [
        Point3::new(1.0, 1.0, 1000.0),
        Point3::new(1.0, 6.0, 1000.0),
        Point3::new(6.0, 1.0, 1000.0),
    ];
    let ccw = [[0u32, 1, 2]];
    let cw = [[0u32, 2, 1]];
    let n = |tris: &[[u32; 3]], culling| {
        let mesh = MeshRef::new(&p, tris).unwrap();
        let o = render_all(
            &mesh,
            &pose,
            &k,
            (8, 8),
            &RenderConfig::default().culling(culling),
        );
        (count(&o.mask), o.stats.culled)
    };
    assert_eq!(n(&ccw, Culling::Back), (15, 0));
    assert_eq!(n(&ccw, Culling::Front), (0, 1));
    assert_eq!(n(&cw, Culling::Back), (0, 1));
    assert_eq!(n(&cw, Culling::Front), (15, 0));
    assert_eq!(n(&cw, Culling::None), (15, 0));
}

#[test]
fn lambert_shading_of_a_tilted_square() {
    let (p, tris, _) = square(50.0);
    let mesh = MeshRef::new(&p, &tris).unwrap();
    let k = Intrinsics::new(400.0, 400.0, 32.0, 32.0).unwrap();
    let cfg = RenderConfig::default().base_rgb([100, 200, 250]);
    let centre = 32 * 64 + 32;
    // Facing the head light: (0.4 + 0.6) × colour.
    let o = render_all(
        &mesh,
        &pose(0.0, 0.0, 0.0, [0.0, 0.0, 600.0]),
        &k,
        (64, 64),
        &cfg,
    );
    assert_eq!(&o.rgb[3 * centre..3 * centre + 3], &[100, 200, 250]);
    // Turned 60° about y: the normal is 60° from the light ray at the
    // centre, (0.4 + 0.6 · cos 60°) = 0.7 of the colour.
    let o = render_all(
        &mesh,
        &pose(0.0, 60.0, 0.0, [0.0, 0.0, 600.0]),
        &k,
        (64, 64),
        &cfg,
    );
    assert_eq!(&o.rgb[3 * centre..3 * centre + 3], &[70, 140, 175]);
    // Coloured light: red only.
    let red = Lighting::new(Vector3::new(0.0, 0.0, -1.0), [0.0; 3], [1.0, 0.0, 0.0]);
    let o = render_all(
        &mesh,
        &pose(0.0, 0.0, 0.0, [0.0, 0.0, 600.0]),
        &k,
        (64, 64),
        &cfg.lighting(red),
    );
    assert_eq!(&o.rgb[3 * centre..3 * centre + 3], &[100, 0, 0]);
}

#[test]
fn far_outside_vertices_are_guard_band_clipped() {
    // A triangle reaching 10^9 px off screen still covers the window
    // correctly (no overflow): it contains the whole window.
    let p = [
        Point3::new(-1e9, -1e9, 100.0),
        Point3::new(1e9, -1e9, 100.0),
        Point3::new(0.0, 1e9, 100.0),
    ];
    let tris = [[0, 1, 2]];
    let mesh = MeshRef::new(&p, &tris).unwrap();
    let k = Intrinsics::new(500.0, 500.0, 32.0, 32.0).unwrap();
    let o = render_all(
        &mesh,
        &ObjToCam::identity(),
        &k,
        (64, 64),
        &RenderConfig::default(),
    );
    assert_eq!(count(&o.mask), 64 * 64);
    assert_eq!(o.stats.clipped, 1);
    assert!(o.depth.iter().all(|&d| (d - 100.0).abs() < 1e-3));
}

#[test]
fn bad_input_is_an_error_and_writes_nothing() {
    let (p, tris, _) = square(10.0);
    let k = Intrinsics::new(100.0, 100.0, 8.0, 8.0).unwrap();
    let pose0 = pose(0.0, 0.0, 0.0, [0.0, 0.0, 100.0]);
    assert_eq!(
        MeshRef::new(&p[..0], &tris).unwrap_err(),
        GeomError::BadMesh
    );
    assert_eq!(MeshRef::new(&p, &[]).unwrap_err(), GeomError::BadMesh);
    assert_eq!(
        MeshRef::new(&p, &[[0, 1, 4]]).unwrap_err(),
        GeomError::BadMesh
    );
    let mut nan = p;
    nan[2].y = f64::NAN;
    assert_eq!(MeshRef::new(&nan, &tris).unwrap_err(), GeomError::NonFinite);
    let mesh = MeshRef::new(&p, &tris).unwrap();
    assert!(matches!(
        mesh.with_colors(&[[0, 0, 0]; 3]),
        Err(GeomError::LengthMismatch { obj: 4, img: 3 })
    ));
    assert_eq!(
        mesh.with_normals(&[Vector3::new(f64::NAN, 0.0, 0.0); 4])
            .unwrap_err(),
        GeomError::NonFinite
    );

    let cfg = RenderConfig::default();
    let run = |k: &Intrinsics,
               pose: &ObjToCam,
               w: usize,
               mlen: usize,
               dlen: Option<usize>,
               rgb: bool,
               cfg: &RenderConfig| {
        let mut mask = vec![0u8; mlen];
        let mut depth = vec![0f32; dlen.unwrap_or(0)];
        let mut colour = vec![0u8; 3 * 256];
        let mut t = RenderTarget::new(w, 16).with_mask(&mut mask);
        if dlen.is_some() {
            t = t.with_depth(&mut depth);
        }
        if rgb {
            t = t.with_rgb(&mut colour);
        }
        let r = render(&mesh, pose, k, &mut t, cfg).map(|_| ());
        assert!(r.is_ok() || mask.iter().all(|&m| m == 0), "wrote on error");
        r
    };
    assert_eq!(run(&k, &pose0, 16, 256, None, false, &cfg), Ok(()));
    assert_eq!(
        run(&k, &pose0, 16, 255, None, false, &cfg),
        Err(GeomError::BufferTooSmall {
            needed: 256,
            got: 255
        })
    );
    assert_eq!(
        run(&k, &pose0, 16, 256, None, true, &cfg),
        Err(GeomError::BufferTooSmall {
            needed: 256,
            got: 0
        })
    );
    assert_eq!(
        run(&k, &pose0, 16, 256, Some(100), false, &cfg),
        Err(GeomError::BufferTooSmall {
            needed: 256,
            got: 100
        })
    );
    assert_eq!(
        run(&k, &pose0, 0, 256, None, false, &cfg),
        Err(GeomError::OutOfRange)
    );
    let bad_k = Intrinsics { fx: 0.0, ..k };
    assert_eq!(
        run(&bad_k, &pose0, 16, 256, None, false, &cfg),
        Err(GeomError::BadIntrinsics)
    );
    let mut bad_pose = pose0;
    bad_pose.cam_t_obj.x = f64::INFINITY;
    assert_eq!(
        run(&k, &bad_pose, 16, 256, None, false, &cfg),
        Err(GeomError::NonFinite)
    );
    for near in [0.0, -1.0, f64::NAN] {
        assert_eq!(
            run(&k, &pose0, 16, 256, None, false, &cfg.near_mm(near)),
            Err(GeomError::OutOfRange)
        );
    }
    let dark = Lighting::new(Vector3::zeros(), [0.5; 3], [0.5; 3]);
    assert_eq!(
        run(&k, &pose0, 16, 256, None, false, &cfg.lighting(dark)),
        Err(GeomError::NonFinite)
    );
}

/// A different colour for each of the 8 vertices of [`cube`].
fn cube_colors() -> Vec<[u8; 3]> {
    (0..8)
        .map(|i| [30 * i as u8, 255 - 20 * i as u8, 100])
        .collect()
}

/// Intrinsics, a 128 × 96 window and two poses of the 120 mm [`cube`]: one
/// at 400 mm, and one with the camera inside the cube's near region
/// (clipped triangles).
fn far_and_near_views() -> (Intrinsics, (usize, usize), [ObjToCam; 2]) {
    (
        Intrinsics::new(300.0, 300.0, 64.0, 48.0).unwrap(),
        (128, 96),
        [
            pose(25.0, -35.0, 60.0, [10.0, 5.0, 400.0]),
            pose(10.0, 20.0, 0.0, [0.0, 0.0, 50.0]),
        ],
    )
}

#[test]
fn vertex_scratch_gives_the_same_output() {
    let (p, tris) = cube(120.0);
    let colors = cube_colors();
    let normals: Vec<Vector3<f64>> = p.iter().map(|q| q.coords).collect();
    let mesh = MeshRef::new(&p, &tris)
        .unwrap()
        .with_colors(&colors)
        .unwrap()
        .with_normals(&normals)
        .unwrap();
    let (k, (w, h), poses) = far_and_near_views();
    for pose in &poses {
        for culling in [Culling::None, Culling::Back, Culling::Front] {
            let cfg = RenderConfig::default().culling(culling).object_id(3);
            let plain = render_all(&mesh, pose, &k, (w, h), &cfg);
            let mut o = Out {
                mask: vec![0; w * h],
                depth: vec![0.0; w * h],
                rgb: vec![0; 3 * w * h],
                ids: vec![0; w * h],
                stats: RenderStats::default(),
            };
            let mut scratch = vec![VertexScratch::default(); p.len()];
            let mut t = RenderTarget::new(w, h)
                .with_mask(&mut o.mask)
                .with_depth(&mut o.depth)
                .with_rgb(&mut o.rgb)
                .with_ids(&mut o.ids)
                .with_vertex_scratch(&mut scratch);
            o.stats = render(&mesh, pose, &k, &mut t, &cfg).unwrap();
            assert_eq!(o.stats, plain.stats);
            assert!(o.mask == plain.mask && o.depth == plain.depth);
            assert!(o.rgb == plain.rgb && o.ids == plain.ids);
        }
    }
    assert!(
        render_all(&mesh, &poses[1], &k, (w, h), &RenderConfig::default())
            .stats
            .clipped
            > 0
    );
    // Too short a scratch is refused before anything is written.
    let mut mask = vec![0u8; w * h];
    let mut scratch = vec![VertexScratch::default(); p.len() - 1];
    let mut t = RenderTarget::new(w, h)
        .with_mask(&mut mask)
        .with_vertex_scratch(&mut scratch);
    assert_eq!(
        render(&mesh, &poses[0], &k, &mut t, &RenderConfig::default()),
        Err(GeomError::BufferTooSmall { needed: 8, got: 7 })
    );
    assert_eq!(count(&mask), 0);
}

#[test]
fn scissor_keeps_its_pixels_exact_and_leaves_the_rest() {
    let (p, tris) = cube(120.0);
    let colors = cube_colors();
    let mesh = MeshRef::new(&p, &tris)
        .unwrap()
        .with_colors(&colors)
        .unwrap();
    let (k, (w, h), poses) = far_and_near_views();
    // Rectangles cutting the cube, holding all of it, past the window, empty.
    let rects = [
        (37, 20, 41, 33),
        (0, 0, w, h),
        (100, 80, 500, 500),
        (50, 50, 0, 10),
    ];
    for pose in &poses {
        let cfg = RenderConfig::default().object_id(3);
        let plain = render_all(&mesh, pose, &k, (w, h), &cfg);
        for &(x0, y0, rw, rh) in &rects {
            // Buffers already holding something, which the scissor must keep outside it.
            let (mut mask, mut depth) = (vec![7u8; w * h], vec![0.0f32; w * h]);
            let (mut rgb, mut ids) = (vec![9u8; 3 * w * h], vec![5u16; w * h]);
            let mut t = RenderTarget::new(w, h)
                .with_mask(&mut mask)
                .with_depth(&mut depth)
                .with_rgb(&mut rgb)
                .with_ids(&mut ids)
                .with_scissor(x0, y0, rw, rh);
            render(&mesh, pose, &k, &mut t, &cfg).unwrap();
            for y in 0..h {
                for x in 0..w {
                    let i = y * w + x;
                    let inside = (x0..x0 + rw).contains(&x) && (y0..y0 + rh).contains(&y);
                    if inside && plain.depth[i] > 0.0 {
                        assert_eq!(depth[i].to_bits(), plain.depth[i].to_bits(), "{x},{y}");
                        assert_eq!(&rgb[3 * i..3 * i + 3], &plain.rgb[3 * i..3 * i + 3]);
                        assert_eq!((mask[i], ids[i]), (plain.mask[i], plain.ids[i]));
                    } else {
                        assert_eq!((mask[i], depth[i], ids[i]), (7, 0.0, 5), "{x},{y}");
                        assert_eq!(&rgb[3 * i..3 * i + 3], &[9, 9, 9]);
                    }
                }
            }
        }
        // Mask only (its branch-free small-triangle path) under a scissor.
        let mut mask = vec![0u8; w * h];
        let mut t = RenderTarget::new(w, h)
            .with_mask(&mut mask)
            .with_scissor(37, 20, 41, 33);
        render(&mesh, pose, &k, &mut t, &cfg).unwrap();
        for y in 0..h {
            for x in 0..w {
                let inside = (37..78).contains(&x) && (20..53).contains(&y);
                let want = if inside { plain.mask[y * w + x] } else { 0 };
                assert_eq!(mask[y * w + x], want, "{x},{y}");
            }
        }
    }
}
