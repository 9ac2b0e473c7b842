"""Shared pieces of the reliability harnesses (python3 standard library only).

- `Server`: starts `tdsearch serve --listen 127.0.0.1:0 --data DIR`, finds the port it bound
  (from its log, else from /proc/net/tcp via the process's socket inodes), reads its RSS from
  /proc/PID/status, stops it (SIGTERM) or kills it (SIGKILL).
- `request`: one HTTP/1.1 request over http.client with a timeout, returning
  (status, headers, parsed JSON body or raw bytes, seconds).
- Mesh generators (`sphere_off`, `torus_off`) for realistic small uploads.
"""

import http.client
import json
import math
import os
import random
import re
import signal
import socket
import subprocess
import threading
import time

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


def find_binary(explicit=None):
    """The tdsearch binary: `explicit`, $TDSEARCH_BIN, else target/release, else target/debug."""
    for cand in (explicit, os.environ.get("TDSEARCH_BIN"),
                 os.path.join(REPO, "target", "release", "tdsearch"),
                 os.path.join(REPO, "target", "ci", "tdsearch"),
                 os.path.join(REPO, "target", "debug", "tdsearch")):
        if cand and os.path.isfile(cand) and os.access(cand, os.X_OK):
            return cand
    raise SystemExit("no tdsearch binary: build with `cargo build --release -p tdsearch` "
                     "or set TDSEARCH_BIN")


def _listening_ports(pid):
    """TCP ports in LISTEN state owned by `pid` (Linux /proc)."""
    inodes = set()
    try:
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                link = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            m = re.match(r"socket:\[(\d+)\]", link)
            if m:
                inodes.add(m.group(1))
    except OSError:
        return []
    ports = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            with open(table) as f:
                next(f)
                for line in f:
                    cols = line.split()
                    if cols[3] == "0A" and cols[9] in inodes:
                        ports.append(int(cols[1].rsplit(":", 1)[1], 16))
        except OSError:
            pass
    return ports


class Server:
    """A `tdsearch serve` child process on 127.0.0.1, port 0."""

    def __init__(self, binary, data_dir, config=None, env=None, log_path=None, extra_args=(),
                 preexec_fn=None):
        self.binary = binary
        self.data_dir = data_dir
        self.config = config
        self.env = dict(os.environ)
        self.env.setdefault("RUST_LOG", "warn")
        if env:
            self.env.update(env)
        self.log_path = log_path or os.path.join(os.path.dirname(data_dir.rstrip("/")) or ".",
                                                 "server.log")
        self.extra_args = list(extra_args)
        self.preexec_fn = preexec_fn
        self.proc = None
        self.port = None
        self.peak_rss_kb = 0

    def start(self, timeout=60.0):
        """Starts the server and waits until /healthz answers; returns the port."""
        cmd = [self.binary, "serve", "--listen", "127.0.0.1:0", "--data", self.data_dir]
        if self.config:
            cmd += ["--config", self.config]
        cmd += self.extra_args
        log = open(self.log_path, "ab")
        log.write(f"\n=== {time.strftime('%H:%M:%S')} start {' '.join(cmd)}\n".encode())
        log.flush()
        self.proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=self.env,
                                     preexec_fn=self.preexec_fn)
        log.close()
        deadline = time.time() + timeout
        self.port = None
        while time.time() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode} at start-up; "
                                   f"see {self.log_path}:\n{self.log_tail()}")
            ports = _listening_ports(self.proc.pid)
            if ports:
                self.port = ports[0]
                try:
                    st, _, _, _ = request(self.port, "GET", "/healthz", timeout=2)
                    if st == 200:
                        return self.port
                except OSError:
                    pass
            time.sleep(0.05)
        raise RuntimeError(f"server did not become healthy in {timeout}s; see {self.log_path}")

    def wait_ready(self, timeout=600.0, poll=0.2):
        """Waits (up to `timeout`) until /readyz answers 200: the index is loaded."""
        deadline = time.time() + timeout
        while time.time() < deadline:
            if request(self.port, "GET", "/readyz", timeout=10)[0] == 200:
                return
            time.sleep(poll)

    def log_tail(self, n=4000):
        try:
            with open(self.log_path, "rb") as f:
                f.seek(0, 2)
                size = f.tell()
                f.seek(max(0, size - n))
                return f.read().decode("utf-8", "replace")
        except OSError:
            return ""

    def alive(self):
        return self.proc is not None and self.proc.poll() is None

    def status_field(self, key):
        """A `kB` field of /proc/PID/status (VmRSS, VmHWM), or None."""
        if not self.alive():
            return None
        try:
            with open(f"/proc/{self.proc.pid}/status") as f:
                for line in f:
                    if line.startswith(key + ":"):
                        return int(line.split()[1])
        except OSError:
            return None
        return None

    def rss_kb(self):
        v = self.status_field("VmRSS")
        if v:
            self.peak_rss_kb = max(self.peak_rss_kb, v)
        return v

    def hwm_kb(self):
        return self.status_field("VmHWM")

    def kill(self):
        """SIGKILL, then reap."""
        if self.alive():
            self.proc.send_signal(signal.SIGKILL)
        if self.proc is not None:
            self.proc.wait()

    def stop(self, timeout=30.0):
        """SIGTERM (graceful), SIGKILL after `timeout`. Returns the exit code."""
        if not self.alive():
            return self.proc.returncode if self.proc else None
        self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            return "killed after SIGTERM timeout"


def request(port, method, path, body=None, headers=None, timeout=30.0):
    """One request; returns (status, headers dict lower-cased, body (JSON or bytes), seconds)."""
    t0 = time.time()
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=timeout)
    try:
        conn.request(method, path, body=body, headers=headers or {})
        resp = conn.getresponse()
        raw = resp.read()
        hdrs = {k.lower(): v for k, v in resp.getheaders()}
        status = resp.status
    finally:
        conn.close()
    dt = time.time() - t0
    parsed = raw
    if raw and hdrs.get("content-type", "").startswith("application/json"):
        try:
            parsed = json.loads(raw)
        except ValueError:
            pass
    return status, hdrs, parsed, dt


def error_code(body):
    """`error.code` of our error JSON, or '-'."""
    if isinstance(body, dict) and isinstance(body.get("error"), dict):
        return str(body["error"].get("code", "-"))
    return "-"


def error_message(body):
    if isinstance(body, dict) and isinstance(body.get("error"), dict):
        return str(body["error"].get("message", ""))
    return ""


def shape_id_of(body):
    """The shape id in an upload answer (`id`, `shape_id`, or `shape.id`)."""
    if not isinstance(body, dict):
        return None
    for key in ("id", "shape_id"):
        if isinstance(body.get(key), str):
            return body[key]
    if isinstance(body.get("shape"), dict):
        return shape_id_of(body["shape"])
    return None


def wait_terminal(port, shape_id, timeout=120.0, poll=0.2):
    """Polls GET /v1/shapes/{id} until status is ready or failed; returns the last body."""
    deadline = time.time() + timeout
    body = None
    while time.time() < deadline:
        st, _, body, _ = request(port, "GET", f"/v1/shapes/{shape_id}", timeout=10)
        if st == 200 and isinstance(body, dict) and body.get("status") in ("ready", "failed"):
            return body
        time.sleep(poll)
    return body


def status_text(body):
    """`status` of a shape body, with the failure reason when failed."""
    if not isinstance(body, dict):
        return "?"
    s = body.get("status", "?")
    if s == "failed":
        reason = body.get("reason") or body.get("error") or body.get("failure") or ""
        if isinstance(reason, dict):
            reason = reason.get("message", "")
        return f"failed: {str(reason)[:60]}"
    return s


def descriptor_values(body):
    """The descriptor vector of a shape body (`descriptor.values` or `descriptor` list)."""
    if not isinstance(body, dict):
        return None
    d = body.get("descriptor")
    if isinstance(d, list):
        return d
    if isinstance(d, dict):
        for key in ("values", "vector", "data"):
            if isinstance(d.get(key), list):
                return d[key]
    return None


# ---------------------------------------------------------------- meshes

def off_text(verts, faces):
    lines = ["OFF", f"{len(verts)} {len(faces)} 0"]
    lines += [f"{x:.9g} {y:.9g} {z:.9g}" for x, y, z in verts]
    lines += [f"3 {a} {b} {c}" for a, b, c in faces]
    return ("\n".join(lines) + "\n").encode()


def uv_sphere(n_lat, n_lon, radius=1.0, squash=(1.0, 1.0, 1.0)):
    """A UV sphere (poles + rings), closed, genus 0: 2 + (n_lat-1) n_lon vertices."""
    verts = [(0.0, 0.0, radius * squash[2])]
    for i in range(1, n_lat):
        th = math.pi * i / n_lat
        for j in range(n_lon):
            ph = 2 * math.pi * j / n_lon
            verts.append((radius * squash[0] * math.sin(th) * math.cos(ph),
                          radius * squash[1] * math.sin(th) * math.sin(ph),
                          radius * squash[2] * math.cos(th)))
    verts.append((0.0, 0.0, -radius * squash[2]))
    south = len(verts) - 1
    faces = []
    ring = lambda i, j: 1 + (i - 1) * n_lon + (j % n_lon)  # noqa: E731
    for j in range(n_lon):
        faces.append((0, ring(1, j), ring(1, j + 1)))
    for i in range(1, n_lat - 1):
        for j in range(n_lon):
            a, b = ring(i, j), ring(i, j + 1)
            c, d = ring(i + 1, j), ring(i + 1, j + 1)
            faces.append((a, c, d))
            faces.append((a, d, b))
    for j in range(n_lon):
        faces.append((south, ring(n_lat - 1, j + 1), ring(n_lat - 1, j)))
    return verts, faces


def torus(nu, nv, big_r=1.0, small_r=0.3):
    verts = []
    for i in range(nu):
        u = 2 * math.pi * i / nu
        for j in range(nv):
            v = 2 * math.pi * j / nv
            verts.append(((big_r + small_r * math.cos(v)) * math.cos(u),
                          (big_r + small_r * math.cos(v)) * math.sin(u),
                          small_r * math.sin(v)))
    faces = []
    for i in range(nu):
        for j in range(nv):
            a = i * nv + j
            b = ((i + 1) % nu) * nv + j
            c = ((i + 1) % nu) * nv + (j + 1) % nv
            d = i * nv + (j + 1) % nv
            faces.append((a, b, c))
            faces.append((a, c, d))
    return verts, faces


def random_mesh(rng, min_v=300, max_v=1500):
    """A random sphere-like or torus OFF with min_v..max_v vertices; returns (bytes, desc)."""
    while True:
        if rng.random() < 0.5:
            n_lat = rng.randint(12, 40)
            n_lon = rng.randint(12, 48)
            nv = 2 + (n_lat - 1) * n_lon
            if not (min_v <= nv <= max_v):
                continue
            sq = (rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5))
            v, f = uv_sphere(n_lat, n_lon, rng.uniform(0.2, 5.0), sq)
            return off_text(v, f), f"sphere {n_lat}x{n_lon}"
        nu, nvv = rng.randint(12, 60), rng.randint(8, 30)
        if not (min_v <= nu * nvv <= max_v):
            continue
        big = rng.uniform(0.5, 3.0)
        v, f = torus(nu, nvv, big, big * rng.uniform(0.1, 0.45))
        return off_text(v, f), f"torus {nu}x{nvv}"


def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


class RssSampler(threading.Thread):
    """Samples a server's VmRSS every `period` seconds (peak in `.peak_kb`)."""

    def __init__(self, server, period=0.05):
        super().__init__(daemon=True)
        self.server = server
        self.period = period
        self.peak_kb = 0
        self._halt = threading.Event()

    def run(self):
        while not self._halt.is_set():
            v = self.server.rss_kb()
            if v:
                self.peak_kb = max(self.peak_kb, v)
            time.sleep(self.period)

    def stop(self):
        self._halt.set()
        self.join()


def seeded_rng(seed):
    return random.Random(seed)
