import json
import subprocess
import sys

import numpy as np
import pytest

from companion.settings.config import load_config
from companion.core.kinematics import forward
from companion.core.simulate import simulate, summarize
from companion.settings.core_config import control_config
from companion.core.trajectories import make_trajectory


@pytest.fixture(scope="module")
def saddle_run():
    cfg = load_config("default.toml")
    traj = make_trajectory(cfg.trajectory, "saddle")
    return cfg, simulate(control_config(cfg), cfg.simulation, traj, 60.0)


def test_starts_about_a_metre_off(saddle_run):
    cfg, res = saddle_run
    e0 = np.linalg.norm(np.array(forward(cfg.simulation.initial_q, cfg.arm.geometry)) - (0.0, 0.2, 3.0))
    assert 0.8 < e0 < 1.5 and res.e[0] == pytest.approx(np.array((0.0, 0.2, 3.0)) - res.h[0])


def test_error_converges_below_a_millimetre(saddle_run):
    _cfg, res = saddle_run
    norm = np.linalg.norm(res.e, axis=1)
    assert norm[-1] < 1e-3
    assert np.all(norm[res.t >= 20.0] < 1e-7)       # docs/results.md: max 5.0e-12 m after 20 s


def test_lyapunov_function_never_increases(saddle_run):
    cfg, res = saddle_run
    lyap = 0.5 * np.sum(res.e ** 2, axis=1)
    tol = cfg.simulation.lyapunov_tol  # the integrator's noise floor, bounded explicitly (1e-14 m^2)
    assert tol <= 1e-14
    assert np.all(np.diff(lyap) <= tol)
    # And it really decreases while the error is above the noise floor.
    big = lyap[:-1] > 1e-10
    assert np.all(np.diff(lyap)[big] < 0)


def test_corrective_term_never_exceeds_L(saddle_run):
    cfg, res = saddle_run
    assert np.all(np.abs(res.corr) <= np.array(cfg.gains.L) + 1e-15)


def test_closed_loop_obeys_the_error_dynamics(saddle_run):
    # Under perfect tracking edot = -L tanh(L^-1 K e): check it numerically.
    cfg, res = saddle_run
    dt = res.t[1] - res.t[0]
    edot = np.gradient(res.e, dt, axis=0)[5:200]
    K, L = np.array(cfg.gains.K), np.array(cfg.gains.L)
    model = -L * np.tanh(K * res.e[5:200] / L)
    assert np.allclose(edot, model, atol=2e-4)


def test_summary_figures(saddle_run):
    """The table of docs/results.md (``amm simulate --trajectory saddle --duration 60 --json``):
    initial error 1.133 m, max after 20 s 5.0e-12 m, 0 of 6000 V increases, 0 %
    saturated, corrective peak 100 % of L (K = 3: the tanh is at its bound while
    the initial metre closes; nothing is scaled). The error after settling is held
    below 1e-7 m: 30x the claim, orders of magnitude below any flown error,
    and a mis-set gain or a wrong Jacobian leaves it at millimetres or more."""
    cfg, res = saddle_run
    s = summarize(res, 20.0, cfg.simulation.lyapunov_tol, cfg.gains.L)
    print(f"\nfigure: simulate saddle 60 s: initial {s['initial_error_m']:.4f} m, rms {s['rms_error_m']:.3g} m, "
          f"max {s['max_error_m']:.3g} m, final {s['final_error_m']:.3g} m, saturated {s['saturated_fraction']}, "
          f"corr peak {s['max_corr_over_L']:.3f} L")
    assert s["lyapunov_increases"] == 0 and s["steps"] == 6001
    assert s["max_error_m"] < 1e-7 and s["rms_error_m"] < 1e-7 and s["final_error_m"] < 1e-7
    assert s["saturated_fraction"] == 0
    assert s["initial_error_m"] == pytest.approx(1.133, rel=0.01)
    assert s["max_corr_over_L"] == pytest.approx(1.0, abs=0.01)


@pytest.mark.parametrize("name", ["hover", "circle", "lemniscate", "waypoints"])
def test_other_trajectories_converge(name):
    cfg = load_config("default.toml")
    res = simulate(control_config(cfg), cfg.simulation, make_trajectory(cfg.trajectory, name), 30.0)
    assert np.linalg.norm(res.e[-1]) < 1e-3


def test_cli_json_and_outputs(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "companion", "simulate", "--trajectory", "saddle",
                           "--duration", "60", "--json", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    figures = json.loads(proc.stdout)  # exactly one JSON object on stdout
    for key in ("rms_error_m", "max_error_m", "final_error_m", "initial_error_m", "lyapunov_increases",
                "saturated_fraction", "steps"):
        assert key in figures
    assert figures["final_error_m"] < 1e-7 and figures["lyapunov_increases"] == 0
    assert figures["max_error_m"] < 1e-7 and figures["saturated_fraction"] == 0
    assert figures["initial_error_m"] > 0.8 and figures["steps"] == 6001
    header = (tmp_path / "simulation.csv").read_text().splitlines()
    assert header[0].startswith("t,hd_x,hd_y,hd_z,h_x,h_y,h_z,e_x,e_y,e_z,v_ul") and len(header) == 6002
    for png in ("fig6_path.png", "fig7_error.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_rejects_bad_duration(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "companion", "simulate", "--duration", "-1", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "--duration" in proc.stderr
