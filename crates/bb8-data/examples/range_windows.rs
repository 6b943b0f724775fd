//! Draws classifier windows of the symmetric LM-O objects sorted by their
//! range label: for each object, a row of r1 windows above a row of r2
//! windows, with the rotation angle β printed, to check by eye that the
//! label is something the image shows (paper §3.3).
//!
//! ```bash
//! cargo run --release -p bb8-data --example range_windows -- /tmp/range_windows.png
//! ```

use std::path::{Path, PathBuf};

use bb8_data::synth::{
    default_distractors, default_occluders, load_bop_objects, BackgroundBank, SceneConfig,
    SceneGenerator, WindowRule,
};

const TILE: usize = 128;
const PER_ROW: usize = 8;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = PathBuf::from(
        std::env::args()
            .nth(1)
            .ok_or("usage: range_windows OUT_PNG")?,
    );
    let assets = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets");
    let models = assets.join("lmo/models");
    let ids = [10u32, 11];
    let objects = load_bop_objects(&models, Some(&ids))?;
    let occ = default_occluders(&assets, &models, &ids)?;
    let clutter = default_distractors(&occ)?;
    let bg = BackgroundBank::load_dir(&assets.join("backgrounds"))?;
    let cfg = SceneConfig::lmo().window(WindowRule::default().size_px(TILE));
    let gen = SceneGenerator::new(objects, occ, bg, cfg)
        .map_err(|e| e.to_string())?
        .with_distractors(clutter);
    let mut sheet = image::RgbImage::new((PER_ROW * TILE) as u32, (4 * TILE) as u32);
    for (oi, &id) in ids.iter().enumerate() {
        let sym = &gen.objects()[oi].symmetry;
        let mut filled = [0usize; 2];
        let mut i = 0u64;
        while filled.iter().any(|&f| f < PER_ROW) && i < 1000 {
            i += 1;
            let Ok(s) = gen.classifier_window(7, i, oi) else {
                continue;
            };
            let r = usize::from(s.range.index());
            if filled[r] >= PER_ROW {
                continue;
            }
            let beta = sym.angle_rad(&s.pose)?.to_degrees();
            println!(
                "obj {id} range r{} beta {beta:.1} deg visib {:.2}",
                r + 1,
                s.visib_fract
            );
            let tile = image::RgbImage::from_raw(TILE as u32, TILE as u32, s.rgb)
                .ok_or("window of the wrong size")?;
            let (x, y) = (filled[r] * TILE, (2 * oi + r) * TILE);
            image::imageops::replace(&mut sheet, &tile, x as i64, y as i64);
            filled[r] += 1;
        }
    }
    sheet.save(&out)?;
    println!("wrote {}", out.display());
    Ok(())
}
