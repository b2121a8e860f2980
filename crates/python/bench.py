"""Throughput of the fluidmas environment from Python, side by side with the same environment
stepped in Rust alone, and the time of `import fluidmas`.

    python crates/python/bench.py [--seconds 5]
    valgrind --tool=callgrind python crates/python/bench.py --steps 400 --only pettingzoo|rust

Booster station, 7 agents, partial observations, discrete random actions drawn uniformly,
resets included; one step = one 0.5 s control period = 20 implicit solves. Figures in
agent-steps per second of wall-clock time, and per second of the process's CPU time (on a busy
machine the fairer comparison; on a quiet one the two agree) (docs/python.md).
"""

import argparse
import os
import subprocess
import sys
import time

import numpy as np

import fluidmas
from fluidmas.env import CentralEnv, parallel_env


class Clock:
    """Wall-clock and CPU time since it was made."""

    def __init__(self):
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def elapsed(self) -> float:
        return time.perf_counter() - self.wall

    def rates(self, agent_steps: int) -> tuple[float, float]:
        """Agent-steps per wall-clock second and per CPU second."""
        return agent_steps / self.elapsed(), agent_steps / (time.process_time() - self.cpu)


def python_parallel(seconds: float, observation: str) -> tuple[float, float]:
    env = parallel_env(observation=observation)
    agents, n = env.possible_agents, len(env.possible_agents)
    rng = np.random.default_rng(1)
    env.reset(seed=1)
    steps, clock = 0, Clock()
    while clock.elapsed() < seconds:
        for row in rng.integers(0, 10, size=(500, n)).tolist():
            env.step(dict(zip(agents, row)))
            if not env.agents:
                env.reset()
        steps += 500
    return clock.rates(steps * n)


def python_gymnasium(seconds: float) -> tuple[float, float]:
    env = CentralEnv()
    n = len(env.agent_ids)
    rng = np.random.default_rng(1)
    env.reset(seed=1)
    steps, clock = 0, Clock()
    while clock.elapsed() < seconds:
        for row in rng.integers(0, 10, size=(500, n)):
            _, _, _, truncated, _ = env.step(row)
            if truncated:
                env.reset()
        steps += 500
    return clock.rates(steps * n)


def rust_alone(seconds: float, observation: str) -> tuple[float, float]:
    """The same environment, the same random actions, stepped by a loop in Rust
    (`_core.rust_rollout`: no Python per step)."""
    rng = np.random.default_rng(1)
    steps, clock, seed = 0, Clock(), 1
    while clock.elapsed() < seconds:
        actions = rng.integers(0, 10, size=(2000, 7))
        fluidmas._core.rust_rollout(None, observation, seed, actions)
        steps, seed = steps + 2000, seed + 1000
    return clock.rates(steps * 7)


def fixed_steps(steps: int, only: str) -> None:
    """Step the partial PettingZoo environment (`pettingzoo`) or the same environment in Rust
    alone (`rust`) `steps` times from seed 1, for counting instructions: the difference of two
    counts (0 and N steps) over N is the cost of one step, independent of the machine's load."""
    rng = np.random.default_rng(1)
    actions = rng.integers(0, 10, size=(steps, 7))
    if only == "rust":
        if steps:
            fluidmas._core.rust_rollout(None, "partial", 1, actions)
        return
    env = parallel_env(observation="partial")
    agents = env.possible_agents
    env.reset(seed=1)
    for row in actions.tolist():
        env.step(dict(zip(agents, row)))
        if not env.agents:
            env.reset()


def import_time(repeats: int = 5) -> float:
    """The best of `repeats` fresh interpreters' `import fluidmas` (s)."""
    code = "import time; t = time.perf_counter(); import fluidmas; print(time.perf_counter() - t)"
    return min(float(subprocess.check_output([sys.executable, "-c", code], text=True)) for _ in range(repeats))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="time per measurement (s)")
    parser.add_argument("--steps", type=int, help="step one environment this many times and exit (see --only)")
    parser.add_argument("--only", choices=["pettingzoo", "rust"], default="pettingzoo")
    args = parser.parse_args()
    if args.steps is not None:
        fixed_steps(args.steps, args.only)
        return
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; {args.seconds:g} s per figure")
    print(f"{'':48s} {'per wall s':>12s} {'per CPU s':>12s}")
    for observation in ("partial", "central"):
        py = python_parallel(args.seconds, observation)
        rs = rust_alone(args.seconds, observation)
        print(f"{observation:8s} PettingZoo parallel_env from Python:    {py[0]:12,.0f} {py[1]:12,.0f} agent-steps/s")
        print(f"{observation:8s} the same environment in Rust alone:     {rs[0]:12,.0f} {rs[1]:12,.0f} agent-steps/s")
        print(f"{observation:8s} Python / Rust:                          {py[0] / rs[0]:12.2f} {py[1] / rs[1]:12.2f}")
    gym = python_gymnasium(args.seconds)
    print(f"central  Gymnasium CentralEnv from Python:      {gym[0]:12,.0f} {gym[1]:12,.0f} agent-steps/s")
    print(f"import fluidmas: {import_time():.3f} s (best of 5 fresh interpreters)")


if __name__ == "__main__":
    main()
