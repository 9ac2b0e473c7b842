//! Writers: OFF (and the frozen canonical OFF of stored shapes and point clouds), PLY
//! (binary, with per-vertex scalars and colours), OBJ and binary STL. OFF, PLY and OBJ keep
//! every `f64` exactly (shortest round-trip decimal or raw doubles); STL stores `f32`.

use std::fmt::Write as _;

use crate::points::PointCloud;
use crate::trimesh::{cross, TriMesh};

/// Appends `x` as the shortest decimal that parses back to the same `f64` (like `%.17g`, but
/// without superfluous digits).
fn push_f64(out: &mut String, x: f64) {
    let a = x.abs();
    if a == 0.0 || (1e-5..1e16).contains(&a) {
        let _ = write!(out, "{x}");
    } else {
        let _ = write!(out, "{x:e}");
    }
}

/// ASCII OFF: `OFF`, `#V #F 0`, one vertex per line, `3 a b c` per face. Coordinates are
/// written so they read back bit for bit (as the shortest round-trip decimal, in exponent
/// notation below 1e-5 and from 1e16 in magnitude, which keeps such files short). For the
/// bytes that identify a stored shape use [`write_canonical_off`], whose format is frozen.
pub fn write_off(mesh: &TriMesh) -> Vec<u8> {
    off_text(mesh.positions(), mesh.faces(), push_f64)
}

/// Writes the canonical form of a cleaned mesh: OFF text, coordinates printed with Rust's
/// shortest round-trip formatting. Equal geometry gives equal bytes, whatever the upload
/// format, so the blake3 of these bytes identifies the shape.
///
/// The format is frozen (stored shapes are addressed by its hash): `OFF\n`, then
/// `#V #F 0\n`, then per vertex `x y z\n` with each coordinate as Rust's `Display` for `f64`
/// (shortest decimal that reads back to the same bits, never in exponent notation: `0`,
/// `-0`, `0.5`, `1e-7` as `0.0000001`), then per face `3 a b c\n`. These are byte for byte
/// the bytes `tdsearch_server::canonical_off` has written since the first release.
pub fn write_canonical_off(mesh: &TriMesh) -> Vec<u8> {
    off_text(mesh.positions(), mesh.faces(), push_display)
}

/// The canonical form of a point cloud, frozen like [`write_canonical_off`]'s: the same OFF
/// text with no faces, `OFF\n#P 0 0\n` then `x y z\n` per point in the cloud's order (the
/// file's order of first appearance). [`read_geometry`](crate::read_geometry) reads it back
/// as the same point cloud, and no mesh has these bytes (a mesh has at least one face), so
/// the hashes of meshes and point clouds never collide.
pub fn write_canonical_points_off(points: &PointCloud) -> Vec<u8> {
    off_text(points.positions(), &[], push_display)
}

/// `Display` for `f64`: the canonical coordinate format (see [`write_canonical_off`]).
fn push_display(out: &mut String, x: f64) {
    let _ = write!(out, "{x}");
}

/// The OFF text every OFF writer produces, with `coord` formatting each coordinate.
fn off_text(positions: &[[f64; 3]], faces: &[[u32; 3]], coord: fn(&mut String, f64)) -> Vec<u8> {
    let mut s = String::with_capacity(32 + positions.len() * 48 + faces.len() * 24);
    let _ = writeln!(s, "OFF\n{} {} 0", positions.len(), faces.len());
    for p in positions {
        coord(&mut s, p[0]);
        s.push(' ');
        coord(&mut s, p[1]);
        s.push(' ');
        coord(&mut s, p[2]);
        s.push('\n');
    }
    for f in faces {
        let _ = writeln!(s, "3 {} {} {}", f[0], f[1], f[2]);
    }
    s.into_bytes()
}

/// Wavefront OBJ: `v x y z` and `f a b c` (1-based), exact coordinates.
pub fn write_obj(mesh: &TriMesh) -> Vec<u8> {
    let mut s = String::with_capacity(40 * mesh.n_vertices() + 20 * mesh.n_faces() + 32);
    s.push_str("# written by tdsearch-mesh\n");
    for p in mesh.positions() {
        s.push_str("v ");
        push_f64(&mut s, p[0]);
        s.push(' ');
        push_f64(&mut s, p[1]);
        s.push(' ');
        push_f64(&mut s, p[2]);
        s.push('\n');
    }
    for f in mesh.faces() {
        let _ = writeln!(s, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    s.into_bytes()
}

/// Binary PLY, little endian: vertices as `double x y z`, then one `double` property per
/// entry of `scalars` (name, one value per vertex), then `uchar red green blue` if `colors`
/// is given; faces as `list uchar int vertex_indices`. MeshLab, CloudCompare and Blender read
/// the scalars and colours (e.g. to show a per-vertex field such as `AVG_t`).
///
/// # Panics
/// If a scalar array or `colors` does not have one entry per vertex, or a scalar name is
/// empty, contains whitespace, or is `x`, `y`, `z`, `red`, `green` or `blue` (caller errors,
/// not input errors).
pub fn write_ply(
    mesh: &TriMesh,
    scalars: &[(&str, &[f64])],
    colors: Option<&[[u8; 3]]>,
) -> Vec<u8> {
    let nv = mesh.n_vertices();
    for (name, values) in scalars {
        assert_eq!(values.len(), nv, "write_ply: scalar '{name}' needs one value per vertex");
        assert!(
            !name.is_empty()
                && !name.chars().any(char::is_whitespace)
                && !["x", "y", "z", "red", "green", "blue"].contains(name),
            "write_ply: invalid property name '{name}'"
        );
    }
    if let Some(c) = colors {
        assert_eq!(c.len(), nv, "write_ply: colors needs one entry per vertex");
    }
    let mut h = String::new();
    let _ = write!(
        h,
        "ply\nformat binary_little_endian 1.0\ncomment written by tdsearch-mesh\nelement vertex {nv}\n\
         property double x\nproperty double y\nproperty double z\n"
    );
    for (name, _) in scalars {
        let _ = writeln!(h, "property double {name}");
    }
    if colors.is_some() {
        h.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    let _ = write!(
        h,
        "element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        mesh.n_faces()
    );
    let vsize = 24 + 8 * scalars.len() + if colors.is_some() { 3 } else { 0 };
    let mut out = Vec::with_capacity(h.len() + nv * vsize + 13 * mesh.n_faces());
    out.extend_from_slice(h.as_bytes());
    for (v, p) in mesh.positions().iter().enumerate() {
        for c in p {
            out.extend_from_slice(&c.to_le_bytes());
        }
        for (_, values) in scalars {
            out.extend_from_slice(&values[v].to_le_bytes());
        }
        if let Some(c) = colors {
            out.extend_from_slice(&c[v]);
        }
    }
    for f in mesh.faces() {
        out.push(3);
        for &i in f {
            // Indices are below the vertex count, which PLY `int` covers up to 2^31 - 1.
            out.extend_from_slice(&(i as i32).to_le_bytes());
        }
    }
    out
}

/// Binary STL: an 80-byte header, the triangle count, and per triangle its unit normal and
/// corners as `f32` (so coordinates are rounded to single precision) and a zero attribute.
pub fn write_stl(mesh: &TriMesh) -> Vec<u8> {
    let mut out = Vec::with_capacity(84 + 50 * mesh.n_faces());
    let mut header = [b' '; 80];
    header[..24].copy_from_slice(b"binary STL, tdsearch-mes");
    out.extend_from_slice(&header);
    out.extend_from_slice(&(mesh.n_faces() as u32).to_le_bytes());
    let p = mesh.positions();
    for f in mesh.faces() {
        let [a, b, c] = f.map(|i| p[i as usize]);
        let n =
            cross([b[0] - a[0], b[1] - a[1], b[2] - a[2]], [c[0] - a[0], c[1] - a[1], c[2] - a[2]]);
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        let n = if len > 0.0 { n.map(|x| x / len) } else { [0.0; 3] };
        for x in n.iter().chain(&a).chain(&b).chain(&c) {
            out.extend_from_slice(&(*x as f32).to_le_bytes());
        }
        out.extend_from_slice(&[0, 0]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small mesh exercising every coordinate form: zero, negative zero, integers,
    /// fractions, tiny and huge magnitudes, and the shortest round-trip of a third.
    fn awkward() -> TriMesh {
        let p = vec![
            [0.0, -0.0, 1.0],
            [0.5, -2.25, 1e-7],
            [1.0 / 3.0, 1e21, -123456.789],
            [f64::MIN_POSITIVE, 7.0, 1e16],
        ];
        TriMesh::from_raw(p, vec![[0, 1, 2], [0, 2, 3]]).unwrap()
    }

    /// The canonical bytes are frozen: stored shapes are addressed by their blake3. This
    /// pins them exactly (the lead's `canonical_off` in crates/server must give these too).
    #[test]
    fn canonical_off_bytes_are_pinned() {
        let tiny = format!("0.{}22250738585072014", "0".repeat(307));
        let want = format!(
            "OFF\n4 2 0\n0 -0 1\n0.5 -2.25 0.0000001\n\
             0.3333333333333333 1000000000000000000000 -123456.789\n\
             {tiny} 7 10000000000000000\n3 0 1 2\n3 0 2 3\n"
        );
        assert_eq!(String::from_utf8(write_canonical_off(&awkward())).unwrap(), want);
    }

    /// The same mesh through `write_off`: identical structure, exponents for the extremes.
    #[test]
    fn write_off_differs_only_in_extreme_coordinates() {
        let want = "OFF\n4 2 0\n0 -0 1\n0.5 -2.25 1e-7\n0.3333333333333333 1e21 -123456.789\n\
            2.2250738585072014e-308 7 1e16\n3 0 1 2\n3 0 2 3\n";
        assert_eq!(String::from_utf8(write_off(&awkward())).unwrap(), want);
        let plain = TriMesh::from_raw(
            vec![[0.0, 0.0, 0.0], [1.5, 0.0, 0.0], [0.0, -1.0, 0.25]],
            vec![[0, 1, 2]],
        )
        .unwrap();
        assert_eq!(write_off(&plain), write_canonical_off(&plain));
    }

    #[test]
    fn canonical_points_off_bytes_are_pinned() {
        let mut p: Vec<[f64; 3]> = (0..32).map(|i| [f64::from(i), 0.5, -0.0]).collect();
        p[1] = [1e-7, 1e21, 2.5];
        let (cloud, _) = PointCloud::new(p).unwrap();
        let text = String::from_utf8(write_canonical_points_off(&cloud)).unwrap();
        let mut want =
            String::from("OFF\n32 0 0\n0 0.5 -0\n0.0000001 1000000000000000000000 2.5\n");
        for i in 2..32 {
            want.push_str(&format!("{i} 0.5 -0\n"));
        }
        assert_eq!(text, want);
    }
}
