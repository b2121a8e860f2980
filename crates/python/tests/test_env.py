"""The PettingZoo environment and its Gymnasium wrapper: the APIs' own checks, agreement with
the Rust environment, disruptions, a generated building, bad input."""

import math

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import fluidmas
from fluidmas.env import CentralEnv, parallel_env
from conftest import DATA

AGENTS = ["pump1", "pump2", "valve1", "valve2", "valve3", "valve4", "valve5"]


@pytest.mark.parametrize("observation", ["central", "partial"])
@pytest.mark.parametrize("actions", ["discrete", "continuous"])
def test_parallel_api(observation, actions):
    env = parallel_env(observation=observation, actions=actions, render_mode="rgb_array")
    parallel_api_test(env, num_cycles=20)


def test_parallel_api_on_a_generated_building(building):
    env = parallel_env(scenario=building, observation="partial", actions="discrete")
    parallel_api_test(env, num_cycles=20)
    net = fluidmas.load_network(building.replace("scenario.toml", "network.toml"))
    assert set(env.possible_agents) == set(net.pump_ids) | set(net.valve_ids)
    assert env.observation_space(env.possible_agents[0]).shape == (4 + len(net.valve_ids),)


@pytest.mark.parametrize("actions", ["discrete", "continuous"])
def test_gymnasium_check_env(actions, building):
    check_env(CentralEnv(actions=actions, render_mode="rgb_array"), skip_render_check=False)
    check_env(CentralEnv(scenario=building, actions=actions))


def test_agents_spaces_and_infos_on_the_booster_station():
    env = parallel_env(observation="central", episode_seconds=4.0)
    obs, infos = env.reset(seed=1)
    assert env.possible_agents == AGENTS
    assert env.observation_space("valve1").shape == (4 * 7 + 5,)
    assert env.action_space("pump1").n == 10
    assert set(infos["valve2"]) == {"cost", "flow", "demand", "setting", "pressure_difference", "power", "messages", "bytes"}
    steps, total = 0, 0.0
    while env.agents:
        obs, rewards, terms, truncs, infos = env.step({a: 9 for a in env.agents})
        steps += 1
        # reward = −Σ_i c_i, the same for every agent
        assert rewards["pump1"] == rewards["valve5"] == pytest.approx(-sum(i["cost"] for i in infos.values()), abs=1e-12)
        assert not any(terms.values())
        total += rewards["pump1"]
    assert steps == 8 and all(truncs.values()) and total < 0
    # all open: the valves see their demands; pumps have power, valves none; central agents all
    # send their outputs to the six others each step
    assert infos["valve1"]["demand"] > 0 and infos["pump1"]["power"] > 0 and infos["valve1"]["power"] == 0
    assert all(i["messages"] == 6 for i in infos.values())
    assert np.array_equal(obs["pump1"], obs["valve3"])


@pytest.mark.parametrize("observation", ["central", "partial"])
def test_same_observations_and_rewards_as_the_rust_environment(observation, building):
    """Python stepping (dict actions through the PettingZoo layer) against an episode of the
    same seed and actions stepped in Rust alone (`_core.rust_rollout`)."""
    for scenario in [None, building]:
        env = parallel_env(scenario=scenario, observation=observation)
        rng = np.random.default_rng(7)
        n, seed = len(env.possible_agents), 42
        actions = rng.integers(0, 10, size=(8, n))
        ref_obs, ref_rewards = fluidmas._core.rust_rollout(scenario, observation, seed, actions)
        obs, _ = env.reset(seed=seed)
        got_obs, got_rewards = [np.concatenate([obs[a] for a in env.possible_agents])], []
        for row in actions:
            obs, rewards, *_ = env.step(dict(zip(env.possible_agents, row.tolist())))
            got_obs.append(np.concatenate([obs[a] for a in env.possible_agents]))
            got_rewards.append(rewards[env.possible_agents[0]])
        np.testing.assert_array_equal(np.stack(got_obs), ref_obs)
        np.testing.assert_array_equal(np.array(got_rewards), ref_rewards)


def test_same_seed_same_episode_and_continuous_levels_match_discrete():
    def episode(actions, seed):
        env = parallel_env(observation="central", actions=actions)
        obs, _ = env.reset(seed=seed)
        table = env.level_table()
        out = [obs["pump1"]]
        for k in range(8):
            levels = [(k + i) % 10 for i in range(7)]
            if actions == "continuous":
                act = {a: np.array([table[i, levels[i]]]) for i, a in enumerate(AGENTS)}
            else:
                act = dict(zip(AGENTS, levels))
            obs, rewards, *_ = env.step(act)
            out.append(obs["pump1"])
            out.append(np.array([rewards["pump1"]], np.float32))
        return np.concatenate(out)

    np.testing.assert_array_equal(episode("discrete", 3), episode("discrete", 3))
    assert not np.array_equal(episode("discrete", 3), episode("discrete", 4))
    np.testing.assert_array_equal(episode("continuous", 3), episode("discrete", 3))


def test_a_scenarios_partition_cuts_what_agents_hear(tmp_path):
    """A partition of the scenario (the default groups: each pump with the valves it serves)
    from 1 s into every episode: partial agents stop hearing the other subsystem's demands."""
    scenario = tmp_path / "partitioned.toml"
    text = (DATA / "scenarios" / "startup30s.toml").read_text().replace("../", str(DATA) + "/")
    scenario.write_text(text + "\n[[disruptions]]\ntype = \"partition\"\nat = 1.0\n")
    cut = parallel_env(scenario=scenario, observation="partial")
    whole = parallel_env(scenario=scenario, observation="partial", disruptions=False)
    for env in (cut, whole):
        env.reset(seed=5)
    for k in range(8):
        act = dict.fromkeys(AGENTS, 5)
        o_cut, *_ = cut.step(act)
        o_whole, *_ = whole.step(act)
        if k == 0:  # the partition starts at 1 s: the first step (t = 0.5 s) hears everyone
            np.testing.assert_array_equal(o_cut["pump1"], o_whole["pump1"])
    assert not np.array_equal(o_cut["pump1"], o_whole["pump1"])
    # the agent's own outputs are its sensors, never cut
    np.testing.assert_array_equal(o_cut["pump1"][:4], o_whole["pump1"][:4])


def test_render_draws_flows_demands_and_speeds():
    env = parallel_env(render_mode="rgb_array")
    env.reset(seed=2)
    env.step(dict.fromkeys(AGENTS, 9))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    blue = np.all(frame == (31, 119, 180), axis=2).sum()
    orange = np.all(frame == (255, 127, 14), axis=2).sum()
    assert blue > 0 and orange > 0


def test_bad_input_raises_clear_errors_and_nothing_panics():
    env = parallel_env(observation="partial", actions="discrete")
    with pytest.raises(fluidmas.FluidmasError, match="reset"):
        env.step(dict.fromkeys(AGENTS, 1))
    env.reset(seed=0)
    with pytest.raises(fluidmas.FluidmasError, match="unknown agent.*pump9"):
        env.step({**dict.fromkeys(AGENTS, 1), "pump9": 1})
    with pytest.raises(fluidmas.FluidmasError, match="no action for agent.*valve5"):
        env.step(dict.fromkeys(AGENTS[:-1], 1))
    with pytest.raises(fluidmas.FluidmasError, match="agent 'valve2': action 10 is not a level 0 … 9"):
        env.step({**dict.fromkeys(AGENTS, 1), "valve2": 10})
    with pytest.raises(fluidmas.FluidmasError, match="agent 'pump2': action -1"):
        env.step({**dict.fromkeys(AGENTS, 1), "pump2": -1})
    with pytest.raises(fluidmas.FluidmasError, match="agent 'valve1': action 2.5 is not a level"):
        env.step({**dict.fromkeys(AGENTS, 1), "valve1": 2.5})
    with pytest.raises(fluidmas.FluidmasError, match="agent 'valve1': a discrete action is one integer"):
        env.step({**dict.fromkeys(AGENTS, 1), "valve1": [1, 2]})
    with pytest.raises(fluidmas.FluidmasError, match="unknown agent 'nobody'"):
        env.action_space("nobody")
    cont = parallel_env(actions="continuous")
    cont.reset(seed=0)
    ok = {a: np.array([0.5]) for a in AGENTS}
    with pytest.raises(fluidmas.FluidmasError, match="valve3"):
        cont.step({**ok, "valve3": np.array([math.nan])})
    with pytest.raises(fluidmas.FluidmasError, match="pump1"):
        cont.step({**ok, "pump1": np.array([3.0])})
    with pytest.raises(fluidmas.FluidmasError, match="agent 'valve4': a continuous action is one number"):
        cont.step({**ok, "valve4": np.array([0.5, 0.5])})
    gym = CentralEnv()
    gym.reset(seed=0)
    with pytest.raises(fluidmas.FluidmasError, match=r"shape \(7,\)"):
        gym.step(np.zeros(3, np.int64))
    # bad settings
    with pytest.raises(fluidmas.FluidmasError, match="observation 'global'"):
        parallel_env(observation="global")
    with pytest.raises(fluidmas.FluidmasError, match="actions 'binary'"):
        parallel_env(actions="binary")
    with pytest.raises(fluidmas.FluidmasError, match="episode"):
        parallel_env(episode_seconds=4.2)
    with pytest.raises(fluidmas.FluidmasError, match="levels"):
        parallel_env(levels=1)
    with pytest.raises(fluidmas.FluidmasError, match="max_demand"):
        parallel_env(max_demand=math.nan)
    with pytest.raises(fluidmas.FluidmasError, match="no-such-scenario"):
        parallel_env(scenario="no-such-scenario.toml")
    # and the environment still works after all of these
    env.reset(seed=1)
    env.step(dict.fromkeys(AGENTS, 3))


def test_a_pump_stopping_at_the_fold_of_its_curve_is_simulated():
    """Both pumps stopped with valves open, from a seeded start (found by
    examples/python/train_ippo.py): the solver's status checks opened and closed pump 1 at the
    fold of its curve until the implicit step gave up at t = 0.975 s. The simulator takes such a
    step in parts now: the period is simulated, in Python as in the Rust environment alone."""
    env = parallel_env(observation="partial")
    env.reset(seed=1926198353)
    env.step(dict(zip(AGENTS, [2, 0, 0, 0, 4, 4, 3])))
    _, rewards, _, _, _ = env.step(dict(zip(AGENTS, [0, 0, 0, 4, 0, 1, 1])))
    assert env.agents == AGENTS
    assert all(np.isfinite(r) and r < 0 for r in rewards.values())
    _, reference = fluidmas._core.rust_rollout(
        None, "partial", 1926198353, np.array([[2, 0, 0, 0, 4, 4, 3], [0, 0, 0, 4, 0, 1, 1]])
    )
    assert reference[-1] == rewards[AGENTS[0]]


def test_the_rust_reference_refuses_bad_levels_too():
    with pytest.raises(fluidmas.FluidmasError, match="agent 'valve1': action 10 is not a level"):
        fluidmas._core.rust_rollout(None, "partial", 1, np.array([[0, 0, 10, 0, 0, 0, 0]]))
    with pytest.raises(fluidmas.FluidmasError, match="expected one action per agent \\(7\\), got 2"):
        fluidmas._core.rust_rollout(None, "partial", 1, np.array([[0, 0]]))
