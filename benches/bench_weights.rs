//! Weights sets for the latency benches (`pipeline`, `nets`): the nets'
//! compact presets for LM-O objects (`assets/lmo/models`), Kaiming-initialised
//! with a fixed seed, with the objects' render meshes; written to
//! `target/bench-weights/` so that `benches/net_peer.py` can build the same
//! nets from the same file.
//!
//! Latency does not depend on weight values, but the pipeline's control flow
//! does: random segmentation nets find no object, or the whole image. So the
//! pipeline sets can be *planted*: the segmentation nets carry the image's
//! R, G, B through channels 0–2 of every trunk layer (centre tap 1, the rest 0)
//! and their heads fire where the colour is object `o`'s code (bit c of `o`
//! set ↔ channel c is 255), so a frame of coloured squares on grey gives one
//! component per object, of the square's size; the corner net's last layer
//! outputs a fixed box projection, so EPnP solves a pose. Every other weight
//! stays random, and every layer still runs at full size.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use bb8_candle::nets::{SegNetConfig, WindowNetConfig};
use bb8_candle::weights::{build_net, write_weights, NetConfig, StoreDtype, WeightsMeta};
use bb8_candle::RefineKind;
use bb8_core::Intrinsics;
use bb8_data::bop::read_models_info;
use bb8_data::synth::{load_bop_objects, BackgroundBank, SceneConfig, SceneGenerator};
use bb8_train::init::kaiming_init;
use bb8_train::meshes::render_meshes;
use bb8_train::recipe::meta_for;
use candle_core::{Device, Tensor};
use candle_nn::VarMap;

/// The LM-O objects, in output order.
pub const LMO_IDS: [u32; 8] = [1, 5, 6, 8, 9, 10, 11, 12];
/// Side of an object's square in the bench frame \[px\]: LM-O objects span
/// 60–150 px at about 1 m.
pub const SQUARE_PX: usize = 88;
/// Frame size \[px\].
pub const FRAME_WH: (usize, usize) = (640, 480);
/// Grey of the bench frame's background.
const BACKGROUND: u8 = 128;
/// Seed of the Kaiming initialisation.
const SEED: u64 = 20_170_101;

/// LM-O's camera (`camera.json`).
pub fn lmo_k() -> Intrinsics {
    Intrinsics::new(572.4114, 573.57043, 325.2611, 242.04899).unwrap()
}

/// Where the weights files go.
pub fn out_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/bench-weights")
}

fn models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/lmo/models")
}

/// A generator over the objects `ids` (no backgrounds: only its objects and
/// camera are used).
pub fn generator(ids: &[u32]) -> SceneGenerator {
    let objects = load_bop_objects(&models(), Some(ids)).unwrap();
    SceneGenerator::new(
        objects,
        vec![],
        BackgroundBank::default(),
        SceneConfig::lmo(),
    )
    .unwrap()
}

fn discrete() -> BTreeMap<u32, Vec<[f64; 16]>> {
    read_models_info(models().join("models_info.json"))
        .unwrap()
        .iter()
        .map(|(k, v)| (*k, v.symmetries_discrete.clone()))
        .collect()
}

fn key_seed(key: &str) -> u64 {
    key.bytes().fold(SEED, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    })
}

/// The presets' set for `ids` (classifiers for the symmetric objects,
/// refiners when asked, `extra` nets added), Kaiming-initialised, planted
/// when asked, written to `out_dir()/name`.
pub fn write_set(
    name: &str,
    ids: &[u32],
    refiners: bool,
    plant: bool,
    extra: &[(&str, NetConfig)],
) -> (PathBuf, WeightsMeta) {
    let gen = generator(ids);
    let n = ids.len();
    let mut meta = meta_for(
        &gen,
        &discrete(),
        (SegNetConfig::coarse_tiny(n), SegNetConfig::fine_tiny(n)),
        WindowNetConfig::corners_tiny(n),
        if refiners {
            &[RefineKind::Mask, RefineKind::Color]
        } else {
            &[]
        },
    );
    for (k, c) in extra {
        meta.nets.insert((*k).to_string(), c.clone());
    }
    let mut nets = BTreeMap::new();
    for (key, cfg) in &meta.nets {
        let vm = VarMap::new();
        build_net(&vm, cfg).unwrap();
        kaiming_init(&vm, key_seed(key)).unwrap();
        if plant {
            match key.as_str() {
                "coarse" | "fine" => plant_segmentation(&vm, n),
                "corners" => plant_corners(&vm, n),
                _ => {}
            }
        }
        nets.insert(key.clone(), vm);
    }
    let meshes = render_meshes(&gen).unwrap();
    std::fs::create_dir_all(out_dir()).unwrap();
    let path = out_dir().join(name);
    write_weights(&path, &meta, &nets, &meshes, StoreDtype::F32).unwrap();
    (path, meta)
}

fn get(vm: &VarMap, name: &str) -> (Vec<usize>, Vec<f32>) {
    let data = vm.data().lock().unwrap();
    let t = data[name].as_tensor();
    (
        t.dims().to_vec(),
        t.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
    )
}

fn set(vm: &VarMap, name: &str, dims: &[usize], v: Vec<f32>) {
    let data = vm.data().lock().unwrap();
    data[name]
        .set(&Tensor::from_vec(v, dims, &Device::Cpu).unwrap())
        .unwrap();
}

/// Trunk channels 0–2 carry R, G, B (+2, so the normalised values in
/// [−2, 2] survive the ReLUs); head `o` scores `Σ_c w_oc (x_c − 2) − 4` with
/// `w_oc = ±1` by bit c of o: +2 on o's colour, ≤ −2 on every other code and
/// −4 on grey.
fn plant_segmentation(vm: &VarMap, n_objects: usize) {
    let mut i = 0;
    while vm
        .data()
        .lock()
        .unwrap()
        .contains_key(&format!("trunk.{i}.weight"))
    {
        let (dims, mut w) = get(vm, &format!("trunk.{i}.weight"));
        let (c_in, k) = (dims[1], dims[2]);
        for c in 0..3 {
            for j in 0..c_in * k * k {
                w[c * c_in * k * k + j] = 0.0;
            }
            w[((c * c_in + c) * k + k / 2) * k + k / 2] = 1.0;
        }
        set(vm, &format!("trunk.{i}.weight"), &dims, w);
        let (bd, mut b) = get(vm, &format!("trunk.{i}.bias"));
        b[..3].fill(if i == 0 { 2.0 } else { 0.0 });
        set(vm, &format!("trunk.{i}.bias"), &bd, b);
        i += 1;
    }
    let (dims, mut w) = get(vm, "head.weight");
    let c_last = dims[1];
    w.fill(0.0);
    let mut bias = vec![0.0f32; n_objects];
    for (o, b) in bias.iter_mut().enumerate() {
        let mut sum = 0.0;
        for c in 0..3 {
            let s = if (o >> c) & 1 == 1 { 1.0 } else { -1.0 };
            w[o * c_last + c] = s;
            sum += s;
        }
        *b = -2.0 * sum - 4.0;
    }
    set(vm, "head.weight", &dims, w);
    set(vm, "head.bias", &[n_objects], bias);
}

/// The corner net's last layer outputs, for every object, the 8 corners of a
/// box seen face-on (near face at ±0.5, far face at ±0.4 of the window).
fn plant_corners(vm: &VarMap, n_objects: usize) {
    let last = (0..)
        .take_while(|j| {
            vm.data()
                .lock()
                .unwrap()
                .contains_key(&format!("fc.{j}.weight"))
        })
        .last()
        .unwrap();
    let (dims, mut w) = get(vm, &format!("fc.{last}.weight"));
    w.fill(0.0);
    set(vm, &format!("fc.{last}.weight"), &dims, w);
    let mut b = vec![0.0f32; 16 * n_objects];
    for o in 0..n_objects {
        for i in 0..8 {
            let s = if i & 1 == 0 { 0.5 } else { 0.4 };
            let sign = |bit: usize| if (i >> bit) & 1 == 1 { 1.0 } else { -1.0 };
            b[16 * o + 2 * i] = sign(2) * s;
            b[16 * o + 2 * i + 1] = sign(1) * s;
        }
    }
    set(vm, &format!("fc.{last}.bias"), &[16 * n_objects], b);
}

/// Centre \[px\] of object `o`'s square among `n`.
pub fn square_center(o: usize, n: usize) -> (usize, usize) {
    let (w, h) = FRAME_WH;
    if n == 1 {
        return (w / 2, h / 2);
    }
    (w / 8 + (w / 4) * (o % 4), h / 4 + (h / 2) * (o / 4))
}

/// A grey 640×480 frame with object `o`'s colour code in its square, for
/// each of the `n` objects of a planted set.
pub fn frame(n: usize) -> Vec<u8> {
    let squares: Vec<(usize, (usize, usize))> = (0..n).map(|o| (o, square_center(o, n))).collect();
    paint(&squares)
}

/// A grey 640×480 frame with `copies` squares of the first object's colour
/// code (at the places of a `copies`-object frame): one segmented component
/// per copy, the candidates of one object.
pub fn frame_copies(copies: usize) -> Vec<u8> {
    let squares: Vec<(usize, (usize, usize))> =
        (0..copies).map(|j| (0, square_center(j, copies))).collect();
    paint(&squares)
}

/// The grey frame with a square of object `o`'s colour code centred at each
/// `(o, (x, y))` of `squares`.
fn paint(squares: &[(usize, (usize, usize))]) -> Vec<u8> {
    let (w, h) = FRAME_WH;
    let mut rgb = vec![BACKGROUND; w * h * 3];
    for &(o, (cx, cy)) in squares {
        let col = [0, 1, 2].map(|c| if (o >> c) & 1 == 1 { 255u8 } else { 0 });
        for y in cy - SQUARE_PX / 2..cy + SQUARE_PX / 2 {
            for x in cx - SQUARE_PX / 2..cx + SQUARE_PX / 2 {
                rgb[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&col);
            }
        }
    }
    rgb
}
