//! Hostile input: arbitrary and mutated bytes must give `Ok` or a typed error, never a panic,
//! in bounded time; limits are enforced; large degenerate inputs stay fast.

use std::time::{Duration, Instant};

use proptest::prelude::*;
use tdsearch_mesh::{
    primitives, read_mesh, read_mesh_as, write_obj, write_off, write_ply, write_stl, Format,
    Limits, MeshErrorKind,
};

/// Valid files of every format and encoding, as mutation seeds.
fn seeds() -> Vec<Vec<u8>> {
    let m = primitives::geodesic_sphere(2);
    let ascii_stl = {
        let mut s = String::from("solid s\n");
        for f in m.faces() {
            s.push_str("facet normal 0 0 1\nouter loop\n");
            for &i in f {
                let p = m.positions()[i as usize];
                s.push_str(&format!("vertex {} {} {}\n", p[0], p[1], p[2]));
            }
            s.push_str("endloop\nendfacet\n");
        }
        s.push_str("endsolid s\n");
        s.into_bytes()
    };
    let ascii_ply = {
        let mut s = format!(
            "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
             element face {}\nproperty list uchar int vertex_indices\nend_header\n",
            m.n_vertices(),
            m.n_faces()
        );
        for p in m.positions() {
            s.push_str(&format!("{} {} {}\n", p[0] as f32, p[1] as f32, p[2] as f32));
        }
        for f in m.faces() {
            s.push_str(&format!("3 {} {} {}\n", f[0], f[1], f[2]));
        }
        s.into_bytes()
    };
    let mut be_ply = b"ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty double x\nproperty double y\n\
        property double z\nelement face 1\nproperty list int uint vertex_indices\nend_header\n"
        .to_vec();
    for v in [[0.0f64, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]] {
        for c in v {
            be_ply.extend_from_slice(&c.to_be_bytes());
        }
    }
    be_ply.extend_from_slice(&3i32.to_be_bytes());
    for i in 0u32..3 {
        be_ply.extend_from_slice(&i.to_be_bytes());
    }
    vec![
        write_off(&m),
        write_obj(&m),
        write_ply(&m, &[], None),
        write_stl(&m),
        ascii_stl,
        ascii_ply,
        be_ply,
    ]
}

fn check_no_panic(bytes: &[u8]) {
    let limits = Limits::default();
    let start = Instant::now();
    let _ = read_mesh(bytes, None, &limits);
    for f in Format::ALL {
        let _ = read_mesh(bytes, Some(f), &limits);
        let _ = read_mesh_as(bytes, f, &limits);
    }
    let took = start.elapsed();
    assert!(took < Duration::from_secs(2), "{} bytes took {took:?}", bytes.len());
}

#[derive(Debug, Clone)]
enum Mutation {
    Set(usize, u8),
    Insert(usize, Vec<u8>),
    Delete(usize, usize),
    Truncate(usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let interesting = prop_oneof![
        any::<u8>(),
        Just(b'\n'),
        Just(b' '),
        Just(b'-'),
        Just(b'9'),
        Just(0u8),
        Just(0xffu8)
    ];
    prop_oneof![
        (any::<usize>(), interesting).prop_map(|(p, b)| Mutation::Set(p, b)),
        (
            any::<usize>(),
            prop_oneof![
                prop::collection::vec(any::<u8>(), 1..8),
                Just(b"-1".to_vec()),
                Just(b"2147483648".to_vec()),
                Just(b"9223372036854775808".to_vec()),
                Just(b"nan".to_vec()),
                Just(b" 4294967295".to_vec()),
                Just(vec![0xff; 4]),
            ]
        )
            .prop_map(|(p, b)| Mutation::Insert(p, b)),
        (any::<usize>(), 1usize..16).prop_map(|(p, n)| Mutation::Delete(p, n)),
        any::<usize>().prop_map(Mutation::Truncate),
    ]
}

fn apply(mut bytes: Vec<u8>, muts: &[Mutation]) -> Vec<u8> {
    for m in muts {
        let len = bytes.len().max(1);
        match m {
            Mutation::Set(p, b) => {
                if !bytes.is_empty() {
                    bytes[p % len] = *b;
                }
            }
            Mutation::Insert(p, b) => {
                let at = p % (bytes.len() + 1);
                bytes.splice(at..at, b.iter().copied());
            }
            Mutation::Delete(p, n) => {
                let at = p % len;
                let end = (at + n).min(bytes.len());
                if at < end {
                    bytes.drain(at..end);
                }
            }
            Mutation::Truncate(p) => bytes.truncate(p % len),
        }
    }
    bytes
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(600))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..1500)) {
        check_no_panic(&bytes);
    }

    #[test]
    fn arbitrary_bytes_after_a_real_header_never_panic(
        which in 0usize..7, cut in any::<usize>(), tail in prop::collection::vec(any::<u8>(), 0..800)
    ) {
        let seed = &seeds()[which];
        let mut bytes = seed[..cut % seed.len().min(300)].to_vec();
        bytes.extend(tail);
        check_no_panic(&bytes);
    }

    #[test]
    fn mutated_valid_files_never_panic(which in 0usize..7, muts in prop::collection::vec(mutation(), 1..6)) {
        let bytes = apply(seeds()[which].clone(), &muts);
        check_no_panic(&bytes);
    }
}

#[test]
fn seeds_are_valid() {
    for (k, s) in seeds().iter().enumerate() {
        let m = read_mesh(s, None, &Limits::default()).unwrap_or_else(|e| panic!("seed {k}: {e}"));
        assert!(m.mesh.n_faces() >= 1);
    }
}

#[test]
fn limits_are_enforced_for_every_format() {
    let m = primitives::geodesic_sphere(4); // 162 vertices, 320 faces
    let few_vertices = Limits { max_vertices: 100, ..Limits::default() };
    let few_faces = Limits { max_faces: 100, ..Limits::default() };
    let few_bytes = Limits { max_bytes: 1000, ..Limits::default() };
    for bytes in [write_off(&m), write_obj(&m), write_ply(&m, &[], None), write_stl(&m)] {
        for limits in [few_vertices, few_faces, few_bytes] {
            let e = read_mesh(&bytes, None, &limits).unwrap_err();
            assert_eq!(e.kind(), MeshErrorKind::LimitExceeded, "{e}");
        }
        let exact = Limits { max_vertices: 162, max_faces: 320, max_bytes: bytes.len() };
        read_mesh(&bytes, None, &exact).unwrap();
    }
}

#[test]
fn a_million_degenerate_faces_is_empty_and_fast() {
    let mut s = String::from("OFF\n3 1000000 0\n0 0 0\n1 0 0\n2 0 0\n");
    for _ in 0..1_000_000 {
        s.push_str("3 0 1 2\n");
    }
    let start = Instant::now();
    let e = read_mesh(s.as_bytes(), None, &Limits::default()).unwrap_err();
    assert_eq!(e.kind(), MeshErrorKind::Empty);
    assert!(start.elapsed() < Duration::from_secs(10), "{:?}", start.elapsed());
}

#[test]
fn many_components_are_counted() {
    // 500 separate triangles.
    let mut s = String::from("OFF\n1500 500 0\n");
    for k in 0..500 {
        let x = f64::from(k) * 3.0;
        s.push_str(&format!("{x} 0 0\n{} 0 0\n{x} 1 0\n", x + 1.0));
    }
    for k in 0..500 {
        s.push_str(&format!("3 {} {} {}\n", 3 * k, 3 * k + 1, 3 * k + 2));
    }
    let m = read_mesh(s.as_bytes(), None, &Limits::default()).unwrap().mesh;
    let c = m.connected_components();
    assert_eq!(c.count, 500);
    assert_eq!(c.vertex_labels[1499], 499);
    assert_eq!(m.boundary_edge_count(), 1500);
}

#[test]
fn crlf_line_endings_and_a_utf8_bom_are_accepted() {
    let ply = "\u{feff}ply\r\nformat ascii 1.0\r\nelement vertex 3\r\nproperty float x\r\nproperty float y\r\n\
               property float z\r\nelement face 1\r\nproperty list uchar int vertex_indices\r\nend_header\r\n\
               0 0 0\r\n1 0 0\r\n0 1 0\r\n3 0 1 2\r\n";
    let off = "\u{feff}OFF\r\n3 1 0\r\n0 0 0\r\n1 0 0\r\n0 1 0\r\n3 0 1 2\r\n";
    let obj = "v 0 0 0\r\nv 1 0 0\r\nv 0 1 0\r\nf 1 2 3\r\n";
    let stl = "solid t\r\nfacet normal 0 0 1\r\nouter loop\r\nvertex 0 0 0\r\nvertex 1 0 0\r\nvertex 0 1 0\r\n\
               endloop\r\nendfacet\r\nendsolid t\r\n";
    for text in [ply, off, obj, stl] {
        let m = read_mesh(text.as_bytes(), None, &Limits::default())
            .unwrap_or_else(|e| panic!("{e}: {text:?}"));
        assert_eq!((m.mesh.n_vertices(), m.mesh.n_faces()), (3, 1));
    }
}

/// A triangle soup (every face with its own three corners, as some exporters write PLY, OBJ
/// and OFF) reads as the connected surface it describes, in every format.
#[test]
fn triangle_soups_are_welded_in_every_format() {
    let p = [[1., 0., 0.], [-1., 0., 0.], [0., 1., 0.], [0., -1., 0.], [0., 0., 1.], [0., 0., -1.]];
    let f =
        [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]];
    let mut off = String::from("OFF\n24 8 0\n");
    let mut obj = String::new();
    let mut ply = String::from(
        "ply\nformat ascii 1.0\nelement vertex 24\nproperty float x\nproperty float y\n\
         property float z\nelement face 8\nproperty list uchar int vertex_indices\nend_header\n",
    );
    for t in &f {
        for &v in t {
            let [x, y, z] = p[v as usize];
            off.push_str(&format!("{x} {y} {z}\n"));
            obj.push_str(&format!("v {x} {y} {z}\n"));
            ply.push_str(&format!("{x} {y} {z}\n"));
        }
    }
    for i in 0..8 {
        let (a, b, c) = (3 * i, 3 * i + 1, 3 * i + 2);
        off.push_str(&format!("3 {a} {b} {c}\n"));
        obj.push_str(&format!("f {} {} {}\n", a + 1, b + 1, c + 1));
        ply.push_str(&format!("3 {a} {b} {c}\n"));
    }
    for (name, text) in [("off", off), ("obj", obj), ("ply", ply)] {
        let loaded =
            tdsearch_mesh::read_mesh(text.as_bytes(), None, &tdsearch_mesh::Limits::default())
                .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(loaded.mesh.n_vertices(), 6, "{name}");
        assert_eq!(loaded.mesh.n_faces(), 8, "{name}");
        assert_eq!(loaded.report.welded_vertices, 18, "{name}");
        assert_eq!(loaded.mesh.connected_components().count, 1, "{name}");
    }
}
