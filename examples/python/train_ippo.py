"""Independent PPO (IPPO) on the fluidmas environment, in numpy alone: one linear softmax policy
and one linear value per agent, each on its own partial observation, all on the shared reward
−c_global. Trains for a few minutes, then evaluates the greedy policies against random actions
and against every actuator held fully open, on the same seeded episodes.

    python examples/python/train_ippo.py --minutes 3 [--scenario SCENARIO.toml]

PPO (Schulman et al. 2017): clipped surrogate objective (ε = 0.2), generalised advantage
estimation (γ = 0.95, λ = 0.9; an episode's end is a time limit, so the last value is
bootstrapped), Adam. A linear policy is a small model: the point is the loop, which a PyTorch
MAPPO or QMIX of one's own replaces.
"""

import argparse
import time

import numpy as np

from fluidmas import FluidmasError
from fluidmas.env import parallel_env


class Adam:
    def __init__(self, shapes, lr):
        self.lr, self.t = lr, 0
        self.m = [np.zeros(s) for s in shapes]
        self.v = [np.zeros(s) for s in shapes]

    def step(self, params, grads, b1=0.9, b2=0.999, eps=1e-8):
        self.t += 1
        for p, g, m, v in zip(params, grads, self.m, self.v):
            m *= b1
            m += (1 - b1) * g
            v *= b2
            v += (1 - b2) * g * g
            p -= self.lr * (m / (1 - b1**self.t)) / (np.sqrt(v / (1 - b2**self.t)) + eps)


class Agent:
    """π(a | o) = softmax(W·[o, 1]), V(o) = w·[o, 1]."""

    def __init__(self, dim, actions, rng, lr):
        self.W = rng.normal(0, 0.01, (actions, dim + 1))
        self.w = np.zeros(dim + 1)
        self.opt = Adam([self.W.shape, self.w.shape], lr)

    @staticmethod
    def features(obs):
        return np.concatenate([obs, np.ones((*obs.shape[:-1], 1))], axis=-1)

    def probabilities(self, x):
        z = x @ self.W.T
        z -= z.max(axis=-1, keepdims=True)
        p = np.exp(z)
        return p / p.sum(axis=-1, keepdims=True)

    def update(self, x, a, logp_old, adv, ret, clip=0.2, entropy=0.01):
        p = self.probabilities(x)
        n = len(a)
        ratio = p[np.arange(n), a] / np.exp(logp_old)
        # d/dz of the clipped surrogate: zero where the clip is active
        active = ((adv >= 0) & (ratio < 1 + clip)) | ((adv < 0) & (ratio > 1 - clip))
        onehot = np.eye(p.shape[1])[a]
        g_logits = -(active * adv * ratio)[:, None] * (onehot - p)
        # entropy bonus: d(−H)/dz = p ⊙ (log p + H)
        logp = np.log(p + 1e-12)
        h = -(p * logp).sum(axis=1, keepdims=True)
        g_logits += entropy * p * (logp + h)
        g_W = g_logits.T @ x / n
        g_w = ((x @ self.w - ret)[:, None] * x).mean(axis=0)
        self.opt.step([self.W, self.w], [g_W, g_w])


def rollout(env, agents, steps, rng, greedy=False):
    names = env.possible_agents
    obs, _ = env.reset(seed=int(rng.integers(2**31)))
    batch = {k: [] for k in ("x", "a", "logp", "r", "v", "last_v", "end")}
    for t in range(steps):
        x = np.stack([Agent.features(obs[n].astype(np.float64)) for n in names])
        probs = [ag.probabilities(x[i]) for i, ag in enumerate(agents)]
        acts = [int(np.argmax(p)) if greedy else int(rng.choice(len(p), p=p)) for p in probs]
        try:
            obs, rewards, _, truncations, _ = env.step(dict(zip(names, acts)))
        except FluidmasError as error:
            # A period whose implicit solve did not converge ends the episode (docs/python.md);
            # its transition is dropped and a new episode begins.
            print(f"  episode ended early: {error}")
            if batch["end"]:
                batch["end"][-1] = True
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
            continue
        end = truncations[names[0]] or t == steps - 1
        batch["x"].append(x)
        batch["a"].append(acts)
        batch["logp"].append([np.log(p[a]) for p, a in zip(probs, acts)])
        batch["r"].append(rewards[names[0]])
        batch["v"].append([ag.w @ x[i] for i, ag in enumerate(agents)])
        x_next = np.stack([Agent.features(obs[n].astype(np.float64)) for n in names])
        batch["last_v"].append([ag.w @ x_next[i] for i, ag in enumerate(agents)])
        batch["end"].append(end)
        if truncations[names[0]]:
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
    return {k: np.array(v) for k, v in batch.items()}


def advantages(b, scale, gamma=0.95, lam=0.9):
    """GAE per agent on the reward r / scale; an episode's last value is bootstrapped."""
    r = b["r"][:, None] / scale
    adv = np.zeros_like(b["v"])
    running = np.zeros(b["v"].shape[1])
    for t in reversed(range(len(r))):
        next_v = b["last_v"][t] if b["end"][t] else b["v"][t + 1]
        delta = r[t] + gamma * next_v - b["v"][t]
        running = delta + gamma * lam * (0 if b["end"][t] else running)
        adv[t] = running
    return adv, adv + b["v"]


def evaluate(env, policy, episodes=40, seed=1000):
    """Mean episode return of `policy(obs) → actions` over seeded episodes."""
    total = 0.0
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        while env.agents:
            try:
                obs, rewards, *_ = env.step(policy(obs))
            except FluidmasError:  # a solve that did not converge ends the episode
                break
            total += rewards[env.possible_agents[0]]
    return total / episodes


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=3.0)
    parser.add_argument("--scenario", default=None, help="a scenario file (the booster station if absent)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--steps", type=int, default=2048, help="environment steps per update")
    args = parser.parse_args()
    env = parallel_env(scenario=args.scenario, observation="partial", actions="discrete")
    names = env.possible_agents
    rng = np.random.default_rng(args.seed)
    dim, m = env.observation_space(names[0]).shape[0], env.action_space(names[0]).n
    agents = [Agent(dim, m, rng, lr=0.02) for _ in names]
    start, iteration, scale = time.time(), 0, None
    while time.time() - start < 60 * args.minutes:
        b = rollout(env, agents, args.steps, rng)
        scale = scale or max(float(np.std(b["r"])), 1e-6)
        adv, ret = advantages(b, scale)
        for _ in range(4):
            order = rng.permutation(len(b["r"]))
            for chunk in np.array_split(order, max(1, len(order) // 256)):
                for i, ag in enumerate(agents):
                    a_adv = adv[chunk, i]
                    a_adv = (a_adv - a_adv.mean()) / (a_adv.std() + 1e-8)
                    ag.update(b["x"][chunk, i], b["a"][chunk, i], b["logp"][chunk, i], a_adv, ret[chunk, i])
        iteration += 1
        episodes = max(1, int(np.sum(b["end"])))
        print(f"update {iteration:3d}  {time.time() - start:6.1f} s  mean episode return {b['r'].sum() / episodes:8.3f}")

    def greedy(obs):
        return {n: int(np.argmax(ag.probabilities(Agent.features(obs[n].astype(np.float64))))) for n, ag in zip(names, agents)}

    def random_policy(obs):
        return {n: int(rng.integers(m)) for n in names}

    print("evaluation, mean episode return over 40 seeded episodes (higher is better):")
    for label, policy in [("IPPO greedy", greedy), ("random actions", random_policy), ("all fully open", lambda o: dict.fromkeys(names, m - 1))]:
        print(f"  {label:16s} {evaluate(env, policy):9.3f}")


if __name__ == "__main__":
    main()
