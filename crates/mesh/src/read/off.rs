//! OFF reader: `[ST][C][N][n]OFF` headers, `#` comments, counts on the keyword line (also
//! glued to the keyword, `OFF3514 3546 0`, as ModelNet writes) or the next, one vertex per line (extra values such as normals, colours or texture coordinates
//! ignored), polygon faces with optional colours after the indices.

use super::text::{
    check_finite, incomplete_kind, last_line, lines, parse_count, parse_f64, parse_i64, show,
    strip_comment, tokens,
};
use super::{capped_capacity, Limits, RawMesh};
use crate::error::{err, MeshError, MeshErrorKind};
use crate::format::split_off_keyword;

pub(crate) fn read(bytes: &[u8], limits: &Limits) -> Result<RawMesh, MeshError> {
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let last = last_line(bytes);
    // Content lines: comments stripped, blank lines skipped.
    let mut content = lines(bytes)
        .map(|(n, l)| (n, strip_comment(l)))
        .filter(|(_, l)| tokens(l).next().is_some());
    let truncated = |what: &str| {
        MeshError::new(MeshErrorKind::Truncated, format!("the file ends before {what}"))
    };

    // Header: the keyword, then (for nOFF) the dimension, then #vertices #faces [#edges].
    let (kw_line, first) = content.next().ok_or_else(|| err!(Empty, "the file has no content"))?;
    let mut head: Vec<&[u8]> = tokens(first).collect();
    let mut has_dim = false;
    if let Some((keyword, glued)) = split_off_keyword(head[0]) {
        let prefix = &keyword[..keyword.len() - 3];
        if prefix.contains(&b'4') {
            return Err(MeshError::at_line(
                MeshErrorKind::Unsupported,
                kw_line,
                "4-dimensional OFF (4OFF) is not supported",
            ));
        }
        has_dim = prefix.contains(&b'n');
        if glued.is_empty() {
            head.remove(0);
        } else {
            head[0] = glued;
        }
        if head.first().is_some_and(|t| t.eq_ignore_ascii_case(b"BINARY")) {
            return Err(MeshError::at_line(
                MeshErrorKind::Unsupported,
                kw_line,
                "binary OFF is not supported",
            ));
        }
    } else if parse_count(head[0], kw_line, "").is_err() {
        return Err(MeshError::at_line(
            MeshErrorKind::Syntax,
            kw_line,
            format!("expected the OFF header keyword, found '{}'", show(head[0])),
        ));
    }
    let needed = if has_dim { 3 } else { 2 };
    let mut count_line = kw_line;
    while head.len() < needed {
        let (n, l) = content.next().ok_or_else(|| truncated("the vertex and face counts"))?;
        count_line = n;
        head.extend(tokens(l));
    }
    let mut it = head.into_iter();
    if has_dim {
        let dim = parse_count(it.next().unwrap_or_default(), count_line, "the dimension")?;
        if dim != 3 {
            return Err(MeshError::at_line(
                MeshErrorKind::Unsupported,
                count_line,
                format!("only 3-dimensional vertices are supported (nOFF declares {dim})"),
            ));
        }
    }
    let nv = parse_count(it.next().unwrap_or_default(), count_line, "the vertex count")?;
    let nf = parse_count(it.next().unwrap_or_default(), count_line, "the face count")?;
    limits.check_vertices(nv).map_err(|e| e.or_line(count_line))?;
    limits.check_faces(nf).map_err(|e| e.or_line(count_line))?;
    let (nv, nf) = (nv as usize, nf as usize);

    // "x y z\n" takes at least 6 bytes, "3 a b c\n" at least 8.
    let mut raw = RawMesh {
        positions: Vec::with_capacity(capped_capacity(nv as u64, bytes.len(), 6)),
        faces: Vec::with_capacity(capped_capacity(nf as u64, bytes.len(), 8)),
        ..Default::default()
    };
    for v in 0..nv {
        let (n, l) = content.next().ok_or_else(|| truncated(&format!("vertex {v} of {nv}")))?;
        let mut t = tokens(l);
        let mut p = [0.0; 3];
        for (d, c) in p.iter_mut().enumerate() {
            let tok = t.next().ok_or_else(|| {
                let kind = incomplete_kind(bytes, n, last);
                MeshError::at_line(kind, n, format!("vertex {v} has {d} coordinates; 3 expected"))
            })?;
            *c = parse_f64(tok, n, "a vertex coordinate")?;
        }
        check_finite(&p, v, n)?;
        raw.positions.push(p);
    }
    let mut corners: Vec<u32> = Vec::new();
    for f in 0..nf {
        let (n, l) = content.next().ok_or_else(|| truncated(&format!("face {f} of {nf}")))?;
        let mut t = tokens(l);
        let k = parse_i64(t.next().unwrap_or_default(), n, "the face's vertex count")?;
        if k < 3 {
            return Err(MeshError::at_line(
                MeshErrorKind::Syntax,
                n,
                format!("face {f} has {k} vertices; at least 3 are needed"),
            ));
        }
        corners.clear();
        for c in 0..k {
            let Some(tok) = t.next() else {
                let kind = incomplete_kind(bytes, n, last);
                return Err(MeshError::at_line(
                    kind,
                    n,
                    format!("face {f} declares {k} vertices but lists {c}"),
                ));
            };
            let i = parse_i64(tok, n, "a vertex index")?;
            if i < 0 || i as u64 >= nv as u64 {
                return Err(MeshError::at_line(
                    MeshErrorKind::IndexOutOfRange,
                    n,
                    format!("face {f} references vertex {i} but the mesh has {nv} vertices"),
                ));
            }
            corners.push(i as u32);
        }
        raw.push_polygon(&corners, limits).map_err(|e| e.or_line(n))?;
    }
    Ok(raw)
}
