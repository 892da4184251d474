"""The Python package against PettingZoo's own checks, the Rust `tender run`, and bad input.

Run after `pip install ./python` (the README's Python quick start): `pytest python/tests`.
The comparison with `tender run` needs the `tender` binary: `$TENDER_BIN`, else `target/release/tender`.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import subprocess

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test, state_test
from pettingzoo.utils.conversions import parallel_to_aec

import tender

REPO = pathlib.Path(__file__).resolve().parents[2]
TEST_CASES = ["star", "corridor", "cuhksz-1", "cuhksz-2"]


def tender_bin() -> pathlib.Path:
    path = pathlib.Path(os.environ.get("TENDER_BIN", REPO / "target" / "release" / "tender"))
    if not path.exists():
        pytest.fail(f"{path} does not exist: build it with `cargo build --release` or set TENDER_BIN")
    return path


@pytest.mark.parametrize("scenario", TEST_CASES)
def test_pettingzoo_parallel_api(scenario):
    # Soft energy, as in training: workers keep moving whatever the sampled actions do to their batteries.
    parallel_api_test(tender.parallel_env(scenario, seed=0, energy="soft"), num_cycles=300)


@pytest.mark.parametrize("scenario", TEST_CASES)
def test_pettingzoo_parallel_seed(scenario):
    parallel_seed_test(lambda: tender.parallel_env(scenario, energy="soft"), num_cycles=100)


@pytest.mark.parametrize("scenario", TEST_CASES)
def test_pettingzoo_state(scenario):
    state_test(parallel_to_aec(tender.parallel_env(scenario)), tender.parallel_env(scenario), num_cycles=20)


@pytest.mark.parametrize("energy", ["soft", "hard"])
def test_observations_and_state_stay_inside_their_spaces(energy):
    env = tender.parallel_env("star", seed=3, energy=energy, decision_period=5)
    obs, _ = env.reset()
    rng = np.random.default_rng(0)
    for _ in range(400):
        for agent, o in obs.items():
            space = env.observation_space(agent)
            assert space.contains(o), f"{agent}: {o['zero_range']}"
        assert env.state_space.contains(env.state())
        if not env.agents:
            break
        obs, *_ = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
    # The world moved: someone covered something.
    assert env.world.coverage > 0.01


def test_spaces_have_the_table_one_layout():
    env = tender.parallel_env("cuhksz-2")
    assert env.possible_agents == [f"worker_{k}" for k in range(6)] + ["station_0", "station_1"]
    worker = env.observation_space("worker_0")
    station = env.observation_space("station_1")
    assert worker["zero_range"].shape == (8,)
    assert worker["perception"].shape == (4, 20, 20)
    assert worker["communication"].shape == (3, 30, 30)
    assert station["perception"].shape == (3, 20, 20)
    assert station["communication"].shape == (3, 30, 30)
    assert env.action_space("station_0").shape == (2,)
    assert env.observation_space("worker_3") is env.observation_space("worker_3")


def run_python_episode(scenario: str, planner_name: str, seed: int) -> tender.TenderParallelEnv:
    """An episode driven from Python the way `tender run` drives it (hard energy; the planner asked
    whether it gives up every GIVE_UP_CHECK_STEPS steps)."""
    env = tender.parallel_env(scenario, seed=seed, energy="hard")
    planner = tender.Planner(planner_name)
    env.reset(seed=seed)
    while env.agents:
        env.step(planner.act(env))
        if env.world.steps % tender.GIVE_UP_CHECK_STEPS == 0 and planner.give_up(env) is not None:
            break
    return env


@pytest.mark.parametrize("planner_name", ["greedy", "learned"])
def test_planner_from_python_matches_tender_run(planner_name):
    env = run_python_episode("star", planner_name, seed=0)
    out = subprocess.run(
        [tender_bin(), "run", "--scenario", "star", "--planner", planner_name, "--seed", "0", "--json", "--out", os.devnull],
        check=True,
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    rust = json.loads(out.stdout)
    assert rust["t_finish"] is not None, rust
    assert env.world.t_finish == pytest.approx(rust["t_finish"], abs=1e-4)
    assert env.world.steps == rust["steps"]
    assert env.world.recharges == rust["recharges"]
    assert env.world.collisions == rust["collisions"]


def test_vector_env_matches_parallel_env_world_by_world():
    num_envs, seed, steps = 4, 11, 60
    vec = tender.VectorEnv("star", num_envs=num_envs, energy="soft", decision_period=5, seed=seed)
    obs = vec.reset()
    singles = [tender.parallel_env("star", seed=seed + i, energy="soft", decision_period=5) for i in range(num_envs)]
    single_obs = [env.reset()[0] for env in singles]
    rng = np.random.default_rng(1)
    worker_array = obs["worker"]
    for _ in range(steps):
        for i, env in enumerate(singles):
            for k, agent in enumerate(env.possible_agents[: vec.workers]):
                np.testing.assert_array_equal(
                    obs["worker"][i, k], np.concatenate([v.ravel() for v in single_obs[i][agent].values()])
                )
        actions = rng.uniform(-1, 1, (num_envs, vec.agents, 2)).astype(np.float32)
        obs, rewards, terminated, truncated = vec.step(actions)
        assert obs["worker"] is worker_array, "observations are written in place"
        for i, env in enumerate(singles):
            o, r, te, tr, _ = env.step({a: actions[i, j] for j, a in enumerate(env.possible_agents)})
            single_obs[i] = o
            assert rewards[i] == pytest.approx(r["worker_0"], rel=1e-6, abs=1e-7)
            assert not terminated[i] and not truncated[i]


def test_vector_env_resets_an_ended_world_in_the_same_step():
    # corridor's max_steps is 60,000; a scenario file with a short episode makes the end come quickly.
    text = (REPO / "scenarios" / "star.toml").read_text()
    assert "max_steps" in text
    short = "\n".join("max_steps = 20" if line.startswith("max_steps") else line for line in text.splitlines())
    path = REPO / "target" / "python-test-short-star.toml"
    path.parent.mkdir(exist_ok=True)
    path.write_text(short)
    vec = tender.VectorEnv(str(path), num_envs=3, seed=5, decision_period=5)
    vec.reset()
    assert vec.seeds == [5, 6, 7]
    actions = np.zeros((3, vec.agents, 2), dtype=np.float32)
    for step in range(4):
        _, _, terminated, truncated = vec.step(actions)
        assert not terminated.any()
        assert truncated.all() == (step == 3)
    assert vec.seeds == [8, 9, 10], "world i's next episode has seed + i + num_envs"
    # The ended episodes' last observations, against a single world driven the same way.
    single = tender.parallel_env(str(path), seed=6, decision_period=5)
    single.reset()
    for _ in range(4):
        last, *_ = single.step({a: np.zeros(2, dtype=np.float32) for a in single.possible_agents})
    np.testing.assert_array_equal(
        vec.final_obs["worker"][1, 0], np.concatenate([v.ravel() for v in last["worker_0"].values()])
    )
    assert not np.array_equal(vec.final_obs["worker"][1], vec.obs["worker"][1]), "obs is the new episode's"
    assert np.all(np.isnan(vec.episode_t_finish))
    assert np.all((vec.episode_coverage > 0) & (vec.episode_coverage < 1))
    vec.reset()
    assert vec.seeds == [5, 6, 7], "reset() without a seed starts over from the constructor's seed"
    vec.reset(seed=100)
    assert vec.seeds == [100, 101, 102]


def test_decision_period_holds_the_action_and_sums_the_rewards():
    held = tender.parallel_env("star", seed=2, decision_period=5)
    single = tender.parallel_env("star", seed=2, decision_period=1)
    held.reset()
    single.reset()
    action = {a: np.array([1.0, 0.3], dtype=np.float32) for a in held.possible_agents}
    for _ in range(6):
        _, r_held, *_ = held.step(action)
        total = sum(single.step(action)[1]["worker_0"] for _ in range(5))
        assert r_held["worker_0"] == pytest.approx(total, rel=1e-5)
    assert held.world.steps == single.world.steps == 30
    np.testing.assert_array_equal(held.state(), single.state())


def test_render_is_the_run_picture_as_rgb():
    env = tender.parallel_env("star", seed=0, render_mode="rgb_array")
    env.reset()
    for _ in range(50):
        env.step({a: np.array([1.0, 0.1], dtype=np.float32) for a in env.agents})
    picture = env.render()
    assert picture.dtype == np.uint8 and picture.ndim == 3 and picture.shape[2] == 3
    assert max(picture.shape[:2]) <= 800 + 2 * 16
    assert len(np.unique(picture.reshape(-1, 3), axis=0)) > 4, "area, coverage, trails and robots are drawn"


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: tender.parallel_env("no-such-case"), "no-such-case"),
        (lambda: tender.parallel_env("star", energy="medium"), "energy `medium`"),
        (lambda: tender.parallel_env("star", decision_period=0), "decision_period 0"),
        (lambda: tender.parallel_env("/nonexistent/area.toml"), "/nonexistent/area.toml"),
        (lambda: tender.VectorEnv("star", num_envs=0), "num_envs 0"),
        (lambda: tender.Planner("teleport"), "teleport"),
    ],
)
def test_bad_construction_raises_a_clear_error(make, message):
    with pytest.raises(tender.TenderError, match=message.replace("`", ".")):
        make()


def test_bad_scenario_file_names_the_key(tmp_path):
    text = (REPO / "scenarios" / "star.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("[workers]", "[workers]\ncover_radius = -1.0", 1) if "cover_radius" not in text else
                   "\n".join("cover_radius = -1.0" if l.startswith("cover_radius") else l for l in text.splitlines()))
    with pytest.raises(tender.TenderError, match="cover_radius"):
        tender.parallel_env(str(bad))


def test_bad_actions_raise_and_leave_the_world_unchanged():
    env = tender.parallel_env("star", seed=0)
    env.reset()
    good = {a: np.zeros(2, dtype=np.float32) for a in env.possible_agents}
    with pytest.raises(tender.TenderError, match=r"shape \(3,\)"):
        env.step({**good, "worker_0": np.zeros(3)})
    with pytest.raises(tender.TenderError, match="finite"):
        env.step({**good, "station_0": np.array([math.nan, 0.0])})
    with pytest.raises(tender.TenderError, match="no action for worker_1"):
        env.step({k: v for k, v in good.items() if k != "worker_1"})
    with pytest.raises(tender.TenderError, match="unknown agent 'worker_9'"):
        env.step({**good, "worker_9": np.zeros(2)})
    assert env.world.steps == 0
    vec = tender.VectorEnv("star", num_envs=2)
    vec.reset()
    with pytest.raises(tender.TenderError, match=r"shape \[2, 2, 2\], expected \[2, 3, 2\]"):
        vec.step(np.zeros((2, 2, 2), dtype=np.float32))
    bad = np.zeros((2, 3, 2), dtype=np.float32)
    bad[1, 2, 0] = np.inf
    with pytest.raises(tender.TenderError, match="world 1, agent 2"):
        vec.step(bad)
    with pytest.raises(tender.TenderError, match="after the episode ended"):
        ended = tender.parallel_env("star", max_cycles=1)
        ended.reset()
        ended.step(good)
        ended.step(good)
