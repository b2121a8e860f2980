"""The MADRL environment of fluidmas (docs/madrl.md) as a PettingZoo ``ParallelEnv``, and a
Gymnasium single-agent wrapper of its centralised form.

One agent per pump and valve, named as in the network. One step = one control period (0.5 s,
20 physics steps of the Rust simulator): every agent's command is set, the plant advances, and
every agent gets the same reward r = −Σ_i c_i, minus the global cost of the paper (Eq. 3, 4) at
the end of the period against the demands in force during it. Every valve's demand is drawn
from U(0, ``max_demand``) m³/h and held ``hold`` s; an episode starts at the steady state of
random action levels and ends after ``episode_seconds`` (a truncation, never a termination).

Observations (float32), scaled to order one — per agent y = (flow / 2 m³/h, pressure
difference / 1 bar, power / P_max, actual setting), every valve's demand in m³/h:

- ``central``: every agent's y and every valve's demand (4·A + V numbers);
- ``partial``: the agent's own y and every valve's demand (4 + V numbers).

What an agent knows of another crosses the message bus, so the scenario's communication
disruptions (partitions, loss, delay; at times into each episode) change what it hears. The
scenario's technical faults (``[[faults]]``, docs/scenarios.md) act at times into each episode
as in ``fluidmas run``: plant faults on the simulator each physics step, sensor faults on what
the agents observe (a missing reading is the agent's last good one, never NaN), demand surges on
the demands; the reward and ``infos`` keep the plant's true values.

Actions: ``discrete`` — ``Discrete(M)`` levels (a pump: stopped or one of M − 1 speeds evenly
spaced in [n_min, n_max]; a valve: M openings evenly spaced in [0, 1]); ``continuous`` —
``Box(0, high, (1,))``, a pump's relative speed (below n_min stops the drive), a valve's
opening.

``infos[agent]``: the agent's ``cost`` of the step, ``flow`` (m³/h), ``demand`` (m³/h),
``setting``, ``pressure_difference`` (bar), ``power`` (W), and the ``messages`` and ``bytes`` it
sent during the step.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from . import FluidmasError, _core

__all__ = ["CentralEnv", "FluidmasParallelEnv", "parallel_env"]

_SEED_RANGE = 2**63


def _core_env(scenario, observation, actions, episode_seconds, levels, hold, max_demand, disruptions, faults):
    if actions not in ("discrete", "continuous"):
        raise FluidmasError(f"actions '{actions}': use 'discrete' or 'continuous'")
    return _core.EnvCore(
        None if scenario is None else os.fspath(scenario),
        observation,
        float(episode_seconds),
        int(levels),
        float(hold),
        None if max_demand is None else float(max_demand),
        bool(disruptions),
        bool(faults),
    )


def _levels(values: np.ndarray, agents: list[str]) -> np.ndarray:
    """``values`` as one integer level per agent; a non-integer is refused naming its agent."""
    if values.dtype.kind in "iu":
        return values.astype(np.int64, copy=False)
    if values.dtype.kind == "f":
        bad = ~np.isfinite(values) | (values != np.round(values))
        if not bad.any():
            return values.astype(np.int64)
        i = int(np.flatnonzero(bad)[0])
        raise FluidmasError(f"agent '{agents[i]}': action {values[i]} is not a level (an integer)")
    raise FluidmasError(f"discrete actions are integers, got {values.dtype}")


def _commands(values: np.ndarray, n: int) -> np.ndarray:
    """``values`` as one command per agent (float64)."""
    if values.dtype.kind not in "iuf":
        raise FluidmasError(f"continuous actions are numbers, got {values.dtype}")
    return values.astype(np.float64, copy=False).reshape(n)


def _frame(info: np.ndarray, kinds: list[str], high: np.ndarray, columns: list[str]) -> np.ndarray:
    """An RGB frame of the plant's state: per valve its demand (grey) and flow (blue) on a common
    flow scale, per pump its speed (orange) relative to n_max; white background."""
    flow, demand, setting = (info[:, columns.index(c)] for c in ("flow", "demand", "setting"))
    height, bar, gap, margin = 160, 14, 10, 10
    n = len(kinds)
    frame = np.full((height + 2 * margin, margin * 2 + n * (2 * bar + gap), 3), 255, np.uint8)
    valves = [i for i, k in enumerate(kinds) if k == "valve"]
    scale = max(float(np.max(np.abs(flow[valves]), initial=0.0)), float(np.max(demand, initial=0.0)), 1e-9)

    def draw(x: int, fraction: float, colour: tuple[int, int, int]) -> None:
        h = int(round(height * min(max(fraction, 0.0), 1.0)))
        if h:
            frame[margin + height - h : margin + height, x : x + bar] = colour

    for i, kind in enumerate(kinds):
        x = margin + i * (2 * bar + gap)
        if kind == "valve":
            draw(x, demand[i] / scale, (160, 160, 160))
            draw(x + bar, abs(flow[i]) / scale, (31, 119, 180))
        else:
            draw(x + bar // 2, setting[i] / high[i], (255, 127, 14))
    frame[margin + height, :] = 0
    return frame


class FluidmasParallelEnv(ParallelEnv):
    """The environment (see the module's doc). ``scenario``: a scenario file whose network,
    cost weights, disruptions (if ``disruptions``) and technical faults (if ``faults``) it takes
    (the booster station if ``None``)."""

    metadata = {"name": "fluidmas_v0", "render_modes": ["rgb_array"], "render_fps": 2, "is_parallelizable": True}

    def __init__(
        self,
        scenario: str | os.PathLike | None = None,
        observation: str = "partial",
        actions: str = "discrete",
        episode_seconds: float = 4.0,
        levels: int = 10,
        hold: float = 0.5,
        max_demand: float | None = None,
        disruptions: bool = True,
        render_mode: str | None = None,
        faults: bool = True,
    ):
        if render_mode not in (None, "rgb_array"):
            raise FluidmasError(f"render_mode '{render_mode}': only 'rgb_array'")
        self._core = _core_env(
            scenario, observation, actions, episode_seconds, levels, hold, max_demand, disruptions, faults
        )
        self.render_mode = render_mode
        self.continuous = actions == "continuous"
        self.observation_kind = observation
        self.possible_agents: list[str] = list(self._core.agent_ids)
        self.agents: list[str] = []
        self.kinds: list[str] = list(self._core.agent_kinds)
        self._keys = set(self.possible_agents)
        self._columns: list[str] = list(self._core.info_columns)
        self._high = self._core.command_high()
        box = spaces.Box(-np.inf, np.inf, (self._core.obs_dim,), np.float32)
        self._observation_spaces = {a: box for a in self.possible_agents}
        if self.continuous:
            self._action_spaces = {
                a: spaces.Box(0.0, float(h), (1,), np.float32) for a, h in zip(self.possible_agents, self._high)
            }
        else:
            self._action_spaces = {a: spaces.Discrete(self._core.levels) for a in self.possible_agents}
        self._rng = np.random.default_rng()
        self._started = False

    def observation_space(self, agent: str) -> spaces.Space:
        return self._observation_spaces[self._known(agent)]

    def action_space(self, agent: str) -> spaces.Space:
        return self._action_spaces[self._known(agent)]

    def _known(self, agent: str) -> str:
        if agent not in self._keys:
            raise FluidmasError(f"unknown agent '{agent}'; agents: {', '.join(self.possible_agents)}")
        return agent

    def level_table(self) -> np.ndarray:
        """The command (speed or opening) of every level of every agent (agents × levels)."""
        return self._core.level_table()

    def _episode_seed(self, seed: int | None) -> int:
        if seed is None:
            return int(self._rng.integers(_SEED_RANGE))
        self._rng = np.random.default_rng(seed)
        return int(seed) % _SEED_RANGE

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self._core.reset_agents(self._episode_seed(seed))
        self.agents = self.possible_agents[:]
        self._started = True
        return obs, infos

    def _vector(self, actions: Mapping[str, Any]) -> np.ndarray:
        """The actions as one level or command per agent, in agent order."""
        if not isinstance(actions, dict) and not isinstance(actions, Mapping):
            raise FluidmasError(f"actions must be a dict of agent → action, got {type(actions).__name__}")
        if actions.keys() != self._keys:
            unknown = sorted(str(a) for a in actions if a not in self._keys)
            if unknown:
                raise FluidmasError(f"unknown agent(s) {', '.join(unknown)}; agents: {', '.join(self.possible_agents)}")
            missing = [a for a in self.possible_agents if a not in actions]
            raise FluidmasError(f"no action for agent(s) {', '.join(missing)}")
        n = len(self.possible_agents)
        values = [actions[a] for a in self.possible_agents]
        try:
            array = np.asarray(values)
        except ValueError:
            array = np.empty(0)
        if self.continuous:
            if array.shape not in ((n,), (n, 1)):
                for a, v in zip(self.possible_agents, values):
                    if np.shape(v) not in ((), (1,)):
                        raise FluidmasError(f"agent '{a}': a continuous action is one number (shape (1,)), got shape {np.shape(v)}")
            return _commands(array, n)
        if array.shape != (n,):
            for a, v in zip(self.possible_agents, values):
                if np.shape(v) != ():
                    raise FluidmasError(f"agent '{a}': a discrete action is one integer, got shape {np.shape(v)}")
        return _levels(array, self.possible_agents)

    def step(self, actions: Mapping[str, Any]):
        if not self.agents:
            raise FluidmasError("the episode is over (or has not started): reset the environment")
        try:
            # the core takes a dict of one plain number per agent in one call; anything else is
            # checked here (naming what is wrong) and given to it as plain numbers
            out = self._core.step_agents(actions, self.continuous)
            if out is None:
                out = self._core.step_agents(dict(zip(self.possible_agents, self._vector(actions).tolist())), self.continuous)
        except FluidmasError:
            if not self._core.running:  # a failed solve ended the episode
                self.agents = []
            raise
        if not self._core.running:
            self.agents = []
        return out

    def state(self) -> np.ndarray:
        """The centralised observation (with ``observation='central'``: what every agent sees)."""
        if self.observation_kind != "central":
            raise FluidmasError("state() is the centralised observation: make the environment with observation='central'")
        if not self._started:
            raise FluidmasError("reset the environment before asking for its state")
        return self._core.observations()[0]

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gymnasium.logger.warn("render() without render_mode='rgb_array' draws nothing")
            return None
        if not self._started:
            raise FluidmasError("reset the environment before rendering it")
        return _frame(self._core.info(), self.kinds, self._high, self._columns)

    def close(self) -> None:
        pass


def parallel_env(**kwargs) -> FluidmasParallelEnv:
    """The fluidmas PettingZoo environment; keywords as :class:`FluidmasParallelEnv`."""
    return FluidmasParallelEnv(**kwargs)


class CentralEnv(gymnasium.Env):
    """The centralised case as one Gymnasium agent: the observation every agent has (4·A + V
    numbers), one action for all agents — ``MultiDiscrete([M] * A)`` or ``Box(0, high, (A,))``
    — and the reward −c_global. ``info``: the per-agent information as arrays in agent order."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(
        self,
        scenario: str | os.PathLike | None = None,
        actions: str = "discrete",
        episode_seconds: float = 4.0,
        levels: int = 10,
        hold: float = 0.5,
        max_demand: float | None = None,
        disruptions: bool = True,
        render_mode: str | None = None,
        faults: bool = True,
    ):
        self._env = FluidmasParallelEnv(
            scenario, "central", actions, episode_seconds, levels, hold, max_demand, disruptions, render_mode, faults
        )
        self.render_mode = render_mode
        self.agent_ids = self._env.possible_agents
        core, n = self._env._core, len(self.agent_ids)
        self.observation_space = spaces.Box(-np.inf, np.inf, (core.obs_dim,), np.float32)
        if self._env.continuous:
            self.action_space = spaces.Box(np.zeros(n, np.float32), self._env._high.astype(np.float32), dtype=np.float32)
        else:
            self.action_space = spaces.MultiDiscrete([core.levels] * n)

    def _info(self, info: np.ndarray) -> dict[str, np.ndarray]:
        return {c: info[:, k] for k, c in enumerate(self._env._columns)}

    def reset(self, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        episode = seed if seed is not None else int(self.np_random.integers(_SEED_RANGE))
        obs, info = self._env._core.reset(int(episode) % _SEED_RANGE)
        self._env._started = True
        return obs[0], self._info(info)

    def step(self, action):
        env, n = self._env, len(self.agent_ids)
        array = np.asarray(action)
        if array.shape != (n,):
            raise FluidmasError(f"expected one action per agent, shape ({n},), got shape {array.shape}")
        if env.continuous:
            obs, reward, done, info = env._core.step_commands(_commands(array, n))
        else:
            obs, reward, done, info = env._core.step_levels(_levels(array, self.agent_ids))
        return obs[0], reward, False, done, self._info(info)

    def render(self):
        return self._env.render()
