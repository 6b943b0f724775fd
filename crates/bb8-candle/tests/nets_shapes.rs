//! Output shapes and FLOP counts of the net presets.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use bb8_candle::nets::{SegNet, SegNetConfig, WindowNet, WindowNetConfig};
use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{VarBuilder, VarMap};

#[test]
fn coarse_net_gives_a_32x24_map() {
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
    let cfg = SegNetConfig::coarse_tiny(2);
    let net = SegNet::load(vb, &cfg).unwrap();
    let x = Tensor::zeros((1, 3, 384, 512), DType::F32, &Device::Cpu).unwrap();
    assert_eq!(net.forward(&x).unwrap().dims(), &[1, 2, 24, 32]);
    assert_eq!(cfg.out_hw(384, 512), (24, 32));
    println!("coarse_tiny: {:.1} MFLOP", cfg.flops(384, 512) as f64 / 1e6);
}

#[test]
fn fine_net_has_stride_8() {
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
    let cfg = SegNetConfig::fine_tiny(1);
    let net = SegNet::load(vb, &cfg).unwrap();
    let x = Tensor::zeros((1, 3, 64, 96), DType::F32, &Device::Cpu).unwrap();
    assert_eq!(net.forward(&x).unwrap().dims(), &[1, 1, 8, 12]);
    println!(
        "fine_tiny on 64x96: {:.2} MFLOP",
        cfg.flops(64, 96) as f64 / 1e6
    );
}

#[test]
fn window_nets_give_their_output_sizes() {
    for cfg in [
        WindowNetConfig::corners_tiny(1),
        WindowNetConfig::corners_wide(8),
        WindowNetConfig::direct_tiny(3),
        WindowNetConfig::classifier_tiny(4),
        WindowNetConfig::refiner_tiny(false),
        WindowNetConfig::refiner_tiny(true),
    ] {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        let net = WindowNet::load(vb, &cfg).unwrap();
        let c = cfg.kind.in_channels();
        let x =
            Tensor::zeros((2, c, cfg.input_px, cfg.input_px), DType::F32, &Device::Cpu).unwrap();
        assert_eq!(net.forward(&x).unwrap().dims(), &[2, cfg.out_dim]);
        println!("{:?}: {:.1} MFLOP", cfg.kind, cfg.flops() as f64 / 1e6);
    }
}

#[test]
fn bad_configs_are_rejected() {
    let mut cfg = SegNetConfig::coarse_tiny(1);
    cfg.stride_px = 8;
    assert!(cfg.validate().is_err());
    let mut w = WindowNetConfig::corners_tiny(1);
    w.input_px = 0;
    assert!(w.validate().is_err());
    w.input_px = 64;
    w.layers[0].k = 2;
    assert!(w.validate().is_err());
}

#[test]
fn the_wide_corner_net_costs_about_twice_the_tiny_one() {
    let tiny = WindowNetConfig::corners_tiny(8).flops() as f64 / 1e6;
    let wide = WindowNetConfig::corners_wide(8).flops() as f64 / 1e6;
    assert!((72.0..74.0).contains(&tiny), "{tiny} MFLOP");
    assert!((133.0..134.0).contains(&wide), "{wide} MFLOP");
}
