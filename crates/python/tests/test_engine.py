"""The engine from Python: networks, steady states, the simulator, runs, the catalogue."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import fluidmas
from conftest import DATA, STARTUP


def test_booster_station_solves_as_the_cli_reports():
    net = fluidmas.load_network(DATA / "networks" / "booster_station.toml")
    r = net.solve()
    assert r["converged"]
    # the documented steady state of the file's own settings (hydraulics' doc test: 1.585 m³/h)
    assert r["flows"]["valve1"] == pytest.approx(1.585, abs=0.01)
    assert r["valves"]["valve1"]["flow"] == r["flows"]["valve1"]
    k = net.link_ids.index("valve1")
    assert r["arrays"]["flow"][k] == r["flows"]["valve1"]
    assert set(r["powers"]) == set(net.pump_ids) and all(p > 0 for p in r["powers"].values())
    j = net.node_ids.index(next(iter(r["heads"])))
    assert r["arrays"]["head"][j] == r["heads"][net.node_ids[j]]


def test_commands_change_the_state_and_bad_ones_get_the_cli_message():
    net = fluidmas.booster_station()
    full, throttled = net.solve(), net.solve({"pump1": 0.8, "valve3": 0.5})
    assert throttled["flows"]["valve3"] < full["flows"]["valve3"]
    assert throttled["pumps"]["pump1"]["speed"] == pytest.approx(0.8)
    with pytest.raises(fluidmas.FluidmasError, match="no such link; links with a setting: pump1"):
        net.solve({"pump9": 0.5})
    with pytest.raises(fluidmas.FluidmasError, match="valve3"):
        net.solve({"valve3": math.nan})
    with pytest.raises(fluidmas.FluidmasError, match="pump1"):
        net.solve({"pump1": 7.0})
    with pytest.raises(fluidmas.FluidmasError, match="not a number"):
        net.solve({"pump1": "fast"})
    with pytest.raises(fluidmas.FluidmasError, match="no-such-file"):
        fluidmas.load_network("no-such-file.toml")


def test_an_epanet_network_reads_and_solves():
    net = fluidmas.load_network(DATA / "networks" / "epanet" / "Net1.inp")
    r = net.solve()
    assert r["converged"] and len(r["heads"]) == len(net.node_ids) > 5
    assert np.all(np.isfinite(r["arrays"]["head"]))


def test_the_simulator_moves_toward_a_command():
    net = fluidmas.booster_station()
    sim = fluidmas.Simulator(net, dt=0.025)
    before = sim.state()
    sim.set_commands({"valve1": 0.2})
    sim.advance(5.0)
    after = sim.state()
    assert sim.time == pytest.approx(5.0)
    k = net.link_ids.index("valve1")
    assert after["arrays"]["commands"][k] == 0.2
    assert after["arrays"]["settings"][k] == pytest.approx(0.2, abs=1e-6)
    assert after["flows"]["valve1"] < before["flows"]["valve1"] - 0.1
    with pytest.raises(fluidmas.FluidmasError, match="dt"):
        fluidmas.Simulator(net, dt=-1.0)
    with pytest.raises(fluidmas.FluidmasError, match="duration"):
        sim.advance(math.nan)


def test_controllers_is_the_catalogue():
    names = [c["name"] for c in fluidmas.controllers()]
    assert {"uncontrolled", "constant-pressure", "optimal", "mpc", "madrl-central"} <= set(names)
    cp = next(c for c in fluidmas.controllers() if c["name"] == "constant-pressure")
    assert cp["parameters"]["safety_factor"][0] == 1.0


def _summary_without_timing(s):
    return {k: v for k, v in s.items() if k != "timing"}


def test_run_gives_the_summary_of_the_cli(cli, tmp_path):
    """`fluidmas.run` against the binary's `fluidmas run … summary.json` (the same Rust runner
    behind both), on the start-up scenario with a parameter override."""
    summary, series = fluidmas.run(STARTUP, controller="proportional-pressure", params={"safety_factor": 1.1})
    out = tmp_path / "cli"
    subprocess.run(
        [cli, "run", str(STARTUP), "--controller", "proportional-pressure", "--param", "safety_factor=1.1", "--out", str(out)],
        check=True,
        capture_output=True,
    )
    expected = json.loads((out / "summary.json").read_text())
    assert _summary_without_timing(summary) == _summary_without_timing(expected)
    assert summary["total_cost"] == pytest.approx(float(np.sum(series["global_cost"])), rel=1e-12)
    # the series has the columns of timeseries.csv, in its order
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert list(series.keys()) == header
    assert len(series["time_s"]) == 60


def test_run_on_a_generated_building_writes_the_cli_files(building, tmp_path):
    summary, series = fluidmas.run(building, out=tmp_path / "run")
    assert summary["controller"] == "constant-pressure" and summary["duration_s"] == 20.0
    assert (tmp_path / "run" / "summary.json").exists()
    written = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert _summary_without_timing(written) == _summary_without_timing(summary)
    assert len(summary["agent_costs"]) == len(fluidmas.load_network(building.replace("scenario.toml", "network.toml")).pump_ids) + 6


def test_bad_runs_raise_the_cli_messages():
    with pytest.raises(fluidmas.FluidmasError, match="unknown controller 'nope'"):
        fluidmas.run(STARTUP, controller="nope")
    with pytest.raises(fluidmas.FluidmasError, match="has no parameter 'no_such_parameter'"):
        fluidmas.run(STARTUP, params={"no_such_parameter": 1.0})
    with pytest.raises(fluidmas.FluidmasError, match="expected a number or a text"):
        fluidmas.run(STARTUP, params={"safety_factor": [1.0]})
    with pytest.raises(fluidmas.FluidmasError, match="cannot read the file"):
        fluidmas.run("missing.toml")


def test_import_is_fast_and_loads_neither_numpy_nor_the_rl_libraries():
    code = (
        "import sys, time; t = time.perf_counter(); import fluidmas; dt = time.perf_counter() - t; "
        "print(dt, *(m in sys.modules for m in ('numpy', 'gymnasium', 'pettingzoo')))"
    )
    runs = [subprocess.check_output([sys.executable, "-c", code], text=True).split() for _ in range(3)]
    assert all(r[1:] == ["False", "False", "False"] for r in runs), runs
    assert min(float(r[0]) for r in runs) < 0.2, runs


def test_run_without_pandas_gives_numpy_arrays(monkeypatch):
    pandas = pytest.importorskip("pandas")
    summary, frame = fluidmas.run(STARTUP)
    assert isinstance(frame, pandas.DataFrame)
    monkeypatch.setitem(sys.modules, "pandas", None)  # `import pandas` now raises ImportError
    again, series = fluidmas.run(STARTUP)
    assert isinstance(series, dict) and isinstance(series["global_cost"], np.ndarray)
    np.testing.assert_array_equal(series["global_cost"], frame["global_cost"].to_numpy())
    assert again["total_cost"] == summary["total_cost"]
