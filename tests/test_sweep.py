"""Robustness sweeps: every grid point runs, results equal single runs, bad grids are named."""
import csv
import math

import pytest

from mwip_fmi.cli import main
from mwip_fmi.engine import run_scenario
from mwip_fmi.monitor import metrics
from mwip_fmi.params import ParameterError
from mwip_fmi.sweep import grid, summarize, sweep


def test_sweep_runs_the_whole_grid_in_parallel(tmp_path):
    params = {"m_b": [200.0, 310.6], "alpha": [0.0, math.radians(-5)]}
    path = sweep("smc1", [0, 1, 2], params, tmp_path, t_stop=3.0, jobs=2)
    rows = list(csv.DictReader(path.open()))
    assert len(rows) == 3 * 2 * 2
    assert {(r["seed"], r["params"]) for r in rows} == {
        (str(s), f"m_b={m:g};alpha={a:g}") for s in (0, 1, 2) for m in params["m_b"] for a in params["alpha"]}
    # a worker's result is the single run's result
    seed, values, sc = next(p for p in grid("smc1", [2], params, t_stop=3.0) if p[1]["m_b"] == 200.0)
    single = metrics(run_scenario(sc, "reference"))
    row = next(r for r in rows if r["seed"] == "2" and r["params"] == f"m_b=200;alpha={values['alpha']:g}")
    assert float(row["final_dth_w"]) == single.final_dth_w and row["status"] == single.status
    assert "m_b=200;alpha=0" in summarize(path)


def test_seeds_change_the_disturbances(tmp_path):
    path = sweep("smc1", [0, 1], {}, tmp_path, t_stop=2.0, jobs=1)
    finals = {r["seed"]: r["final_dth_w"] for r in csv.DictReader(path.open())}
    assert finals["0"] != finals["1"]


@pytest.mark.parametrize("args,match", [
    (["--vary", "mass=1,2"], "--vary mass: not a plant or disturbance parameter"),
    (["--vary", "m_b=-1"], "parameter m_b = -1 kg is out of range"),
    (["--vary", "m_b=a,b"], "not a comma-separated list"),
    (["--seeds", "x:y"], "--seeds 'x:y'"),
])
def test_bad_sweep_arguments_are_named(tmp_path, capsys, args, match):
    assert main(["sweep", "--out", str(tmp_path), *args]) == 1
    assert match in capsys.readouterr().err
    with pytest.raises(ParameterError):
        list(grid("smc1", [0], {"alpha": [2.0]}))
