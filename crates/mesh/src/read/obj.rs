//! OBJ reader: `v x y z [w | r g b]` and `f` with `v`, `v/vt`, `v//vn` or `v/vt/vn` corners,
//! negative (relative) indices, polygons; every other statement (`vt`, `vn`, `o`, `g`, `s`,
//! `usemtl`, `l`, ...) is ignored, so several objects or groups in one file become one mesh.
//! A statement continues on the next line when its line ends in `\` (the format's line
//! continuation, which long `f` statements of some exporters use); errors name its first line.

use std::borrow::Cow;

use super::text::{
    check_finite, incomplete_kind, last_line, lines, parse_f64, parse_i64, show, strip_comment,
    tokens,
};
use super::{Limits, RawMesh};
use crate::error::{MeshError, MeshErrorKind};

pub(crate) fn read(bytes: &[u8], limits: &Limits) -> Result<RawMesh, MeshError> {
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let mut raw = RawMesh::default();
    // Positive indices may refer to vertices defined later in the file, so they are checked at
    // the end; (face number, line, 0-based index) of the largest one seen.
    let mut max_ref: Option<(usize, usize, u64)> = None;
    let mut corners: Vec<u32> = Vec::new();
    let mut n_faces = 0usize;
    let last = last_line(bytes);
    for (n, line) in statements(bytes) {
        let mut t = tokens(&line);
        match t.next() {
            Some(b"v") => {
                if raw.positions.len() >= limits.vertex_cap() {
                    return Err(MeshError::at_line(
                        MeshErrorKind::LimitExceeded,
                        n,
                        format!(
                            "the file has more than {} vertices; the limit is {}",
                            limits.vertex_cap(),
                            limits.vertex_cap()
                        ),
                    ));
                }
                let mut p = [0.0; 3];
                for (d, c) in p.iter_mut().enumerate() {
                    let tok = t.next().ok_or_else(|| {
                        MeshError::at_line(
                            incomplete_kind(bytes, n, last),
                            n,
                            format!("vertex has {d} coordinates; 3 expected"),
                        )
                    })?;
                    *c = parse_f64(tok, n, "a vertex coordinate")?;
                }
                check_finite(&p, raw.positions.len(), n)?;
                raw.positions.push(p);
            }
            Some(b"f") => {
                let nv = raw.positions.len();
                corners.clear();
                for tok in t {
                    let vtok = tok.split(|&c| c == b'/').next().unwrap_or_default();
                    let i = parse_i64(vtok, n, "a face's vertex index")?;
                    let idx = if i > 0 {
                        let idx = (i - 1) as u64;
                        if max_ref.is_none_or(|(_, _, m)| idx > m) {
                            max_ref = Some((n_faces, n, idx));
                        }
                        idx
                    } else if i < 0 && i.unsigned_abs() <= nv as u64 {
                        nv as u64 - i.unsigned_abs()
                    } else {
                        let why = if i == 0 { " (OBJ indices start at 1)" } else { "" };
                        return Err(MeshError::at_line(
                            MeshErrorKind::IndexOutOfRange,
                            n,
                            format!(
                                "face {n_faces} references vertex {i} but {nv} vertices are defined before it{why}"
                            ),
                        ));
                    };
                    if idx >= limits.vertex_cap() as u64 {
                        return Err(MeshError::at_line(
                            MeshErrorKind::IndexOutOfRange,
                            n,
                            format!(
                                "face {n_faces} references vertex {i}, beyond the vertex limit {}",
                                limits.vertex_cap()
                            ),
                        ));
                    }
                    corners.push(idx as u32);
                }
                if corners.len() < 3 {
                    return Err(MeshError::at_line(
                        incomplete_kind(bytes, n, last),
                        n,
                        format!(
                            "face {n_faces} has {} vertices; at least 3 are needed",
                            corners.len()
                        ),
                    ));
                }
                raw.push_polygon(&corners, limits).map_err(|e| e.or_line(n))?;
                n_faces += 1;
            }
            Some(tok) if tok.iter().any(|c| !c.is_ascii_graphic()) => {
                return Err(MeshError::at_line(
                    MeshErrorKind::Syntax,
                    n,
                    format!("'{}' is not an OBJ statement", show(tok)),
                ));
            }
            _ => {}
        }
    }
    if let Some((f, n, idx)) = max_ref {
        let nv = raw.positions.len();
        if idx >= nv as u64 {
            return Err(MeshError::at_line(
                MeshErrorKind::IndexOutOfRange,
                n,
                format!(
                    "face {f} references vertex {} but the file defines {nv} vertices",
                    idx + 1
                ),
            ));
        }
    }
    Ok(raw)
}

/// The statements of an OBJ file with the number of the line each starts on, comments
/// removed: a line whose content (before any `#`) ends in `\` is joined, with a space, to
/// the next one. Borrowed from `bytes` unless a continuation joined lines.
fn statements(bytes: &[u8]) -> impl Iterator<Item = (usize, Cow<'_, [u8]>)> {
    let mut physical = lines(bytes);
    std::iter::from_fn(move || {
        let (n, first) = physical.next()?;
        let mut statement = Cow::Borrowed(strip_comment(first));
        loop {
            let end = statement.trim_ascii_end().len();
            if !statement[..end].ends_with(b"\\") {
                break;
            }
            // Appended in place (copied once, when the first continuation is found), so a
            // statement continued over many lines costs linear time.
            let joined = statement.to_mut();
            joined.truncate(end - 1);
            let Some((_, next)) = physical.next() else { break };
            joined.push(b' ');
            joined.extend_from_slice(strip_comment(next));
        }
        Some((n, statement))
    })
}
