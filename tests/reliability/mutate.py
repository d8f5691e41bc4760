"""Mutation check: break one thing at a time and check that the tests that
must notice it fail on a behavioural assertion.

    python tests/reliability/mutate.py [--list] [--keep] [NAME_PREFIX ...]

Works on a copy of the tree in a temporary directory (the working tree is
never edited): each mutation is applied to the copy, the catching tests run
there (``PYTHONPATH`` and ``amm_config`` point at the copy, so subprocess
tests run the mutated code too), and the copy's file is restored. A
mutation counts as *caught* only when at least one catching test fails with
an ``AssertionError`` in its test body; a failure by any other exception
(KeyError, ImportError, a timeout, an error in a fixture) is reported as
*not caught by an assertion*. Run on demand, not in CI (not collected: no
``test_`` prefix); about 5 minutes. The list of mutations and their catching
tests is in docs/testing.md.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Mutation:
    name: str
    path: str              # relative to the repository root
    old: str               # must occur exactly once
    new: str
    tests: tuple[str, ...]  # pytest node ids (file or file::test, ``-k`` style prefix allowed)


LOCKSTEP = "tests/integration/test_lockstep_mock.py"
SIMULATE = "tests/core/test_simulate.py"
REL = "tests/reliability/"

MUTATIONS = (
    # --- the figures ------------------------------------------------------------------
    Mutation("G1 gain K 1 -> 0.6", "config/default.toml", "K = [1.0, 1.0, 1.0]", "K = [0.6, 0.6, 0.6]",
             (f"{LOCKSTEP}::test_flown_figures_pinned", f"{SIMULATE}::test_summary_figures")),
    Mutation("G2 saturation L 0.5 -> 0.3", "config/default.toml", "L = [0.5, 0.5, 0.5]",
             "L = [0.3, 0.3, 0.3]",
             (f"{SIMULATE}::test_summary_figures", f"{LOCKSTEP}::test_flown_figures_pinned")),
    Mutation("F1 ENU->NED z sign", "companion/core/frames.py",
             'def enu_to_ned(v: Vec3) -> Vec3:\n    """A position or velocity from ENU to NED (the map is its own inverse)."""\n'
             "    return (v[1], v[0], -v[2])",
             'def enu_to_ned(v: Vec3) -> Vec3:\n    """A position or velocity from ENU to NED (the map is its own inverse)."""\n'
             "    return (v[1], v[0], v[2])",
             ("tests/core/test_frames.py", f"{LOCKSTEP}::test_flown_figures_pinned")),
    Mutation("F2 yaw-rate sign", "companion/core/frames.py", "    return -rate_enu\n", "    return rate_enu\n",
             ("tests/core/test_frames.py", f"{LOCKSTEP}::test_flown_figures_pinned")),
    Mutation("F3 FLU->FRD lateral sign", "companion/core/frames.py",
             "def flu_to_frd(v: Vec3) -> Vec3:\n    return (v[0], -v[1], -v[2])",
             "def flu_to_frd(v: Vec3) -> Vec3:\n    return (v[0], v[1], -v[2])",
             ("tests/core/test_frames.py", f"{LOCKSTEP}::test_body_ned_frame_flies_the_same")),
    # the Jacobian's forearm terms (kinematics.terms: used by J and by the hot path's
    # closed-form solve, not by h); and one entry of the assembled J (general W, tests)
    Mutation("J1 Jacobian forearm d sign", "companion/core/kinematics.py",
             "arm.l2 * math.sin(q2) + b, b, d)", "arm.l2 * math.sin(q2) + b, b, -d)",
             ("tests/core/test_kinematics.py", SIMULATE)),
    Mutation("J2 Jacobian forearm b sign", "companion/core/kinematics.py",
             "arm.l2 * math.sin(q2) + b, b, d)", "arm.l2 * math.sin(q2) + b, -b, d)",
             ("tests/core/test_kinematics.py", SIMULATE)),
    Mutation("J3 assembled J dx/du_m sign", "companion/core/kinematics.py",
             "(c, -s, 0.0, r * s1, r * s1, a * c1, b * c1),", "(c, s, 0.0, r * s1, r * s1, a * c1, b * c1),",
             ("tests/core/test_kinematics.py", "tests/core/test_control.py")),
    Mutation("L1 lead ignored", "companion/core/control.py", "hdot_d = traj.at(t + t_lead_s)[1]",
             "hdot_d = traj.at(t)[1]",
             (f"{LOCKSTEP}::test_lead_ratio_pinned", f"{LOCKSTEP}::test_flown_figures_pinned")),
    Mutation("L2 lead doubled", "companion/core/control.py", "hdot_d = traj.at(t + t_lead_s)[1]",
             "hdot_d = traj.at(t + 2.0 * t_lead_s)[1]",
             (f"{LOCKSTEP}::test_lead_ratio_pinned", f"{LOCKSTEP}::test_flown_figures_pinned")),
    Mutation("B1 budget: 8 bits a byte", "companion/mavlink/budget.py",
             "return None if baud is None else baud / 10.0", "return None if baud is None else baud / 8.0",
             ("tests/mavlink/test_budget.py",)),
    Mutation("B2 budget: one joint counted", "companion/mavlink/budget.py",
             "cmd_hz = plan.joints * plan.joint_command_hz", "cmd_hz = plan.joint_command_hz",
             ("tests/mavlink/test_budget.py",)),
    Mutation("B3 budget: refusal at 130 %", "companion/mavlink/budget.py", "    if fraction > refuse:",
             "    if fraction > refuse + 0.5:", ("tests/mavlink/test_budget.py",)),
    # --- the failsafes (tests/reliability) ------------------------------------------------
    Mutation("M1 liveness = heartbeat only", "companion/flight/supervisor.py",
             "age = v.link_age(now)", "age = v.heartbeat_age(now)",
             (f"{REL}test_rel_lockstep.py::test_short_mission_completes_under_30pct",)),
    Mutation("M2 no reset detection", "companion/flight/vehicle.py",
             "        if old is None or not old.armed or new.armed:\n            return", "        return",
             (f"{REL}test_rel_lockstep.py::test_reboot_mid", f"{REL}test_rel_units.py::test_back_disarmed")),
    Mutation("M3 no handover supervision", "companion/flight/supervisor.py",
             "            events += self._handover(now, phase, profile)", "            pass",
             (f"{REL}test_rel_lockstep.py::test_pilot_takes_control",)),
    Mutation("M4 no mode check in control", "companion/flight/supervisor.py",
             "        if mode is None or profile is None or profile.is_control_mode(mode):",
             "        if True:", (f"{REL}test_rel_lockstep.py::test_pilot_takes_control",)),
    Mutation("M5 stale estimate used", "companion/flight/estimator.py", "        if age > self.timeout_s:",
             "        if False:",
             (f"{REL}test_rel_lockstep.py::test_estimate_failure", f"{REL}test_rel_lockstep.py::test_link_cut")),
    Mutation("M6 NaN accepted", "companion/flight/estimator.py",
             "            if _finite(*record.pos_enu, *record.vel_enu):", "            if True:",
             (f"{REL}test_rel_lockstep.py::test_estimate_failure",)),
    Mutation("M7 no runtime fence", "companion/flight/supervisor.py",
             "            if why:\n                return [(Event.FAILSAFE, Reason(K.GEOFENCE,",
             "            if False:\n                return [(Event.FAILSAFE, Reason(K.GEOFENCE,",
             (f"{REL}test_rel_lockstep.py::test_runtime_fence", f"{REL}test_rel_lockstep.py::test_end_effector")),
    Mutation("M8 SIGTERM as SIGINT", "companion/flight/supervisor.py",
             'stop = self.service or s.stop_reason == "SIGTERM"', "stop = self.service",
             (f"{REL}test_rel_sockets.py::test_sigterm", f"{REL}test_rel_units.py::test_sigterm")),
    Mutation("M9 no setpoint timeout", "companion/settings/sections.py",
             "set_setpoint_timeout: bool = param(True,", "set_setpoint_timeout: bool = param(False,",
             (f"{REL}test_rel_lockstep.py::test_link_cut", f"{REL}test_rel_sockets.py::test_sigkill")),
    Mutation("M10 bad frames not reported", "companion/runtime/loop.py",
             '            "link_bad_frames": st.bad_frames,\n',
             '            "link_bad_frames": 0,\n',
             (f"{REL}test_rel_lockstep.py::test_corrupted",)),
    # --- the error tally: the reported tracking error halved ---------------------------------
    Mutation("T1 error tally halved", "companion/flight/step.py",
             "self.tally.errors_m.append(s.error_m)", "self.tally.errors_m.append(0.5 * s.error_m)",
             (f"{LOCKSTEP}::test_flown_figures_pinned",
              "tests/integration/test_error_from_tlog.py::test_reported_error_agrees_with_the_tlog")),
    Mutation("M11 no fence pre-check", "companion/flight/feasibility.py",
             "        if why:\n            return f\"{what} {why}\"", "        if False:\n            return f\"{what} {why}\"", (f"{REL}test_rel_refuse.py::test_mission_leaving",)),
)


PLUGIN = '''
import json, os
import pytest
_out = []

@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    if rep.failed:
        et = call.excinfo.type if call.excinfo is not None else None
        _out.append({"test": item.nodeid, "when": rep.when, "exc": et.__name__ if et else "?",
                     "assertion": bool(et is not None and rep.when == "call" and issubclass(et, AssertionError))})

def pytest_sessionfinish(session, exitstatus):
    with open(os.environ["MUTATE_REPORT"], "w") as fh:
        json.dump(_out, fh)
'''


def copy_tree(dst: Path) -> Path:
    """The repository's files (not .git, venvs, caches, run outputs) copied to ``dst``."""
    ignore = shutil.ignore_patterns(".git", ".venv", "venv*", "__pycache__", "*.egg-info", ".pytest_cache",
                                    "runs", "amm-flight", ".hypothesis")
    tree = dst / "tree"
    shutil.copytree(ROOT, tree, ignore=ignore, symlinks=True)
    (tree / "amm_config").symlink_to("config", target_is_directory=True)   # the shipped configs, from the copy
    (dst / "mutate_plugin.py").write_text(PLUGIN)
    return tree


def pytest_args(tests: tuple[str, ...]) -> list[str]:
    """Node ids whose test part may be a prefix: files, then ``-k`` over the prefixes."""
    files = sorted({t.split("::")[0] for t in tests})
    names = [t.split("::")[1] for t in tests if "::" in t]
    whole_files = {t for t in tests if "::" not in t}
    args = files
    if names and not whole_files:
        args += ["-k", " or ".join(names)]
    return args


def run_tests(work: Path, tree: Path, tests: tuple[str, ...]) -> tuple[int, list, str]:
    report = work / "report.json"
    report.unlink(missing_ok=True)
    env = dict(os.environ, PYTHONPATH=f"{tree}{os.pathsep}{work}", MUTATE_REPORT=str(report),
               PYTHONDONTWRITEBYTECODE="1")
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "mutate_plugin",
           *pytest_args(tests)]
    r = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=900)
    failures = json.loads(report.read_text()) if report.exists() else []
    last = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else r.stderr.strip()[-300:]
    return r.returncode, failures, last


def check_copy(work: Path, tree: Path) -> None:
    """The copy, not the working tree, is what the tests import."""
    env = dict(os.environ, PYTHONPATH=f"{tree}{os.pathsep}{work}")
    out = subprocess.run([sys.executable, "-c", "import companion, sitl_mock, amm_config; "
                          "print(companion.__file__, sitl_mock.__file__, list(amm_config.__path__)[0])"],
                         cwd=tree, env=env, capture_output=True, text=True, check=True).stdout
    for path in out.split():
        assert Path(path).resolve().is_relative_to(tree.resolve()), f"not the copy: {path}"


def main(argv: list[str]) -> int:
    keep = "--keep" in argv
    names = [a for a in argv if not a.startswith("--")]
    chosen = [m for m in MUTATIONS if not names or any(m.name.startswith(n) for n in names)]
    if "--list" in argv:
        for m in chosen:
            print(f"{m.name:34} {m.path:32} caught by {', '.join(m.tests)}")
        return 0
    work = Path(tempfile.mkdtemp(prefix="amm-mutate-"))
    bad = 0
    try:
        tree = copy_tree(work)
        check_copy(work, tree)
        print(f"copy of {ROOT} in {tree}", flush=True)
        for m in chosen:
            f = tree / m.path
            src = f.read_text()
            assert src.count(m.old) == 1, f"{m.name}: the text to mutate occurs {src.count(m.old)} times in {m.path}"
            f.write_text(src.replace(m.old, m.new))
            try:
                rc, failures, last = run_tests(work, tree, m.tests)
            finally:
                f.write_text(src)
            by_assert = sorted({x["test"] for x in failures if x["assertion"]})
            other = sorted({f"{x['test']} ({x['exc']} in {x['when']})" for x in failures if not x["assertion"]})
            if by_assert:
                verdict = "CAUGHT"
            else:
                verdict = "NOT CAUGHT" if rc == 0 else "NOT CAUGHT BY AN ASSERTION"
                bad += 1
            print(f"{m.name}: {verdict} | {last}", flush=True)
            for t in by_assert:
                print(f"    assertion: {t}", flush=True)
            for t in other:
                print(f"    other:     {t}", flush=True)
    finally:
        if keep:
            print(f"kept {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)
    print(f"{len(chosen) - bad} of {len(chosen)} mutations caught by an assertion", flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
