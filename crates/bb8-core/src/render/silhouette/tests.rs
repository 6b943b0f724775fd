//! The contour silhouette against `render` with back faces culled, to the
//! bit, on closed, open, split-vertex and random meshes, and on poses whose
//! vertices fall on pixel centres.

extern crate std;

use std::vec;
use std::vec::Vec;

use nalgebra::{Point3, Rotation3, Vector3};

use super::*;

/// A small deterministic generator (xorshift64*).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in `[lo, hi)`.
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

struct Mesh {
    positions: Vec<Point3<f64>>,
    triangles: Vec<[u32; 3]>,
}

impl Mesh {
    fn mesh_ref(&self) -> MeshRef<'_> {
        MeshRef::new(&self.positions, &self.triangles).unwrap()
    }

    fn neighbours(&self) -> Vec<[u32; 3]> {
        let m = self.mesh_ref();
        let mut half = vec![HalfEdge::default(); 3 * self.triangles.len()];
        let mut out = vec![[0; 3]; self.triangles.len()];
        face_neighbours(&m, &mut half, &mut out).unwrap();
        out
    }
}

/// A UV sphere of radius `r` \[mm\], outward-facing (counter-clockwise seen
/// from outside), welded.
fn sphere(r: f64, rings: usize, segments: usize) -> Mesh {
    let mut positions = vec![Point3::new(0.0, 0.0, r)];
    for i in 1..rings {
        let th = core::f64::consts::PI * i as f64 / rings as f64;
        for j in 0..segments {
            let ph = 2.0 * core::f64::consts::PI * j as f64 / segments as f64;
            positions.push(Point3::new(
                r * th.sin() * ph.cos(),
                r * th.sin() * ph.sin(),
                r * th.cos(),
            ));
        }
    }
    positions.push(Point3::new(0.0, 0.0, -r));
    let bottom = (positions.len() - 1) as u32;
    let at = |i: usize, j: usize| (1 + (i - 1) * segments + j % segments) as u32;
    let mut triangles = Vec::new();
    for j in 0..segments {
        triangles.push([0, at(1, j), at(1, j + 1)]);
        triangles.push([bottom, at(rings - 1, j + 1), at(rings - 1, j)]);
    }
    for i in 1..rings - 1 {
        for j in 0..segments {
            let (a, b, c, d) = (at(i, j), at(i, j + 1), at(i + 1, j), at(i + 1, j + 1));
            triangles.push([a, c, d]);
            triangles.push([a, d, b]);
        }
    }
    Mesh {
        positions,
        triangles,
    }
}

/// A torus (tube radius `r` around a circle of radius `big_r`, about z),
/// welded: its silhouette folds over itself.
fn torus(big_r: f64, r: f64, n: usize, m: usize) -> Mesh {
    let mut positions = Vec::new();
    for i in 0..n {
        let u = 2.0 * core::f64::consts::PI * i as f64 / n as f64;
        for j in 0..m {
            let v = 2.0 * core::f64::consts::PI * j as f64 / m as f64;
            let rho = big_r + r * v.cos();
            positions.push(Point3::new(rho * u.cos(), rho * u.sin(), r * v.sin()));
        }
    }
    let at = |i: usize, j: usize| ((i % n) * m + j % m) as u32;
    let mut triangles = Vec::new();
    for i in 0..n {
        for j in 0..m {
            let (a, b, c, d) = (at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1));
            triangles.push([a, b, d]);
            triangles.push([a, d, c]);
        }
    }
    Mesh {
        positions,
        triangles,
    }
}

/// An axis-aligned box of half-sides `h` \[mm\] with four vertices per face
/// (split, as a mesh with per-face colours stores them).
fn split_box(h: [f64; 3]) -> Mesh {
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    for axis in 0..3 {
        for sign in [-1.0, 1.0] {
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            let base = positions.len() as u32;
            for (a, b) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                let mut p = [0.0; 3];
                p[axis] = sign * h[axis];
                p[u] = a * h[u];
                p[v] = b * h[v];
                positions.push(Point3::from(p));
            }
            // Counter-clockwise seen from outside.
            let quad = if sign > 0.0 {
                [[0, 1, 2], [0, 2, 3]]
            } else {
                [[0, 2, 1], [0, 3, 2]]
            };
            for t in quad {
                triangles.push(t.map(|i| base + i));
            }
        }
    }
    Mesh {
        positions,
        triangles,
    }
}

/// An open height field over a `n × n` grid of side `side` \[mm\].
fn height_field(side: f64, n: usize, rng: &mut Rng) -> Mesh {
    let mut positions = Vec::new();
    for i in 0..=n {
        for j in 0..=n {
            positions.push(Point3::new(
                side * (i as f64 / n as f64 - 0.5),
                side * (j as f64 / n as f64 - 0.5),
                rng.uniform(-0.2, 0.2) * side,
            ));
        }
    }
    let at = |i: usize, j: usize| (i * (n + 1) + j) as u32;
    let mut triangles = Vec::new();
    for i in 0..n {
        for j in 0..n {
            triangles.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
            triangles.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
        }
    }
    Mesh {
        positions,
        triangles,
    }
}

/// Random triangles over a few shared vertices: non-manifold edges, both
/// windings, repeated indices (zero-area faces).
fn soup(rng: &mut Rng, vertices: usize, faces: usize, size: f64) -> Mesh {
    let positions = (0..vertices)
        .map(|_| {
            Point3::new(
                rng.uniform(-size, size),
                rng.uniform(-size, size),
                rng.uniform(-size, size),
            )
        })
        .collect();
    let triangles = (0..faces)
        .map(|_| [0; 3].map(|_: u32| rng.below(vertices) as u32))
        .collect();
    Mesh {
        positions,
        triangles,
    }
}

/// `render` with back faces culled into a cleared mask.
fn reference(mesh: &MeshRef<'_>, pose: &ObjToCam, k: &Intrinsics, size: (usize, usize)) -> Vec<u8> {
    let cfg = RenderConfig::default()
        .culling(Culling::Back)
        .mask_value(255);
    super::super::tests::mask_with(mesh, pose, k, size, &cfg)
}

/// The contour silhouette, every buffer filled with junk first.
fn contour(
    mesh: &MeshRef<'_>,
    neighbours: &[[u32; 3]],
    pose: &ObjToCam,
    k: &Intrinsics,
    (w, h): (usize, usize),
) -> (Vec<u8>, SilhouetteStats) {
    let mut mask = vec![7; w * h];
    let mut screen = vec![[5, -3]; mesh.vertex_count()];
    let mut front = vec![true; mesh.triangles().len()];
    let mut winding = vec![-9; w * h];
    let mut t = SilhouetteTarget::new(w, h, &mut mask, &mut screen, &mut front, &mut winding);
    let cfg = RenderConfig::default().mask_value(255);
    let stats = render_silhouette(mesh, neighbours, pose, k, &mut t, &cfg).unwrap();
    (mask, stats)
}

fn random_pose(rng: &mut Rng, z_mm: f64, spread_mm: f64) -> ObjToCam {
    let axis = Vector3::new(
        rng.uniform(-1.0, 1.0),
        rng.uniform(-1.0, 1.0),
        rng.uniform(-1.0, 1.0),
    );
    let angle = rng.uniform(0.0, core::f64::consts::PI);
    let r = Rotation3::from_scaled_axis(axis.normalize() * angle);
    let t = Vector3::new(
        rng.uniform(-spread_mm, spread_mm),
        rng.uniform(-spread_mm, spread_mm),
        z_mm * rng.uniform(0.8, 1.25),
    );
    ObjToCam::new(r, t)
}

/// Equal masks on `poses` random poses; returns the contour edges and
/// front faces summed, to show that pairing saved work.
fn check_mesh(mesh: &Mesh, rng: &mut Rng, poses: usize, size: (usize, usize)) -> (u64, u64) {
    let m = mesh.mesh_ref();
    let nb = mesh.neighbours();
    let k = Intrinsics::new(
        300.0,
        310.0,
        size.0 as f64 / 2.0 - 0.5,
        size.1 as f64 / 2.0 + 0.25,
    )
    .unwrap();
    let (mut edges, mut faces) = (0, 0);
    for i in 0..poses {
        let pose = random_pose(rng, 400.0, 60.0);
        let want = reference(&m, &pose, &k, size);
        let (got, stats) = contour(&m, &nb, &pose, &k, size);
        assert!(got == want, "pose {i}: {pose:?}");
        assert!(!stats.through_render);
        assert_eq!(
            stats.pixels as usize,
            want.iter().filter(|&&v| v != 0).count()
        );
        edges += u64::from(stats.contour_edges);
        faces += u64::from(stats.front_faces);
    }
    (edges, faces)
}

#[test]
fn closed_meshes_match_the_culled_render_with_few_edges() {
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    for mesh in [sphere(40.0, 24, 48), torus(40.0, 14.0, 48, 20)] {
        let (edges, faces) = check_mesh(&mesh, &mut rng, 200, (128, 96));
        // Only the contour is rasterised: far fewer edges than the front
        // faces have.
        assert!(edges * 4 < 3 * faces, "{edges} edges of {faces} faces");
    }
}

#[test]
fn split_vertices_weld_and_match() {
    let mut rng = Rng(42);
    let mesh = split_box([30.0, 20.0, 12.0]);
    let nb = mesh.neighbours();
    assert!(nb.iter().flatten().all(|&f| f != NO_NEIGHBOUR));
    check_mesh(&mesh, &mut rng, 300, (97, 128));
}

#[test]
fn open_and_random_meshes_match() {
    let mut rng = Rng(7);
    let field = height_field(90.0, 12, &mut rng);
    check_mesh(&field, &mut rng, 200, (128, 128));
    for s in 0..20 {
        let mesh = soup(&mut rng, 6 + s, 40, 40.0);
        check_mesh(&mesh, &mut rng, 20, (64, 80));
    }
}

#[test]
fn an_empty_pairing_gives_the_same_mask() {
    // The sum is linear: rasterising every front face's every edge gives the
    // same mask, with more work.
    let mut rng = Rng(99);
    let mesh = torus(40.0, 14.0, 24, 12);
    let m = mesh.mesh_ref();
    let (nb, none) = (
        mesh.neighbours(),
        vec![[NO_NEIGHBOUR; 3]; mesh.triangles.len()],
    );
    let k = Intrinsics::new(300.0, 300.0, 63.5, 63.5).unwrap();
    for _ in 0..50 {
        let pose = random_pose(&mut rng, 400.0, 40.0);
        let (a, sa) = contour(&m, &nb, &pose, &k, (128, 128));
        let (b, sb) = contour(&m, &none, &pose, &k, (128, 128));
        assert_eq!(a, b);
        assert_eq!(sb.contour_edges, 3 * sb.front_faces);
        assert!(sa.contour_edges < sb.contour_edges);
    }
}

#[test]
fn vertices_on_pixel_centres_match() {
    // 1 mm = 1 px at 100 mm with f = 100 and integer principal point: box
    // corners, edges and faces fall exactly on pixel centres and rows, where
    // the top-left rule decides.
    let k = Intrinsics::new(100.0, 100.0, 32.0, 32.0).unwrap();
    let q = core::f64::consts::FRAC_PI_2;
    let mut rng = Rng(5);
    for h in [[10.0, 6.0, 4.0], [0.5, 3.0, 7.5], [20.0, 20.0, 1.0]] {
        let mesh = split_box(h);
        let m = mesh.mesh_ref();
        let nb = mesh.neighbours();
        for turns in 0..64 {
            let r = Rotation3::from_euler_angles(
                q * (turns % 4) as f64,
                q * (turns / 4 % 4) as f64,
                q * (turns / 16) as f64,
            );
            let t = Vector3::new(
                rng.below(9) as f64 - 4.0 + 0.5 * rng.below(2) as f64,
                rng.below(9) as f64 - 4.0,
                100.0 + h[0].max(h[1]).max(h[2]),
            );
            // Depth 100 mm at the face nearest the camera: the box's
            // far faces project smaller, onto fractional positions.
            let pose = ObjToCam::new(r, t);
            let want = reference(&m, &pose, &k, (64, 64));
            let (got, _) = contour(&m, &nb, &pose, &k, (64, 64));
            assert_eq!(got, want, "box {h:?}, turns {turns}");
        }
    }
}

#[test]
fn meshes_past_the_window_match() {
    let mut rng = Rng(1234);
    let mesh = sphere(40.0, 12, 24);
    let m = mesh.mesh_ref();
    let nb = mesh.neighbours();
    let k = Intrinsics::new(300.0, 300.0, 20.0, 20.0).unwrap();
    for _ in 0..200 {
        // Mostly outside a 40 × 40 window, on any side.
        let pose = random_pose(&mut rng, 300.0, 120.0);
        let want = reference(&m, &pose, &k, (40, 40));
        let (got, _) = contour(&m, &nb, &pose, &k, (40, 40));
        assert_eq!(got, want);
    }
}

#[test]
fn vertices_behind_the_near_plane_go_through_render() {
    // A bar along the optical axis, off to the side, from z = 5 mm (behind
    // the near plane) to 195 mm: its side towards the axis is in view.
    let mesh = split_box([10.0, 10.0, 95.0]);
    let (m, nb) = (mesh.mesh_ref(), mesh.neighbours());
    let k = Intrinsics::new(300.0, 300.0, 63.5, 63.5).unwrap();
    let pose = ObjToCam::new(Rotation3::identity(), Vector3::new(30.0, -3.0, 100.0));
    let want = reference(&m, &pose, &k, (128, 128));
    let (got, stats) = contour(&m, &nb, &pose, &k, (128, 128));
    assert!(stats.through_render);
    assert!(want.iter().any(|&v| v != 0));
    assert_eq!(got, want);
}

#[test]
fn neighbour_tables() {
    // Two triangles of a quad share their diagonal, run both ways.
    let quad = Mesh {
        positions: vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(1.0, 1.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
        ],
        triangles: vec![[0, 1, 2], [0, 2, 3]],
    };
    assert_eq!(
        quad.neighbours(),
        vec![
            [NO_NEIGHBOUR, NO_NEIGHBOUR, 1],
            [0, NO_NEIGHBOUR, NO_NEIGHBOUR]
        ]
    );
    // Three faces on one edge, or two that run it the same way: no pair.
    let fan = Mesh {
        positions: vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(0.0, -1.0, 0.0),
            Point3::new(0.0, 0.0, 1.0),
        ],
        triangles: vec![[0, 1, 2], [1, 0, 3], [1, 0, 4]],
    };
    assert!(fan
        .neighbours()
        .iter()
        .flatten()
        .all(|&f| f == NO_NEIGHBOUR));
    let same_way = Mesh {
        triangles: vec![[0, 1, 2], [0, 1, 3]],
        ..fan
    };
    assert!(same_way
        .neighbours()
        .iter()
        .flatten()
        .all(|&f| f == NO_NEIGHBOUR));
}

#[test]
fn bad_buffers_and_tables_are_errors() {
    let mesh = sphere(40.0, 6, 8);
    let m = mesh.mesh_ref();
    let faces = mesh.triangles.len();
    let mut half = vec![HalfEdge::default(); 3 * faces - 1];
    let mut nb = vec![[0; 3]; faces];
    assert!(matches!(
        face_neighbours(&m, &mut half, &mut nb),
        Err(GeomError::BufferTooSmall { .. })
    ));
    let nb = mesh.neighbours();
    let k = Intrinsics::new(300.0, 300.0, 15.5, 15.5).unwrap();
    let pose = ObjToCam::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 400.0));
    let cfg = RenderConfig::default();
    let run = |w: usize, verts: usize, fronts: usize, table: &[[u32; 3]], k: &Intrinsics| {
        let mut mask = vec![3; w * w];
        let mut screen = vec![[0; 2]; verts];
        let mut front = vec![false; fronts];
        let mut winding = vec![0; w * w];
        let mut t = SilhouetteTarget::new(w, w, &mut mask, &mut screen, &mut front, &mut winding);
        let r = render_silhouette(&m, table, &pose, k, &mut t, &cfg);
        (r, mask.iter().all(|&v| v == 3))
    };
    let n = mesh.positions.len();
    assert!(run(32, n, faces, &nb, &k).0.is_ok());
    for (r, untouched) in [
        run(32, n - 1, faces, &nb, &k),
        run(32, n, faces - 1, &nb, &k),
        run(0, n, faces, &nb, &k),
    ] {
        assert!(r.is_err() && untouched, "{r:?}");
    }
    assert!(matches!(
        run(32, n, faces, &nb[1..], &k),
        (Err(GeomError::BadMesh), true)
    ));
    let mut wrong = nb.clone();
    wrong[3][1] = faces as u32;
    assert!(matches!(
        run(32, n, faces, &wrong, &k),
        (Err(GeomError::BadMesh), true)
    ));
    let mut bad_k = k;
    bad_k.fx = f64::NAN;
    assert!(matches!(
        run(32, n, faces, &nb, &bad_k),
        (Err(GeomError::BadIntrinsics), true)
    ));
}
