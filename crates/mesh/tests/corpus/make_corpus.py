#!/usr/bin/env python3
"""Writes the malformed-mesh corpus next to this script. Run: python3 make_corpus.py

Each file's expected outcome (the MeshErrorKind as_str(), or "ok") is listed in expected.txt,
which `tests/corpus.rs` checks. Regenerating must not change any file (the script is the
documentation of how each file was made).
"""
import os
import struct

HERE = os.path.dirname(os.path.abspath(__file__))
FILES = {}


def put(name, data):
    FILES[name] = data if isinstance(data, bytes) else data.encode()


TRI_OFF = "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
CUBE_V = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]
CUBE_Q = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]


def off_cube():
    s = "OFF\n8 6 12\n" + "".join(f"{x} {y} {z}\n" for x, y, z in CUBE_V)
    return s + "".join("4 " + " ".join(map(str, q)) + "\n" for q in CUBE_Q)


def ply_header(fmt, nv, nf, vtype="float", count="uchar", index="int", extra=""):
    return (f"ply\nformat {fmt} 1.0\nelement vertex {nv}\nproperty {vtype} x\nproperty {vtype} y\n"
            f"property {vtype} z\n{extra}element face {nf}\nproperty list {count} {index} vertex_indices\n"
            "end_header\n").encode()


def ply_bin_tri(endian="<", fmt="binary_little_endian"):
    body = b"".join(struct.pack(endian + "3f", *v) for v in [(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    body += struct.pack(endian + "B3i", 3, 0, 1, 2)
    return ply_header(fmt, 3, 1) + body


def stl_bin(tris, count=None, header=b"binary"):
    out = header.ljust(80, b" ") + struct.pack("<I", len(tris) if count is None else count)
    for t in tris:
        out += struct.pack("<12fH", 0, 0, 1, *t[0], *t[1], *t[2], 0)
    return out


TRI = ((0, 0, 0), (1, 0, 0), (0, 1, 0))
STL_ASCII_TRI = ("solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\n"
                 "endloop\nendfacet\nendsolid t\n")

# --- valid inputs ------------------------------------------------------------------------------
put("ok_single_triangle.off", TRI_OFF)
put("ok_single_triangle.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
put("ok_single_triangle_ascii.stl", STL_ASCII_TRI)
put("ok_single_triangle_binary.stl", stl_bin([TRI]))
put("ok_binary_stl_header_says_solid.stl", stl_bin([TRI, ((0, 0, 0), (0, 1, 0), (0, 0, 1))], header=b"solid fooled you"))
put("ok_single_triangle_ascii.ply", ply_header("ascii", 3, 1) + b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
put("ok_single_triangle_le.ply", ply_bin_tri())
put("ok_single_triangle_be.ply", ply_bin_tri(">", "binary_big_endian"))
put("ok_cube_quads.off", off_cube())
put("ok_coff_comments_colours.off",
    "# a comment\n\nCOFF # trailing comment\n# counts next\n4 2 0\n0 0 0 255 0 0 255\n1 0 0 0 255 0 255\n"
    "1 1 0 0 0 255 255\n0 1 0 9 9 9 255\n3 0 1 2 1.0 0.0 0.0\n3 0 2 3 0.5 0.5 0.5\n")
put("ok_noff_counts_on_keyword_line.off", "NOFF 3 1 0\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n3 0 1 2\n")
put("ok_obj_two_objects_polygon_slashes.obj",
    "# two objects\nmtllib x.mtl\no a\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\n"
    "usemtl m\ns 1\nf 1/1/1 2/1/1 3/1/1 4/1/1\no b\ng part\nv 5 0 0\nv 6 0 0\nv 5 1 0\nf -3//1 -2//1 -1//1\n"
    "l 1 2\n")
put("ok_nonmanifold_book.obj", "v 0 0 0\nv 0 0 1\nv 1 0 0\nv 0 1 0\nv -1 0 0\nf 1 2 3\nf 1 2 4\nf 2 1 5\n")
put("ok_some_degenerate_and_duplicate.off",
    "OFF\n5 5 0\n0 0 0\n1 0 0\n0 1 0\n2 0 0\n7 7 7\n3 0 1 2\n3 2 1 0\n3 0 0 1\n3 0 1 3\n3 1 2 0\n")

# --- empty, unknown, wrong magic ------------------------------------------------------------------
put("empty.off", b"")
put("whitespace_only.obj", b"  \n\n\t\n")
put("garbage.bin", bytes((i * 7919 + 13) % 256 for i in range(997)))
put("garbage_no_extension", b"\x00\x01\x02hello\xff\xfe")
put("wrong_magic.ply", b"plx\nformat ascii 1.0\nelement vertex 3\nend_header\n")
put("off_keyword_misspelt.off", "OF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
put("obj_garbage_statement.obj", b"v 0 0 0\n\x00\x9f\x92 junk\n")

# --- truncated -------------------------------------------------------------------------------
put("truncated_header.off", "OFF\n")
put("truncated_vertices.off", "OFF\n3 1 0\n0 0 0\n1 0")
put("truncated_faces.off", "OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
put("truncated_binary.ply", ply_bin_tri()[:-7])
put("truncated_ascii.ply", ply_header("ascii", 3, 1) + b"0 0 0\n1 0 0\n")
put("truncated_header.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n")
put("truncated_binary.stl", stl_bin([TRI] * 3)[:-20])
put("truncated_ascii.stl", STL_ASCII_TRI[:70])
put("truncated_face.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2")
put("stl_binary_count_too_large.stl", stl_bin([TRI, TRI], count=1000))
put("stl_binary_too_short_for_header.stl", b"\x00" * 50)

# --- counts: 2^31, 2^63, 2^64, negative, huge lists --------------------------------------------------
put("off_vertex_count_2pow31.off", "OFF\n2147483648 1 0\n0 0 0\n")
put("off_face_count_2pow63.off", "OFF\n3 9223372036854775808 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
put("off_count_2pow64_overflows.off", "OFF\n18446744073709551616 1 0\n")
put("off_negative_vertex_count.off", "OFF\n-3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
put("off_negative_polygon_size.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n-3 0 1 2\n")
put("off_huge_polygon_size.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n1000000000 0 1 2\n")
put("off_two_vertex_face.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n")
put("ply_vertex_count_2pow31.ply", ply_header("binary_little_endian", 2 ** 31, 1) + b"\x00" * 64)
put("ply_vertex_count_2pow63.ply", ply_header("binary_little_endian", 2 ** 63, 1) + b"\x00" * 64)
put("ply_face_count_2pow31_ascii.ply", ply_header("ascii", 3, 2 ** 31) + b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
put("ply_other_element_count_2pow62.ply",
    ply_header("binary_little_endian", 3, 1, extra="element edge 4611686018427387904\nproperty int vertex1\n")
    .replace(b"element edge 4611686018427387904\nproperty int vertex1\nelement face 1\nproperty list uchar int vertex_indices\n",
             b"element face 1\nproperty list uchar int vertex_indices\nelement edge 4611686018427387904\nproperty int vertex1\n")
    + ply_bin_tri()[len(ply_header("binary_little_endian", 3, 1)):])
put("ply_element_without_properties.ply",
    b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
    b"element face 1\nproperty list uchar int vertex_indices\nelement nothing 1099511627776\nend_header\n"
    + ply_bin_tri()[len(ply_header("binary_little_endian", 3, 1)):])
neg = ply_header("binary_little_endian", 3, 1, count="int")
neg += b"".join(struct.pack("<3f", *v) for v in TRI) + struct.pack("<i3i", -1, 0, 1, 2)
put("ply_negative_list_count_binary.ply", neg)
put("ply_negative_list_count_ascii.ply", ply_header("ascii", 3, 1) + b"0 0 0\n1 0 0\n0 1 0\n-1 0 1 2\n")
huge = ply_header("binary_little_endian", 3, 1, count="uint")
huge += b"".join(struct.pack("<3f", *v) for v in TRI) + struct.pack("<I3i", 4_000_000_000, 0, 1, 2)
put("ply_huge_list_count.ply", huge)

# --- non-finite coordinates ------------------------------------------------------------------------
put("nan_coordinate.off", "OFF\n3 1 0\n0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n")
put("inf_coordinate.obj", "v 0 0 0\nv 1 inf 0\nv 0 1 0\nf 1 2 3\n")
# The PLY ASCII grammar has no NaN: a syntax error, not a non-finite one.
put("nan_coordinate_ascii.ply", ply_header("ascii", 3, 1) + b"0 0 0\n1 0 NaN\n0 1 0\n3 0 1 2\n")
put("nan_coordinate_binary_be.ply", ply_bin_tri(">", "binary_big_endian").replace(struct.pack(">3f", 0, 1, 0), struct.pack(">3f", 0, float("nan"), 0)))
put("inf_coordinate_binary.ply", ply_bin_tri().replace(struct.pack("<3f", 1, 0, 0), struct.pack("<3f", 1, float("inf"), 0)))
put("nan_coordinate_binary.stl", stl_bin([((0, 0, 0), (float("nan"), 0, 0), (0, 1, 0))]))
put("inf_coordinate_ascii.stl", STL_ASCII_TRI.replace("vertex 1 0 0", "vertex 1 -inf 0"))
put("unused_nan_vertex.off", "OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\nnan nan nan\n3 0 1 2\n")

# --- indices ------------------------------------------------------------------------------------
put("off_index_out_of_range.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 99999\n")
put("off_negative_index.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n")
put("obj_index_zero.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n")
put("obj_index_out_of_range.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n")
put("obj_relative_index_too_far.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n")
put("obj_index_beyond_u32.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999\n")
put("ply_index_out_of_range.ply", ply_header("ascii", 3, 1) + b"0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n")
put("ply_negative_index.ply", ply_header("ascii", 3, 1) + b"0 0 0\n1 0 0\n0 1 0\n3 0 -5 2\n")

# --- degenerate / empty results -----------------------------------------------------------------------
put("all_degenerate.off", "OFF\n4 3 0\n0 0 0\n1 0 0\n2 0 0\n3 0 0\n3 0 1 2\n3 1 2 3\n3 0 0 0\n")
put("all_degenerate_repeated_index.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 1 2\nf 2 3 3\n")
put("zero_faces.off", "OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n")
put("ply_point_cloud.ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n")
put("obj_vertices_only.obj", "v 0 0 0\nv 1 0 0\n")
put("stl_ascii_empty_solid.stl", "solid nothing\nendsolid nothing\n")
put("stl_binary_zero_triangles.stl", stl_bin([]))

# --- syntax ----------------------------------------------------------------------------------------
put("off_bad_number.off", "OFF\n3 1 0\n0 0 0\n1 0 zero\n0 1 0\n3 0 1 2\n")
put("off_binary_garbage_in_body.off", b"OFF\n3 1 0\n0 0 0\n\xff\xfe\xfd 0 0\n0 1 0\n3 0 1 2\n")
put("obj_face_two_vertices.obj", "v 0 0 0\nv 1 0 0\nf 1 2\n")
put("obj_vertex_two_coordinates.obj", "v 0 0\n")
put("stl_ascii_vertex_outside_loop.stl", "solid t\nfacet normal 0 0 1\nvertex 0 0 0\nendfacet\nendsolid t\n")
put("stl_ascii_two_vertex_loop.stl",
    "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nendloop\nendfacet\nendsolid t\n")
put("stl_binary_count_too_small.stl", stl_bin([TRI, TRI, TRI], count=1))
put("ply_bad_format_line.ply", b"ply\nformat cbor 1.0\nelement vertex 0\nend_header\n")
put("ply_ascii_bad_number.ply", ply_header("ascii", 3, 1) + b"0 0 0\n1 x 0\n0 1 0\n3 0 1 2\n")

# --- unsupported ------------------------------------------------------------------------------------
put("off_4d.off", "4OFF\n3 1 0\n0 0 0 0\n1 0 0 0\n0 1 0 0\n3 0 1 2\n")
put("off_binary.off", b"OFF BINARY\n" + struct.pack(">3i", 3, 1, 0))
put("noff_dimension_2.off", "nOFF\n2\n3 1 0\n0 0\n1 0\n0 1\n3 0 1 2\n")
put("ply_float_indices.ply", ply_header("ascii", 3, 1, index="float") + b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
put("ply_missing_z.ply",
    b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nelement face 1\n"
    b"property list uchar int vertex_indices\nend_header\n0 0\n1 0\n0 1\n3 0 1 2\n")
# A PLY without a vertex element is a malformed mesh (400), like one without faces.
put("ply_no_vertex_element.ply",
    b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n3 0 1 2\n")

# --- glTF 2.0 / GLB ---------------------------------------------------------------------------------
def gltf_doc(verts, idx=None, mode=4, nodes=None, extra=None):
    """(json dict, bin bytes): FLOAT VEC3 positions, optional UNSIGNED_INT indices, one mesh;
    `nodes` replaces the default single root node drawing mesh 0."""
    import json  # noqa: F401 (used by the callers through glb / gltf_json)
    pos = b"".join(struct.pack("<3f", *v) for v in verts)
    views = [{"buffer": 0, "byteOffset": 0, "byteLength": len(pos)}]
    accs = [{"bufferView": 0, "componentType": 5126, "type": "VEC3", "count": len(verts),
             "min": [0, 0, 0], "max": [1, 1, 1]}]
    prim = {"attributes": {"POSITION": 0}, "mode": mode}
    binary = pos
    if idx is not None:
        ib = struct.pack(f"<{len(idx)}I", *idx)
        views.append({"buffer": 0, "byteOffset": len(binary), "byteLength": len(ib)})
        accs.append({"bufferView": 1, "componentType": 5125, "type": "SCALAR", "count": len(idx)})
        prim["indices"] = 1
        binary += ib
    doc = {"asset": {"version": "2.0"}, "buffers": [{"byteLength": len(binary)}],
           "bufferViews": views, "accessors": accs, "meshes": [{"primitives": [prim]}],
           "nodes": nodes if nodes is not None else [{"mesh": 0}], "scenes": [{"nodes": [0]}],
           "scene": 0}
    doc.update(extra or {})
    return doc, binary


def glb(doc, binary, version=2, length=None):
    import json
    j = json.dumps(doc, separators=(",", ":")).encode()
    j += b" " * (-len(j) % 4)
    b = binary + b"\0" * (-len(binary) % 4)
    body = struct.pack("<I", len(j)) + b"JSON" + j
    if b:
        body += struct.pack("<I", len(b)) + b"BIN\0" + b
    total = 12 + len(body) if length is None else length
    return b"glTF" + struct.pack("<II", version, total) + body


def gltf_json(doc, binary, uri=None):
    import base64
    import json
    d = json.loads(json.dumps(doc))
    d["buffers"][0]["uri"] = uri if uri is not None else \
        "data:application/octet-stream;base64," + base64.b64encode(binary).decode()
    return json.dumps(d, separators=(",", ":")).encode()


def gltf_cases():
    """(name, bytes) of the glTF corpus; hostile.py sends some of these too."""
    out = []
    tri = gltf_doc(list(TRI), [0, 1, 2])
    out.append(("ok_single_triangle.glb", glb(*tri)))
    out.append(("ok_single_triangle_data_uri.gltf", gltf_json(*tri)))
    # a 2,000-node chain (each node translates by 1): deep, not recursive
    chain = [{"translation": [1, 0, 0], "children": [k + 1]} for k in range(1999)] + [{"mesh": 0}]
    out.append(("ok_glb_deep_hierarchy_2000.glb", glb(*gltf_doc(list(TRI), None, nodes=chain))))
    full = glb(*tri)
    out.append(("glb_truncated_header.glb", full[:10]))
    out.append(("glb_truncated_in_bin.glb", full[:-6]))
    out.append(("glb_total_length_below_header.glb", full[:8] + struct.pack("<I", 8) + full[12:]))
    out.append(("glb_version_1.glb", glb(*tri, version=1)))
    d, b = gltf_doc(list(TRI), [0, 1, 2])
    d["accessors"][0]["count"] = 2 ** 40
    out.append(("glb_accessor_count_2pow40.glb", glb(d, b)))
    d, b = gltf_doc(list(TRI), [0, 1, 2])
    d["accessors"][0]["count"] = 1000000
    out.append(("glb_accessor_count_beyond_view.glb", glb(d, b)))
    d, b = gltf_doc(list(TRI), [0, 1, 2])
    d["bufferViews"][0]["byteOffset"] = 2 ** 64 - 8
    out.append(("glb_view_offset_2pow64.glb", glb(d, b)))
    d, b = gltf_doc(list(TRI), [0, 1, 2])
    d["buffers"][0]["byteLength"] = len(b) + 4
    out.append(("gltf_data_uri_shorter_than_byte_length.gltf", gltf_json(d, b)))
    out.append(("gltf_external_uri.gltf", gltf_json(*tri, uri="triangle.bin")))
    out.append(("glb_node_cycle.glb", glb(*gltf_doc(list(TRI), [0, 1, 2], nodes=[
        {"mesh": 0, "children": [1]}, {"children": [0]}]))))
    out.append(("glb_index_out_of_range.glb", glb(*gltf_doc(list(TRI), [0, 1, 7]))))
    out.append(("glb_points_only.glb", glb(*gltf_doc(list(TRI), None, mode=0))))
    out.append(("glb_requires_draco.glb", glb(*gltf_doc(list(TRI), [0, 1, 2], extra={
        "extensionsRequired": ["KHR_draco_mesh_compression"],
        "extensionsUsed": ["KHR_draco_mesh_compression"]}))))
    return out


for _name, _data in gltf_cases():
    put(_name, _data)

# --- OFF headers glued to the keyword (ModelNet), point clouds ---------------------------------------
put("ok_off_counts_glued_to_keyword.off", "OFF3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
put("off_glued_count_2pow31.off", "OFF2147483648 1 0\n0 0 0\n")
put("off_glued_count_2pow64_overflows.off", "OFF18446744073709551616 1 0\n")
put("off_points_zero_faces.off", "OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n")
put("ply_points_no_face_element.ply",
    b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
    b"end_header\n0 0 0\n1 0 0\n0 1 0\n")


if __name__ == "__main__":
    for name, data in FILES.items():
        with open(os.path.join(HERE, name), "wb") as f:
            f.write(data)
    print(len(FILES), "files")
