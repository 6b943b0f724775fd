//! Draws `docs/synth_vs_real.png`: for each LM-O object, synthetic training
//! windows next to a window of the same object in a real LM-O development
//! image (a visual check of scale, lighting and clutter; the real pixels are
//! only looked at, never trained on).
//!
//! ```bash
//! cargo run --release -p bb8-data --example synth_vs_real -- <LM-O BOP folder with test/000002/rgb> docs/synth_vs_real.png
//! ```

use std::path::{Path, PathBuf};

use bb8_core::resample::resample_rgb8;
use bb8_core::window::Window;
use bb8_core::Box2;
use bb8_data::synth::{
    default_distractors, default_occluders, load_bop_objects, BackgroundBank, SceneConfig,
    SceneGenerator, WindowRule,
};
use bb8_data::BopDataset;

const TILE: usize = 128;
const SYNTH_PER_OBJECT: usize = 3;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let lmo = PathBuf::from(args.next().ok_or("usage: synth_vs_real LMO_DIR OUT_PNG")?);
    let out = PathBuf::from(args.next().ok_or("usage: synth_vs_real LMO_DIR OUT_PNG")?);
    let assets = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets");
    let models = assets.join("lmo/models");
    let ids = [1u32, 5, 6, 8, 9, 10, 11, 12];
    let objects = load_bop_objects(&models, Some(&ids))?;
    // As `bb8 train` builds it: the targets are not occluders, clutter everywhere.
    let occ = default_occluders(&assets, &models, &ids)?;
    let clutter = default_distractors(&occ)?;
    let bg = BackgroundBank::load_dir(&assets.join("backgrounds"))?;
    let rule = WindowRule::default().size_px(TILE);
    let cfg = SceneConfig::lmo().window(rule);
    let gen = SceneGenerator::new(objects, occ, bg, cfg)
        .map_err(|e| e.to_string())?
        .with_distractors(clutter);
    let ds = BopDataset::open(&lmo, "test")?;
    let scene = ds.scene(2)?;
    let cols = SYNTH_PER_OBJECT + 1;
    let mut sheet = image::RgbImage::new((cols * TILE) as u32, (ids.len() * TILE) as u32);
    for (row, &id) in ids.iter().enumerate() {
        for c in 0..SYNTH_PER_OBJECT {
            let s = gen.window(3, (row * 10 + c) as u64, row)?;
            paste(&mut sheet, &s.rgb, c, row);
        }
        // The most visible instance of the object among the dev images.
        let best = scene
            .gt
            .iter()
            .flat_map(|(im, g)| g.iter().enumerate().map(move |(n, gi)| (*im, n, gi)))
            .filter(|(_, _, g)| g.obj_id == id)
            .max_by(|a, b| {
                let va = scene.gt_info[&a.0][a.1].visib_fract;
                let vb = scene.gt_info[&b.0][b.1].visib_fract;
                va.total_cmp(&vb)
            });
        if let Some((im, n, _)) = best {
            let img = image::open(ds.rgb_path(2, im))?.to_rgb8();
            // The window the pipeline takes: around the visible silhouette's box, as the
            // training windows are (not the larger box of the projected 3D corners).
            let [x, y, w, h] = scene.gt_info[&im][n].bbox_visib.map(|v| v as f64);
            let b = Box2 {
                u_min: x,
                v_min: y,
                u_max: x + w,
                v_max: y + h,
            };
            let side = rule.margin * b.width().max(b.height());
            let w = Window::centered(&b.center(), side, TILE)?;
            let mut rgb = vec![0u8; TILE * TILE * 3];
            resample_rgb8(
                img.as_raw(),
                img.width() as usize,
                img.height() as usize,
                &w.resample_spec(false),
                &mut rgb,
            )?;
            paste(&mut sheet, &rgb, SYNTH_PER_OBJECT, row);
        }
    }
    sheet.save(&out)?;
    println!("wrote {}", out.display());
    Ok(())
}

fn paste(sheet: &mut image::RgbImage, rgb: &[u8], col: usize, row: usize) {
    for y in 0..TILE {
        for x in 0..TILE {
            let p = &rgb[(y * TILE + x) * 3..(y * TILE + x) * 3 + 3];
            sheet.put_pixel(
                (col * TILE + x) as u32,
                (row * TILE + y) as u32,
                image::Rgb([p[0], p[1], p[2]]),
            );
        }
    }
}
