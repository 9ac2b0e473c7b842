//! The variants of the text and binary formats people have (issue #11): ModelNet's glued OFF
//! headers, PLY `vertex_index` and every list type, OBJ corner forms, negative indices and
//! several objects, binary STL headers that say `solid`; and point clouds (vertices without
//! faces) in every format that can hold one.

use tdsearch_mesh::{
    primitives, read_geometry, read_mesh, write_canonical_off, write_canonical_points_off, Format,
    Geometry, Limits, MeshErrorKind, PointCloud, TriMesh,
};

fn mesh(bytes: &[u8], hint: Option<Format>) -> TriMesh {
    read_mesh(bytes, hint, &Limits::default()).unwrap_or_else(|e| panic!("{e}")).mesh
}

fn quad() -> TriMesh {
    TriMesh::from_raw(
        vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
        vec![[0, 1, 2], [0, 2, 3]],
    )
    .unwrap()
}

const QUAD_BODY: &str = "0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";

#[test]
fn off_counts_on_the_keyword_line_glued_or_not() {
    for head in
        ["OFF\n4 1 0\n", "OFF 4 1 0\n", "OFF4 1 0\n", "OFF4 1\n", "COFF4 1 0\n", "OFF\n4\n1 0\n"]
    {
        let text = format!("{head}{QUAD_BODY}");
        assert_eq!(Format::detect(text.as_bytes()), Some(Format::Off), "{head:?}");
        assert_eq!(mesh(text.as_bytes(), None), quad(), "{head:?}");
    }
    // nOFF with the dimension glued.
    assert_eq!(mesh(format!("nOFF3 4 1 0\n{QUAD_BODY}").as_bytes(), None), quad());
    // ModelNet's form at scale: the counts of a real file's size, glued.
    let s = primitives::geodesic_sphere(8);
    let text = String::from_utf8(write_canonical_off(&s)).unwrap();
    let glued = text.replacen("OFF\n", "OFF", 1);
    assert!(glued.starts_with(&format!("OFF{} {} 0\n", s.n_vertices(), s.n_faces())));
    assert_eq!(mesh(glued.as_bytes(), None), s);
}

#[test]
fn off_glued_headers_with_absurd_counts_are_refused_before_allocating() {
    for (head, want) in [
        ("OFF2147483648 1 0", MeshErrorKind::LimitExceeded),
        ("OFF4 99999999999 0", MeshErrorKind::LimitExceeded),
        ("OFF18446744073709551616 1 0", MeshErrorKind::Syntax),
        ("OFF4 1000000 0", MeshErrorKind::Truncated),
        ("OFF4x 1 0", MeshErrorKind::Syntax),
    ] {
        let text = format!("{head}\n{QUAD_BODY}");
        let e = read_mesh(text.as_bytes(), Some(Format::Off), &Limits::default()).unwrap_err();
        assert_eq!(e.kind(), want, "{head}: {e}");
    }
}

fn ply_ascii(count: &str, index: &str, name: &str) -> Vec<u8> {
    format!(
        "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n\
         element face 1\nproperty list {count} {index} {name}\nend_header\n{QUAD_BODY}"
    )
    .into_bytes()
}

fn ply_binary(count: &str, index: &str, name: &str, big_endian: bool) -> Vec<u8> {
    let enc = if big_endian { "binary_big_endian" } else { "binary_little_endian" };
    let mut out = format!(
        "ply\nformat {enc} 1.0\nelement vertex 4\nproperty double x\nproperty double y\nproperty double z\n\
         element face 1\nproperty list {count} {index} {name}\nend_header\n"
    )
    .into_bytes();
    let num = |v: u64, ty: &str| -> Vec<u8> {
        let le: Vec<u8> = match ty {
            "char" | "uchar" | "int8" | "uint8" => vec![v as u8],
            "short" | "ushort" | "int16" | "uint16" => (v as u16).to_le_bytes().to_vec(),
            _ => (v as u32).to_le_bytes().to_vec(),
        };
        if big_endian {
            le.into_iter().rev().collect()
        } else {
            le
        }
    };
    for p in quad().positions() {
        for c in p {
            out.extend(if big_endian { c.to_be_bytes() } else { c.to_le_bytes() });
        }
    }
    out.extend(num(4, count));
    for i in 0..4 {
        out.extend(num(i, index));
    }
    out
}

#[test]
fn ply_vertex_index_or_vertex_indices_with_any_list_types() {
    let ints = [
        "char", "uchar", "short", "ushort", "int", "uint", "int8", "uint8", "int16", "uint16",
        "int32", "uint32",
    ];
    let mut n = 0;
    for name in ["vertex_indices", "vertex_index"] {
        for count in ints {
            for index in ints {
                let ascii = ply_ascii(count, index, name);
                assert_eq!(mesh(&ascii, None), quad(), "ascii {count} {index} {name}");
                for be in [false, true] {
                    let bin = ply_binary(count, index, name, be);
                    assert_eq!(mesh(&bin, None), quad(), "binary be={be} {count} {index} {name}");
                }
                n += 3;
            }
        }
    }
    assert_eq!(n, 2 * 12 * 12 * 3);
    // Float indices stay unsupported.
    let e = read_mesh(&ply_ascii("uchar", "float", "vertex_indices"), None, &Limits::default());
    assert_eq!(e.unwrap_err().kind(), MeshErrorKind::Unsupported);
}

#[test]
fn obj_corner_forms_negative_indices_and_several_objects() {
    let v = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n";
    for f in [
        "f 1 2 3 4",
        "f 1/1 2/2 3/3 4/4",
        "f 1//1 2//1 3//1 4//1",
        "f 1/1/1 2/2/1 3/3/1 4/4/1",
        "f -4 -3 -2 -1",
        "f -4/-4/-1 -3/-3/-1 -2/-2/-1 -1/-1/-1",
        "f -4//-1 -3//-1 -2//-1 -1//-1",
    ] {
        let text = format!("{v}{f}\n");
        assert_eq!(mesh(text.as_bytes(), None), quad(), "{f}");
    }
    // Two objects and groups, the second with relative indices, a smoothing group, materials.
    let text =
        "mtllib a.mtl\no first\ng one\nv 0 0 0\nv 1 0 0\nv 1 1 0\nusemtl red\ns 1\nf 1 2 3\n\
                o second\ng two\nv 0 1 0\nv 5 5 5\nv 6 5 5\nv 5 6 5\ns off\nf 1 3 -4\nf -3 -2 -1\n";
    let m = mesh(text.as_bytes(), None);
    assert_eq!(m.n_faces(), 3);
    assert_eq!(m.connected_components().count, 2);
    assert!((m.surface_area() - 1.5).abs() < 1e-12);
}

#[test]
fn obj_statements_continue_after_a_backslash() {
    // A face split over three lines (CRLF endings, spaces after the backslash), a vertex over
    // two, and a comment whose last character is a backslash, which continues nothing.
    let text = "v 0 0 0\r\nv 1 0 \\\r\n0\r\nv 1 1 0\r\nv 0 1 0\r\n# a comment \\\r\n\
                f 1 \\  \r\n 2 3\\\r\n 4\r\n";
    assert_eq!(mesh(text.as_bytes(), None), quad());
    // An error in a continued statement names the line the statement starts on.
    let text = "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 \\\n2 9\n";
    let e = read_mesh(text.as_bytes(), None, &Limits::default()).unwrap_err();
    assert_eq!(e.kind(), MeshErrorKind::IndexOutOfRange);
    assert!(e.to_string().contains("line 4"), "{e}");
    // A backslash on the last line continues into nothing: the statement ends there.
    let text = "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3 \\";
    assert_eq!(mesh(text.as_bytes(), None).n_faces(), 1);
    // One statement continued over 200,000 lines is one statement (the reader appends each
    // line in place; copying the statement at every line would move about 6 x 10^10 bytes).
    let mut text = String::from("v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3");
    text.push_str(&" \\\n".repeat(200_000));
    text.push_str(" 1 2 3\n");
    let m = mesh(text.as_bytes(), None);
    assert_eq!(m.n_faces(), 1, "the repeated corners make degenerate triangles, dropped");
}

#[test]
fn binary_stl_whose_header_starts_with_solid() {
    let s = primitives::geodesic_sphere(3);
    let mut stl = tdsearch_mesh::write_stl(&s);
    stl[..80].copy_from_slice(&[b' '; 80]);
    stl[..24].copy_from_slice(b"solid exported by a CAD ");
    assert_eq!(stl.len(), 84 + 50 * s.n_faces());
    assert_eq!(Format::detect(&stl), Some(Format::Stl));
    let m = mesh(&stl, None);
    assert_eq!((m.n_vertices(), m.n_faces()), (s.n_vertices(), s.n_faces()));
    // One byte more and the size formula fails: read as ASCII, which it is not.
    stl.push(b'\n');
    assert_eq!(
        read_mesh(&stl, None, &Limits::default()).unwrap_err().kind(),
        MeshErrorKind::Syntax
    );
}

/// A point set of `n` distinct points (the vertices of a sphere), as OFF, PLY and OBJ.
fn sphere_points() -> Vec<[f64; 3]> {
    primitives::geodesic_sphere(3).positions().to_vec()
}

fn points(bytes: &[u8], hint: Option<Format>) -> (PointCloud, tdsearch_mesh::CleanupReport) {
    let loaded = read_geometry(bytes, hint, &Limits::default()).unwrap_or_else(|e| panic!("{e}"));
    match loaded.geometry {
        Geometry::Points(c) => (c, loaded.report),
        Geometry::Mesh(m) => panic!("a mesh of {} faces, not points", m.n_faces()),
    }
}

#[test]
fn vertices_without_faces_are_point_clouds_in_every_format() {
    let p = sphere_points();
    assert!(p.len() >= PointCloud::MIN_POINTS);
    let (cloud, _) = PointCloud::new(p.clone()).unwrap();
    let off = write_canonical_points_off(&cloud);
    let ply_ascii = {
        let mut s = format!(
            "ply\nformat ascii 1.0\nelement vertex {}\nproperty double x\nproperty double y\nproperty double z\n\
             property uchar red\nend_header\n",
            p.len()
        );
        for q in &p {
            s.push_str(&format!("{} {} {} 7\n", q[0], q[1], q[2]));
        }
        s.into_bytes()
    };
    let ply_bin = {
        let mut s = format!(
            "ply\nformat binary_little_endian 1.0\nelement vertex {}\nproperty double x\nproperty double y\n\
             property double z\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n",
            p.len()
        )
        .into_bytes();
        for c in p.iter().flatten() {
            s.extend(c.to_le_bytes());
        }
        s
    };
    let obj: Vec<u8> = p
        .iter()
        .map(|q| format!("v {} {} {}\n", q[0], q[1], q[2]))
        .collect::<String>()
        .into_bytes();
    for (name, bytes) in
        [("off", &off), ("ply ascii", &ply_ascii), ("ply binary", &ply_bin), ("obj", &obj)]
    {
        let (c, report) = points(bytes, None);
        assert_eq!(c, cloud, "{name}");
        assert_eq!(report.input_vertices, p.len(), "{name}");
        // read_mesh keeps refusing them, with a message that says why.
        let e = read_mesh(bytes, None, &Limits::default()).unwrap_err();
        assert_eq!(e.kind(), MeshErrorKind::Empty, "{name}");
        assert!(e.to_string().contains("point cloud"), "{name}: {e}");
    }
    // The canonical point OFF reads back to the same cloud and the same bytes.
    let (again, _) = points(&off, Some(Format::Off));
    assert_eq!(write_canonical_points_off(&again), off);
}

#[test]
fn point_clouds_merge_duplicates_and_need_enough_points() {
    let mut p = sphere_points();
    let n = p.len();
    p.extend_from_within(..10);
    let obj: String = p.iter().map(|q| format!("v {} {} {}\n", q[0], q[1], q[2])).collect();
    let (c, report) = points(obj.as_bytes(), None);
    assert_eq!(c.n_points(), n);
    assert_eq!(report.welded_vertices, 10);
    // 31 distinct points (repeated) are too few.
    let few: String =
        p[..31].iter().chain(&p[..31]).map(|q| format!("v {} {} {}\n", q[0], q[1], q[2])).collect();
    let e = read_geometry(few.as_bytes(), None, &Limits::default()).unwrap_err();
    assert_eq!(e.kind(), MeshErrorKind::Empty);
    assert!(e.to_string().contains("31 distinct points"), "{e}");
    // The vertex limit bounds points.
    let limits = Limits { max_vertices: n - 1, ..Limits::default() };
    let e = read_geometry(obj.as_bytes(), None, &limits).unwrap_err();
    assert_eq!(e.kind(), MeshErrorKind::LimitExceeded);
    let off = format!("OFF\n{} 0 0\n", 5_000_001);
    let e = read_geometry(off.as_bytes(), None, &Limits::default()).unwrap_err();
    assert_eq!(e.kind(), MeshErrorKind::LimitExceeded);
    // A non-finite point names its line.
    for bad in ["nan", "inf", "-inf"] {
        let text = format!("{obj}v 0 {bad} 0\n");
        let e = read_geometry(text.as_bytes(), None, &Limits::default()).unwrap_err();
        assert_eq!(e.kind(), MeshErrorKind::NonFinite, "{e}");
        assert_eq!(e.line(), Some(p.len() + 1), "{e}");
    }
}

#[test]
fn meshes_read_the_same_through_read_geometry() {
    let s = primitives::torus(16, 8);
    for bytes in [
        tdsearch_mesh::write_off(&s),
        tdsearch_mesh::write_obj(&s),
        tdsearch_mesh::write_ply(&s, &[], None),
    ] {
        let g = read_geometry(&bytes, None, &Limits::default()).unwrap();
        let m = read_mesh(&bytes, None, &Limits::default()).unwrap();
        assert_eq!(g.geometry.as_mesh(), Some(&m.mesh));
        assert_eq!(g.report, m.report);
        assert_eq!(g.into_mesh().unwrap(), m);
    }
}
