#!/usr/bin/env python3
"""A full disk and a read-only data directory under a running `tdsearch serve` (needs root for
`mount -t tmpfs`; python3 standard library only).

Scenario "full": the data dir lives on a small tmpfs (default 32 MiB). A few uploads become
ready; then a filler file takes all the remaining space; more uploads are sent (each must get a
clear non-2xx error, or a 2xx that is really durable); reads must keep working; the filler is
removed, one more upload must succeed, and after a SIGKILL + restart the store must open with
every acknowledged shape ready.

Scenario "ro": the tmpfs is remounted read-only under the running server: uploads must fail
with a clear error, reads must keep working; the server is then stopped, started on the
read-only directory (it must refuse with a clear message, or serve reads only), and after a
remount read-write + restart every acknowledged shape must be there and ready.

    sudo python3 scripts/reliability/fsfail.py [--size-mb 32] [--only full|ro]
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import harness as H  # noqa: E402

CONFIG = """
[workers]
count = 1
"""


def sh(*cmd):
    return subprocess.run(cmd, capture_output=True, text=True)


def upload(port, body, name, wait=0):
    q = f"/v1/shapes?format=off&name={name}" + (f"&wait={wait}" if wait else "")
    try:
        return H.request(port, "POST", q, body=body, timeout=90)
    except OSError as e:
        return None, {}, f"transport: {e}", 0.0


def fill(mnt):
    """Writes a filler file until ENOSPC; returns its size."""
    path = os.path.join(mnt, "filler")
    n = 0
    chunk = b"\xab" * 65536
    with open(path, "wb") as f:
        try:
            while True:
                f.write(chunk)
                f.flush()
                n += len(chunk)
        except OSError:
            pass
    # fill the last partial block too (creating the file may itself fail: the disk is full)
    try:
        with open(os.path.join(mnt, "filler2"), "wb") as f:
            while True:
                f.write(b"x")
                f.flush()
                n += 1
    except OSError:
        pass
    return n


def check_all_ready(srv, acked, out, label):
    bad = 0
    for name, sid in acked:
        body = H.wait_terminal(srv.port, sid, timeout=120)
        if not (isinstance(body, dict) and body.get("status") == "ready"
                and H.descriptor_values(body)):
            bad += 1
            out.append(f"- VIOLATION ({label}): {name} {sid}: {H.status_text(body)}")
    return bad


def scenario_full(binary, tmp, size_mb, out, min_free_bytes):
    """Run once with the service's free-space guard below the tmpfs size (uploads refused
    before writing once free space drops under it), once with it off (0: sled's own
    full-disk path)."""
    mnt = os.path.join(tmp, f"full-{min_free_bytes}")
    os.makedirs(mnt)
    r = sh("mount", "-t", "tmpfs", "-o", f"size={size_mb}m", "tmpfs", mnt)
    if r.returncode:
        out.append(f"full disk: skipped, mount failed: {r.stderr.strip()}")
        return 0
    violations = 0
    srv = None
    try:
        cfg = os.path.join(tmp, f"config-full-{min_free_bytes}.toml")
        with open(cfg, "w") as f:
            f.write(CONFIG + f"\n[store]\nmin_free_bytes = {min_free_bytes}\n")
        srv = H.Server(binary, os.path.join(mnt, "data"), config=cfg,
                       log_path=os.path.join(tmp, f"full-{min_free_bytes}.log"))
        srv.start()
        rng = H.seeded_rng(7)
        acked = []
        for i in range(3):
            st, _, b, _ = upload(srv.port, H.random_mesh(rng)[0], f"pre{i}", wait=60)
            if st in (200, 201, 202):
                acked.append((f"pre{i}", H.shape_id_of(b)))
        used = sh("df", "-k", mnt).stdout.splitlines()[-1]
        if len(acked) < 3:
            violations += 1
            out.append(f"- VIOLATION: only {len(acked)} of 3 uploads before filling succeeded: "
                       "the scenario would test nothing")
        filler = fill(mnt)
        out.append(f"full disk: tmpfs {size_mb} MiB, store.min_free_bytes = {min_free_bytes}; "
                   f"before filling: `{used}`; filler {filler / 2**20:.1f} MiB")
        out.append("")
        out.append("| upload on a full disk | status | code | message | s |")
        out.append("|---|---|---|---|---|")
        full_acked = []
        for i in range(6):
            st, _, b, dt = upload(srv.port, H.random_mesh(rng)[0], f"full{i}")
            msg = H.error_message(b) if isinstance(b, dict) else str(b)[:100]
            out.append(f"| full{i} | {st} | {H.error_code(b)} | {msg[:120]} | {dt:.2f} |")
            if st in (200, 201, 202):
                full_acked.append((f"full{i}", H.shape_id_of(b)))
        alive = srv.alive()
        reads = [H.request(srv.port, "GET", f"/v1/shapes/{sid}")[0] for _, sid in acked] \
            if alive else []
        health = H.request(srv.port, "GET", "/healthz")[0] if alive else None
        ready = H.request(srv.port, "GET", "/readyz")[0] if alive else None
        out.append("")
        out.append(f"server alive on a full disk: {alive}; reads of earlier shapes: {reads}; "
                   f"/healthz {health}; /readyz {ready}")
        if not alive or any(s != 200 for s in reads):
            violations += 1
            out.append("- VIOLATION: server died or reads failed on a full disk\n```\n"
                       + srv.log_tail(2000) + "\n```")
        for name in ("filler", "filler2"):
            if os.path.exists(os.path.join(mnt, name)):
                os.remove(os.path.join(mnt, name))
        if srv.alive():
            st, _, b, _ = upload(srv.port, H.random_mesh(rng)[0], "after", wait=60)
            out.append(f"upload after freeing space (no restart): {st} {H.error_code(b)} "
                       f"{H.error_message(b)[:100]}")
            if st in (200, 201, 202):
                acked.append(("after", H.shape_id_of(b)))
            else:
                violations += 1
                out.append("- VIOLATION: no recovery after space was freed")
        srv.kill()
        srv.start()
        bad = check_all_ready(srv, acked + full_acked, out, "full disk")
        out.append(f"after SIGKILL + restart: store opened; {len(acked) + len(full_acked) - bad}"
                   f"/{len(acked) + len(full_acked)} acknowledged shapes ready "
                   f"(incl. {len(full_acked)} acknowledged while full)")
        violations += bad
        srv.stop()
    finally:
        if srv is not None and srv.alive():
            srv.kill()
        sh("umount", "-l", mnt)
    return violations


def scenario_ro(binary, tmp, size_mb, out):
    """Read-only data directory, two ways: (a) a read-only bind mount at start-up; (b) the
    directory made unwritable (chmod) under a server running as an unprivileged user (root
    ignores permissions)."""
    violations = 0
    cfg = os.path.join(tmp, "config.toml")
    os.chmod(tmp, 0o755)
    data = os.path.join(tmp, "ro-data")
    os.makedirs(data)
    os.chown(data, 65534, 65534)

    def as_nobody():
        os.setgid(65534)
        os.setuid(65534)

    srv = H.Server(binary, data, config=cfg, log_path=os.path.join(tmp, "ro.log"),
                   preexec_fn=as_nobody)
    ro = os.path.join(tmp, "ro-mount")
    mounted = False
    try:
        srv.start()
        rng = H.seeded_rng(8)
        acked = []
        for i in range(3):
            st, _, b, _ = upload(srv.port, H.random_mesh(rng)[0], f"pre{i}", wait=60)
            if st in (200, 201, 202):
                acked.append((f"pre{i}", H.shape_id_of(b)))
        # (b) chmod under the running server (it runs as nobody)
        r = sh("chmod", "-R", "a-w", data)
        out.append(f"read-only (b): `chmod -R a-w` of the data dir under a server running as "
                   f"nobody: rc {r.returncode}")
        out.append("")
        out.append("| upload to an unwritable dir | status | code | message | s |")
        out.append("|---|---|---|---|---|")
        ro_acked = []
        for i in range(4):
            st, _, b, dt = upload(srv.port, H.random_mesh(rng)[0], f"ro{i}")
            msg = H.error_message(b) if isinstance(b, dict) else str(b)[:100]
            out.append(f"| ro{i} | {st} | {H.error_code(b)} | {msg[:120]} | {dt:.2f} |")
            if st in (200, 201, 202):
                ro_acked.append((f"ro{i}", H.shape_id_of(b)))
        alive = srv.alive()
        reads = [H.request(srv.port, "GET", f"/v1/shapes/{sid}")[0] for _, sid in acked] \
            if alive else []
        out.append("")
        out.append(f"server alive with an unwritable dir: {alive}; reads of earlier shapes: "
                   f"{reads}; 2xx while unwritable: {len(ro_acked)}")
        if not alive or any(s_ != 200 for s_ in reads):
            violations += 1
            out.append("- VIOLATION: server died or reads failed on an unwritable dir")
        code = srv.stop()
        out.append(f"graceful stop with an unwritable dir: exit {code}")
        sh("chmod", "-R", "u+w", data)
        # (a) a read-only bind mount at start-up (as root: the mount is read-only for everyone)
        os.makedirs(ro)
        r1 = sh("mount", "--bind", data, ro)
        r2 = sh("mount", "-o", "remount,bind,ro", ro)
        mounted = r1.returncode == 0
        out.append(f"read-only (a): bind mount + `remount,bind,ro`: rc {r1.returncode}/{r2.returncode}")
        srv_ro = H.Server(binary, ro, config=cfg, log_path=os.path.join(tmp, "ro-mount.log"))
        t0 = time.time()
        try:
            srv_ro.start(timeout=30)
            st_get = H.request(srv_ro.port, "GET", "/v1/shapes/" + acked[0][1])[0]
            st_up, _, b, _ = upload(srv_ro.port, H.random_mesh(rng)[0], "rox")
            out.append(f"start on a read-only mount: it started ({time.time() - t0:.1f} s); GET "
                       f"earlier shape {st_get}; upload {st_up} {H.error_code(b)} "
                       f"{H.error_message(b)[:100]}")
            if st_up in (200, 201, 202):
                violations += 1
                out.append("- VIOLATION: an upload was acknowledged on a read-only mount")
            srv_ro.stop()
        except RuntimeError:
            tail = [ln for ln in srv_ro.log_tail(3000).splitlines() if ln.strip()][-2:]
            out.append(f"start on a read-only mount: refused in {time.time() - t0:.1f} s, exit "
                       f"{srv_ro.proc.returncode}, last lines: `{' / '.join(tail)[:300]}`")
        sh("umount", ro)
        mounted = False
        srv.start()
        bad = check_all_ready(srv, acked + ro_acked, out, "read-only")
        out.append(f"after restoring write access + restart: store opened; "
                   f"{len(acked) + len(ro_acked) - bad}/{len(acked) + len(ro_acked)} acknowledged "
                   f"shapes ready")
        r = H.request(srv.port, "GET", "/readyz")
        out.append(f"/readyz after recovery: {r[0]} {r[2]}")
        violations += bad
        srv.stop()
    finally:
        if srv.alive():
            srv.kill()
        if mounted:
            sh("umount", "-l", ro)
        sh("chmod", "-R", "u+w", data)
    return violations


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--bin")
    ap.add_argument("--size-mb", type=int, default=32)
    ap.add_argument("--only", choices=("full", "ro"))
    args = ap.parse_args()
    binary = H.find_binary(args.bin)
    tmp = tempfile.mkdtemp(prefix="tds-fs-")
    with open(os.path.join(tmp, "config.toml"), "w") as f:
        f.write(CONFIG)
    out = []
    v = 0
    if args.only in (None, "full"):
        for guard in (8 << 20, 0):
            v += scenario_full(binary, tmp, args.size_mb, out, guard)
            out.append("")
    if args.only in (None, "ro"):
        v += scenario_ro(binary, tmp, args.size_mb, out)
    print("\n".join(out))
    print(f"\n{'passed' if not v else 'FAILED'}: {v} violations (logs in {tmp})")
    return 1 if v else 0


if __name__ == "__main__":
    sys.exit(main())
