"""``amm``: the command line. Each subcommand lives in its own module with a
``main(argv) -> int``; this dispatcher only finds it and turns a
configuration error into one clear line and exit code 2."""

from __future__ import annotations

import importlib
import os
import sys

from companion.settings.params import ConfigError

COMMANDS = {
    "simulate": ("companion.cli.simulate", "offline closed loop under perfect velocity tracking, with plots"),
    "fly": ("companion.cli.fly", "fly a mission against an autopilot (or --sim, the built-in mock)"),
    "check": ("companion.cli.check", "can the mission be flown? speed, acceleration, arm, fence, take-off"),
    "serve": ("companion.cli.serve", "the systemd service: fly when the pilot hands over control"),
    "sitl": ("sitl_mock.cli", "run the mock autopilot on MAVLink endpoints"),
    "view": ("companion.cli.view", "replay a finished flight (run dir or .tlog) in the browser"),
    "bench": ("companion.cli.bench", "benchmarks: controller step, mock speed, loop timing, link budget"),
    "sweep": ("companion.cli.sweep", "many lockstep flights on Dask: tuning and robustness tables"),
}


def usage() -> str:
    lines = ["usage: amm COMMAND [options]   (amm COMMAND --help for its options)", "", "commands:"]
    lines += [f"  {name:<9} {doc}" for name, (_mod, doc) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(usage(), file=sys.stdout if argv else sys.stderr)
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"amm: unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[name][0])
    try:
        return int(module.main(rest) or 0)
    except ConfigError as err:
        print(f"amm {name}: configuration error: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. piped into `head`: not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except KeyboardInterrupt:
        print(f"amm {name}: interrupted", file=sys.stderr)
        return 130
