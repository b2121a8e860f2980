"""The PettingZoo environment and its Gymnasium wrapper: the APIs' own checks, agreement with
the Rust environment, disruptions, a generated building, bad input."""

import math
import pathlib
import re

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import fluidmas
from fluidmas.env import CentralEnv, parallel_env
from conftest import DATA, STARTUP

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


def _scenario_with(base, faults: str, path) -> str:
    """`base` (a scenario file) with `faults` (TOML `[[faults]]` entries) added, written to `path`
    (its relative paths made absolute)."""
    base = pathlib.Path(base)
    absolute = lambda m: f'{m[1]} = "{(base.parent / m[2]).resolve()}"'
    text = re.sub(r'^(network|profile) = "(.*)"$', absolute, base.read_text(), flags=re.M)
    path.write_text(text + "\n" + faults)
    return str(path)


def _plants(building, tmp_path, faults):
    """The booster station's start-up and the generated building with `faults` (a format string
    of `pump`, `valve`), and their agents."""
    net = fluidmas.load_network(building.replace("scenario.toml", "network.toml"))
    for base, pump, valve in [(STARTUP, "pump2", "valve1"), (building, net.pump_ids[-1], net.valve_ids[0])]:
        name = pathlib.Path(base).parent.name
        yield _scenario_with(base, faults.format(pump=pump, valve=valve), tmp_path / f"{name}-faults.toml"), pump, valve


def test_a_pump_trip_in_the_scenario_acts_from_its_time_on_as_in_the_rust_environment(building, tmp_path):
    """A trip 1 s into every episode: observations and rewards as the intact plant's up to 1 s,
    other from the period after on, and the same as the Rust environment alone for the same
    seed (booster station and a generated building)."""
    trip = '[[faults]]\ntype = "pump_trip"\npump = "{pump}"\nat = 1.0\n'
    for scenario, pump, _ in _plants(building, tmp_path, trip):
        faulty = parallel_env(scenario=scenario, observation="central")
        intact = parallel_env(scenario=scenario, observation="central", faults=False)
        agents = faulty.possible_agents
        rng = np.random.default_rng(3)
        actions = rng.integers(0, 10, size=(8, len(agents)))
        actions[:, [i for i, k in enumerate(faulty.kinds) if k == "pump"]] = 9  # the pumps run
        got = [faulty.reset(seed=11)[0], intact.reset(seed=11)[0]]
        np.testing.assert_array_equal(got[0][pump], got[1][pump])
        obs_f, rewards_f = [np.concatenate([got[0][a] for a in agents])], []
        for k, row in enumerate(actions):
            act = dict(zip(agents, row.tolist()))
            o_f, r_f, *_ = faulty.step(act)
            o_i, r_i, *_ = intact.step(act)
            obs_f.append(np.concatenate([o_f[a] for a in agents]))
            rewards_f.append(r_f[pump])
            if k < 2:  # periods ending at 0.5 s and 1 s: before the trip
                np.testing.assert_array_equal(o_f[pump], o_i[pump])
                assert r_f[pump] == r_i[pump]
            elif k == 2:
                assert not np.array_equal(o_f[pump], o_i[pump]) and r_f[pump] != r_i[pump]
        ref_obs, ref_rewards = fluidmas._core.rust_rollout(scenario, "central", 11, actions)
        np.testing.assert_array_equal(np.stack(obs_f), ref_obs)
        np.testing.assert_array_equal(np.array(rewards_f), ref_rewards)


def test_a_sensor_dropout_gives_the_last_good_reading_never_nan(building, tmp_path):
    """Every sensor of a valve lost 1 s into every episode (and another valve's flow from the
    start): its observation holds its last good readings — those at 0.5 s; from the start, the
    plant's first reading — never NaN; infos and rewards keep the plant's true values."""
    dropout = (
        '[[faults]]\ntype = "sensor_dropout"\nagent = "{valve}"\nat = 1.0\n\n'
        '[[faults]]\ntype = "sensor_dropout"\nagent = "{pump}"\nsensor = "flow"\nat = 0.0\n'
    )
    for scenario, pump, valve in _plants(building, tmp_path, dropout):
        faulty = parallel_env(scenario=scenario, observation="partial")
        intact = parallel_env(scenario=scenario, observation="partial", faults=False)
        for seed in (2, 3):
            o_f, _ = faulty.reset(seed=seed)
            o_i, _ = intact.reset(seed=seed)
            first_flow = o_f[pump][0]
            held = None
            for k in range(8):
                act = dict.fromkeys(faulty.possible_agents, 7)
                o_f, r_f, _, _, i_f = faulty.step(act)
                o_i, r_i, _, _, i_i = intact.step(act)
                assert all(np.all(np.isfinite(o)) for o in o_f.values())
                assert r_f == r_i and i_f == i_i
                assert o_f[pump][0] == first_flow
                if k == 0:
                    held = o_f[valve][:4].copy()
                    np.testing.assert_array_equal(held, o_i[valve][:4])
                else:
                    np.testing.assert_array_equal(o_f[valve][:4], held)
            assert not np.array_equal(o_i[valve][:4], held), "the true readings moved"


def test_a_demand_surge_scales_the_demand_from_its_time_on(building, tmp_path):
    surge = '[[faults]]\ntype = "demand_surge"\nvalve = "{valve}"\nfactor = 3.0\nat = 1.0\n'
    for scenario, _, valve in _plants(building, tmp_path, surge):
        faulty, intact = parallel_env(scenario=scenario), parallel_env(scenario=scenario, faults=False)
        faulty.reset(seed=4)
        intact.reset(seed=4)
        for k in range(4):
            act = dict.fromkeys(faulty.possible_agents, 5)
            *_, i_f = faulty.step(act)
            *_, i_i = intact.step(act)
            factor = 3.0 if k >= 1 else 1.0  # the demand in force from t = 1 s (after the second step)
            assert i_f[valve]["demand"] == pytest.approx(factor * i_i[valve]["demand"], rel=1e-12)
