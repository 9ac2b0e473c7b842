//! Fuzzes `read_mesh` as the upload handler calls it: detection from the bytes, with the first
//! byte choosing the fallback hint (none, or one of `Format::ALL`).
#![no_main]

use libfuzzer_sys::fuzz_target;
use tdsearch_mesh::{read_mesh, Format};

#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    let (hint, body) = match data.split_first() {
        Some((&b, rest)) => {
            (Format::ALL.get(usize::from(b) % (Format::ALL.len() + 1)).copied(), rest)
        }
        None => (None, data),
    };
    common::check(read_mesh(body, hint, &common::limits()));
});
