#!/usr/bin/env python3
"""Hostile inputs over HTTP against a real `tdsearch serve` (python3 standard library only).

Starts the server on 127.0.0.1 port 0 with a temporary data directory and a small config
(16 MiB body limit, 5 s upload deadline, 1 worker), then sends each adversarial request below
and records: HTTP status, error code, wall time, the outcome of the job when the upload was
accepted (ready / failed + reason), and the server's RSS afterwards (/proc/PID/status VmRSS).
After every case it checks that the server is still up (/healthz). Prints a markdown table and
exits non-zero when a case got an unexpected status, took longer than its time bound, or the
server died.

    python3 scripts/reliability/hostile.py [--bin target/release/tdsearch] [--only NAME] [--keep]

Every case lists the statuses it may get. "202" means the input is a valid (if odd) mesh: it is
stored and its job must then end (ready, or failed with a reason) within the job bound.
"""

import argparse
import gzip
import json
import os
import shutil
import socket
import struct
import sys
import tempfile
import time
import zlib

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import harness as H  # noqa: E402

BODY_LIMIT = 16 * 1024 * 1024
UPLOAD_DEADLINE = 5
CONFIG = f"""
[server]
max_body_bytes = {BODY_LIMIT}
upload_deadline_secs = {UPLOAD_DEADLINE}
request_timeout_secs = 30
[workers]
count = 1
"""

# ------------------------------------------------------------------ mesh builders

TETRA_V = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)]
TETRA_F = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]


def off(verts, faces, header=None):
    head = header if header is not None else f"{len(verts)} {len(faces)} 0"
    body = "OFF\n" + head + "\n"
    body += "".join(f"{x} {y} {z}\n" for x, y, z in verts)
    body += "".join(f"{len(f)} " + " ".join(str(i) for i in f) + "\n" for f in faces)
    return body.encode()


def ply_ascii(verts, faces, vcount=None, fcount=None, extra_header=""):
    vc = len(verts) if vcount is None else vcount
    fc = len(faces) if fcount is None else fcount
    h = ("ply\nformat ascii 1.0\n"
         f"element vertex {vc}\nproperty float x\nproperty float y\nproperty float z\n"
         f"{extra_header}"
         f"element face {fc}\nproperty list uchar int vertex_indices\nend_header\n")
    body = "".join(f"{x} {y} {z}\n" for x, y, z in verts)
    body += "".join(f"{len(f)} " + " ".join(str(i) for i in f) + "\n" for f in faces)
    return (h + body).encode()


def ply_binary(verts, faces, vcount=None, fcount=None, list_count=None, count_type="uchar"):
    vc = len(verts) if vcount is None else vcount
    fc = len(faces) if fcount is None else fcount
    h = ("ply\nformat binary_little_endian 1.0\n"
         f"element vertex {vc}\nproperty float x\nproperty float y\nproperty float z\n"
         f"element face {fc}\nproperty list {count_type} int vertex_indices\nend_header\n")
    out = bytearray(h.encode())
    for v in verts:
        out += struct.pack("<3f", *v)
    fmt = {"uchar": "<B", "int": "<i", "uint": "<I"}[count_type]
    for f in faces:
        out += struct.pack(fmt, len(f) if list_count is None else list_count)
        out += struct.pack(f"<{len(f)}i", *f)
    return bytes(out)


def obj(verts, faces):
    s = "".join(f"v {x} {y} {z}\n" for x, y, z in verts)
    s += "".join("f " + " ".join(str(i) for i in f) + "\n" for f in faces)
    return s.encode()


def stl_binary(tris, count=None):
    out = bytearray(b"binary stl written by hostile.py".ljust(80, b" "))
    out += struct.pack("<I", len(tris) if count is None else count)
    for t in tris:
        out += struct.pack("<3f", 0, 0, 0)
        for p in t:
            out += struct.pack("<3f", *p)
        out += b"\0\0"
    return bytes(out)


def stl_ascii(tris):
    s = "solid t\n"
    for t in tris:
        s += "facet normal 0 0 0\nouter loop\n"
        s += "".join(f"vertex {x} {y} {z}\n" for x, y, z in t)
        s += "endloop\nendfacet\n"
    return (s + "endsolid t\n").encode()


def tetra_tris():
    return [tuple(TETRA_V[i] for i in f) for f in TETRA_F]


def sphere():
    v, f = H.uv_sphere(12, 16)
    return v, f


def many_components(n):
    verts, faces = [], []
    for c in range(n):
        ox = (c % 100) * 3.0
        oy = (c // 100) * 3.0
        base = len(verts)
        verts += [(x + ox, y + oy, z) for x, y, z in TETRA_V]
        faces += [tuple(base + i for i in f) for f in TETRA_F]
    return verts, faces


def nonmanifold_fan(n):
    """n triangles sharing the one edge (0, 1): a 'book' with n pages."""
    import math
    verts = [(0, 0, 0), (0, 0, 1)]
    faces = []
    for k in range(n):
        a = 2 * math.pi * k / n
        verts.append((math.cos(a), math.sin(a), 0.5))
        faces.append((0, 1, 2 + k))
    return verts, faces


def gzip_bomb(uncompressed_bytes):
    co = zlib.compressobj(9, zlib.DEFLATED, 31)  # gzip wrapper
    chunk = b"\0" * (1 << 20)
    parts = []
    for _ in range(uncompressed_bytes >> 20):
        parts.append(co.compress(chunk))
    parts.append(co.flush())
    return b"".join(parts)


def mesh_corpus():
    """crates/mesh/tests/corpus/make_corpus.py as a module: its glTF builders (gltf_doc, glb,
    gltf_json) and gltf_cases(), so the service sees the same hostile files the reader's own
    corpus test reads."""
    import importlib.util
    path = os.path.join(H.REPO, "crates", "mesh", "tests", "corpus", "make_corpus.py")
    spec = importlib.util.spec_from_file_location("make_corpus", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# ------------------------------------------------------------------ raw socket requests

def raw_exchange(port, head, chunks=(), delay=0.0, timeout=40.0, half_close=False):
    """Sends `head` then each chunk (sleeping `delay` between), reads the answer until the server
    closes or the response is complete. Returns (status or None, headers, body, seconds, note)."""
    t0 = time.time()
    s = socket.create_connection(("127.0.0.1", port), timeout=timeout)
    note = ""
    try:
        s.sendall(head)
        for c in chunks:
            if delay:
                time.sleep(delay)
            try:
                s.sendall(c)
            except OSError as e:  # the server answered early and closed: expected for limits
                note = f"send stopped: {e.__class__.__name__}"
                break
            if time.time() - t0 > timeout:
                note = "client gave up sending"
                break
        if half_close:
            s.shutdown(socket.SHUT_WR)
        data = b""
        s.settimeout(max(1.0, timeout - (time.time() - t0)))
        while True:
            try:
                b = s.recv(65536)
            except socket.timeout:
                note = (note + "; " if note else "") + "no answer before client timeout"
                break
            except OSError as e:
                note = (note + "; " if note else "") + f"recv: {e.__class__.__name__}"
                break
            if not b:
                break
            data += b
            if _complete(data):
                break
    finally:
        s.close()
    dt = time.time() - t0
    return _parse(data) + (dt, note)


def _complete(data):
    if b"\r\n\r\n" not in data:
        return False
    head, body = data.split(b"\r\n\r\n", 1)
    for line in head.split(b"\r\n")[1:]:
        k, _, v = line.partition(b":")
        if k.strip().lower() == b"content-length":
            return len(body) >= int(v.strip())
    return False


def _parse(data):
    if not data.startswith(b"HTTP/"):
        return None, {}, data[:200]
    head, _, body = data.partition(b"\r\n\r\n")
    lines = head.split(b"\r\n")
    status = int(lines[0].split()[1])
    hdrs = {}
    for line in lines[1:]:
        k, _, v = line.partition(b":")
        hdrs[k.strip().lower().decode()] = v.strip().decode("latin-1")
    if hdrs.get("transfer-encoding", "").lower() == "chunked":
        body = _dechunk(body)
    try:
        body = json.loads(body)
    except ValueError:
        pass
    return status, hdrs, body


def _dechunk(b):
    out = b""
    while b:
        line, _, rest = b.partition(b"\r\n")
        try:
            n = int(line.split(b";")[0], 16)
        except ValueError:
            break
        if n == 0:
            break
        out += rest[:n]
        b = rest[n + 2:]
    return out


def http_head(method, path, headers):
    lines = [f"{method} {path} HTTP/1.1", "Host: 127.0.0.1"] + [f"{k}: {v}" for k, v in headers]
    return ("\r\n".join(lines) + "\r\n\r\n").encode()


def chunked(data, size=65536):
    for i in range(0, len(data), size):
        part = data[i:i + size]
        yield f"{len(part):x}\r\n".encode() + part + b"\r\n"
    yield b"0\r\n\r\n"


def multipart(fields, boundary="hostileBOUNDARY42"):
    out = bytearray()
    for name, filename, ctype, data in fields:
        out += f"--{boundary}\r\n".encode()
        disp = f'form-data; name="{name}"'
        if filename:
            disp += f'; filename="{filename}"'
        out += f"Content-Disposition: {disp}\r\n".encode()
        if ctype:
            out += f"Content-Type: {ctype}\r\n".encode()
        out += b"\r\n" + data + b"\r\n"
    out += f"--{boundary}--\r\n".encode()
    return bytes(out), f"multipart/form-data; boundary={boundary}"


# ------------------------------------------------------------------ the cases

M4XX = {400}
# Input that parses but has nothing to describe (no area, no points, no faces of 3 distinct
# vertices): refused at upload with 422 `undescribable_mesh` since issue 11 (before: 400, or
# 202 and a late `failed`).
NOTHING = {400, 422}
BIG = {400, 413}
ACCEPT = {202}


def cases():
    """(name, kind, payload, expected statuses, time bound s, note). kind: 'upload' (raw body
    POST /v1/shapes with the given query and headers), 'raw' (socket-level function), 'get',
    'search'."""
    sv, sf = sphere()
    c = []

    def up(name, body, fmt, exp, bound=10, note="", headers=None):
        q = f"?format={fmt}" if fmt else ""
        c.append((name, "upload", (q, body, headers or {}), exp, bound, note))

    tv, tf = TETRA_V, TETRA_F
    # controls
    up("control: valid sphere OFF", H.off_text(sv, sf), "off", ACCEPT, note="must become ready")
    up("control: valid tetra PLY ascii", ply_ascii(tv, tf), "ply", ACCEPT)
    # OFF
    up("OFF empty body", b"", "off", M4XX)
    up("OFF header keyword only", b"OFF\n", "off", M4XX)
    up("OFF counts 2^31 vertices", off(tv, tf, header="2147483648 4 0"), "off", BIG)
    up("OFF counts 2^31 faces", off(tv, tf, header="4 2147483648 0"), "off", BIG)
    up("OFF counts 2^64+1", off(tv, tf, header="18446744073709551617 4 0"), "off", BIG)
    up("OFF negative counts", off(tv, tf, header="-1 -1 0"), "off", M4XX)
    full = off(sv, sf)
    up("OFF truncated in vertices", full[: len(full) // 4], "off", M4XX)
    up("OFF truncated in faces", full[: len(full) * 9 // 10], "off", M4XX)
    up("OFF NaN coordinate", off([(float("nan"), 0, 0)] + tv[1:], tf), "off", M4XX)
    up("OFF inf coordinate", off([(float("inf"), 0, 0)] + tv[1:], tf), "off", M4XX)
    up("OFF 1e308 coordinates (area overflows)",
       off([(x * 1e308, y * 1e308, z * 1e308) for x, y, z in tv], tf), "off", NOTHING | {202},
       note="finite input whose areas overflow: 400, or accepted and the job fails")
    up("OFF index out of range", off(tv, [(0, 1, 4)] + tf[1:]), "off", M4XX)
    up("OFF index 2^32", off(tv, [(0, 1, 4294967296)] + tf[1:]), "off", M4XX)
    up("OFF negative index", off(tv, [(0, 1, -1)] + tf[1:]), "off", M4XX)
    up("OFF face arity 2^31", off(tv, tf).replace(b"\n3 0 2 1", b"\n2147483648 0 2 1"), "off",
       M4XX)
    up("OFF face arity -3", off(tv, tf).replace(b"\n3 0 2 1", b"\n-3 0 2 1"), "off", M4XX)
    up("OFF face arity 0", off(tv, tf).replace(b"\n3 0 2 1", b"\n0"), "off", {400, 202},
       note="an empty face: rejected or dropped")
    up("OFF non-numeric token", off(tv, tf).replace(b"1 0 0", b"1 zero 0", 1), "off", M4XX)
    up("OFF zero vertices zero faces", b"OFF\n0 0 0\n", "off", NOTHING)
    up("OFF single triangle", off(tv[:3], [(0, 1, 2)]), "off", {400, 202},
       note="valid but tiny: rejected, or accepted and the job ends")
    deg = b"OFF\n3 1000000 0\n0 0 0\n1 0 0\n0 1 0\n" + b"3 0 0 0\n" * 1_000_000
    up("OFF a million degenerate faces (8 MB)", deg, "off", NOTHING | {202}, bound=20,
       note="every face degenerate: no faces left")
    up("OFF all vertices coincident", off([(1, 1, 1)] * 4, tf), "off", NOTHING | {202})
    up("OFF non-manifold fan: 300 pages on one edge", off(*nonmanifold_fan(300)), "off",
       {400, 202})
    mv, mf = many_components(3000)
    up("OFF 3000 disjoint tetrahedra (12k v)", off(mv, mf), "off", {400, 202}, bound=15,
       note="3000 zero eigenvalues")
    up("OFF one 2 MB token", b"OFF\n4 4 0\n" + b"1" * (2 << 20) + b" 0 0\n", "off", M4XX)
    up("OFF 'OFF BINARY' header", b"OFF BINARY\n" + os.urandom(200), "off", {400, 415})
    up("OFF NUL bytes", b"OFF\n4 4 0\n\0\0\0\0\0\0", "off", M4XX)
    up("OFF invalid UTF-8", b"OFF\n4 4 0\n\xff\xfe\xfd 0 0\n", "off", M4XX)
    # PLY
    tiny = ply_ascii(tv, tf)
    up("PLY header only, no end_header", b"ply\nformat ascii 1.0\n", "ply", M4XX)
    up("PLY 1 MB of comments, no end_header",
       b"ply\nformat ascii 1.0\n" + b"comment aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa\n" * 20000,
       "ply", M4XX)
    up("PLY vertex count 2^31 (ascii)", ply_ascii(tv, tf, vcount=2**31), "ply", BIG)
    up("PLY face count 2^31 (binary)", ply_binary(tv, tf, fcount=2**31), "ply", BIG)
    up("PLY vertex count 2^32+4 (binary)", ply_binary(tv, tf, vcount=2**32 + 4), "ply", BIG)
    up("PLY negative int list count (binary)", ply_binary(tv, tf, list_count=-1,
                                                          count_type="int"), "ply", M4XX)
    up("PLY list count 255, truncated (binary)", ply_binary(tv, tf[:1], list_count=255), "ply",
       M4XX)
    up("PLY truncated binary body", ply_binary(sv, sf)[:3000], "ply", M4XX)
    up("PLY ascii NaN", ply_ascii([(float("nan"), 0, 0)] + tv[1:], tf), "ply", M4XX)
    up("PLY ascii index out of range", ply_ascii(tv, [(0, 1, 7)] + tf[1:]), "ply", M4XX)
    up("PLY no vertex element",
       b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\n"
       b"end_header\n3 0 1 2\n", "ply", NOTHING)
    up("PLY no face element",
       b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
       b"property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n", "ply", NOTHING)
    up("PLY format binary_middle_endian", tiny.replace(b"ascii", b"binary_middle_endian"), "ply",
       M4XX)
    up("PLY unknown property type", tiny.replace(b"property float y", b"property quad y"), "ply",
       M4XX)
    up("PLY 5000 extra vertex properties", ply_ascii(tv, tf, extra_header="".join(
        f"element junk{i} 0\nproperty float p\n" for i in range(5000))), "ply", {400, 202, 413})
    up("PLY list of 10^6 indices in one face",
       ply_binary(tv, [(0, 1, 2) * 333_333 + (3,)], count_type="int"), "ply", {400, 202, 413},
       note="a 10^6-gon: rejected or triangulated within limits")
    up("PLY declared ascii, binary body",
       ply_binary(tv, tf).replace(b"binary_little_endian", b"ascii"), "ply", M4XX)
    # OBJ
    up("OBJ empty", b"", "obj", M4XX)
    up("OBJ face uses index 0", obj(tv, [(0, 1, 2)]), "obj", M4XX)
    up("OBJ relative index beyond start", obj(tv, [(-9, -1, -2)]), "obj", M4XX)
    up("OBJ NaN coordinate", obj([(float("nan"), 0, 0)] + tv[1:], [(1, 2, 3)]), "obj", M4XX)
    up("OBJ index 2^31", obj(tv, [(1, 2, 2**31)]), "obj", M4XX)
    up("OBJ index 10^30 (overflow)", obj(tv, [(1, 2, 10**30)]), "obj", M4XX)
    up("OBJ faces but no vertices", b"f 1 2 3\nf 2 3 4\n", "obj", M4XX)
    up("OBJ garbage lines only", b"hello world\nthis is not obj\n" * 100, "obj", NOTHING)
    up("OBJ quads (valid)", obj([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1),
                                 (1, 0, 1), (1, 1, 1), (0, 1, 1)],
                                [(1, 4, 3, 2), (5, 6, 7, 8), (1, 2, 6, 5), (2, 3, 7, 6),
                                 (3, 4, 8, 7), (4, 1, 5, 8)]), "obj", ACCEPT,
       note="a cube of quads: valid")
    # STL
    tt = tetra_tris()
    up("STL binary count 2^31, 4 triangles", stl_binary(tt, count=2**31), "stl", BIG)
    up("STL binary count 0xFFFFFFFF", stl_binary(tt, count=0xFFFFFFFF), "stl", BIG)
    up("STL binary truncated (100 declared, 4 sent)", stl_binary(tt, count=100), "stl", M4XX)
    up("STL binary header only (80 bytes)", b"\0" * 80, "stl", M4XX)
    up("STL binary NaN vertex", stl_binary([((float("nan"), 0, 0),) + tt[0][1:]] + tt[1:]),
       "stl", M4XX)
    up("STL ascii truncated", stl_ascii(tt)[:60], "stl", M4XX)
    up("STL binary whose header starts with 'solid'",
       b"solid " + stl_binary(tt)[6:], "stl", ACCEPT,
       note="classic detection pitfall: a valid binary STL")
    up("STL ascii with 2 vertices in a facet", stl_ascii(tt).replace(b"vertex 0 0 0\n", b"", 1),
       "stl", M4XX)
    # glTF 2.0 / GLB (builders shared with crates/mesh/tests/corpus/make_corpus.py)
    mc = mesh_corpus()
    flat = [i for f in sf for i in f]
    sphere_doc = mc.gltf_doc(sv, flat)
    up("control: valid sphere GLB", mc.glb(*sphere_doc), "glb", ACCEPT, note="must become ready")
    up("control: valid sphere glTF, data: URI buffer", mc.gltf_json(*sphere_doc), "gltf", ACCEPT)
    corpus = dict(mc.gltf_cases())
    for name, exp in [("glb_truncated_header.glb", M4XX), ("glb_truncated_in_bin.glb", M4XX),
                      ("glb_total_length_below_header.glb", M4XX),
                      ("glb_version_1.glb", {400, 415}),
                      ("glb_accessor_count_2pow40.glb", BIG),
                      ("glb_accessor_count_beyond_view.glb", M4XX),
                      ("glb_view_offset_2pow64.glb", M4XX),
                      ("gltf_data_uri_shorter_than_byte_length.gltf", M4XX),
                      ("gltf_external_uri.gltf", {400, 415}),
                      ("glb_node_cycle.glb", M4XX), ("glb_index_out_of_range.glb", M4XX),
                      ("glb_requires_draco.glb", {400, 415})]:
        up(f"glTF corpus {name}", corpus[name], name.rsplit(".", 1)[1], exp)
    full = mc.glb(*sphere_doc)
    up("GLB total length 0xFFFFFFFF", full[:8] + struct.pack("<I", 0xFFFFFFFF) + full[12:], "glb",
       M4XX)
    up("GLB JSON chunk length 0xFFFFFFFF", full[:12] + struct.pack("<I", 0xFFFFFFFF) + full[16:],
       "glb", M4XX)
    d, b = mc.gltf_doc(sv, flat)
    d["accessors"][1]["count"] = 3 * 10**9
    up("GLB index count 3e9 (faces over the limit)", mc.glb(d, b), "glb", BIG)
    d, b = mc.gltf_doc(sv, flat)
    d["buffers"][0]["byteLength"] = 2**62
    up("glTF data: URI of the wrong length (byteLength 2^62)", mc.gltf_json(d, b), "gltf", M4XX)
    up("glTF data: URI of 8 MB that is not base64",
       mc.gltf_json(*sphere_doc, uri="data:application/octet-stream;base64," + "!" * (8 << 20)),
       "gltf", M4XX, bound=15)
    chain = [{"translation": [0.001, 0, 0], "children": [k + 1]} for k in range(99_999)]
    up("GLB 100,000-node chain (deep hierarchy)",
       mc.glb(*mc.gltf_doc(sv, flat, nodes=chain + [{"mesh": 0}])), "glb", ACCEPT, bound=15,
       note="iterative walk: no stack overflow")
    fanout = [{"children": list(range(1, 40_001))}] + [{"mesh": 0}] * 40_000
    up("GLB 40,000 nodes instancing one sphere (vertex limit summed over copies)",
       mc.glb(*mc.gltf_doc(sv, flat, nodes=fanout)), "glb", BIG, bound=15,
       note=f"{40_000 * len(sv)} vertices drawn from a small file")
    deep = b'{"asset":{"version":"2.0","extras":' + b"[" * 100_000 + b"]" * 100_000 + b"}}"
    deep += b" " * (-len(deep) % 4)
    up("GLB JSON nested 100k deep in asset.extras",
       b"glTF" + struct.pack("<III", 2, 20 + len(deep), len(deep)) + b"JSON" + deep, "glb", NOTHING,
       note="serde_json recursion limit")
    up("GLB points only (a point cloud of the sphere's vertices)",
       mc.glb(*mc.gltf_doc(sv, None, mode=0)), "glb", {400, 202},
       note="400 from read_mesh; a point cloud once the server reads geometry")
    # OFF headers glued to the keyword (ModelNet), point clouds
    up("OFF counts glued to the keyword (ModelNet 'OFF3514 3546 0')",
       H.off_text(sv, sf).replace(b"OFF\n", b"OFF", 1), "off", ACCEPT)
    up("OFF glued count 2^31", off(tv, tf, header="").replace(b"OFF\n\n", b"OFF2147483648 4 0\n"),
       "off", BIG)
    up("OFF glued count 2^64+1",
       off(tv, tf, header="").replace(b"OFF\n\n", b"OFF18446744073709551617 4 0\n"), "off", BIG)
    up("OFF glued count with garbage 'OFF12x 4 0'",
       off(tv, tf, header="").replace(b"OFF\n\n", b"OFF12x 4 0\n"), "off", M4XX)
    up("OFF point cloud (sphere vertices, 0 faces)", off(sv, []), "off", {400, 202},
       note="400 from read_mesh; a point cloud once the server reads geometry")
    # format declaration
    # tdsearch_mesh::read_mesh: the content is detected first; the declared format is a hint
    # used only for content it does not recognise.
    up("declared format contradicts content: OFF body as ?format=ply", H.off_text(sv, sf), "ply",
       ACCEPT, note="content wins (read_mesh detects first)")
    up("declared format contradicts content: PLY body as ?format=stl", tiny, "stl", ACCEPT,
       note="content wins")
    up("unrecognised content with ?format=off (hint used)", b"3 0 1 2\n" * 10, "off", NOTHING)
    up("unknown ?format=xyz", tiny, "xyz", {415})
    up("unknown Content-Type, no ?format", tiny, None, {415},
       headers={"Content-Type": "application/x-unknown-mesh"})
    up("random bytes, no format", os.urandom(4096), None, {400, 415},
       headers={"Content-Type": "application/octet-stream"})
    up("Content-Type model/stl with OFF body", H.off_text(sv, sf), None, ACCEPT,
       headers={"Content-Type": "model/stl"}, note="content wins")
    # transport
    c.append(("gzip bomb: 1 GiB of zeros as 1 MB, Content-Encoding: gzip", "raw",
              ("gzip", None), {400, 413, 415}, 20, "decompressed (then limited) or refused"))
    c.append(("gzip bomb of OFF text (header + 200 MB of spaces)", "raw", ("gzipoff", None),
              {400, 413, 415}, 20, ""))
    c.append(("body over the limit, with Content-Length", "raw", ("over_cl", None), {413}, 10, ""))
    c.append(("Content-Length 10^12 declared, nothing sent", "raw", ("huge_cl", None), {413}, 10,
              "must answer from the header alone"))
    c.append(("chunked body over the limit (no length)", "raw", ("over_chunked", None), {413},
              10, ""))
    c.append(("chunked valid mesh (no length)", "raw", ("chunked_ok", None), ACCEPT, 10, ""))
    c.append(("Content-Length 1000, 10 bytes sent, half-close", "raw", ("short_cl", None),
              {400, None}, 10, "400 or connection closed"))
    c.append((f"slow-loris body: 1 byte / 0.5 s for {UPLOAD_DEADLINE * 3} s", "raw",
              ("slowloris_body", None), {408}, UPLOAD_DEADLINE + 5, "upload deadline"))
    c.append(("slow-loris headers: a header line every 2 s", "raw", ("slowloris_head", None),
              {None, 408, 400, 431}, 45, "closed by the server, or not (finding)"))
    c.append(("200 idle connections, then a normal request", "raw", ("idle_flood", None),
              {200}, 10, "the normal request must still be served"))
    c.append(("64 KB header value", "raw", ("big_header", None), {200, 431, 400, None}, 10,
              "within hyper's header buffer: served"))
    c.append(("1 MB header value", "raw", ("huge_header", None), {431, 400, None}, 10,
              "over hyper's header buffer: refused or closed"))
    c.append(("malformed multipart (no closing boundary)", "raw", ("mp_broken", None), M4XX, 10,
              ""))
    c.append(("multipart without a file field", "raw", ("mp_nofile", None), {400, 422}, 10, ""))
    c.append(("multipart with a malformed mesh file", "raw", ("mp_badmesh", None), M4XX, 10, ""))
    # other endpoints
    c.append(("GET /v1/shapes/../../etc/passwd (encoded)", "get",
              "/v1/shapes/..%2F..%2Fetc%2Fpasswd", {404, 400}, 5, ""))
    c.append(("GET unknown 32-hex id", "get", "/v1/shapes/" + "0" * 31 + "1", {404}, 5, ""))
    c.append(("GET 33-hex id", "get", "/v1/shapes/" + "a" * 33, {404, 400}, 5, ""))
    c.append(("GET /v1/jobs/-1", "get", "/v1/jobs/-1", {404, 400, 422}, 5, ""))
    c.append(("similar k=0", "similar", "k=0", {422}, 5, ""))
    c.append(("similar k=10^9", "similar", "k=1000000000", {422}, 5, ""))
    c.append(("similar k=-1", "similar", "k=-1", {422}, 5, ""))
    c.append(("similar k=abc", "similar", "k=abc", {422}, 5, ""))
    c.append(("search JSON descriptor of length 3", "search",
              json.dumps({"descriptor": [1, 2, 3]}).encode(), {422, 400}, 5, ""))
    c.append(("search JSON with NaN token", "search", b'{"descriptor": [NaN' + b", 0" * 127 + b"]}",
              {400, 422}, 5, ""))
    c.append(("search JSON nested 100k deep", "search", b"[" * 100_000 + b"]" * 100_000,
              {400, 422, 415}, 5, "serde_json recursion limit"))
    return c


def run_raw(port, key):
    sv, sf = sphere()
    mesh = H.off_text(sv, sf)
    up = "/v1/shapes?format=off"
    if key == "gzip":
        bomb = gzip_bomb(1 << 30)
        head = http_head("POST", up, [("Content-Encoding", "gzip"),
                                      ("Content-Length", len(bomb))])
        return raw_exchange(port, head, [bomb], timeout=30) + (len(bomb),)
    if key == "gzipoff":
        co = zlib.compressobj(9, zlib.DEFLATED, 31)
        parts = [co.compress(b"OFF\n4 4 0\n")]
        blank = b" " * (1 << 20)
        for _ in range(200):
            parts.append(co.compress(blank))
        parts.append(co.flush())
        bomb = b"".join(parts)
        head = http_head("POST", up, [("Content-Encoding", "gzip"),
                                      ("Content-Length", len(bomb))])
        return raw_exchange(port, head, [bomb], timeout=30) + (len(bomb),)
    if key == "over_cl":
        n = BODY_LIMIT + 1
        body = b"OFF\n" + b" " * (n - 4)
        head = http_head("POST", up, [("Content-Length", n)])
        return raw_exchange(port, head, [body[i:i + (1 << 20)] for i in range(0, n, 1 << 20)],
                            timeout=30) + (n,)
    if key == "huge_cl":
        head = http_head("POST", up, [("Content-Length", 10**12)])
        return raw_exchange(port, head, [], timeout=10) + (0,)
    if key == "over_chunked":
        n = BODY_LIMIT + 1024
        body = b"OFF\n" + b" " * (n - 4)
        head = http_head("POST", up, [("Transfer-Encoding", "chunked")])
        return raw_exchange(port, head, list(chunked(body, 1 << 20)), timeout=30) + (n,)
    if key == "chunked_ok":
        head = http_head("POST", up, [("Transfer-Encoding", "chunked")])
        return raw_exchange(port, head, list(chunked(mesh, 1000)), timeout=30) + (len(mesh),)
    if key == "short_cl":
        head = http_head("POST", up, [("Content-Length", 1000)])
        return raw_exchange(port, head, [mesh[:10]], half_close=True, timeout=10) + (10,)
    if key == "slowloris_body":
        head = http_head("POST", up, [("Content-Length", len(mesh))])
        n = UPLOAD_DEADLINE * 3 * 2
        return raw_exchange(port, head, [mesh[i:i + 1] for i in range(n)], delay=0.5,
                            timeout=UPLOAD_DEADLINE + 8) + (n,)
    if key == "slowloris_head":
        head = b"POST /v1/shapes?format=off HTTP/1.1\r\nHost: 127.0.0.1\r\n"
        lines = [f"X-Slow-{i}: {i}\r\n".encode() for i in range(30)]
        return raw_exchange(port, head, lines, delay=2.0, timeout=45) + (0,)
    if key == "idle_flood":
        socks = []
        for _ in range(200):
            s = socket.create_connection(("127.0.0.1", port), timeout=5)
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")  # never finished
            socks.append(s)
        try:
            st, hd, body, dt = H.request(port, "GET", "/healthz", timeout=10)
        finally:
            for s in socks:
                s.close()
        return st, hd, body, dt, "", 0
    if key in ("big_header", "huge_header"):
        n = 65536 if key == "big_header" else 1 << 20
        head = http_head("GET", "/healthz", [("X-Big", "a" * n)])
        return raw_exchange(port, head, [], timeout=10) + (n,)
    if key.startswith("mp_"):
        if key == "mp_broken":
            body, ctype = multipart([("file", "m.off", "application/octet-stream", mesh)])
            body = body[: -len(b"--hostileBOUNDARY42--\r\n")]
        elif key == "mp_nofile":
            body, ctype = multipart([("name", None, None, b"just a name")])
        else:
            body, ctype = multipart([("file", "m.off", "application/octet-stream",
                                      b"OFF\n4 4 0\n1 2\n")])
        head = http_head("POST", "/v1/shapes", [("Content-Type", ctype),
                                                ("Content-Length", len(body))])
        return raw_exchange(port, head, [body], timeout=10) + (len(body),)
    raise ValueError(key)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--bin")
    ap.add_argument("--only", help="run only cases whose name contains this")
    ap.add_argument("--keep", action="store_true", help="keep the temp dir")
    ap.add_argument("--job-timeout", type=float, default=120.0)
    args = ap.parse_args()
    binary = H.find_binary(args.bin)
    tmp = tempfile.mkdtemp(prefix="tds-hostile-")
    cfg = os.path.join(tmp, "config.toml")
    with open(cfg, "w") as f:
        f.write(CONFIG)
    srv = H.Server(binary, os.path.join(tmp, "data"), config=cfg,
                   log_path=os.path.join(tmp, "server.log"))
    srv.start()
    print(f"# server pid {srv.proc.pid} port {srv.port} data {tmp}; RSS {srv.rss_kb()} kB",
          file=sys.stderr)
    # one ready shape for the /similar cases
    sv, sf = sphere()
    st, _, body, _ = H.request(srv.port, "POST", "/v1/shapes?format=off&wait=60",
                               body=H.off_text(*H.uv_sphere(10, 14)), timeout=90)
    ready_id = H.shape_id_of(body)
    if ready_id:
        H.wait_terminal(srv.port, ready_id, timeout=args.job_timeout)

    rows = []
    failures = 0
    for i, (name, kind, payload, expected, bound, note) in enumerate(cases(), 1):
        if args.only and args.only.lower() not in name.lower():
            continue
        size = 0
        outcome = ""
        extra = ""
        try:
            if kind == "upload":
                q, body, headers = payload
                size = len(body)
                st, hd, resp, dt = H.request(srv.port, "POST", "/v1/shapes" + q, body=body,
                                             headers=headers, timeout=bound + 30)
            elif kind == "raw":
                st, hd, resp, dt, extra, size = run_raw(srv.port, payload[0])
            elif kind == "get":
                st, hd, resp, dt = H.request(srv.port, "GET", payload, timeout=bound + 30)
            elif kind == "similar":
                st, hd, resp, dt = H.request(srv.port, "GET",
                                             f"/v1/shapes/{ready_id}/similar?{payload}",
                                             timeout=bound + 30)
            elif kind == "search":
                size = len(payload)
                st, hd, resp, dt = H.request(srv.port, "POST", "/v1/search?k=5", body=payload,
                                             headers={"Content-Type": "application/json"},
                                             timeout=bound + 30)
            else:
                raise ValueError(kind)
        except Exception as e:  # noqa: BLE001 - a transport failure is a result, not a crash
            st, hd, resp, dt = None, {}, b"", float("nan")
            extra = f"client: {e.__class__.__name__}: {e}"
        code = H.error_code(resp)
        if st in (200, 201, 202) and kind in ("upload", "raw"):
            sid = H.shape_id_of(resp)
            if sid:
                t0 = time.time()
                final = H.wait_terminal(srv.port, sid, timeout=args.job_timeout)
                outcome = f"{H.status_text(final)} ({time.time() - t0:.1f} s)"
                if isinstance(final, dict) and final.get("status") not in ("ready", "failed"):
                    outcome = "JOB DID NOT END: " + outcome
        alive = srv.alive()
        healthy = False
        if alive:
            try:
                healthy = H.request(srv.port, "GET", "/healthz", timeout=5)[0] == 200
            except OSError:
                healthy = False
        rss = srv.rss_kb()
        ok = (st in expected or (st in (200, 201) and 202 in expected)) and healthy and \
            (dt == dt and dt <= bound) and not outcome.startswith("JOB DID NOT END")
        if not ok:
            failures += 1
        msg = "".join(ch if ch.isprintable() and ord(ch) < 0x2000 else "?"
                      for ch in H.error_message(resp)[:70]).replace("|", "/")
        rows.append((i, name, size, "/".join(str(e) for e in sorted(expected, key=str)),
                     st, code, dt, outcome or msg, extra, rss, ok))
        print(f"[{i}] {name}: {st} {code} {dt:.2f}s {outcome} {extra} rss={rss}kB "
              f"{'ok' if ok else 'UNEXPECTED'}", file=sys.stderr)
        if not alive:
            print("SERVER DIED:\n" + srv.log_tail(), file=sys.stderr)
            break

    hwm = srv.hwm_kb()
    print(f"\nServer: `{binary}`, config: body limit {BODY_LIMIT} B, upload deadline "
          f"{UPLOAD_DEADLINE} s, 1 worker. Peak RSS (VmHWM) over the run: "
          f"{(hwm or 0) / 1024:.0f} MB. Server alive at the end: {srv.alive()}.\n")
    print("| # | case | bytes | expected | status | code | time s | outcome / message | RSS MB | ok |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for (i, name, size, exp, st, code, dt, outcome, extra, rss, ok) in rows:
        detail = outcome + (f" ({extra})" if extra else "")
        print(f"| {i} | {name} | {size} | {exp} | {st} | {code} | {dt:.2f} | "
              f"{detail.replace('|', '/')} | {(rss or 0) / 1024:.0f} | "
              f"{'yes' if ok else '**NO**'} |")
    print(f"\n{len(rows) - failures} passed, {failures} failed")
    srv.stop()
    if not args.keep:
        shutil.rmtree(tmp, ignore_errors=True)
    else:
        print(f"kept {tmp}", file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
