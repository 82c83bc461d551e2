"""The ``helijax point`` command: JSON contract, human output, one-line errors."""

import json
import subprocess
import sys

import numpy as np
import pytest

import helijax as hj
from helijax import _paper as paper
from helijax.cli import main


def run(*args):
    return subprocess.run([sys.executable, "-m", "helijax.cli", *args], capture_output=True, text=True, timeout=300)


def run_here(capsys, *args):
    """``main`` in this process (the entry point's code, without a 2 s interpreter start per case):
    (exit status, stdout, stderr); argparse's own errors exit through SystemExit."""
    try:
        rc = main(list(args))
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def test_point_json_equilibria_and_lyapunov(capsys):
    rc = main(["point", "--json", "--n-starts", "512", "--t-transient", "20", "--t-measure", "40"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    eqs = out["equilibria"]
    # Each is an equilibrium by the identity f(E) = 0, and one is the paper's E1 (Table 2, printed to
    # 4 decimals, which the report finds off the computed point by up to 6e-4).
    assert all(_residual(e["state"], hj.HeliParams()) < 1e-8 for e in eqs)
    assert any(np.allclose(e["state"], paper.E1, atol=1e-3) for e in eqs)
    for e in eqs:
        assert len(e["state"]) == 5 and all(len(z) == 2 for z in e["eigenvalues"])
        assert sum(z[0] for z in e["eigenvalues"]) == pytest.approx(-20.0, rel=1e-10)
        assert e["label"] in {"stable-focus", "stable-node", "saddle", "saddle-focus", "unstable-focus",
                              "unstable-node", "non-hyperbolic"}
    ly = out["lyapunov"]
    assert set(ly) >= {"exponents", "stderr", "kaplan_yorke"}
    assert len(ly["exponents"]) == 5 and ly["exponents"][0] < 0
    assert sum(ly["exponents"]) == pytest.approx(-20.0, rel=1e-6)


def test_point_parameters_by_paper_name(capsys):
    rc = main(["point", "--json", "--equilibria", "--I_x", "0.29", "--I_y", "0.233",
               "--I_z", "0.236", "--k", "18", "--beta", "10"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert "lyapunov" not in out
    assert out["parameters"]["I_x"] == 0.29 and out["parameters"]["k"] == 18.0
    p = hj.HeliParams(I_x=0.29, I_y=0.233, I_z=0.236, k=18.0, beta=10.0)
    assert all(_residual(e["state"], p) < 1e-8 for e in out["equilibria"])
    # The controlled system's E3 (Sect. 3.4): the paper's omega_x and b to its 4 decimals (its a and b columns
    # carry the sign and rounding slips the report lists, so only these two are compared).
    assert any(abs(e["state"][0] - paper.E3[0]) < 1e-3 and abs(e["state"][4] - paper.E3[4]) < 1e-3
               for e in out["equilibria"])


def _residual(state, params) -> float:
    """max |f(E)|: zero at an equilibrium (the printed state is rounded: 1e-8 allows for its digits)."""
    return float(np.max(np.abs(np.asarray(hj.vector_field(0.0, np.asarray(state, float), params)))))


def test_point_trim_and_text_output(capsys):
    rc = main(["point", "--lyapunov", "--n-exponents", "2", "--T_t", "trim", "--t-transient", "10",
               "--t-measure", "20"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "L1 = " in text and "L2 = " in text and "L3" not in text
    assert "T_t=4.2063 N" in text  # Q_m / l_t = 3.8277 / 0.91


@pytest.mark.parametrize(
    "args, culprit",
    [
        (["--I_x", "-0.1"], "I_x"),
        (["--I_x", "abc"], "I_x"),
        (["--tau", "0"], "tau"),
        (["--T_t", "trimm"], "T_t"),
        (["--dt", "0"], "dt"),
        (["--t-measure", "-5"], "t_measure"),
        (["--n-exponents", "7"], "n-exponents"),
        (["--y0", "1", "2"], "y0"),
        (["--y0", "1", "2", "3", "4", "nan"], "y0"),
        (["--I_q", "3"], "I_q"),
        (["--channel", "u_yaw"], "channel"),
    ],
)
def test_bad_input_exits_nonzero_with_one_line(args, culprit, capsys):
    rc, _, err = run_here(capsys, "point", *args)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert culprit in lines[0]
    assert "Traceback" not in err


def test_unknown_option_suggests_a_name():
    # The installed entry point itself, in a process of its own: exit status and stderr as a shell sees them.
    r = run("point", "--I_xx", "3")
    assert r.returncode == 2 and "did you mean '--I_x'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_help_has_worked_example(capsys):
    rc, out, _ = run_here(capsys, "point", "--help")
    assert rc == 0
    assert "helijax point --y0 -54 -0.7 4 2 6 --lyapunov --json" in out
    assert "--K_beta" in out
