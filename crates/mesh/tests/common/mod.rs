//! Test support: builds glTF 2.0 files (GLB and JSON with data URIs) from meshes.

#![allow(dead_code)] // each test binary uses part of it

use serde_json::{json, Value};
use tdsearch_mesh::TriMesh;

/// A glTF under construction: the JSON document and the one binary buffer.
pub(crate) struct Gltf {
    pub(crate) json: Value,
    pub(crate) bin: Vec<u8>,
}

impl Default for Gltf {
    fn default() -> Self {
        Self::new()
    }
}

impl Gltf {
    pub(crate) fn new() -> Self {
        Gltf {
            json: json!({
                "asset": {"version": "2.0", "generator": "tdsearch-mesh tests"},
                "buffers": [], "bufferViews": [], "accessors": [], "meshes": [], "nodes": [],
                "scenes": [{"nodes": []}], "scene": 0
            }),
            bin: Vec::new(),
        }
    }

    fn push(&mut self, key: &str, v: Value) -> usize {
        let a = self.json[key].as_array_mut().unwrap();
        a.push(v);
        a.len() - 1
    }

    /// Appends raw bytes (4-aligned) as a buffer view; returns its index.
    pub(crate) fn view(&mut self, bytes: &[u8], stride: Option<usize>) -> usize {
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        let mut v = json!({"buffer": 0, "byteOffset": offset, "byteLength": bytes.len()});
        if let Some(s) = stride {
            v["byteStride"] = json!(s);
        }
        self.push("bufferViews", v)
    }

    /// An accessor over `view`; returns its index.
    pub(crate) fn accessor(&mut self, view: usize, component: u32, ty: &str, count: u64) -> usize {
        let mut a =
            json!({"bufferView": view, "componentType": component, "type": ty, "count": count});
        if ty == "VEC3" {
            a["min"] = json!([0, 0, 0]);
            a["max"] = json!([1, 1, 1]);
        }
        self.push("accessors", a)
    }

    /// `FLOAT VEC3` positions (rounded to f32).
    pub(crate) fn positions(&mut self, p: &[[f64; 3]]) -> usize {
        let bytes: Vec<u8> = p.iter().flatten().flat_map(|&c| (c as f32).to_le_bytes()).collect();
        let v = self.view(&bytes, None);
        self.accessor(v, 5126, "VEC3", p.len() as u64)
    }

    /// `UNSIGNED_INT SCALAR` indices.
    pub(crate) fn indices(&mut self, idx: &[u32]) -> usize {
        let bytes: Vec<u8> = idx.iter().flat_map(|i| i.to_le_bytes()).collect();
        let v = self.view(&bytes, None);
        self.accessor(v, 5125, "SCALAR", idx.len() as u64)
    }

    /// A mesh of the given primitives `(position accessor, index accessor, mode)`.
    pub(crate) fn mesh(&mut self, prims: &[(usize, Option<usize>, u32)]) -> usize {
        let prims: Vec<Value> = prims
            .iter()
            .map(|&(p, i, mode)| {
                let mut v = json!({"attributes": {"POSITION": p}, "mode": mode});
                if let Some(i) = i {
                    v["indices"] = json!(i);
                }
                v
            })
            .collect();
        self.push("meshes", json!({"primitives": prims}))
    }

    /// Adds a node (extra fields merged in: "matrix", "translation", "children", ...).
    pub(crate) fn node(&mut self, mesh: Option<usize>, extra: Value) -> usize {
        let mut n = extra;
        if let Some(m) = mesh {
            n["mesh"] = json!(m);
        }
        self.push("nodes", n)
    }

    /// Makes `node` a root of scene 0.
    pub(crate) fn root(&mut self, node: usize) {
        self.json["scenes"][0]["nodes"].as_array_mut().unwrap().push(json!(node));
    }

    /// One indexed triangle primitive of `mesh`, drawn by one root node; returns the node.
    pub(crate) fn add_trimesh(&mut self, mesh: &TriMesh, extra: Value) -> usize {
        let p = self.positions(mesh.positions());
        let idx: Vec<u32> = mesh.faces().iter().flatten().copied().collect();
        let i = self.indices(&idx);
        let m = self.mesh(&[(p, Some(i), 4)]);
        let n = self.node(Some(m), extra);
        self.root(n);
        n
    }

    fn finish_json(&self, uri: Option<String>) -> Vec<u8> {
        let mut j = self.json.clone();
        let mut buffer = json!({"byteLength": self.bin.len()});
        if let Some(u) = uri {
            buffer["uri"] = json!(u);
        }
        if !self.bin.is_empty() {
            j["buffers"] = json!([buffer]);
        }
        serde_json::to_vec(&j).unwrap()
    }

    /// A binary glTF: header, JSON chunk (space padded), BIN chunk (zero padded).
    pub(crate) fn glb(&self) -> Vec<u8> {
        glb_container(&self.finish_json(None), Some(&self.bin))
    }

    /// A JSON glTF whose one buffer is a base64 data URI.
    pub(crate) fn gltf(&self) -> Vec<u8> {
        self.finish_json(Some(format!(
            "data:application/octet-stream;base64,{}",
            base64(&self.bin)
        )))
    }
}

/// Packs a JSON chunk and an optional BIN chunk into a GLB.
pub(crate) fn glb_container(json: &[u8], bin: Option<&[u8]>) -> Vec<u8> {
    let mut j = json.to_vec();
    while j.len() % 4 != 0 {
        j.push(b' ');
    }
    let mut chunks = Vec::new();
    chunks.extend_from_slice(&(j.len() as u32).to_le_bytes());
    chunks.extend_from_slice(b"JSON");
    chunks.extend_from_slice(&j);
    if let Some(b) = bin.filter(|b| !b.is_empty()) {
        let mut b = b.to_vec();
        while b.len() % 4 != 0 {
            b.push(0);
        }
        chunks.extend_from_slice(&(b.len() as u32).to_le_bytes());
        chunks.extend_from_slice(b"BIN\0");
        chunks.extend_from_slice(&b);
    }
    let mut out = b"glTF".to_vec();
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(12 + chunks.len() as u32).to_le_bytes());
    out.extend_from_slice(&chunks);
    out
}

/// Standard base64 with padding (a test-side encoder, independent of the reader's decoder).
pub(crate) fn base64(data: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::new();
    for c in data.chunks(3) {
        let n = (u32::from(c[0]) << 16)
            | (u32::from(*c.get(1).unwrap_or(&0)) << 8)
            | u32::from(*c.get(2).unwrap_or(&0));
        for k in 0..4 {
            if k <= c.len() {
                s.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

/// A copy of `mesh` with coordinates rounded to f32 (what a FLOAT accessor keeps).
pub(crate) fn f32_exact(mesh: &TriMesh) -> TriMesh {
    let p = mesh.positions().iter().map(|p| p.map(|c| f64::from(c as f32))).collect();
    TriMesh::from_raw(p, mesh.faces().to_vec()).unwrap()
}
