//! bb8-core on a Cortex-M4F with no allocator and no OS.
//!
//! Projects the 8 corners of the LM-O ape's 3D box at a known pose with the
//! LM-O intrinsics, recovers the pose from them with EPnP (and its
//! refinement), mirrors the corners left-right and back, and measures the
//! rotation and translation errors. The results are handed to
//! `core::hint::black_box` forever, so the optimiser keeps the whole
//! computation; a debugger can read them from the stack.
#![no_std]
#![no_main]
#![forbid(unsafe_code)]
#![deny(missing_docs)]

use core::hint::black_box;

use bb8_core::nalgebra::{Rotation3, Vector3};
use bb8_core::{
    epnp_corners, mirror_corners, project_corners, rotation_error_deg, translation_error_mm,
    unmirror_corners, Bbox3, EpnpConfig, GeomError, Intrinsics, MirrorPlane, ObjToCam,
};
use cortex_m_rt::entry;
// The panic handler: halt in a loop (bb8-core itself never panics on bad input).
use panic_halt as _;

/// The ape's (LM-O object 1) box corner with the smallest coordinates \[mm\]:
/// `min_x`, `min_y`, `min_z` of `"1"` in `assets/lmo/models/models_info.json`.
const APE_MIN_MM: [f64; 3] = [-37.9343, -38.7996, -45.8845];

/// The ape's box size \[mm\]: `size_x`, `size_y`, `size_z` of `"1"` in
/// `assets/lmo/models/models_info.json`.
const APE_SIZE_MM: [f64; 3] = [75.8686, 77.5992, 91.769];

/// LM-O intrinsics `fx, fy, cx, cy` \[px\] (`testdata/lmo/camera.json`, the BOP
/// LM-O `camera.json`).
const LMO_K_PX: [f64; 4] = [572.4114, 573.57043, 325.2611, 242.04899];

/// LM-O image width \[px\] (`testdata/lmo/camera.json`): the mirror axis.
const LMO_WIDTH_PX: u32 = 640;

/// The known pose: rotation as roll, pitch, yaw \[rad\] (nalgebra's
/// `from_euler_angles`), an arbitrary oblique view.
const GT_EULER_RAD: [f64; 3] = [2.1, -0.4, 0.7];

/// The known pose's translation \[mm\]: slightly off-axis, 80 cm away, a
/// typical LM-O object distance.
const GT_T_MM: [f64; 3] = [-45.0, 30.0, 800.0];

/// What one run found.
#[derive(Debug, Clone, Copy)]
struct Report {
    /// Rotation error of the EPnP pose \[deg\].
    rotation_error_deg: f64,
    /// Translation error of the EPnP pose \[mm\].
    translation_error_mm: f64,
    /// Reprojection RMSE of the EPnP pose \[px\].
    reprojection_rmse_px: f64,
    /// Largest distance between a corner and its mirrored-and-back image
    /// \[px\] (rounding only: `W − 1 − (W − 1 − u)`).
    mirror_round_trip_px: f64,
}

/// Projects, solves, mirrors and measures once.
fn run(
    min_mm: [f64; 3],
    size_mm: [f64; 3],
    k_px: [f64; 4],
    euler_rad: [f64; 3],
    t_mm: [f64; 3],
) -> Result<Report, GeomError> {
    let bbox = Bbox3::from_extents(min_mm, size_mm)?;
    let k = Intrinsics::new(k_px[0], k_px[1], k_px[2], k_px[3])?;
    let gt = ObjToCam::new(
        Rotation3::from_euler_angles(euler_rad[0], euler_rad[1], euler_rad[2]),
        Vector3::from(t_mm),
    );
    let uv = project_corners(&bbox, &gt, &k)?;
    let sol = epnp_corners(&bbox.corners(), &uv, &k, &EpnpConfig::default())?;
    let mirrored = mirror_corners(&uv, LMO_WIDTH_PX, MirrorPlane::X)?;
    let back = unmirror_corners(&mirrored, LMO_WIDTH_PX, MirrorPlane::X)?;
    Ok(Report {
        rotation_error_deg: rotation_error_deg(&sol.pose.cam_r_obj, &gt.cam_r_obj),
        translation_error_mm: translation_error_mm(&sol.pose.cam_t_obj, &gt.cam_t_obj),
        reprojection_rmse_px: sol.reprojection_rmse_px,
        mirror_round_trip_px: back
            .iter()
            .zip(uv.iter())
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max),
    })
}

#[entry]
fn main() -> ! {
    loop {
        // black_box on the inputs keeps the compiler from evaluating the run
        // at build time; on the result, from dropping it.
        let report = run(
            black_box(APE_MIN_MM),
            black_box(APE_SIZE_MM),
            black_box(LMO_K_PX),
            black_box(GT_EULER_RAD),
            black_box(GT_T_MM),
        );
        // Each result in its own local, read by black_box: what a debugger
        // shows, and what a real firmware would act on.
        match report {
            Ok(r) => {
                black_box(r.rotation_error_deg);
                black_box(r.translation_error_mm);
                black_box(r.reprojection_rmse_px);
                black_box(r.mirror_round_trip_px);
            }
            Err(e) => {
                black_box(e);
            }
        }
    }
}
