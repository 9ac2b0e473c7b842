#!/usr/bin/env python3
"""A small client for the tdsearch HTTP API (docs/API.md), Python 3 standard library only.

Copy `TdsearchClient` into your code, or run this file against a server:

    python3 examples/client.py --server http://127.0.0.1:8080 demo
    python3 examples/client.py --server URL --api-key KEY demo   # server with server.api_keys
    python3 examples/client.py --server URL auth-check           # expects 401 without a key

`demo` makes small meshes (OFF text, in memory), uploads them (one by one and several in one
request), waits for their descriptors, edits one, cancels and retries a job, reads a stored
mesh back, searches (one query and a batch), deletes them and exits 0; a failed check exits 1.
Use a scratch server.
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


# "Not given" for `edit`, where None means "remove this field".
_UNSET = object()


def _json_or_none(value):
    return None if value is None else json.dumps(value)


def _multipart(fields, files):
    """A multipart/form-data body: (body, content type) of text `fields` (None values left out)
    and `files`, a list of (file name, bytes) sent as `file` parts."""
    boundary = uuid.uuid4().hex
    parts = []
    for field, value in fields.items():
        if value is not None:
            parts.append(f'--{boundary}\r\nContent-Disposition: form-data; name="{field}"'
                         f"\r\n\r\n{value}\r\n".encode())
    for file_name, data in files:
        ext = os.path.splitext(file_name)[1].lstrip(".").lower()
        parts.append(f'--{boundary}\r\nContent-Disposition: form-data; name="file"; '
                     f'filename="{file_name}"\r\nContent-Type: '
                     f'{MESH_TYPES.get(ext, "application/octet-stream")}\r\n\r\n'.encode()
                     + data + b"\r\n")
    parts.append(f"--{boundary}--\r\n".encode())
    return b"".join(parts), f"multipart/form-data; boundary={boundary}"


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
        """The answer's JSON (None for an empty body); an error answer raises TdsearchError."""
        text = self._send(method, path, query, body, content_type)
        return json.loads(text) if text else None  # DELETE answers 204 with no body

    def _send(self, method, path, query=None, body=None, content_type=None,
              accept="application/json"):
        """The answer's bytes; an error answer raises TdsearchError."""
        url = self.base_url + path
        if query:  # a list of pairs: `label` may repeat
            url += "?" + urllib.parse.urlencode([(k, v) for k, v in query if v is not None])
        headers = {"Accept": accept}
        if content_type:
            headers["Content-Type"] = content_type
        if self.api_key:  # only writes need it; sending it on reads is harmless
            headers["Authorization"] = f"Bearer {self.api_key}"
        req = urllib.request.Request(url, data=body, headers=headers, method=method)
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as resp:
                return resp.read()
        except urllib.error.HTTPError as e:
            raw = e.read()
            try:
                err = json.loads(raw)["error"]
                code, message = err["code"], err["message"]
            except (ValueError, KeyError, TypeError):  # not the API's error body (a proxy?)
                code, message = "http_error", raw.decode("utf-8", "replace")[:200] or e.reason
            raise TdsearchError(e.code, code, message) from None

    @staticmethod
    def _read(path_or_bytes, fmt):
        """(bytes, file name, format) of a path or of bytes (with `fmt` naming their format)."""
        if isinstance(path_or_bytes, (bytes, bytearray)):
            return bytes(path_or_bytes), f"mesh.{fmt or 'bin'}", fmt
        with open(path_or_bytes, "rb") as f:
            data = f.read()
        file_name = os.path.basename(os.fspath(path_or_bytes))
        return data, file_name, fmt or os.path.splitext(file_name)[1].lstrip(".").lower()

    @staticmethod
    def _named_file(entry):
        """(file name, bytes) of a path or of a (file name, bytes) pair."""
        if isinstance(entry, tuple):
            file_name, data = entry
            return file_name, bytes(data)
        with open(entry, "rb") as f:
            return os.path.basename(os.fspath(entry)), f.read()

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
        data, file_name, _ = self._read(path_or_bytes, fmt)
        fields = {"name": name, "label": label, "metadata": _json_or_none(metadata), "format": fmt}
        body, ctype = _multipart(fields, [(file_name, data)])
        return self._request("POST", "/v1/shapes", body=body, content_type=ctype)

    def upload_many(self, files, label=None, metadata=None):
        """Several meshes in one multipart POST /v1/shapes (a `file` part each, 2 to 256).

        `files` holds paths or (file name, bytes) pairs; the file name's extension gives the
        format and its stem the shape's name; `label` and `metadata` apply to every file.
        Answers 207 and returns its `items`, one per file in order: `{file, status, shape_id,
        job_id, duplicate, ignored}` (status 202 stored and queued, 200 already stored) or
        `{file, status, error: {code, message}}` for a file refused alone.
        """
        if len(files) < 2:  # the server answers a single `file` part as a plain upload
            raise ValueError("upload_many takes 2 to 256 files; upload_multipart takes one")
        fields = {"label": label, "metadata": _json_or_none(metadata)}
        body, ctype = _multipart(fields, [self._named_file(f) for f in files])
        return self._request("POST", "/v1/shapes", body=body, content_type=ctype)["items"]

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

    def mesh(self, shape_id):
        """GET /v1/shapes/{id}/mesh: the stored (cleaned) geometry as OFF bytes."""
        return self._send("GET", f"/v1/shapes/{shape_id}/mesh", accept="model/x-off")

    def edit(self, shape_id, name=_UNSET, label=_UNSET, metadata=_UNSET):
        """PATCH /v1/shapes/{id} with a JSON merge patch of the fields given; returns the shape.

        A field left out stays; None removes it. `metadata` merges key by key: a key set to
        None is removed, the others are set (`metadata=None` removes every key). Nothing is
        recomputed.
        """
        given = {"name": name, "label": label, "metadata": metadata}
        patch = {field: value for field, value in given.items() if value is not _UNSET}
        return self._request("PATCH", f"/v1/shapes/{shape_id}", body=json.dumps(patch).encode(),
                             content_type="application/merge-patch+json")

    def retry(self, shape_id):
        """POST /v1/shapes/{id}/retry: queues a failed shape again; returns the new job (202).
        A shape that has not failed raises TdsearchError 409."""
        return self._request("POST", f"/v1/shapes/{shape_id}/retry")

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

    # --- jobs ---------------------------------------------------------------------------

    def job(self, job_id):
        """GET /v1/jobs/{id}: `{id, shape_id, state, attempts, ...}`, state pending, running,
        done or failed (with `reason`)."""
        return self._request("GET", f"/v1/jobs/{job_id}")

    def cancel(self, job_id):
        """POST /v1/jobs/{id}/cancel: a pending job and its shape end `failed` ("cancelled by
        a client"; `retry` queues the shape again). Returns the job. A job that is running or
        has finished raises TdsearchError 409."""
        return self._request("POST", f"/v1/jobs/{job_id}/cancel")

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

    def search_batch(self, queries, k=10, labels=None, exact=False):
        """POST /v1/search/batch: many searches in one request (1 to 256).

        Each query is a shape id (a str: its neighbours, as `similar`) or a descriptor (a
        sequence of 128 numbers, as `search_vector`). Returns the `results`, one per query in
        order: `{status: 200, result}` (`result` as `similar` answers) or `{status, error}` for
        a query that failed alone (e.g. 404 unknown shape, 409 not ready).
        """
        body = {
            "queries": [{"shape_id": q} if isinstance(q, str) else {"descriptor": list(q)}
                        for q in queries],
            "k": k,
            "labels": list(labels or ()),
            "exact": exact,
        }
        answer = self._request("POST", "/v1/search/batch", body=json.dumps(body).encode(),
                               content_type="application/json")
        return answer["results"]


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


def read_off(data):
    """(vertices, faces) of OFF bytes: the `OFF` header, the counts, then the two lists."""
    text = " ".join(line.split("#", 1)[0] for line in data.decode("ascii").splitlines())
    tokens = text.split()
    check(tokens[:1] == ["OFF"], f"not an OFF file: {data[:40]!r}")
    n_vertices, n_faces = int(tokens[1]), int(tokens[2])
    at = 4
    vertices = [tuple(map(float, tokens[at + 3 * i:at + 3 * i + 3])) for i in range(n_vertices)]
    at += 3 * n_vertices
    faces = []
    for _ in range(n_faces):
        n = int(tokens[at])
        faces.append(tuple(map(int, tokens[at + 1:at + 1 + n])))
        at += 1 + n
    check(at == len(tokens), f"OFF file with {len(tokens) - at} tokens after its faces")
    return vertices, faces


# A file the server refuses (400 malformed_mesh): a coordinate that is not a number.
BROKEN_OFF = b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 one 0\n3 0 1 2\n"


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

    _demo_edit(client, tag, sphere_id=ids[0], egg_id=ids[1])
    _demo_mesh(client, shapes[0])
    batch = _demo_upload_many(client, tag)
    ids += [item["shape_id"] for item in batch]
    _demo_cancel_retry(client, batch[-1], done=shapes[0])
    for item in batch:
        shape = client.wait_ready(item["shape_id"], timeout=120)
        want = (item["file"].removesuffix(".off"), tag, {"run": tag})
        check((shape["name"], shape["label"], shape["metadata"]) == want,
              f"{item['file']}: name, label, metadata {shape['name']!r}, {shape['label']!r}, "
              f"{shape['metadata']}")
    print(f"all {len(batch)} of upload_many ready, named after their files")
    _demo_search_batch(client, tag, ids[0], values)

    listed = sorted(s["id"] for s in client.list_shapes(label=tag))
    check(listed == sorted(ids), f"listing label {tag}: {listed}")
    count = len(ids)
    while ids:
        i = ids.pop()
        client.delete(i)
        expect_error(404, "not_found", client.shape, i)
    check(not list(client.list_shapes(label=tag)), "shapes still listed after DELETE")
    print(f"deleted all {count}; GET answers 404")


def _demo_edit(client, tag, sphere_id, egg_id):
    """A merge patch: the fields given change, the others stay; None removes."""
    new_label = f"{tag}-edited"
    shape = client.edit(egg_id, label=new_label, metadata={"reviewed": True, "by": "demo"})
    check(shape["name"] == "egg", f"a name not given changed: {shape['name']!r}")
    shape = client.shape(egg_id)
    check((shape["label"], shape["metadata"]) == (new_label, {"reviewed": True, "by": "demo"}),
          f"GET after the edit: label {shape['label']!r}, metadata {shape['metadata']}")
    hits = client.similar(sphere_id, k=5, labels=[new_label])["hits"]
    check([(h["id"], h["label"]) for h in hits] == [(egg_id, new_label)],
          f"the label filter does not see the new label: {hits}")
    shape = client.edit(egg_id, name=None, metadata={"by": None})
    check(shape.get("name") is None and shape["label"] == new_label
          and shape["metadata"] == {"reviewed": True},
          f"name=None and metadata {{'by': None}} should remove just those: {shape}")
    shape = client.edit(egg_id, name="egg", label=tag)
    check((shape["name"], shape["label"]) == ("egg", tag), f"edit back: {shape}")
    expect_error(404, "not_found", client.edit, "0" * 32, label=tag)
    print(f"edited the egg: label {new_label} (found by that label), name removed and back, "
          f"metadata now {shape['metadata']}")


def _demo_mesh(client, sphere):
    """The stored mesh is the uploaded sphere, as OFF."""
    vertices, faces = read_off(client.mesh(sphere["id"]))
    check((len(vertices), len(faces)) == (sphere["n_vertices"], sphere["n_faces"]),
          f"the stored mesh has {len(vertices)} vertices and {len(faces)} faces, the shape "
          f"{sphere['n_vertices']} and {sphere['n_faces']}")
    off_sphere = max(abs(math.hypot(*v) - 1) for v in vertices)
    check(off_sphere < 1e-4, f"a stored vertex is {off_sphere} off the unit sphere")
    print(f"mesh: OFF with {len(vertices)} vertices on the unit sphere, {len(faces)} faces")


def _demo_upload_many(client, tag):
    """Three meshes and a broken file in one request: each has its own outcome. Returns the
    items of the three (stored and queued)."""
    # Two larger meshes first: with two workers, the donut's job waits behind them (see cancel).
    files = [("pebble.off", icosphere(4, (1.0, 0.8, 1.2))),
             ("bean.off", icosphere(4, (1.3, 1.0, 0.9))),
             ("donut.off", torus(r=0.5)), ("broken.off", BROKEN_OFF)]
    items = client.upload_many(files, label=tag, metadata={"run": tag})
    outcomes = [(item["file"], item["status"]) for item in items]
    check(outcomes == [(f, 202) for f in ("pebble.off", "bean.off", "donut.off")]
          + [("broken.off", 400)], f"upload_many outcomes: {items}")
    check(items[-1]["error"]["code"] == "malformed_mesh", f"the broken file: {items[-1]}")
    print(f"upload_many: {', '.join(f'{f} {status}' for f, status in outcomes)} "
          f"({items[-1]['error']['message']})")
    return items[:-1]


def _demo_cancel_retry(client, item, done):
    """Cancels the job of a batch's last file, then retries its failed shape. `done` is a ready
    shape: its job cannot be cancelled (409) and it cannot be retried (409)."""
    job = _cancel_if_pending(client, item)
    expect_error(409, "conflict", client.cancel, done["job_id"])
    expect_error(409, "conflict", client.retry, done["id"])
    if job is None:
        return
    check(job["state"] == "failed" and job["reason"], f"the cancelled job: {job}")
    shape = client.shape(item["shape_id"])
    check((shape["status"], shape.get("reason")) == ("failed", job["reason"]),
          f"the shape of a cancelled job: {shape['status']} ({shape.get('reason')})")
    again = client.retry(item["shape_id"])
    check(again["shape_id"] == item["shape_id"] and again["id"] != job["id"]
          and again["state"] != "failed", f"retry: {again}")
    ready = client.wait_ready(item["shape_id"], timeout=120)
    check(ready["job_id"] == again["id"], f"ready with job {ready['job_id']}, not {again['id']}")
    print(f"cancel: {item['file']}'s job failed ({job['reason']}); retry: job {again['id']}, "
          "then ready")


def _cancel_if_pending(client, item):
    """The cancelled job of a batch item, or None when a worker took it first (409): the last
    file of a batch waits behind the others unless there are workers enough for all."""
    try:
        return client.cancel(item["job_id"])
    except TdsearchError as e:
        if e.status != 409:
            raise
    state = client.job(item["job_id"])["state"]
    check(state in ("running", "done"), f"cancel answered 409 for a {state} job")
    print(f"cancel: a worker had taken {item['file']}'s job already ({state}): nothing to retry")
    return None


def _demo_search_batch(client, tag, sphere_id, values):
    """A stored shape, a descriptor and an unknown shape in one request: each answers as alone."""
    unknown = "0" * 32
    results = client.search_batch([sphere_id, values, unknown], k=3, labels=[tag])
    check([r["status"] for r in results] == [200, 200, 404], f"search_batch statuses: {results}")
    alone = (client.similar(sphere_id, k=3, labels=[tag]),
             client.search_vector(values, k=3, labels=[tag]))
    for got, want in zip(results, alone):
        pairs = list(zip(got["result"]["hits"], want["hits"]))
        check(len(pairs) == len(want["hits"]) == 3
              and all(a["id"] == b["id"] and abs(a["distance"] - b["distance"]) < 1e-6
                      for a, b in pairs),
              f"search_batch {got['result']['hits']} but alone {want['hits']}")
    print(f"search_batch: the sphere's id and its descriptor answer as similar and search_vector "
          f"({len(results[0]['result']['hits'])} hits each); the unknown id {results[2]['status']} "
          f"{results[2]['error']['code']}")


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
