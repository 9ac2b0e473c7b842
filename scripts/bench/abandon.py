#!/usr/bin/env python3
"""Clients that give up: opens N connections to a running server, sends one
`GET /v1/shapes/{random id}/similar?k=10` on each, closes them all without reading, then prints
the server's `tdsearch_searches_abandoned_total` and `/similar` 200 counts (`/metrics`).

    python3 scripts/bench/abandon.py --port 18080 --ids DATA/ids.txt [--connections 400] [--rounds 3]

Run it against a server whose searches queue (e.g. `index.search_threads = 1` on a seeded
store of 100K shapes, `tdsearch seed`): the searches still in line when their sockets close
are not run (docs/INDEX.md, "Label filters, the query from memory, and a search gate").
"""
import argparse
import random
import socket
import time
import urllib.request


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--ids", required=True, help="file of stored shape ids, one a line")
    ap.add_argument("--connections", type=int, default=400)
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    ids = [line.strip() for line in open(a.ids) if line.strip()]
    for _ in range(a.rounds):
        socks = []
        for _ in range(a.connections):
            s = socket.create_connection(("127.0.0.1", a.port))
            req = f"GET /v1/shapes/{random.choice(ids)}/similar?k=10 HTTP/1.1\r\nHost: x\r\n\r\n"
            s.sendall(req.encode())
            socks.append(s)
        for s in socks:
            s.close()
    time.sleep(2)
    body = urllib.request.urlopen(f"http://127.0.0.1:{a.port}/metrics").read().decode()
    sent = a.connections * a.rounds
    for line in body.splitlines():
        if line.startswith("tdsearch_searches_abandoned_total") or (
                line.startswith("tdsearch_http_requests_total") and "similar" in line):
            print(line)
    print(f"requests sent and abandoned by their clients: {sent}")


if __name__ == "__main__":
    main()
