#!/usr/bin/env python3
"""A small client for the tdsearch HTTP API (docs/API.md), Python 3 standard library only.

Copy `TdsearchClient` into your code, or run this file against a server:

    python3 examples/client.py --server http://127.0.0.1:8080 demo
    python3 examples/client.py --server URL --api-key KEY demo   # server with server.api_keys
    python3 examples/client.py --server URL auth-check           # expects 401 without a key

`demo` makes three small meshes (OFF text, in memory), uploads them, waits for their
descriptors, searches, deletes them and exits 0; a failed check exits 1. Use a scratch server.
"""
import argparse
import json
import math
import os
import sys
import time
import urllib.error
import urllib.parse
import urllib.request
import uuid

# Content-Type of a raw mesh body, by file extension (or `fmt`).
MESH_TYPES = {
    "ply": "model/x-ply", "off": "model/x-off", "obj": "model/obj", "stl": "model/stl",
    "glb": "model/gltf-binary", "gltf": "model/gltf+json",
}


def _json_or_none(value):
    return None if value is None else json.dumps(value)


class TdsearchError(Exception):
    """An error answer: `{"error": {"code", "message"}}` with its HTTP status."""

    def __init__(self, status, code, message):
        super().__init__(f"HTTP {status} {code}: {message}")
        self.status, self.code, self.message = status, code, message


class ShapeFailed(Exception):
    """The server could not compute a shape's descriptor (its status is `failed`)."""

    def __init__(self, shape_id, reason):
        super().__init__(f"shape {shape_id} failed: {reason}")
        self.shape_id, self.reason = shape_id, reason


class TdsearchClient:
    """`TdsearchClient("http://127.0.0.1:8080", api_key=None)`; every method returns parsed JSON."""

    def __init__(self, base_url, api_key=None, timeout=120):
        self.base_url = base_url.rstrip("/")  # may carry server.base_path, e.g. http://h/tdsearch
        self.api_key, self.timeout = api_key, timeout

    def _request(self, method, path, query=None, body=None, content_type=None):
        url = self.base_url + path
        if query:  # a list of pairs: `label` may repeat
            url += "?" + urllib.parse.urlencode([(k, v) for k, v in query if v is not None])
        headers = {"Accept": "application/json"}
        if content_type:
            headers["Content-Type"] = content_type
        if self.api_key:  # only writes need it; sending it on reads is harmless
            headers["Authorization"] = f"Bearer {self.api_key}"
        req = urllib.request.Request(url, data=body, headers=headers, method=method)
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as resp:
                text = resp.read()
        except urllib.error.HTTPError as e:
            raw = e.read()
            try:
                err = json.loads(raw)["error"]
                code, message = err["code"], err["message"]
            except (ValueError, KeyError, TypeError):  # not the API's error body (a proxy?)
                code, message = "http_error", raw.decode("utf-8", "replace")[:200] or e.reason
            raise TdsearchError(e.code, code, message) from None
        return json.loads(text) if text else None  # DELETE answers 204 with no body

    @staticmethod
    def _read(path_or_bytes, fmt):
        """(bytes, file name, format) of a path or of bytes (with `fmt` naming their format)."""
        if isinstance(path_or_bytes, (bytes, bytearray)):
            return bytes(path_or_bytes), f"mesh.{fmt or 'bin'}", fmt
        with open(path_or_bytes, "rb") as f:
            data = f.read()
        file_name = os.path.basename(os.fspath(path_or_bytes))
        return data, file_name, fmt or os.path.splitext(file_name)[1].lstrip(".").lower()

    # --- shapes -------------------------------------------------------------------------

    def upload(self, path_or_bytes, name=None, label=None, metadata=None, fmt=None, wait=None):
        """POST /v1/shapes with the mesh as the raw body; name, label, metadata in the query.

        Answers `{shape_id, job_id, status, duplicate}` (202, or 200 when the same geometry is
        stored already); with `wait=SECONDS`, 201 and the finished `shape` when it is ready in time.
        """
        data, _, ext = self._read(path_or_bytes, fmt)
        query = [("format", fmt), ("name", name), ("label", label),
                 ("metadata", _json_or_none(metadata)), ("wait", wait)]
        # Neither a known extension nor `fmt`: application/octet-stream, the server detects it.
        ctype = MESH_TYPES.get(ext, "application/octet-stream")
        return self._request("POST", "/v1/shapes", query, data, ctype)

    def upload_multipart(self, path_or_bytes, name=None, label=None, metadata=None, fmt=None):
        """POST /v1/shapes as multipart/form-data: a `file` part and `name`/`label`/`metadata`."""
        data, file_name, fmt = self._read(path_or_bytes, fmt)
        boundary = uuid.uuid4().hex
        parts = []
        fields = {"name": name, "label": label, "metadata": _json_or_none(metadata)}
        for field, value in fields.items():
            if value is not None:
                parts.append(f'--{boundary}\r\nContent-Disposition: form-data; name="{field}"'
                             f"\r\n\r\n{value}\r\n".encode())
        parts.append(f'--{boundary}\r\nContent-Disposition: form-data; name="file"; '
                     f'filename="{file_name}"\r\nContent-Type: '
                     f'{MESH_TYPES.get(fmt, "application/octet-stream")}\r\n\r\n'.encode()
                     + data + b"\r\n")
        parts.append(f"--{boundary}--\r\n".encode())
        return self._request("POST", "/v1/shapes", body=b"".join(parts),
                             content_type=f"multipart/form-data; boundary={boundary}")

    def shape(self, shape_id):
        """GET /v1/shapes/{id}: status, metadata, and `descriptor.values` once ready."""
        return self._request("GET", f"/v1/shapes/{shape_id}")

    def wait_ready(self, shape_id, timeout=60.0, interval=0.2):
        """Polls the shape until `ready` (returns it) or `failed` (raises ShapeFailed)."""
        deadline = time.monotonic() + timeout
        while True:
            shape = self.shape(shape_id)
            if shape["status"] == "ready":
                return shape
            if shape["status"] == "failed":
                raise ShapeFailed(shape_id, shape.get("reason", "no reason given"))
            if time.monotonic() > deadline:
                raise TimeoutError(f"shape {shape_id} still {shape['status']} after {timeout} s")
            time.sleep(interval)

    def delete(self, shape_id):
        """DELETE /v1/shapes/{id} (204; 404 raises)."""
        self._request("DELETE", f"/v1/shapes/{shape_id}")

    def list_shapes(self, label=None, page_size=100):
        """Every stored shape (without descriptors), in id order, following the `next` cursor."""
        after = None
        while True:
            page = self._request("GET", "/v1/shapes",
                                 [("limit", page_size), ("label", label), ("after", after)])
            yield from page["items"]
            after = page.get("next")
            if not after:  # none after a short page; a full last page is followed by an empty one
                return

    # --- search -------------------------------------------------------------------------

    @staticmethod
    def _search_query(k, labels, exact):
        labels = [("label", label) for label in labels or ()]
        return [("k", k), *labels, ("exact", "true" if exact else None)]

    def similar(self, shape_id, k=10, labels=None, exact=False):
        """GET /v1/shapes/{id}/similar: `{query, descriptor_id, k, search, hits}` nearest first."""
        return self._request("GET", f"/v1/shapes/{shape_id}/similar",
                             self._search_query(k, labels, exact))

    def search_mesh(self, data, k=10, fmt=None, labels=None, exact=False):
        """POST /v1/search with a mesh body (nothing stored); the answer has its `descriptor`."""
        query = self._search_query(k, labels, exact) + [("format", fmt)]
        return self._request("POST", "/v1/search", query, data,
                             MESH_TYPES.get(fmt, "application/octet-stream"))

    def search_vector(self, values, k=10, labels=None, exact=False):
        """POST /v1/search with `{"descriptor": [128 numbers]}`."""
        body = json.dumps({"descriptor": list(values)}).encode()
        return self._request("POST", "/v1/search", self._search_query(k, labels, exact), body,
                             "application/json")


# --- the demo: meshes made here, as OFF text ----------------------------------------------

def icosphere(levels=2, scale=(1.0, 1.0, 1.0)):
    """The icosahedron subdivided `levels` times onto the unit sphere, then scaled per axis."""
    t = (1 + 5 ** 0.5) / 2
    verts = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t),
             (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    verts = [tuple(x / math.hypot(*v) for x in v) for v in verts]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
             (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
             (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    for _ in range(levels):
        mid = {}

        def midpoint(a, b):
            key = (min(a, b), max(a, b))
            if key not in mid:
                m = [(p + q) / 2 for p, q in zip(verts[a], verts[b])]
                verts.append(tuple(x / math.hypot(*m) for x in m))
                mid[key] = len(verts) - 1
            return mid[key]

        new = []
        for a, b, c in faces:
            ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
            new += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new
    return to_off([tuple(x * s for x, s in zip(v, scale)) for v in verts], faces)


def torus(R=1.0, r=0.35, n=32, m=12):
    """A torus of n x m vertices."""
    verts = [((R + r * math.cos(2 * math.pi * j / m)) * math.cos(2 * math.pi * i / n),
              (R + r * math.cos(2 * math.pi * j / m)) * math.sin(2 * math.pi * i / n),
              r * math.sin(2 * math.pi * j / m)) for i in range(n) for j in range(m)]
    faces = []
    for i in range(n):
        for j in range(m):
            a, b = i * m + j, (i + 1) % n * m + j
            c, d = (i + 1) % n * m + (j + 1) % m, i * m + (j + 1) % m
            faces += [(a, b, c), (a, c, d)]
    return to_off(verts, faces)


def to_off(verts, faces):
    lines = ["OFF", f"{len(verts)} {len(faces)} 0"]
    lines += [" ".join(f"{x:.6f}" for x in v) for v in verts]
    lines += ["3 " + " ".join(map(str, f)) for f in faces]
    return ("\n".join(lines) + "\n").encode()


def check(condition, message):
    if not condition:
        raise AssertionError(message)


def expect_error(status, code, call, *args, **kwargs):
    """Checks that `call(*args, **kwargs)` raises TdsearchError(status, code), and returns it."""
    try:
        answer = call(*args, **kwargs)
    except TdsearchError as e:
        check((e.status, e.code) == (status, code), f"expected {status} {code}, got {e}")
        return e
    raise AssertionError(f"expected {status} {code} from {call.__name__}, got {answer}")


def demo(client):
    tag = "demo-" + uuid.uuid4().hex[:8]  # a label of this run's shapes only
    sphere, egg, ring = icosphere(2), icosphere(2, (1.0, 1.0, 1.6)), torus()
    ids = []  # uploaded and not deleted yet: removed again if a check fails
    try:
        meta = {"run": tag}
        up = client.upload(sphere, name="sphere", label=tag, metadata=meta, fmt="off", wait=30)
        check(not up["duplicate"], "the server already stores the demo's sphere (not ours to "
              "delete): run the demo against a scratch server")
        ids.append(up["shape_id"])
        ids.append(client.upload_multipart(egg, name="egg", label=tag, fmt="off")["shape_id"])
        ids.append(client.upload(ring, name="torus", label=tag, fmt="off")["shape_id"])
        print(f"uploaded sphere {ids[0]} (raw, {up['status']}), egg {ids[1]} (multipart), "
              f"torus {ids[2]} (raw)")
        _demo_checks(client, tag, sphere, ids)
    finally:
        for i in ids:
            try:
                client.delete(i)
            except TdsearchError:
                pass


def _demo_checks(client, tag, sphere, ids):
    shapes = [client.wait_ready(i, timeout=120) for i in ids]
    check(shapes[0]["metadata"] == {"run": tag}, f"metadata not kept: {shapes[0]['metadata']}")
    check(shapes[1]["name"] == "egg", f"multipart name not kept: {shapes[1]['name']!r}")
    print("all three ready:", ", ".join(f"{s['name']} {s['n_vertices']} vertices" for s in shapes))

    hits = client.similar(ids[0], k=2, labels=[tag])["hits"]
    print("similar to the sphere:", ", ".join(f"{h['name']} {h['distance']:.5f}" for h in hits))
    check([h["id"] for h in hits] == ids[1:],
          f"expected the egg nearer to the sphere than the torus, got {hits}")

    by_mesh = client.search_mesh(sphere, k=1, fmt="off", labels=[tag])
    check(by_mesh["hits"][0]["id"] == ids[0], f"search with the sphere's mesh: {by_mesh['hits']}")
    values = shapes[0]["descriptor"]["values"]
    check(len(values) == 128, f"descriptor has {len(values)} values, expected 128")
    drift = max(abs(a - b) for a, b in zip(values, by_mesh["descriptor"]))
    check(drift < 1e-4, f"the searched mesh's descriptor differs from the stored one by {drift}")
    hit = client.search_vector(values, k=1, labels=[tag])["hits"][0]
    check(hit["id"] == ids[0] and hit["distance"] < 1e-4, f"search with the descriptor: {hit}")
    print(f"search by mesh and by descriptor: the sphere (distance {hit['distance']:.2g})")

    listed = sorted(s["id"] for s in client.list_shapes(label=tag))
    check(listed == sorted(ids), f"listing label {tag}: {listed}")
    while ids:
        i = ids.pop()
        client.delete(i)
        expect_error(404, "not_found", client.shape, i)
    check(not list(client.list_shapes(label=tag)), "shapes still listed after DELETE")
    print("deleted all three; GET answers 404")


def auth_check(client):
    """Against a server with server.api_keys: writes without a key or with a wrong one fail."""
    tag = "auth-check-" + uuid.uuid4().hex[:8]
    for key, status, code in ((None, 401, "unauthorized"), ("not-a-key-0000", 403, "forbidden")):
        keyed = TdsearchClient(client.base_url, api_key=key)
        try:
            error = expect_error(status, code, keyed.upload, icosphere(1), label=tag, fmt="off")
            print(f"upload with key {key!r}: {error}")
        except AssertionError:
            for shape in keyed.list_shapes(label=tag):  # writes are open: leave nothing behind
                keyed.delete(shape["id"])
            raise


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--server", default="http://127.0.0.1:8080", help="base URL")
    parser.add_argument("--api-key", help="sent as Authorization: Bearer KEY")
    parser.add_argument("command", choices=["demo", "auth-check"])
    args = parser.parse_args()
    client = TdsearchClient(args.server, api_key=args.api_key)
    try:
        (demo if args.command == "demo" else auth_check)(client)
    except (AssertionError, TdsearchError, ShapeFailed, TimeoutError, urllib.error.URLError) as e:
        print(f"FAILED ({args.command}): {e}", file=sys.stderr)
        return 1
    print(f"{args.command}: OK")
    return 0


if __name__ == "__main__":
    sys.exit(main())
