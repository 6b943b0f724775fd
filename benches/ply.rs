//! PLY parsing of the LM-O models (`assets/lmo/models`): the largest ascii
//! model (obj_000005, 2.5 MB, 22831 vertices with normals and colours,
//! 45666 faces) as stored, and the same mesh re-encoded as binary little
//! endian. The file is read into memory once; only parsing is timed.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::path::Path;

use bb8_data::{encode_ply, parse_ply, PlyFormat};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};

fn bench_ply(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/lmo/models/obj_000005.ply");
    let ascii = std::fs::read(&path).unwrap();
    let mesh = parse_ply(&ascii, &path).unwrap();
    let binary = encode_ply(&mesh, PlyFormat::BinaryLittleEndian, &path).unwrap();
    let mut group = c.benchmark_group("ply/obj_000005");
    group.sample_size(20);
    for (name, bytes) in [("ascii", &ascii), ("binary_le", &binary)] {
        group.bench_function(BenchmarkId::from_parameter(name), |b| {
            b.iter(|| black_box(parse_ply(black_box(bytes), &path).unwrap()))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_ply);
criterion_main!(benches);
