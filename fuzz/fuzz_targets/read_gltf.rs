//! Fuzzes the glTF reader directly (no format detection): GLB containers and JSON glTF with
//! data URIs alike (the reader tells them apart by the `glTF` magic).
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    common::run_as(data, tdsearch_mesh::Format::Glb);
    common::check_geometry(tdsearch_mesh::read_geometry_as(
        data,
        tdsearch_mesh::Format::Gltf,
        &common::limits(),
    ));
});
