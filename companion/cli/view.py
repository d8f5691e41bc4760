"""``amm view``: replay a finished flight in the browser.

    amm view RUN_DIR|FILE.tlog [--port PORT] [--host HOST] [--view-allow-remote]
             [--mission FILE|NAME]

A run directory (``amm fly --out``) replays its ``cycles.csv`` (the pose
from its ``flight.tlog``); a bare ``.tlog`` is rebuilt from the telemetry
(:mod:`companion.view.replay`). The mission gives the geometry, limits,
fence and, for a bare tlog, the trajectory (default: saddle, as ``amm
fly``). The page has a time slider and play/pause at 0.25x-8x; the server
is the live view's, read-only. Runs until Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path

from companion.settings.config import load_config
from companion.settings.params import ConfigError


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="amm view", description="Replay a flight in the browser.")
    p.add_argument("source", metavar="RUN_DIR|FILE.tlog", help="an amm fly --out directory or a .tlog")
    p.add_argument("--port", type=int, default=8765, help="TCP port (default 8765; 0 = any free port)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--view-allow-remote", action="store_true",
                   help="allow a --host other than loopback (prints a warning)")
    p.add_argument("--mission", default="saddle", metavar="FILE|NAME",
                   help="the mission that was flown (geometry, limits, trajectory; default: saddle)")
    return p


def main(argv: list[str] | None = None) -> int:
    try:
        args = parser().parse_args(sys.argv[1:] if argv is None else argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    if not 0 <= args.port <= 65535:
        print(f"amm view: --port {args.port}: not a TCP port (0..65535; 0 = any free port)", file=sys.stderr)
        return 2
    from companion.view import replay
    from companion.view.server import ViewAddressError, ViewServer, check_host
    try:
        name = args.mission
        cfg = load_config(f"missions/{name}" if "/" not in name and not Path(name).exists() else name)
        check_host(args.host, args.view_allow_remote)
        data = replay.load(args.source, cfg)
    except (ConfigError, ViewAddressError, FileNotFoundError, replay.ReplayError) as err:
        print(f"amm view: {err}", file=sys.stderr)
        return 2
    if not data["frames"]:
        print(f"amm view: {args.source}: nothing to replay (no cycles)", file=sys.stderr)
        return 2
    body = json.dumps(data, separators=(",", ":"), allow_nan=False).encode()
    try:
        server = ViewServer((args.host, args.port), data["scene"], replay=body).start()
    except OSError as err:
        print(f"amm view: cannot serve on {args.host}:{args.port}: {err}", file=sys.stderr)
        return 2
    print(f"replay of {data['scene']['source']}: {len(data['frames'])} frames, "
          f"{data['frames'][-1]['t'] - data['frames'][0]['t']:.1f} s", file=sys.stderr)
    print(f"view: {server.url}", file=sys.stderr, flush=True)
    done = threading.Event()
    old = signal.signal(signal.SIGTERM, lambda *_: done.set())
    try:
        done.wait()
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, old)
        server.stop()
    return 0
