//! Fuzzes `read_geometry` (meshes and point clouds) as an upload would reach it: detection
//! from the bytes, with the first byte choosing the fallback hint (none, or one of
//! `Format::ALL`). Accepted point clouds must be valid and survive their canonical OFF.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tdsearch_mesh::{read_geometry, Format};

#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    let (hint, body) = match data.split_first() {
        Some((&b, rest)) => {
            (Format::ALL.get(usize::from(b) % (Format::ALL.len() + 1)).copied(), rest)
        }
        None => (None, data),
    };
    common::check_geometry(read_geometry(body, hint, &common::limits()));
});
