//! glTF 2.0 reader: binary `.glb` (the JSON chunk and the embedded `BIN` chunk) and JSON
//! `.gltf` whose buffers are `data:` URIs. Nothing outside the bytes is loaded: a buffer that
//! names another file is an `Unsupported` error.
//!
//! The JSON is parsed by `gltf-json` (serde) into its typed `Root`; everything after that is
//! ours, with every index and byte range checked (the `gltf` crate's own validation indexes
//! arrays without checking and its GLB splitter subtracts unchecked lengths, so neither runs
//! on untrusted bytes). What is read: every primitive of every mesh of every node of the
//! default scene (`scene`, else scene 0; a file without scenes: every node that is no other
//! node's child; without nodes: every mesh once), with the node's world transform (the
//! product of the transforms down the hierarchy) applied to `POSITION`. `TRIANGLES`,
//! `TRIANGLE_STRIP` and `TRIANGLE_FAN`, indexed or not, give triangles (a transform with a
//! negative determinant reverses their winding, as the specification says); `POINTS`
//! primitives give a point cloud when the scene has no triangles; line primitives are
//! skipped. Morph targets, skins and instancing extensions are not applied (the rest pose is
//! read). `POSITION` may be `FLOAT` or, as `KHR_mesh_quantization` allows, normalized or plain
//! integers. Sparse accessors, accessors without a buffer view, and files that require
//! `KHR_draco_mesh_compression`, `EXT_meshopt_compression` or `EXT_mesh_gpu_instancing` are
//! `Unsupported`.
//!
//! Bounds: accessor counts are checked against [`Limits`] (summed over every drawn copy)
//! and against the bytes their buffer view really has before anything is allocated; the
//! node walk is iterative and enters each node at most once, so deep hierarchies cannot
//! overflow the stack and cycles are reported, not followed.

use std::borrow::Cow;

use base64::engine::general_purpose::{GeneralPurpose, GeneralPurposeConfig};
use base64::engine::DecodePaddingMode;
use base64::Engine as _;
use gltf::json::accessor::{ComponentType, GenericComponentType, Type};
use gltf::json::mesh::{Mode, Semantic};
use gltf::json::validation::Checked;
use gltf::json::Root;

use super::{Limits, RawMesh};
use crate::error::{err, MeshError};
use crate::format::is_glb;

/// A column-major 4x4 matrix (`m[4 * column + row]`), as glTF stores `matrix`.
use transform::{apply, det3, local_matrix, mul, Mat4, IDENTITY};

mod transform;

type Buffer<'a> = Result<Cow<'a, [u8]>, MeshError>;

/// Extensions whose geometry we cannot read: when a file requires one, what we could read is
/// not the shape.
const UNSUPPORTED_REQUIRED: [&str; 3] =
    ["KHR_draco_mesh_compression", "EXT_meshopt_compression", "EXT_mesh_gpu_instancing"];

pub(crate) fn read(bytes: &[u8], limits: &Limits) -> Result<RawMesh, MeshError> {
    let (json, bin) = if bytes.starts_with(b"glTF") { split_glb(bytes)? } else { (bytes, None) };
    let json = json.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(json);
    let root: Root = gltf::json::deserialize::from_slice(json).map_err(|e| {
        // serde quotes the input in its messages: cut on a character boundary.
        let msg: String = e.to_string().chars().take(300).collect();
        err!(Syntax, "glTF: the JSON does not parse as glTF 2.0: {msg}")
    })?;
    if !root.asset.version.starts_with("2.") {
        return Err(err!(
            Unsupported,
            "glTF: asset version '{}' is not supported (only glTF 2.0)",
            crate::read::text::show(root.asset.version.as_bytes())
        ));
    }
    if let Some(ext) =
        root.extensions_required.iter().find(|e| UNSUPPORTED_REQUIRED.contains(&e.as_str()))
    {
        return Err(err!(
            Unsupported,
            "glTF: the file requires the extension {ext}, which is not supported"
        ));
    }
    let buffers = decoded_buffers(&root, bin)?;
    let instances = instances(&root)?;
    let mut out = Output::default();
    for (mesh, world) in instances {
        let m = root.meshes.get(mesh).ok_or_else(|| {
            err!(
                IndexOutOfRange,
                "glTF: a node references mesh {mesh} but the file has {}",
                root.meshes.len()
            )
        })?;
        for (p, prim) in m.primitives.iter().enumerate() {
            out.primitive(&root, &buffers, prim, mesh, p, &world, limits)?;
        }
    }
    out.finish()
}

/// The JSON chunk and the first `BIN` chunk of a GLB (unknown chunk types are skipped, as the
/// specification says).
fn split_glb(bytes: &[u8]) -> Result<(&[u8], Option<&[u8]>), MeshError> {
    if bytes.len() < 12 {
        return Err(err!(
            Truncated,
            "GLB: the file has {} bytes; the header alone has 12",
            bytes.len()
        ));
    }
    if !is_glb(bytes) {
        let v = u32_at(bytes, 4);
        return Err(err!(Unsupported, "GLB: container version {v} is not supported (only 2)"));
    }
    let declared = u32_at(bytes, 8) as usize;
    if declared < 20 {
        return Err(err!(Syntax, "GLB: the header declares a total length of {declared} bytes, less than a header and a chunk header"));
    }
    if declared > bytes.len() {
        return Err(err!(
            Truncated,
            "GLB: the header declares {declared} bytes but the file has {}",
            bytes.len()
        ));
    }
    let body = &bytes[..declared];
    let mut at = 12usize;
    let mut json = None;
    let mut bin = None;
    while at < body.len() {
        if body.len() - at < 8 {
            return Err(err!(Truncated, "GLB: the file ends inside a chunk header at byte {at}"));
        }
        let len = u32_at(body, at) as usize;
        let ty = &body[at + 4..at + 8];
        let start = at + 8;
        if len > body.len() - start {
            return Err(err!(
                Truncated,
                "GLB: a chunk at byte {at} declares {len} bytes but only {} follow",
                body.len() - start
            ));
        }
        let data = &body[start..start + len];
        match ty {
            b"JSON" if json.is_none() => json = Some(data),
            b"BIN\0" if json.is_some() && bin.is_none() => bin = Some(data),
            _ if json.is_none() => {
                return Err(err!(Syntax, "GLB: the first chunk is not the JSON chunk"));
            }
            _ => {}
        }
        at = start + len;
    }
    let json = json.ok_or_else(|| err!(Truncated, "GLB: the file has no JSON chunk"))?;
    Ok((json, bin))
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// Every buffer's bytes (cut to its `byteLength`), or the error using it will give: an
/// external file, a missing `BIN` chunk, data shorter than declared. Decoding is eager (at
/// most about 3/4 of the input); errors are lazy, so an unused external buffer (animation
/// data, say) does not stop the geometry from being read.
fn decoded_buffers<'a>(root: &Root, bin: Option<&'a [u8]>) -> Result<Vec<Buffer<'a>>, MeshError> {
    let engine = GeneralPurpose::new(
        &base64::alphabet::STANDARD,
        GeneralPurposeConfig::new().with_decode_padding_mode(DecodePaddingMode::Indifferent),
    );
    let mut out = Vec::with_capacity(root.buffers.len());
    for (i, b) in root.buffers.iter().enumerate() {
        let declared = b.byte_length.0;
        let data: Buffer<'a> = match b.uri.as_deref() {
            None if i == 0 && bin.is_some() => Ok(Cow::Borrowed(bin.unwrap_or_default())),
            None => Err(err!(Syntax, "glTF: buffer {i} has no uri and is not the GLB's BIN chunk")),
            Some(uri) if uri.starts_with("data:") => {
                let Some((meta, payload)) = uri["data:".len()..].split_once(',') else {
                    return Err(err!(Syntax, "glTF: buffer {i}'s data URI has no ','"));
                };
                if !meta.ends_with(";base64") {
                    Err(err!(
                        Unsupported,
                        "glTF: buffer {i}'s data URI is not base64 ('{}')",
                        crate::read::text::show(meta.as_bytes())
                    ))
                } else {
                    let decoded = engine.decode(payload.trim_end()).map_err(|e| {
                        err!(Syntax, "glTF: buffer {i}'s data URI is not valid base64: {e}")
                    })?;
                    Ok(Cow::Owned(decoded))
                }
            }
            Some(uri) => Err(err!(
                Unsupported,
                "glTF: buffer {i} refers to the external file '{}'; only embedded data is read \
                 (a .glb, or a .gltf with data: URIs)",
                crate::read::text::show(uri.as_bytes())
            )),
        };
        let data = data.and_then(|d| {
            if (d.len() as u64) < declared {
                Err(err!(
                    Truncated,
                    "glTF: buffer {i} declares {declared} bytes but its data has {}",
                    d.len()
                ))
            } else {
                Ok(match d {
                    Cow::Borrowed(s) => Cow::Borrowed(&s[..declared as usize]),
                    Cow::Owned(mut v) => {
                        v.truncate(declared as usize);
                        Cow::Owned(v)
                    }
                })
            }
        });
        out.push(data);
    }
    Ok(out)
}

/// The meshes the scene draws, each with its node's world matrix, in depth-first order.
fn instances(root: &Root) -> Result<Vec<(usize, Mat4)>, MeshError> {
    let n_nodes = root.nodes.len();
    let starts: Vec<usize> =
        match root.scene.map(|s| s.value()).or((!root.scenes.is_empty()).then_some(0)) {
            Some(s) => {
                let scene = root.scenes.get(s).ok_or_else(|| {
                    err!(
                        IndexOutOfRange,
                        "glTF: the default scene is {s} but the file has {} scenes",
                        root.scenes.len()
                    )
                })?;
                scene.nodes.iter().map(|n| n.value()).collect()
            }
            None if n_nodes == 0 => {
                // No scenes and no nodes: every mesh once, untransformed.
                return Ok((0..root.meshes.len()).map(|m| (m, IDENTITY)).collect());
            }
            None => {
                let mut is_child = vec![false; n_nodes];
                for c in root.nodes.iter().flat_map(|n| n.children.iter().flatten()) {
                    if let Some(slot) = is_child.get_mut(c.value()) {
                        *slot = true;
                    }
                }
                (0..n_nodes).filter(|&n| !is_child[n]).collect()
            }
        };
    let mut entered = vec![false; n_nodes];
    let mut out = Vec::new();
    let mut stack: Vec<(usize, Mat4)> = starts.into_iter().rev().map(|n| (n, IDENTITY)).collect();
    while let Some((n, parent)) = stack.pop() {
        let node = root.nodes.get(n).ok_or_else(|| {
            err!(
                IndexOutOfRange,
                "glTF: the scene references node {n} but the file has {n_nodes} nodes"
            )
        })?;
        if std::mem::replace(&mut entered[n], true) {
            return Err(err!(
                Syntax,
                "glTF: node {n} is reached twice from the scene (a cycle, or a node with two parents: glTF node hierarchies are trees)"
            ));
        }
        let world = mul(&parent, &local_matrix(node, n)?);
        if !world.iter().all(|x| x.is_finite()) {
            return Err(err!(NonFinite, "glTF: the world transform of node {n} is not finite"));
        }
        if let Some(m) = node.mesh {
            out.push((m.value(), world));
        }
        for c in node.children.iter().flatten().rev() {
            stack.push((c.value(), world));
        }
    }
    Ok(out)
}

/// An accessor resolved to bytes: element `k` starts at `data[k * stride]`.
struct Elements<'a> {
    data: &'a [u8],
    count: usize,
    stride: usize,
    component: ComponentType,
    normalized: bool,
}

impl Elements<'_> {
    /// Component `c` of element `k` (both in range), as glTF defines its value.
    fn get(&self, k: usize, c: usize) -> f64 {
        let size = self.component.size();
        let b = &self.data[k * self.stride + c * size..];
        let raw = match self.component {
            ComponentType::F32 => return f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            ComponentType::I8 => f64::from(b[0] as i8),
            ComponentType::U8 => f64::from(b[0]),
            ComponentType::I16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
            ComponentType::U16 => f64::from(u16::from_le_bytes([b[0], b[1]])),
            ComponentType::U32 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        };
        if !self.normalized {
            return raw;
        }
        match self.component {
            ComponentType::I8 => (raw / 127.0).max(-1.0),
            ComponentType::U8 => raw / 255.0,
            ComponentType::I16 => (raw / 32767.0).max(-1.0),
            ComponentType::U16 => raw / 65535.0,
            ComponentType::U32 => raw / f64::from(u32::MAX),
            ComponentType::F32 => raw,
        }
    }

    /// Element `k` of an index accessor.
    fn index(&self, k: usize) -> u32 {
        let b = &self.data[k * self.stride..];
        match self.component {
            ComponentType::U8 => u32::from(b[0]),
            ComponentType::U16 => u32::from(u16::from_le_bytes([b[0], b[1]])),
            _ => u32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        }
    }
}

/// What an accessor is used as, for messages: `(attribute, mesh, primitive)`, formatted
/// only when an error is made.
type Use<'s> = (&'s str, usize, usize);

struct What<'s>(Use<'s>);

impl std::fmt::Display for What<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (attribute, mesh, prim) = self.0;
        write!(f, "the {attribute} of mesh {mesh} primitive {prim}")
    }
}

/// Resolves accessor `a` (used as `what`) to its bytes, checking that every element lies
/// inside its buffer view and the view inside its buffer. `ty` is the only type accepted;
/// `index` selects the index rules (unsigned integer components, no stride).
fn elements<'a>(
    root: &Root,
    buffers: &'a [Buffer<'_>],
    a: usize,
    used_as: Use<'_>,
    ty: Type,
    index: bool,
) -> Result<Elements<'a>, MeshError> {
    let what = What(used_as);
    let acc = root.accessors.get(a).ok_or_else(|| {
        err!(
            IndexOutOfRange,
            "glTF: {what} is accessor {a} but the file has {}",
            root.accessors.len()
        )
    })?;
    if acc.sparse.is_some() {
        return Err(err!(
            Unsupported,
            "glTF: {what} (accessor {a}) is sparse; sparse accessors are not supported"
        ));
    }
    let Some(view_index) = acc.buffer_view else {
        return Err(err!(Unsupported, "glTF: {what} (accessor {a}) has no bufferView (all zeros)"));
    };
    let component = match acc.component_type {
        Checked::Valid(GenericComponentType(c)) => c,
        Checked::Invalid => {
            return Err(err!(Syntax, "glTF: accessor {a} has an invalid componentType"))
        }
    };
    match acc.type_ {
        Checked::Valid(t) if t == ty => {}
        _ => return Err(err!(Syntax, "glTF: {what} (accessor {a}) must be of type {ty:?}")),
    }
    if index && !matches!(component, ComponentType::U8 | ComponentType::U16 | ComponentType::U32) {
        return Err(err!(Syntax, "glTF: {what} (accessor {a}) must be unsigned integers"));
    }
    let v = view_index.value();
    let view = root.buffer_views.get(v).ok_or_else(|| {
        err!(
            IndexOutOfRange,
            "glTF: accessor {a} uses buffer view {v} but the file has {}",
            root.buffer_views.len()
        )
    })?;
    let b = view.buffer.value();
    let buffer = buffers
        .get(b)
        .ok_or_else(|| {
            err!(
                IndexOutOfRange,
                "glTF: buffer view {v} uses buffer {b} but the file has {}",
                buffers.len()
            )
        })?
        .as_ref()
        .map_err(Clone::clone)?;
    let view_start = view.byte_offset.map_or(0, |o| o.0);
    let view_len = view.byte_length.0;
    if u128::from(view_start) + u128::from(view_len) > buffer.len() as u128 {
        return Err(err!(
            Truncated,
            "glTF: buffer view {v} spans bytes {view_start}..{} but buffer {b} has {} bytes",
            u128::from(view_start) + u128::from(view_len),
            buffer.len()
        ));
    }
    let view_bytes = &buffer[view_start as usize..(view_start + view_len) as usize];
    let elem = ty.multiplicity() * component.size();
    let stride = match view.byte_stride {
        Some(s) if !index => s.0,
        _ => elem,
    };
    if stride < elem {
        return Err(err!(Syntax, "glTF: buffer view {v} has byteStride {stride}, less than the {elem}-byte elements of accessor {a}"));
    }
    let offset = acc.byte_offset.map_or(0, |o| o.0);
    let count = acc.count.0;
    let needed = if count == 0 {
        u128::from(offset)
    } else {
        u128::from(offset) + u128::from(count - 1) * stride as u128 + elem as u128
    };
    if needed > u128::from(view_len) {
        return Err(err!(
            Truncated,
            "glTF: {what} (accessor {a}) declares {count} elements needing {needed} bytes of buffer view {v}, which has {view_len}"
        ));
    }
    Ok(Elements {
        data: &view_bytes[offset as usize..],
        count: count as usize,
        stride,
        component,
        normalized: acc.normalized,
    })
}

/// What the primitives add up to.
#[derive(Default)]
struct Output {
    /// Vertices of triangle primitives, and their triangles.
    mesh: RawMesh,
    /// Vertices of `POINTS` primitives.
    points: Vec<[f64; 3]>,
    skipped_lines: usize,
    /// Primitives drawn so far (each node drawing a mesh draws all its primitives).
    draws: usize,
}

impl Output {
    #[allow(clippy::too_many_arguments)]
    fn primitive(
        &mut self,
        root: &Root,
        buffers: &[Buffer<'_>],
        prim: &gltf::json::mesh::Primitive,
        mesh: usize,
        p: usize,
        world: &Mat4,
        limits: &Limits,
    ) -> Result<(), MeshError> {
        let mode = match prim.mode {
            Checked::Valid(m) => m,
            Checked::Invalid => {
                return Err(err!(Syntax, "glTF: mesh {mesh} primitive {p} has an invalid mode"))
            }
        };
        if matches!(mode, Mode::Lines | Mode::LineLoop | Mode::LineStrip) {
            self.skipped_lines += 1;
            return Ok(());
        }
        self.draws += 1;
        if self.draws > limits.vertex_cap() {
            return Err(err!(
                LimitExceeded,
                "glTF: the scene draws more than {} primitives; the limit is {} (the vertex limit)",
                limits.vertex_cap(),
                limits.vertex_cap()
            ));
        }
        let Some(pos) = prim.attributes.get(&Checked::Valid(Semantic::Positions)) else {
            return Err(err!(Syntax, "glTF: mesh {mesh} primitive {p} has no POSITION attribute"));
        };
        let pos = pos.value();
        // Limits first, from the declared count alone.
        let declared = root.accessors.get(pos).map_or(0, |a| a.count.0);
        let target = if mode == Mode::Points { &self.points } else { &self.mesh.positions };
        let total = target.len() as u64 + declared;
        if total > limits.vertex_cap() as u64 {
            return Err(err!(
                LimitExceeded,
                "glTF: the scene draws at least {total} vertices (mesh {mesh} primitive {p} declares {declared}); the limit is {}",
                limits.vertex_cap()
            ));
        }
        let el = elements(root, buffers, pos, ("POSITION", mesh, p), Type::Vec3, false)?;
        let base = self.mesh.positions.len();
        let target = if mode == Mode::Points { &mut self.points } else { &mut self.mesh.positions };
        target.reserve(el.count);
        for k in 0..el.count {
            let q = apply(world, [el.get(k, 0), el.get(k, 1), el.get(k, 2)]);
            if !q.iter().all(|c| c.is_finite()) {
                return Err(err!(
                    NonFinite,
                    "glTF: vertex {k} of mesh {mesh} primitive {p} has a non-finite position ({} {} {})",
                    q[0],
                    q[1],
                    q[2]
                ));
            }
            target.push(q);
        }
        if mode == Mode::Points {
            return Ok(());
        }
        let nv = el.count;
        let indices = match prim.indices {
            Some(i) => {
                Some(elements(root, buffers, i.value(), ("indices", mesh, p), Type::Scalar, true)?)
            }
            None => None,
        };
        let n = indices.as_ref().map_or(nv, |e| e.count);
        let n_tri = match mode {
            Mode::Triangles => n / 3,
            _ => n.saturating_sub(2),
        };
        if self.mesh.faces.len() as u64 + n_tri as u64 > limits.max_faces as u64 {
            return Err(err!(
                LimitExceeded,
                "glTF: the scene draws more than {} triangles (mesh {mesh} primitive {p} adds {n_tri}); the limit is {}",
                limits.max_faces,
                limits.max_faces
            ));
        }
        let corner = |k: usize| -> Result<u32, MeshError> {
            let i = indices.as_ref().map_or(k as u32, |e| e.index(k));
            if i as usize >= nv {
                return Err(err!(
                    IndexOutOfRange,
                    "glTF: index {k} of mesh {mesh} primitive {p} is {i} but the primitive has {nv} vertices"
                ));
            }
            Ok(base as u32 + i)
        };
        let flip = det3(world) < 0.0;
        self.mesh.faces.reserve(n_tri);
        for t in 0..n_tri {
            let [a, b, c] = match mode {
                Mode::Triangles => [3 * t, 3 * t + 1, 3 * t + 2],
                Mode::TriangleStrip if t % 2 == 0 => [t, t + 1, t + 2],
                Mode::TriangleStrip => [t + 1, t, t + 2],
                _ => [0, t + 1, t + 2],
            };
            let (a, b, c) = (corner(a)?, corner(b)?, corner(c)?);
            self.mesh.faces.push(if flip { [a, c, b] } else { [a, b, c] });
        }
        Ok(())
    }

    fn finish(self) -> Result<RawMesh, MeshError> {
        if !self.mesh.faces.is_empty() {
            return Ok(self.mesh);
        }
        if !self.points.is_empty() {
            return Ok(RawMesh { positions: self.points, ..Default::default() });
        }
        Err(err!(
            Empty,
            "glTF: the scene draws no triangles and no points{}",
            if self.skipped_lines > 0 {
                format!(" ({} line primitives skipped)", self.skipped_lines)
            } else {
                String::new()
            }
        ))
    }
}
