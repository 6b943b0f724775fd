//! Diagnostic: a copy of a BOP test split in which every annotated object is
//! replaced by bb8's own render of its mesh at its ground-truth pose (vertex
//! colours, the synthetic generator's lighting, depth-tested among the
//! objects), pasted over the real image; `scene_gt_info.json` is rewritten
//! from the rendered silhouettes.
//!
//! It tells the sim-to-real gap's parts apart: scored with `bb8 eval
//! --known-boxes`, the real split against this copy measures what our
//! renders' appearance costs, and against copies on grey (`--background
//! gray`, `--isolate`: one object per image) what the real context costs.
//! Session 8 found with it that every training view had been upside down
//! (README "Accuracy"). Validation only: nothing trains on these images.
//!
//! ```bash
//! cargo run --release -p bb8-data --example paste_renders -- <LM-O BOP folder> assets/lmo/models /tmp/lmo-pasted \
//!     --side-by-side /tmp/pasted-sheets 3 438 909
//! bb8 eval --dataset /tmp/lmo-pasted --weights assets/weights/bb8-lmo.safetensors --out /tmp/pasted.csv --known-boxes
//! ```
//!
//! usage: paste_renders SRC_DATASET MESH_DIR OUT_DATASET [--light-seed N] [--background real|gray|bank:DIR]
//! [--isolate] [--side-by-side DIR IM_ID...]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use bb8_core::render::Lighting;
use bb8_core::{render, MeshRef, RenderConfig, RenderTarget};
use bb8_data::bop::{read_scene_camera, read_scene_gt};
use bb8_data::ply::read_ply;
use bb8_data::synth::{LightConfig, Pcg32};
use bb8_data::Mesh;
use serde_json::{json, Value};

type R<T> = Result<T, Box<dyn std::error::Error>>;

fn copy_tree(src: &Path, dst: &Path, skip: &dyn Fn(&Path) -> bool) -> R<()> {
    std::fs::create_dir_all(dst)?;
    for e in std::fs::read_dir(src)? {
        let e = e?;
        let p = e.path();
        if skip(&p) {
            continue;
        }
        let d = dst.join(e.file_name());
        if e.file_type()?.is_dir() {
            copy_tree(&p, &d, skip)?;
        } else {
            std::fs::copy(&p, &d)?;
        }
    }
    Ok(())
}

/// BOP box `[x, y, w, h]` as bop_toolkit's calc_2d_bbox (w = x_max - x_min), -1s when empty.
fn bop_box(w: usize, hit: impl Fn(usize) -> bool, n: usize) -> ([i64; 4], i64) {
    let (mut x0, mut y0, mut x1, mut y1, mut cnt) = (usize::MAX, usize::MAX, 0, 0, 0i64);
    for i in 0..n {
        if hit(i) {
            let (x, y) = (i % w, i / w);
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x);
            y1 = y1.max(y);
            cnt += 1;
        }
    }
    if cnt == 0 {
        return ([-1; 4], 0);
    }
    (
        [x0 as i64, y0 as i64, (x1 - x0) as i64, (y1 - y0) as i64],
        cnt,
    )
}

fn main() -> R<()> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 4 {
        return Err(
            "usage: paste_renders SRC MESH_DIR OUT [--light-seed N] [--side-by-side DIR IM_ID...]"
                .into(),
        );
    }
    let (src, mesh_dir, out) = (
        PathBuf::from(&args[1]),
        PathBuf::from(&args[2]),
        PathBuf::from(&args[3]),
    );
    let mut light_seed: Option<u64> = None;
    let mut sbs_dir: Option<PathBuf> = None;
    let mut sbs_ids: Vec<u32> = Vec::new();
    let mut background = String::from("real");
    let mut isolate = false;
    let mut i = 4;
    while i < args.len() {
        match args[i].as_str() {
            "--light-seed" => {
                light_seed = Some(args[i + 1].parse()?);
                i += 2;
            }
            "--isolate" => {
                isolate = true;
                i += 1;
            }
            "--background" => {
                background = args[i + 1].clone();
                i += 2;
            }
            "--side-by-side" => {
                sbs_dir = Some(PathBuf::from(&args[i + 1]));
                i += 2;
                while i < args.len() && !args[i].starts_with("--") {
                    sbs_ids.push(args[i].parse()?);
                    i += 1;
                }
            }
            a => return Err(format!("unknown argument {a}").into()),
        }
    }

    // Copy everything except the rgb folders and scene_gt_info.json of the test split.
    if out.exists() {
        std::fs::remove_dir_all(&out)?;
    }
    copy_tree(&src, &out, &|p: &Path| {
        let n = p.file_name().and_then(|s| s.to_str()).unwrap_or("");
        let in_test = p.components().any(|c| c.as_os_str() == "test");
        in_test && (n == "rgb" || n == "scene_gt_info.json")
    })?;

    // real: the real pixels; gray: uniform 128; bank:DIR: a random crop of a
    // training background photo per image (as the synthetic generator draws them).
    let bank = match background.strip_prefix("bank:") {
        Some(d) => Some(bb8_data::synth::BackgroundBank::load_dir(Path::new(d))?),
        None => None,
    };
    let mut meshes: BTreeMap<u32, Mesh> = BTreeMap::new();
    let test = src.join("test");
    let mut scenes: Vec<PathBuf> = std::fs::read_dir(&test)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    scenes.sort();
    for scene in scenes {
        let name = scene
            .file_name()
            .and_then(|n| n.to_str())
            .ok_or("scene folder without a UTF-8 name")?
            .to_owned();
        let scene_id: u32 = name.parse()?;
        let out_scene = out.join("test").join(&name);
        std::fs::create_dir_all(out_scene.join("rgb"))?;
        let cams = read_scene_camera(scene.join("scene_camera.json"))?;
        let gts0 = read_scene_gt(scene.join("scene_gt.json"))?;
        let cams0 = cams.clone();
        let mut gts = BTreeMap::new();
        let mut cams = BTreeMap::new();
        let mut src_im = BTreeMap::new();
        let raw_gt: Value =
            serde_json::from_str(&std::fs::read_to_string(scene.join("scene_gt.json"))?)?;
        let raw_cam: Value =
            serde_json::from_str(&std::fs::read_to_string(scene.join("scene_camera.json"))?)?;
        let (mut new_gt, mut new_cam, mut targets) =
            (serde_json::Map::new(), serde_json::Map::new(), Vec::new());
        for (&im, insts) in &gts0 {
            if isolate {
                for (j, g) in insts.iter().enumerate() {
                    let id = im * 100 + j as u32;
                    gts.insert(id, vec![*g]);
                    cams.insert(id, cams0[&im]);
                    src_im.insert(id, im);
                    new_gt.insert(
                        id.to_string(),
                        Value::Array(vec![raw_gt[im.to_string()][j].clone()]),
                    );
                    new_cam.insert(id.to_string(), raw_cam[im.to_string()].clone());
                    targets.push(json!({"im_id": id, "inst_count": 1, "obj_id": g.obj_id, "scene_id": scene_id}));
                }
            } else {
                gts.insert(im, insts.clone());
                cams.insert(im, cams0[&im]);
                src_im.insert(im, im);
            }
        }
        if isolate {
            std::fs::write(
                out_scene.join("scene_gt.json"),
                serde_json::to_string(&Value::Object(new_gt))?,
            )?;
            std::fs::write(
                out_scene.join("scene_camera.json"),
                serde_json::to_string(&Value::Object(new_cam))?,
            )?;
            std::fs::write(
                out.join("test_targets_bop19.json"),
                serde_json::to_string(&Value::Array(targets))?,
            )?;
        }
        let mut info_out = serde_json::Map::new();
        for (&im_id, insts) in &gts {
            let rgb_path = scene.join("rgb").join(format!("{:06}.png", src_im[&im_id]));
            let mut real = image::open(&rgb_path)?.to_rgb8();
            if background == "gray" {
                real.pixels_mut()
                    .for_each(|p| *p = image::Rgb([128, 128, 128]));
            } else if let Some(b) = &bank {
                let (bw, bh) = (real.width() as usize, real.height() as usize);
                let mut buf = vec![0u8; 3 * bw * bh];
                b.sample_into(
                    &mut Pcg32::new(0xbac6 ^ u64::from(im_id), 3),
                    &mut buf,
                    bw,
                    bh,
                );
                real =
                    image::RgbImage::from_raw(bw as u32, bh as u32, buf).ok_or("bad background")?;
            } else if background != "real" {
                return Err(format!("unknown background {background}").into());
            }
            let (w, h) = (real.width() as usize, real.height() as usize);
            let n = w * h;
            let k = cams[&im_id].intrinsics;
            let lighting = match light_seed {
                None => Lighting::default(),
                Some(s) => LightConfig::default().sample(&mut Pcg32::new(s ^ u64::from(im_id), 7)),
            };
            let mut depth = vec![0f32; n];
            let mut rgb = vec![0u8; 3 * n];
            let mut ids = vec![0u16; n];
            let mut masks: Vec<Vec<u8>> = Vec::new();
            for (j, g) in insts.iter().enumerate() {
                if let std::collections::btree_map::Entry::Vacant(e) = meshes.entry(g.obj_id) {
                    e.insert(read_ply(mesh_dir.join(format!("obj_{:06}.ply", g.obj_id)))?);
                }
                let m = &meshes[&g.obj_id];
                let mut mr = MeshRef::new(&m.positions_mm, &m.faces)?;
                if let Some(c) = &m.colors_rgb {
                    mr = mr.with_colors(c)?;
                }
                if let Some(nr) = &m.normals {
                    mr = mr.with_normals(nr)?;
                }
                let mut mask = vec![0u8; n];
                let cfg = RenderConfig::default()
                    .lighting(lighting)
                    .object_id((j + 1) as u16);
                let mut t = RenderTarget::new(w, h)
                    .with_mask(&mut mask)
                    .with_depth(&mut depth)
                    .with_rgb(&mut rgb)
                    .with_ids(&mut ids);
                render(&mr, &g.pose(), &k, &mut t, &cfg)?;
                masks.push(mask);
            }
            // Paste.
            let mut pasted = real.clone();
            for (i, &id) in ids.iter().enumerate() {
                if id != 0 {
                    let (x, y) = ((i % w) as u32, (i / w) as u32);
                    pasted.put_pixel(
                        x,
                        y,
                        image::Rgb([rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]]),
                    );
                }
            }
            pasted.save(out_scene.join("rgb").join(format!("{im_id:06}.png")))?;
            // Visibility.
            let mut list = Vec::new();
            for (j, mask) in masks.iter().enumerate() {
                let id = (j + 1) as u16;
                let (bbox_obj, all) = bop_box(w, |i| mask[i] > 0, n);
                let (bbox_visib, vis) = bop_box(w, |i| ids[i] == id, n);
                let fract = if all > 0 {
                    vis as f64 / all as f64
                } else {
                    0.0
                };
                list.push(json!({
                    "bbox_obj": bbox_obj, "bbox_visib": bbox_visib,
                    "px_count_all": all, "px_count_valid": all,
                    "px_count_visib": vis, "visib_fract": fract,
                }));
            }
            info_out.insert(im_id.to_string(), Value::Array(list));
            if let (Some(dir), true) = (&sbs_dir, sbs_ids.contains(&im_id)) {
                std::fs::create_dir_all(dir)?;
                // real | pasted | real with the rendered visible silhouettes outlined (green).
                let mut s = image::RgbImage::new(3 * w as u32, h as u32);
                for y in 0..h {
                    for x in 0..w {
                        let i = y * w + x;
                        s.put_pixel(x as u32, y as u32, *real.get_pixel(x as u32, y as u32));
                        s.put_pixel(
                            (w + x) as u32,
                            y as u32,
                            *pasted.get_pixel(x as u32, y as u32),
                        );
                        let id = ids[i];
                        let edge = id != 0
                            && (x == 0
                                || y == 0
                                || x + 1 == w
                                || y + 1 == h
                                || ids[i - 1] != id
                                || ids[i + 1] != id
                                || ids[i - w] != id
                                || ids[i + w] != id);
                        let px = if edge {
                            image::Rgb([0, 255, 0])
                        } else {
                            *real.get_pixel(x as u32, y as u32)
                        };
                        s.put_pixel((2 * w + x) as u32, y as u32, px);
                    }
                }
                s.save(dir.join(format!("side_by_side_{im_id:06}.png")))?;
            }
            eprintln!("image {im_id}: {} instances pasted", insts.len());
        }
        std::fs::write(
            out_scene.join("scene_gt_info.json"),
            serde_json::to_string_pretty(&Value::Object(info_out))?,
        )?;
    }
    Ok(())
}
