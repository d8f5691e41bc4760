"""Trajectories from outside the program, read at the edge: a CSV file of samples
(``[trajectory.csv] file``) and a Python function (``[trajectory.python] target``).

A relative file is relative to the TOML file that names it (:func:`relative_to`,
applied to each file's table as it is read, so a ``base`` file's path stays its
own). :func:`attach` reads the samples and builds the spline (the core's
:func:`companion.core.trajectories.spline_through`), or imports the function and
calls it once at t = 0, when the configuration is loaded: a bad file is a
:class:`ConfigError` before anything is sent, naming the mission file, the key,
and the CSV's row. The trajectory the core then gets is a pure function of t.
"""

from __future__ import annotations

import csv
import dataclasses
import importlib
import importlib.util
import math
import sys
from pathlib import Path

from companion.core.trajectories import SPLINE_DEGREE, FromCallable, spline_through
from companion.settings.params import ConfigError

COLUMNS = ("t", "x", "y", "z")
OPTIONAL = ("yaw",)


def relative_to(table: dict, toml_path: Path) -> dict:
    """``table`` (one TOML file's) with a relative CSV file or ``.py`` target made
    relative to that file's folder."""
    traj = table.get("trajectory")
    if not isinstance(traj, dict):
        return table
    here = Path(toml_path).parent
    c = traj.get("csv")
    if isinstance(c, dict) and isinstance(c.get("file"), str) and c["file"] and not Path(c["file"]).is_absolute():
        c["file"] = str(here / c["file"])
    p = traj.get("python")
    if isinstance(p, dict) and isinstance(p.get("target"), str):
        module, sep, func = p["target"].rpartition(":")
        if sep and module.endswith(".py") and not Path(module).is_absolute():
            p["target"] = f"{here / module}:{func}"
    return table


def attach(cfg):
    """``cfg`` with its csv spline or python function made (the other trajectories: as is)."""
    traj = cfg.trajectory
    if traj.name == "csv":
        spline = read_spline(traj.csv.file, cfg.source)
        traj = dataclasses.replace(traj, csv=dataclasses.replace(traj.csv, spline=spline))
    elif traj.name == "python":
        func = import_target(traj.python.target, cfg.source)
        traj = dataclasses.replace(traj, python=dataclasses.replace(traj.python, function=func))
    else:
        return cfg
    return dataclasses.replace(cfg, trajectory=traj)


def read_samples(path: str, source: str) -> tuple[list, list, list | None]:
    """(t, xyz, yaw or None) from the CSV; ConfigError naming the row for a bad one."""
    key = "trajectory.csv.file"

    def bad(problem: str) -> ConfigError:
        return ConfigError(source, key, f"{path}: {problem}")
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            lines = [(n, row) for n, row in enumerate(csv.reader(fh), start=1)
                     if row and not row[0].lstrip().startswith("#") and any(c.strip() for c in row)]
    except FileNotFoundError:
        raise bad("no such file") from None
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise bad(f"cannot be read: {err}") from None
    if not lines:
        raise bad("empty: expected a header row t,x,y,z[,yaw] and the samples")
    line, header = lines[0]
    names = [h.strip().lower() for h in header]
    unknown = [n for n in names if n not in COLUMNS + OPTIONAL]
    if unknown or any(c not in names for c in COLUMNS) or len(set(names)) != len(names):
        raise bad(f"line {line}: the header must name the columns t, x, y, z (and optionally yaw), "
                  f"each once; got {','.join(header)}")
    col = {n: i for i, n in enumerate(names)}
    t, xyz, yaw = [], [], [] if "yaw" in col else None
    for row_no, (line, row) in enumerate(lines[1:], start=1):
        where = f"row {row_no} (line {line})"
        if len(row) != len(names):
            raise bad(f"{where}: {len(row)} values, expected {len(names)} ({','.join(names)})")
        vals = {}
        for n, i in col.items():
            try:
                vals[n] = float(row[i])
            except ValueError:
                raise bad(f"{where}: {n} = {row[i].strip()!r} is not a number") from None
            if not math.isfinite(vals[n]):
                raise bad(f"{where}: {n} = {row[i].strip()} is not finite")
        if t and not vals["t"] > t[-1]:
            raise bad(f"{where}: t = {vals['t']:g} s does not increase (the row before has {t[-1]:g} s)")
        t.append(vals["t"])
        xyz.append((vals["x"], vals["y"], vals["z"]))
        if yaw is not None:
            yaw.append(vals["yaw"])
    if len(t) < SPLINE_DEGREE + 1:
        raise bad(f"{len(t)} rows; the quintic spline needs at least {SPLINE_DEGREE + 1}")
    return t, xyz, yaw


def read_spline(path: str, source: str):
    t, xyz, yaw = read_samples(path, source)
    return spline_through(tuple(t), tuple(xyz), None if yaw is None else tuple(yaw))


def import_target(target: str, source: str):
    """The function ``module:function`` (or ``file.py:function``) names, called once at
    t = 0 to check it returns three finite 3-vectors; ConfigError otherwise."""
    key = "trajectory.python.target"
    module_name, sep, func_name = target.rpartition(":")
    if not sep or not module_name or not func_name.isidentifier():
        raise ConfigError(source, key, f"expected 'module:function' or 'file.py:function', got {target!r}")
    try:
        if module_name.endswith(".py"):
            spec = importlib.util.spec_from_file_location(Path(module_name).stem, module_name)
            if spec is None or not Path(module_name).exists():
                raise ConfigError(source, key, f"{module_name}: no such file")
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
        else:
            module = importlib.import_module(module_name)
    except ConfigError:
        raise
    except Exception as err:            # the user's module: any import failure is a bad target
        raise ConfigError(source, key, f"cannot import {module_name}: {type(err).__name__}: {err}") from None
    func = getattr(module, func_name, None)
    if not callable(func):
        raise ConfigError(source, key, f"{module_name} has no function {func_name!r}")
    p, v, a = FromCallable(func, target).sample(0.0)
    if not all(math.isfinite(c) for c in p + v + a):
        raise ConfigError(source, key, f"{target}(0.0) must return (position, velocity, acceleration), "
                                       "three finite 3-vectors (ENU m, m/s, m/s^2)")
    sys.modules.setdefault(module.__name__, module)
    return func
