"""fluidmas from Python: the Rust engine of fluidmas — networks, the steady-state solver, the
dynamic simulator, scenario runs with every controller — and a PettingZoo environment
(``fluidmas.env``) for multi-agent reinforcement learning on the plants.

Units as everywhere in fluidmas: flow m³/h, pressure bar (gauge), head m, power W, time s.
Every error is a :class:`FluidmasError` (a ``ValueError``) with the CLI's message.
"""

from __future__ import annotations

import json
import numbers
import os
from collections.abc import Mapping
from typing import Any

# numpy is imported by the core when it first makes an array, not here: `import fluidmas` stays
# fast (docs/python.md).
from . import _core
from ._core import FluidmasError

__all__ = [
    "FluidmasError",
    "Network",
    "Simulator",
    "booster_station",
    "controllers",
    "generate_building",
    "load_network",
    "run",
]
__version__ = _core.__version__


def _commands(commands: Mapping[str, float] | None) -> list[tuple[str, float]]:
    """``{id: value}`` as the core's ``(id, value)`` pairs; values must be numbers."""
    if commands is None:
        return []
    if not isinstance(commands, Mapping):
        raise TypeError(f"commands must be a dict of link id → speed or opening, got {type(commands).__name__}")
    pairs = []
    for key, value in commands.items():
        if not isinstance(key, str):
            raise TypeError(f"command key {key!r}: expected a link id (str)")
        try:
            pairs.append((key, float(value)))
        except (TypeError, ValueError):
            raise FluidmasError(f"{key}: '{value}' is not a number") from None
    return pairs


def _state(report_json: str, arrays, node_ids: list[str], link_ids: list[str]) -> dict[str, Any]:
    """A steady or instantaneous state: the report (``fluidmas solve --format json``) with the
    heads (m), pressures (bar), flows (m³/h) and pump powers (W) as dicts by id and as numpy
    arrays in node and link order (``arrays``)."""
    report = json.loads(report_json)
    head, pressure, flow, power = arrays
    report["heads"] = dict(zip(node_ids, head.tolist()))
    report["pressures"] = dict(zip(node_ids, pressure.tolist()))
    report["flows"] = dict(zip(link_ids, flow.tolist()))
    report["powers"] = {k: v["power"] for k, v in report["pumps"].items()}
    report["arrays"] = {"head": head, "pressure": pressure, "flow": flow, "power": power}
    return report


class Network:
    """A validated network: :func:`load_network` reads one, :func:`booster_station` is the
    paper's plant."""

    def __init__(self, core: _core.Network):
        self._core = core
        self.name: str = core.name
        self.node_ids: list[str] = core.node_ids
        self.link_ids: list[str] = core.link_ids
        self.pump_ids: list[str] = core.pump_ids
        self.valve_ids: list[str] = core.valve_ids

    def solve(self, commands: Mapping[str, float] | None = None) -> dict[str, Any]:
        """The steady state under ``commands`` ({pump id: relative speed, valve id: opening};
        the file's own settings for the others), as ``fluidmas solve --format json`` reports it,
        plus ``heads``, ``pressures``, ``flows``, ``powers`` by id and ``arrays``."""
        report, arrays = self._core.solve(_commands(commands))
        return _state(report, arrays, self.node_ids, self.link_ids)

    def to_toml(self) -> str:
        """The network as fluidmas TOML (``docs/network-format.md``)."""
        return self._core.to_toml()

    def __repr__(self) -> str:
        return f"<fluidmas.Network {self.name!r}: {len(self.node_ids)} nodes, {len(self.link_ids)} links>"


def load_network(path: str | os.PathLike) -> Network:
    """The network in ``path``: fluidmas TOML or EPANET ``.inp`` (by the extension)."""
    return Network(_core.load_network(os.fspath(path)))


def booster_station() -> Network:
    """The paper's booster station (``data/networks/booster_station.toml``), built in."""
    return Network(_core.booster_station())


class Simulator:
    """The dynamic simulator: rigid water column, implicit steps of ``dt`` s, actuators with lags
    and rate limits. It starts at the steady state of the network's own settings with
    ``commands`` applied."""

    def __init__(self, network: Network, dt: float = 0.025, commands: Mapping[str, float] | None = None):
        self.network = network
        self._core = _core.Simulator(network._core, float(dt), _commands(commands))

    def set_commands(self, commands: Mapping[str, float]) -> None:
        """Command pumps (relative speed) and valves (opening); the actuators move from the next step."""
        self._core.set_commands(_commands(commands))

    def step(self, steps: int = 1) -> None:
        """Advance ``steps`` physics steps."""
        self._core.step(int(steps))

    def advance(self, duration: float) -> None:
        """Advance ``duration`` seconds (whole steps)."""
        self._core.advance(float(duration))

    @property
    def time(self) -> float:
        return self._core.time

    @property
    def dt(self) -> float:
        return self._core.dt

    def state(self) -> dict[str, Any]:
        """The state now, as :meth:`Network.solve` reports one, plus the actual ``settings`` and
        the ``commands`` (numpy arrays in link order)."""
        report, arrays, settings, commands = self._core.state()
        state = _state(report, arrays, self.network.node_ids, self.network.link_ids)
        state["arrays"]["settings"] = settings
        state["arrays"]["commands"] = commands
        return state


def controllers() -> list[dict[str, Any]]:
    """The controllers (``fluidmas controllers``): name, description and parameters
    ({name: (default, description)})."""
    return _core.controllers()


def run(
    scenario: str | os.PathLike,
    controller: str | None = None,
    params: Mapping[str, float | str] | None = None,
    central: bool = False,
    out: str | os.PathLike | None = None,
):
    """Run a scenario file as ``fluidmas run`` does: ``controller`` (the scenario's own if
    ``None``) with ``params`` (numbers, or text for text-valued parameters such as ``policy``),
    behind a central unit if ``central``; ``out``, if given, gets the CLI's files
    (summary.json, timeseries.csv, the figures).

    Returns ``(summary, series)``: the summary as ``summary.json`` holds it, and the time series
    (the columns of ``timeseries.csv``) as a pandas DataFrame when pandas imports, else a dict of
    numpy arrays.
    """
    numeric, texts = [], []
    for key, value in (params or {}).items():
        if isinstance(value, str):
            texts.append((key, value))
        elif isinstance(value, numbers.Real) and not isinstance(value, bool):
            numeric.append((key, float(value)))
        else:
            raise FluidmasError(f"params: '{key}' = {value!r}: expected a number or a text")
    summary, columns = _core.run_scenario(
        os.fspath(scenario), controller, numeric, texts, bool(central), None if out is None else os.fspath(out)
    )
    series = dict(columns)
    try:
        import pandas
    except ImportError:
        return json.loads(summary), series
    return json.loads(summary), pandas.DataFrame(series)


def generate_building(
    out: str | os.PathLike,
    zones: int,
    valves_per_zone: int,
    parallel_pumps: int = 1,
    seed: int = 1,
    duration: float | None = None,
) -> str:
    """``fluidmas generate building``: a building's network.toml, profile.csv and scenario.toml in
    ``out``; returns the scenario's path."""
    return os.fspath(_core.generate_building(os.fspath(out), zones, valves_per_zone, parallel_pumps, seed, duration))


def __getattr__(name: str):
    # fluidmas.env imports gymnasium and pettingzoo: only when asked for, so that
    # `import fluidmas` stays fast.
    if name == "env":
        from . import env

        return env
    raise AttributeError(f"module 'fluidmas' has no attribute {name!r}")
