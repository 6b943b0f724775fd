//! Fuzzes the PLY parser: any byte string must give a mesh or a `DataError`,
//! never a panic, an abort or an unbounded allocation. A mesh that comes back
//! must pass validation and survive a write/read round trip unchanged.
#![no_main]

use std::path::Path;

use bb8_data::{encode_ply, parse_ply, PlyFormat};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = Path::new("fuzz.ply");
    if let Ok(mesh) = parse_ply(data, path) {
        assert!(mesh.validate(path).is_ok());
        for format in [PlyFormat::Ascii, PlyFormat::BinaryLittleEndian] {
            let bytes = encode_ply(&mesh, format, path).expect("a parsed mesh is writable");
            let back = parse_ply(&bytes, path).expect("our own output parses");
            assert_eq!(back, mesh);
        }
    }
});
