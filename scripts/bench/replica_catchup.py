#!/usr/bin/env python3
"""How long a new read replica takes to catch up with a primary that already holds N shapes
(docs/SCALING.md), python3 standard library only.

`tdsearch seed` fills the primary's data directory with N ready shapes (TD-like descriptors,
tiny meshes that travel inside the feed messages). Then, on one `nats-server -js` (with its
monitoring port, to watch the feed stream):
  1. the primary starts on the NATS queue: it turns its change log on (every shape logged
     once) and publishes every shape's state to the feed; measured: the time from its
     `/readyz` 200 until the feed stream holds N messages (the publish rate);
  2. a replica starts on an empty data directory: measured: from its start until `/readyz`
     answers 200 (it has reached the end of the feed), and that its index holds N vectors.
Meshes too large for a message take the bucket path instead (one object get each), which
this run does not measure.

    NATS_SERVER_BIN=$(scripts/ci/nats.sh) python3 scripts/bench/replica_catchup.py [--shapes 20000]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import urllib.request

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "reliability"))
import harness as H  # noqa: E402


def start_nats(binary, workdir):
    port, mon = H.free_port(), H.free_port()
    proc = subprocess.Popen([binary, "-js", "-a", "127.0.0.1", "-p", str(port), "-m", str(mon),
                             "-sd", os.path.join(workdir, "js")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 20
    while time.time() < deadline:
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{mon}/healthz", timeout=1).read()
            return proc, f"nats://127.0.0.1:{port}", mon
        except OSError:
            time.sleep(0.05)
    proc.kill()
    raise SystemExit("nats-server did not start")


def feed_messages(mon, stream="TDSEARCH_FEED"):
    with urllib.request.urlopen(f"http://127.0.0.1:{mon}/jsz?streams=true", timeout=5) as r:
        body = json.load(r)
    for acc in body.get("account_details", []):
        for s in acc.get("stream_detail", []):
            if s.get("name") == stream:
                return s["state"]["messages"]
    return 0


def index_vectors(port):
    st, _, body, _ = H.request(port, "GET", "/metrics")
    text = body.decode() if isinstance(body, bytes) else str(body)
    for line in text.splitlines():
        if line.startswith("tdsearch_index_vectors"):
            return int(float(line.rsplit(" ", 1)[1]))
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--shapes", type=int, default=20000)
    ap.add_argument("--binary")
    ap.add_argument("--json")
    a = ap.parse_args()
    binary = H.find_binary(a.binary)
    nats_bin = os.environ.get("NATS_SERVER_BIN") or "nats-server"
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?")
    print(f"# {a.shapes} seeded shapes; {os.cpu_count()} cores, {cpu}; binary {binary}")
    with tempfile.TemporaryDirectory() as tmp:
        pdata, rdata = os.path.join(tmp, "primary"), os.path.join(tmp, "replica")
        t0 = time.time()
        subprocess.run([binary, "seed", "--data", pdata, "--count", str(a.shapes)], check=True,
                       stdout=subprocess.DEVNULL)
        seed_s = time.time() - t0
        nats, url, mon = start_nats(nats_bin, tmp)
        primary = H.Server(binary, pdata, extra_args=["--queue", url],
                           log_path=os.path.join(tmp, "primary.log"))
        replica = H.Server(binary, rdata, extra_args=["--follow", url],
                           log_path=os.path.join(tmp, "replica.log"))
        try:
            t0 = time.time()
            pport = primary.start(timeout=600)
            primary.wait_ready()
            t_ready = time.time()
            while feed_messages(mon) < a.shapes + 1:  # every shape, and the config message
                if time.time() - t_ready > 3600:
                    raise SystemExit(f"feed holds {feed_messages(mon)} after an hour")
                time.sleep(0.1)
            publish_s = time.time() - t_ready
            t0 = time.time()
            rport = replica.start(timeout=600)
            replica.wait_ready(timeout=3600, poll=0.1)
            catchup_s = time.time() - t0
            n = index_vectors(rport)
            status = H.request(rport, "GET", "/readyz")[2]
            rss_mb = (replica.hwm_kb() or 0) / 1024
        finally:
            replica.stop()
            primary.stop()
            nats.kill()
            nats.wait()
    r = {"shapes": a.shapes, "seed_s": seed_s, "primary_publish_s": publish_s,
         "publish_per_s": a.shapes / publish_s, "replica_catchup_s": catchup_s,
         "catchup_per_s": a.shapes / catchup_s, "replica_index_vectors": n,
         "replica_peak_rss_mb": rss_mb, "replica_status": status.get("replica") if isinstance(status, dict) else None}
    print(json.dumps(r, indent=1))
    print(f"\n| shapes | primary publishes the feed | replica start to /readyz 200 | replica index | replica peak RSS |")
    print("|---|---|---|---|---|")
    print(f"| {a.shapes} | {publish_s:.1f} s ({r['publish_per_s']:.0f}/s) | {catchup_s:.1f} s "
          f"({r['catchup_per_s']:.0f}/s) | {n} vectors | {rss_mb:.0f} MB |")
    if n != a.shapes:
        raise SystemExit(f"the replica indexed {n} of {a.shapes}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(r, f, indent=1)


if __name__ == "__main__":
    main()
