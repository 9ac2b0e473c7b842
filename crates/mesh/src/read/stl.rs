//! STL reader, binary and ASCII. STL is a triangle soup: corners with exactly equal
//! coordinates (`-0.0 == 0.0`) are welded into one vertex, numbered in order of first use.

use std::collections::HashMap;

use super::text::{check_finite, incomplete_kind, last_line, lines, parse_f64, show, tokens};
use super::{capped_capacity, Limits, RawMesh};
use crate::error::{err, MeshError, MeshErrorKind};
use crate::format::binary_stl_size_matches;

pub(crate) fn read(bytes: &[u8], limits: &Limits) -> Result<RawMesh, MeshError> {
    let looks_ascii = {
        let start = bytes.iter().position(|c| !c.is_ascii_whitespace()).unwrap_or(bytes.len());
        bytes[start..].starts_with(b"solid")
    };
    if looks_ascii && !binary_stl_size_matches(bytes) {
        read_ascii(bytes, limits)
    } else {
        read_binary(bytes, limits)
    }
}

/// Welds corners by exact coordinate equality.
struct Welder {
    raw: RawMesh,
    index: HashMap<[u64; 3], u32>,
    corners: usize,
}

impl Welder {
    fn new(capacity: usize) -> Self {
        Welder {
            raw: RawMesh { faces: Vec::with_capacity(capacity), ..Default::default() },
            index: HashMap::with_capacity(capacity / 2),
            corners: 0,
        }
    }

    fn vertex(&mut self, p: [f64; 3], limits: &Limits) -> Result<u32, MeshError> {
        self.corners += 1;
        let key = super::weld_key(p);
        if let Some(&i) = self.index.get(&key) {
            return Ok(i);
        }
        let i = self.raw.positions.len();
        if i >= limits.vertex_cap() {
            return Err(err!(
                LimitExceeded,
                "the mesh has more than {} distinct vertices; the limit is {}",
                limits.vertex_cap(),
                limits.vertex_cap()
            ));
        }
        self.raw.positions.push(p);
        self.index.insert(key, i as u32);
        Ok(i as u32)
    }

    fn finish(mut self) -> RawMesh {
        self.raw.welded_vertices = self.corners - self.raw.positions.len();
        self.raw
    }
}

fn read_binary(bytes: &[u8], limits: &Limits) -> Result<RawMesh, MeshError> {
    if bytes.len() < 84 {
        return Err(err!(
            Truncated,
            "a binary STL needs an 84-byte header; the file has {} bytes",
            bytes.len()
        ));
    }
    let count = u64::from(u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]));
    limits.check_faces(count)?;
    let expected = 84 + 50 * count;
    let len = bytes.len() as u64;
    if len < expected {
        return Err(err!(
            Truncated,
            "the binary STL declares {count} triangles ({expected} bytes) but the file has {len} bytes"
        ));
    }
    if len > expected {
        return Err(err!(
            Syntax,
            "the binary STL declares {count} triangles ({expected} bytes) but the file has {len} bytes"
        ));
    }
    let mut w = Welder::new(capped_capacity(count, bytes.len(), 50));
    for (t, rec) in bytes[84..].chunks_exact(50).enumerate() {
        let mut tri = [0u32; 3];
        for (c, slot) in tri.iter_mut().enumerate() {
            let at = 12 + 12 * c;
            let f = |k: usize| {
                let o = at + 4 * k;
                f64::from(f32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]]))
            };
            let p = [f(0), f(1), f(2)];
            if !p.iter().all(|x| x.is_finite()) {
                return Err(err!(
                    NonFinite,
                    "triangle {t} corner {c} has a non-finite coordinate ({} {} {})",
                    p[0],
                    p[1],
                    p[2]
                ));
            }
            *slot = w.vertex(p, limits)?;
        }
        w.raw.push_polygon(&tri, limits)?;
    }
    Ok(w.finish())
}

fn read_ascii(bytes: &[u8], limits: &Limits) -> Result<RawMesh, MeshError> {
    let mut w = Welder::new(0);
    let mut in_solid = false;
    let mut in_facet = false;
    let mut loop_corners: Option<Vec<u32>> = None;
    let mut n_facets = 0usize;
    let mut last = 0;
    let final_line = last_line(bytes);
    let syntax = |n: usize, msg: String| MeshError::at_line(MeshErrorKind::Syntax, n, msg);
    for (n, line) in lines(bytes) {
        last = n;
        let mut t = tokens(line);
        let Some(kw) = t.next() else { continue };
        match kw {
            b"solid" if !in_solid => in_solid = true,
            b"endsolid" if in_solid && !in_facet => in_solid = false,
            b"facet" if in_solid && !in_facet => in_facet = true,
            b"outer" if in_facet && loop_corners.is_none() => {
                loop_corners = Some(Vec::with_capacity(3))
            }
            b"vertex" => {
                let Some(corners) = loop_corners.as_mut() else {
                    return Err(syntax(n, "'vertex' outside an 'outer loop'".into()));
                };
                let mut p = [0.0; 3];
                for (d, c) in p.iter_mut().enumerate() {
                    let tok = t.next().ok_or_else(|| {
                        MeshError::at_line(
                            incomplete_kind(bytes, n, final_line),
                            n,
                            format!("vertex has {d} coordinates; 3 expected"),
                        )
                    })?;
                    *c = parse_f64(tok, n, "a vertex coordinate")?;
                }
                check_finite(&p, w.raw.positions.len(), n)?;
                let i = w.vertex(p, limits).map_err(|e| e.or_line(n))?;
                corners.push(i);
            }
            b"endloop" if loop_corners.is_some() => {
                let corners = loop_corners.take().unwrap_or_default();
                if corners.len() < 3 {
                    return Err(syntax(
                        n,
                        format!(
                            "facet {n_facets} has {} vertices; at least 3 are needed",
                            corners.len()
                        ),
                    ));
                }
                w.raw.push_polygon(&corners, limits).map_err(|e| e.or_line(n))?;
            }
            b"endfacet" if in_facet && loop_corners.is_none() => {
                in_facet = false;
                n_facets += 1;
            }
            other => {
                return Err(syntax(n, format!("unexpected '{}' in an ASCII STL", show(other))));
            }
        }
    }
    if in_facet || loop_corners.is_some() {
        return Err(MeshError::at_line(
            MeshErrorKind::Truncated,
            last,
            "the file ends inside a facet",
        ));
    }
    Ok(w.finish())
}
