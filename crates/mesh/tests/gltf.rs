//! glTF 2.0 / GLB: what is read (scenes, node transforms, modes, indices, quantized
//! positions, points) and what is refused (external files, bad lengths, cycles, huge counts).

mod common;

use std::time::{Duration, Instant};

use common::{f32_exact, glb_container, Gltf};
use serde_json::json;
use tdsearch_mesh::{
    primitives, read_geometry, read_mesh, read_mesh_as, Format, Geometry, Limits, MeshErrorKind,
    TriMesh,
};

fn read(bytes: &[u8]) -> Result<TriMesh, tdsearch_mesh::MeshError> {
    read_mesh(bytes, None, &Limits::default()).map(|l| l.mesh)
}

fn kind(bytes: &[u8]) -> MeshErrorKind {
    read(bytes).expect_err("expected an error").kind()
}

/// Signed volume of a closed mesh (positive when its faces wind outward).
fn volume(m: &TriMesh) -> f64 {
    let p = m.positions();
    m.faces()
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| p[i as usize]);
            (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                + a[2] * (b[0] * c[1] - b[1] * c[0]))
                / 6.0
        })
        .sum()
}

#[test]
fn glb_and_data_uri_gltf_read_the_mesh_exactly() {
    let sphere = f32_exact(&primitives::geodesic_sphere(4));
    let mut g = Gltf::new();
    g.add_trimesh(&sphere, json!({}));
    let glb = g.glb();
    let gltf = g.gltf();
    assert_eq!(Format::detect(&glb), Some(Format::Glb));
    assert_eq!(Format::detect(&gltf), Some(Format::Gltf));
    for bytes in [&glb, &gltf] {
        let loaded = read_mesh(bytes, None, &Limits::default()).unwrap();
        assert_eq!(loaded.mesh, sphere);
        assert!(loaded.report.is_clean(), "{:?}", loaded.report);
    }
    // Through the hint alone, and as either format (the container is recognised by magic).
    assert_eq!(read_mesh_as(&glb, Format::Gltf, &Limits::default()).unwrap().mesh, sphere);
}

#[test]
fn node_transforms_compose_down_the_hierarchy_and_instances_repeat() {
    let ball = f32_exact(&primitives::geodesic_sphere(2));
    let mut g = Gltf::new();
    let p = g.positions(ball.positions());
    let idx: Vec<u32> = ball.faces().iter().flatten().copied().collect();
    let i = g.indices(&idx);
    let m = g.mesh(&[(p, Some(i), 4)]);
    // child: scale 2 then translate by (10, 0, 0) in its parent's frame; parent: rotate 90
    // degrees about z, then translate by (0, 0, 5).
    let child = g.node(Some(m), json!({"scale": [2.0, 2.0, 2.0], "translation": [10.0, 0.0, 0.0]}));
    let s = std::f64::consts::FRAC_1_SQRT_2;
    let parent = g.node(
        None,
        json!({"rotation": [0.0, 0.0, s, s], "translation": [0.0, 0.0, 5.0], "children": [child]}),
    );
    g.root(parent);
    // The same mesh again, untransformed, as a second root (an instance).
    let plain = g.node(Some(m), json!({}));
    g.root(plain);
    let loaded = read_mesh(&g.glb(), None, &Limits::default()).unwrap();
    let mesh = loaded.mesh;
    assert_eq!(mesh.n_vertices(), 2 * ball.n_vertices());
    assert_eq!(mesh.n_faces(), 2 * ball.n_faces());
    // The first copy: x -> rotated to y, so its centre is at (0, 10, 5), radius 2.
    let n = ball.n_vertices();
    for (k, q) in mesh.positions()[..n].iter().enumerate() {
        let p = ball.positions()[k];
        let want = [-2.0 * p[1], 2.0 * p[0] + 10.0, 2.0 * p[2] + 5.0];
        for d in 0..3 {
            assert!((q[d] - want[d]).abs() < 1e-6, "vertex {k}: {q:?} vs {want:?}");
        }
    }
    assert_eq!(&mesh.positions()[n..], ball.positions());
    let area = f32_exact(&ball).surface_area();
    assert!((mesh.surface_area() - 5.0 * area).abs() < 1e-6 * area);
}

#[test]
fn a_matrix_with_negative_determinant_keeps_faces_outward() {
    let sphere = f32_exact(&primitives::geodesic_sphere(3));
    let v0 = volume(&sphere);
    assert!(v0 > 0.0);
    let mut g = Gltf::new();
    g.add_trimesh(
        &sphere,
        json!({"matrix": [-1.0, 0, 0, 0,  0, 1.0, 0, 0,  0, 0, 1.0, 0,  0, 0, 0, 1.0]}),
    );
    let m = read(&g.glb()).unwrap();
    assert!((volume(&m) - v0).abs() < 1e-9 * v0, "{} vs {v0}", volume(&m));
}

#[test]
fn strips_fans_and_non_indexed_triangles() {
    // A strip over a 2 x 3 grid of points: 4 triangles, all facing +z.
    let grid = [
        [0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [1.0, 0.0, 0.0],
        [1.0, 1.0, 0.0],
        [2.0, 0.0, 0.0],
        [2.0, 1.0, 0.0],
    ];
    let normal_z = |m: &TriMesh| {
        m.faces()
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| m.positions()[i as usize]);
                (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
            })
            .collect::<Vec<f64>>()
    };
    let mut g = Gltf::new();
    let p = g.positions(&grid);
    let m = g.mesh(&[(p, None, 5)]);
    let n = g.node(Some(m), json!({}));
    g.root(n);
    let strip = read(&g.glb()).unwrap();
    assert_eq!(strip.n_faces(), 4);
    assert!(normal_z(&strip).iter().all(|&z| z < 0.0), "{:?}", normal_z(&strip));

    // A fan over a hexagon: 4 triangles around corner 0, all counter-clockwise.
    let hex: Vec<[f64; 3]> = (0..6)
        .map(|k| {
            let a = std::f64::consts::PI / 3.0 * f64::from(k);
            [a.cos(), a.sin(), 0.0]
        })
        .collect();
    let mut g = Gltf::new();
    let p = g.positions(&hex);
    let i = g.indices(&[0, 1, 2, 3, 4, 5]);
    let m = g.mesh(&[(p, Some(i), 6)]);
    let n = g.node(Some(m), json!({}));
    g.root(n);
    let fan = read(&g.glb()).unwrap();
    assert_eq!(fan.faces(), &[[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5]]);
    assert!((fan.surface_area() - 1.5 * 3f64.sqrt()).abs() < 1e-6);

    // Non-indexed TRIANGLES: a soup, welded.
    let sphere = f32_exact(&primitives::geodesic_sphere(2));
    let soup: Vec<[f64; 3]> =
        sphere.faces().iter().flatten().map(|&i| sphere.positions()[i as usize]).collect();
    let mut g = Gltf::new();
    let p = g.positions(&soup);
    let m = g.mesh(&[(p, None, 4)]);
    let n = g.node(Some(m), json!({}));
    g.root(n);
    let loaded = read_mesh(&g.glb(), None, &Limits::default()).unwrap();
    assert_eq!(loaded.mesh.n_vertices(), sphere.n_vertices());
    assert_eq!(loaded.mesh.n_faces(), sphere.n_faces());
    assert_eq!(loaded.report.welded_vertices, soup.len() - sphere.n_vertices());
}

#[test]
fn interleaved_and_quantized_positions() {
    // UNSIGNED_SHORT normalized positions, interleaved with 6 bytes of padding (stride 12).
    let q: [[u16; 3]; 3] = [[0, 0, 0], [65535, 0, 0], [0, 32768, 0]];
    let mut bytes = Vec::new();
    for p in q {
        for c in p {
            bytes.extend_from_slice(&c.to_le_bytes());
        }
        bytes.extend_from_slice(&[0xAB; 6]);
    }
    let mut g = Gltf::new();
    let v = g.view(&bytes, Some(12));
    let a = g.accessor(v, 5123, "VEC3", 3);
    g.json["accessors"][a]["normalized"] = json!(true);
    let m = g.mesh(&[(a, None, 4)]);
    let n = g.node(Some(m), json!({}));
    g.root(n);
    let mesh = read(&g.glb()).unwrap();
    assert_eq!(
        mesh.positions(),
        &[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 32768.0 / 65535.0, 0.0]]
    );
}

#[test]
fn points_primitives_are_a_point_cloud() {
    let sphere = f32_exact(&primitives::geodesic_sphere(3));
    let mut g = Gltf::new();
    let p = g.positions(sphere.positions());
    let m = g.mesh(&[(p, None, 0)]);
    let n = g.node(Some(m), json!({"translation": [0.0, 0.0, 0.0]}));
    g.root(n);
    let glb = g.glb();
    let loaded = read_geometry(&glb, None, &Limits::default()).unwrap();
    let Geometry::Points(cloud) = &loaded.geometry else { panic!("not points: {loaded:?}") };
    assert_eq!(cloud.positions(), sphere.positions());
    assert_eq!(loaded.format, Format::Glb);
    let e = read(&glb).unwrap_err();
    assert_eq!(e.kind(), MeshErrorKind::Empty);
    assert!(e.to_string().contains("point cloud"), "{e}");
    // With a triangle primitive beside it, the file is a mesh and the points are ignored.
    let tri = g.positions(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
    let m2 = g.mesh(&[(tri, None, 4)]);
    let n2 = g.node(Some(m2), json!({}));
    g.root(n2);
    let loaded = read_geometry(&g.glb(), None, &Limits::default()).unwrap();
    assert_eq!(loaded.geometry.as_mesh().map(TriMesh::n_vertices), Some(3));
}

#[test]
fn scene_selection() {
    let sphere = f32_exact(&primitives::geodesic_sphere(2));
    let mut g = Gltf::new();
    g.add_trimesh(&sphere, json!({}));
    // Scene 1 draws a triangle only, and is the default.
    let tri = g.positions(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
    let m = g.mesh(&[(tri, None, 4)]);
    let n = g.node(Some(m), json!({}));
    g.json["scenes"] = json!([{"nodes": [0]}, {"nodes": [n]}]);
    g.json["scene"] = json!(1);
    assert_eq!(read(&g.glb()).unwrap().n_faces(), 1);
    // No "scene": scene 0.
    g.json.as_object_mut().unwrap().remove("scene");
    assert_eq!(read(&g.glb()).unwrap().n_faces(), sphere.n_faces());
    // No scenes at all: every root node (0 and n), each once.
    g.json.as_object_mut().unwrap().remove("scenes");
    assert_eq!(read(&g.glb()).unwrap().n_faces(), sphere.n_faces() + 1);
    // A default scene that does not exist.
    g.json["scenes"] = json!([{"nodes": [0]}]);
    g.json["scene"] = json!(3);
    assert_eq!(kind(&g.glb()), MeshErrorKind::IndexOutOfRange);
}

#[test]
fn lines_only_is_empty_and_lines_are_skipped_beside_triangles() {
    let mut g = Gltf::new();
    let p = g.positions(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
    let m = g.mesh(&[(p, None, 1)]);
    let n = g.node(Some(m), json!({}));
    g.root(n);
    let e = read(&g.glb()).unwrap_err();
    assert_eq!(e.kind(), MeshErrorKind::Empty);
    assert!(e.to_string().contains("1 line primitives skipped"), "{e}");
}

/// A valid one-triangle GLB to break in the tests below.
fn triangle() -> Gltf {
    let mut g = Gltf::new();
    let p = g.positions(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
    let i = g.indices(&[0, 1, 2]);
    let m = g.mesh(&[(p, Some(i), 4)]);
    let n = g.node(Some(m), json!({}));
    g.root(n);
    g
}

#[test]
fn every_truncation_of_a_glb_is_an_error_not_a_panic() {
    let glb = triangle().glb();
    assert!(read(&glb).is_ok());
    for len in 0..glb.len() {
        let r = read_mesh_as(&glb[..len], Format::Glb, &Limits::default());
        let e = r.expect_err("a truncated GLB was accepted");
        assert!(
            matches!(
                e.kind(),
                MeshErrorKind::Truncated | MeshErrorKind::Syntax | MeshErrorKind::Empty
            ),
            "{len}: {e}"
        );
    }
    // The header's own length field lying either way.
    let mut short = glb.clone();
    short[8..12].copy_from_slice(&5u32.to_le_bytes());
    assert_eq!(kind(&short), MeshErrorKind::Syntax);
    let mut long = glb.clone();
    long[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
    assert_eq!(kind(&long), MeshErrorKind::Truncated);
    let mut chunk = glb;
    chunk[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    assert_eq!(kind(&chunk), MeshErrorKind::Truncated);
}

#[test]
fn accessor_counts_are_checked_before_allocating() {
    // A count far beyond the limits: refused from the number alone.
    let mut g = triangle();
    g.json["accessors"][0]["count"] = json!(1u64 << 40);
    let start = Instant::now();
    let e = read(&g.glb()).unwrap_err();
    assert_eq!(e.kind(), MeshErrorKind::LimitExceeded, "{e}");
    assert!(start.elapsed() < Duration::from_secs(1));
    // Within the limits but beyond the bytes of the view.
    g.json["accessors"][0]["count"] = json!(1_000_000);
    let e = read(&g.glb()).unwrap_err();
    assert_eq!(e.kind(), MeshErrorKind::Truncated, "{e}");
    assert!(e.to_string().contains("1000000 elements"), "{e}");
    // A view beyond its buffer; a byteOffset near 2^64.
    let mut g = triangle();
    g.json["bufferViews"][0]["byteLength"] = json!(1 << 30);
    assert_eq!(kind(&g.glb()), MeshErrorKind::Truncated);
    let mut g = triangle();
    g.json["accessors"][0]["byteOffset"] = json!(u64::MAX - 3);
    assert_eq!(kind(&g.glb()), MeshErrorKind::Truncated);
    // Index count beyond the face limit, summed over instances.
    let mut g = triangle();
    for _ in 0..5 {
        let n = g.node(Some(0), json!({}));
        g.root(n);
    }
    let limits = Limits { max_faces: 5, ..Limits::default() };
    let e = read_mesh(&g.glb(), None, &limits).unwrap_err();
    assert_eq!(e.kind(), MeshErrorKind::LimitExceeded, "{e}");
    let limits = Limits { max_vertices: 17, ..Limits::default() };
    let e = read_mesh(&g.glb(), None, &limits).unwrap_err();
    assert_eq!(e.kind(), MeshErrorKind::LimitExceeded, "{e}");
    assert!(read_mesh(
        &g.glb(),
        None,
        &Limits { max_vertices: 18, max_faces: 6, ..Limits::default() }
    )
    .is_ok());
}

#[test]
fn data_uris_of_the_wrong_length_and_external_files() {
    let g = triangle();
    let text = String::from_utf8(g.gltf()).unwrap();
    assert!(read(text.as_bytes()).is_ok());
    // byteLength larger than the decoded data.
    let n = g.bin.len();
    let longer = text.replace(&format!("\"byteLength\":{n}"), &format!("\"byteLength\":{}", n + 4));
    assert_ne!(longer, text);
    assert_eq!(kind(longer.as_bytes()), MeshErrorKind::Truncated);
    // The payload cut short (and so also not valid base64 padding).
    let cut = text.replacen("AAAA", "", 1);
    let e = read(cut.as_bytes()).unwrap_err();
    assert!(matches!(e.kind(), MeshErrorKind::Truncated | MeshErrorKind::Syntax), "{e}");
    // Not base64 at all.
    let bad = text.replace(";base64,", ";base64,@@@@");
    assert_eq!(kind(bad.as_bytes()), MeshErrorKind::Syntax);
    // An external file.
    let mut j: serde_json::Value = serde_json::from_str(&text).unwrap();
    j["buffers"][0]["uri"] = json!("mesh.bin");
    let e = read(&serde_json::to_vec(&j).unwrap()).unwrap_err();
    assert_eq!(e.kind(), MeshErrorKind::Unsupported);
    assert!(e.to_string().contains("external file 'mesh.bin'"), "{e}");
    // A .gltf buffer without any uri.
    j["buffers"][0].as_object_mut().unwrap().remove("uri");
    assert_eq!(kind(&serde_json::to_vec(&j).unwrap()), MeshErrorKind::Syntax);
}

#[test]
fn cycles_and_deep_hierarchies() {
    // 0 -> 1 -> 0.
    let mut g = triangle();
    let n1 = g.node(None, json!({"children": [0]}));
    g.json["nodes"][0]["children"] = json!([n1]);
    let e = read(&g.glb()).unwrap_err();
    assert_eq!(e.kind(), MeshErrorKind::Syntax);
    assert!(e.to_string().contains("reached twice"), "{e}");
    // A child index that does not exist.
    let mut g = triangle();
    g.json["nodes"][0]["children"] = json!([99]);
    assert_eq!(kind(&g.glb()), MeshErrorKind::IndexOutOfRange);
    // A chain of 100,000 nodes, each translating by 1: no stack overflow, bounded time.
    let mut g = triangle();
    let depth = 100_000;
    let nodes: Vec<serde_json::Value> = (0..depth)
        .map(|k| {
            if k + 1 < depth {
                json!({"translation": [1.0, 0.0, 0.0], "children": [k + 1]})
            } else {
                json!({"mesh": 0})
            }
        })
        .collect();
    g.json["nodes"] = json!(nodes);
    g.json["scenes"] = json!([{"nodes": [0]}]);
    let start = Instant::now();
    let m = read(&g.glb()).unwrap();
    assert!(start.elapsed() < Duration::from_secs(2), "{:?}", start.elapsed());
    assert_eq!(m.positions()[0], [f64::from(depth - 1), 0.0, 0.0]);
}

#[test]
fn other_refusals_are_typed() {
    let base = triangle();
    type Change = Box<dyn Fn(&mut Gltf)>;
    let cases: Vec<(&str, Change, MeshErrorKind)> = vec![
        (
            "index out of range",
            Box::new(|g| g.bin[36..40].copy_from_slice(&7u32.to_le_bytes())),
            MeshErrorKind::IndexOutOfRange,
        ),
        (
            "sparse",
            Box::new(
                |g| g.json["accessors"][0]["sparse"] = json!({"count": 1, "indices": {"bufferView": 1, "componentType": 5125}, "values": {"bufferView": 0}}),
            ),
            MeshErrorKind::Unsupported,
        ),
        (
            "no bufferView",
            Box::new(|g| {
                g.json["accessors"][0].as_object_mut().unwrap().remove("bufferView");
            }),
            MeshErrorKind::Unsupported,
        ),
        (
            "draco required",
            Box::new(|g| g.json["extensionsRequired"] = json!(["KHR_draco_mesh_compression"])),
            MeshErrorKind::Unsupported,
        ),
        (
            "glTF 1.0",
            Box::new(|g| g.json["asset"]["version"] = json!("1.0")),
            MeshErrorKind::Unsupported,
        ),
        (
            "POSITION as VEC2",
            Box::new(|g| g.json["accessors"][0]["type"] = json!("VEC2")),
            MeshErrorKind::Syntax,
        ),
        (
            "float indices",
            Box::new(|g| g.json["accessors"][1]["componentType"] = json!(5126)),
            MeshErrorKind::Syntax,
        ),
        (
            "bad componentType",
            Box::new(|g| g.json["accessors"][0]["componentType"] = json!(1)),
            MeshErrorKind::Syntax,
        ),
        (
            "bad mode",
            Box::new(|g| g.json["meshes"][0]["primitives"][0]["mode"] = json!(9)),
            MeshErrorKind::Syntax,
        ),
        (
            "no POSITION",
            Box::new(|g| g.json["meshes"][0]["primitives"][0]["attributes"] = json!({"NORMAL": 0})),
            MeshErrorKind::Syntax,
        ),
        (
            "mesh out of range",
            Box::new(|g| g.json["nodes"][0]["mesh"] = json!(5)),
            MeshErrorKind::IndexOutOfRange,
        ),
        (
            "accessor out of range",
            Box::new(|g| g.json["meshes"][0]["primitives"][0]["indices"] = json!(50)),
            MeshErrorKind::IndexOutOfRange,
        ),
        (
            "stride below element",
            Box::new(|g| g.json["bufferViews"][0]["byteStride"] = json!(4)),
            MeshErrorKind::Syntax,
        ),
        (
            "NaN position",
            Box::new(|g| g.bin[0..4].copy_from_slice(&f32::NAN.to_le_bytes())),
            MeshErrorKind::NonFinite,
        ),
        (
            "zero quaternion",
            Box::new(|g| g.json["nodes"][0]["rotation"] = json!([0, 0, 0, 0])),
            MeshErrorKind::Syntax,
        ),
        (
            "scale not numbers",
            Box::new(|g| g.json["nodes"][0]["scale"] = json!("big")),
            MeshErrorKind::Syntax,
        ),
        (
            "scale overflowing f32",
            Box::new(|g| g.json["nodes"][0]["scale"] = json!([1e39, 1.0, 1.0])),
            MeshErrorKind::NonFinite,
        ),
    ];
    for (name, change, want) in cases {
        let mut g = Gltf { json: base.json.clone(), bin: base.bin.clone() };
        change(&mut g);
        let r = read_mesh_as(&g.glb(), Format::Glb, &Limits::default());
        let got = r.as_ref().map_err(|e| e.kind());
        eprintln!(
            "{name}: {:?}",
            r.as_ref().map(|l| l.mesh.n_faces()).map_err(ToString::to_string)
        );
        assert_eq!(got.err(), Some(want), "{name}");
    }
    // A GLB whose first chunk is not JSON, and a JSON chunk that is not UTF-8 JSON.
    assert_eq!(kind(&glb_container(b"\xff\xfe", None)), MeshErrorKind::Syntax);
    let mut bin_first = glb_container(b"{}", None);
    bin_first[16..20].copy_from_slice(b"BIN\0");
    assert_eq!(kind(&bin_first), MeshErrorKind::Syntax);
}

#[test]
fn many_cheap_draws_are_bounded_and_messages_cut_on_char_boundaries() {
    // 1,000 empty primitives drawn by 10,000 nodes: 10^7 draws from a small file.
    let mut g = Gltf::new();
    let p = g.positions(&[[0.0; 3]]);
    g.json["accessors"][p]["count"] = json!(0);
    let m = g.mesh(&vec![(p, None, 4); 1000]);
    let nodes: Vec<serde_json::Value> = (0..10_000).map(|_| json!({"mesh": m})).collect();
    g.json["nodes"] = json!(nodes);
    g.json["scenes"] = json!([{"nodes": (0..10_000).collect::<Vec<u32>>()}]);
    let start = Instant::now();
    let e = read(&g.glb()).unwrap_err();
    assert_eq!(e.kind(), MeshErrorKind::LimitExceeded, "{e}");
    assert!(start.elapsed() < Duration::from_secs(3), "{:?}", start.elapsed());
    // serde quotes the offending string; a long non-ASCII one must not be cut mid-character.
    let mut g = triangle();
    g.json["meshes"][0]["primitives"][0]["mode"] = json!(format!("x{}", "é".repeat(400)));
    let e = read(&g.glb()).unwrap_err();
    assert_eq!(e.kind(), MeshErrorKind::Syntax, "{e}");
}
