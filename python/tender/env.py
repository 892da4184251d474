"""Tender's world as a PettingZoo ``ParallelEnv``, a vectorized form, and the planners.

The classes here are thin: the world, its observations and the planners are Rust (``tender._tender``);
this module names the agents, builds the gymnasium spaces and turns arrays into PettingZoo's dicts.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from . import _tender
from ._tender import TenderError

__all__ = ["TenderParallelEnv", "VectorEnv", "Planner", "parallel_env", "split_observation", "TenderError"]


def _zero_range_space(min_charge: float) -> spaces.Box:
    # Table I's zero-range vector: position over the area's bounding box (0..1), heading (cos, sin),
    # linear and angular velocity over their maxima, charge (energy over capacity; below 0 only in soft
    # energy, where a worker may run on: `World.min_charge`), docked flag.
    low = np.array([0, 0, -1, -1, -1, -1, min_charge, 0], dtype=np.float32)
    high = np.ones(8, dtype=np.float32)
    return spaces.Box(low, high, dtype=np.float32)


def _observation_space(role: str, min_charge: float) -> spaces.Dict:
    zero, p_channels, p_size, c_channels, c_size = _tender.observation_layout(role)
    assert zero == 8
    return spaces.Dict(
        {
            "zero_range": _zero_range_space(min_charge),
            "perception": spaces.Box(0.0, 1.0, (p_channels, p_size, p_size), dtype=np.float32),
            "communication": spaces.Box(0.0, 1.0, (c_channels, c_size, c_size), dtype=np.float32),
        }
    )


def observation_len(role: str) -> int:
    """Floats of one flat observation of ``role`` (Table I layout)."""
    zero, p_channels, p_size, c_channels, c_size = _tender.observation_layout(role)
    return zero + p_channels * p_size * p_size + c_channels * c_size * c_size


def _split_observation(flat: np.ndarray, role: str) -> dict[str, np.ndarray]:
    """Views (no copies) of one flat observation as the Dict space's three arrays."""
    zero, p_channels, p_size, c_channels, c_size = _tender.observation_layout(role)
    p_len = p_channels * p_size * p_size
    return {
        "zero_range": flat[:zero],
        "perception": flat[zero : zero + p_len].reshape(p_channels, p_size, p_size),
        "communication": flat[zero + p_len :].reshape(c_channels, c_size, c_size),
    }


def _state_space(world: _tender.World) -> spaces.Box:
    # The critic's state (world/src/observe.rs, `global_state`): per body the zero-range features and a
    # one-hot kind (worker, station, interferer), then coverage and elapsed steps over max_steps.
    bodies = world.workers + world.stations + world.interferers
    per_body_low = np.array([0, 0, -1, -1, -1, -1, world.min_charge, 0, 0, 0, 0], dtype=np.float32)
    low = np.concatenate([np.tile(per_body_low, bodies), np.zeros(2, dtype=np.float32)])
    high = np.ones(world.state_len, dtype=np.float32)
    return spaces.Box(low, high, dtype=np.float32)


class TenderParallelEnv(ParallelEnv):
    """One Tender world as a PettingZoo ``ParallelEnv``.

    Agents are ``worker_0 .. worker_{m-1}`` then ``station_0 .. station_{n-1}``; every agent receives the
    shared team reward. An episode ends for all agents at once: terminated when every coverable point is
    covered, truncated at the scenario's ``max_steps`` or after ``max_cycles`` calls of ``step``. Actions are
    ``(linear, angular)`` velocity in [-1, 1] (clipped), held for ``decision_period`` world steps whose
    rewards are summed.
    """

    metadata = {"name": "tender_v0", "render_modes": ["rgb_array"], "is_parallelizable": True}

    def __init__(
        self,
        scenario: str = "star",
        seed: int = 0,
        energy: str = "soft",
        decision_period: int = 1,
        max_cycles: int | None = None,
        render_mode: str | None = None,
    ):
        if render_mode not in (None, "rgb_array"):
            raise TenderError(f"render_mode {render_mode!r}: only 'rgb_array' is offered")
        self._world = _tender.World(scenario, energy=energy, decision_period=decision_period)
        self._seed = int(seed)
        self.scenario = self._world.name
        self.render_mode = render_mode
        self.max_cycles = max_cycles
        self._cycles = 0
        self._roles: dict[str, str] = {}
        for k in range(self._world.workers):
            self._roles[f"worker_{k}"] = "worker"
        for k in range(self._world.stations):
            self._roles[f"station_{k}"] = "station"
        self.possible_agents = list(self._roles)
        self.agents: list[str] = []
        self._spaces = {role: _observation_space(role, self._world.min_charge) for role in ("worker", "station")}
        self._action_space = {a: spaces.Box(-1.0, 1.0, (2,), dtype=np.float32) for a in self.possible_agents}
        self.state_space = _state_space(self._world)
        self._actions = np.zeros((self._world.agents, 2), dtype=np.float32)

    def observation_space(self, agent: str) -> spaces.Dict:
        # The same object on every call (PettingZoo's API test checks it): one space per role, built once.
        return self._spaces[self._role(agent)]

    def action_space(self, agent: str) -> spaces.Box:
        self._role(agent)
        return self._action_space[agent]

    def _role(self, agent: str) -> str:
        try:
            return self._roles[agent]
        except KeyError:
            raise TenderError(f"unknown agent {agent!r}; agents are {self.possible_agents}") from None

    @property
    def world(self) -> _tender.World:
        """The Rust world (coverage, time, t_finish, recharges, ...)."""
        return self._world

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Starts an episode with ``seed``; without one, the first episode uses the constructor's seed and
        each later one the previous seed plus one. ``options`` are accepted and ignored."""
        if seed is not None:
            self._seed = int(seed)
        elif self._world.episode > 0:
            self._seed += 1
        self._world.reset(self._seed)
        self._cycles = 0
        self.agents = list(self.possible_agents)
        return self._observations(), {a: {} for a in self.agents}

    def _observations(self) -> dict[str, dict[str, np.ndarray]]:
        return {
            agent: _split_observation(self._world.observe(i), self._roles[agent])
            for i, agent in enumerate(self.possible_agents)
        }

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise TenderError("step() after the episode ended: call reset() first")
        for agent in actions:
            self._role(agent)
        for i, agent in enumerate(self.possible_agents):
            if agent not in actions:
                raise TenderError(f"no action for {agent}: every live agent acts in every step")
            a = np.asarray(actions[agent], dtype=np.float32)
            if a.shape != (2,):
                raise TenderError(f"action of {agent} has shape {a.shape}, expected (2,)")
            self._actions[i] = a
        reward, terminated, truncated = self._world.step(self._actions)
        self._cycles += 1
        if self.max_cycles is not None and self._cycles >= self.max_cycles:
            truncated = True
        observations = self._observations()
        rewards = {a: float(reward) for a in self.agents}
        terminations = {a: bool(terminated) for a in self.agents}
        truncations = {a: bool(truncated and not terminated) for a in self.agents}
        info = {
            "coverage": self._world.coverage,
            "time": self._world.time,
            "t_finish": self._world.t_finish,
        }
        infos = {a: dict(info) for a in self.agents}
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        return self._world.state()

    def render(self):
        if self.render_mode is None:
            return None
        return self._world.render()

    def close(self):
        pass


def parallel_env(scenario: str = "star", **kwargs) -> TenderParallelEnv:
    """The PettingZoo ``ParallelEnv`` of a built-in test case or a scenario TOML file."""
    return TenderParallelEnv(scenario, **kwargs)


class VectorEnv:
    """``num_envs`` worlds of one scenario, stepped in Rust in one call.

    Arrays are stacked over worlds and written in place each step (the same numpy objects every call):
    ``obs["worker"]`` ``(num_envs, workers, worker_len)`` and ``obs["station"]`` ``(num_envs, stations,
    station_len)`` flat observations (Table I layout, see :func:`split_observation`), and rewards,
    terminated, truncated ``(num_envs,)``. Autoreset is same-step (gymnasium's ``AutoresetMode.SAME_STEP``):
    a world whose episode ended is reset at once and its observation is the new episode's first; the ended
    episode's coverage and T_finish (NaN: not finished) are in ``episode_coverage``/``episode_t_finish`` and
    its last observation in the rows of ``final_obs`` for those worlds (for bootstrapping a truncation).
    Copy an array if you keep it beyond the next ``step``.
    """

    metadata = {"autoreset_mode": "same-step"}

    def __init__(
        self,
        scenario: str = "star",
        num_envs: int = 16,
        energy: str = "soft",
        decision_period: int = 1,
        seed: int = 0,
        observations: bool = True,
    ):
        self._core = _tender.VectorWorld(scenario, num_envs, energy=energy, decision_period=decision_period, seed=seed)
        self._seed = int(seed)
        self.num_envs = num_envs
        self.workers = self._core.workers
        self.stations = self._core.stations
        self.agents = self._core.agents
        self.observations_enabled = observations
        self.single_observation_space = {
            role: _observation_space(role, self._core.min_charge) for role in ("worker", "station")
        }
        self.single_action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (num_envs, self.agents, 2), dtype=np.float32)
        worker_len, station_len = observation_len("worker"), observation_len("station")
        self.obs = {
            "worker": np.zeros((num_envs, self.workers, worker_len), dtype=np.float32),
            "station": np.zeros((num_envs, self.stations, station_len), dtype=np.float32),
        }
        # The last observation of an episode that ended in the latest step (its rows only; see `step`).
        self.final_obs = {role: np.zeros_like(array) for role, array in self.obs.items()}
        self.rewards = np.zeros(num_envs, dtype=np.float32)
        self.terminated = np.zeros(num_envs, dtype=bool)
        self.truncated = np.zeros(num_envs, dtype=bool)
        self.episode_coverage = np.full(num_envs, np.nan, dtype=np.float32)
        self.episode_t_finish = np.full(num_envs, np.nan, dtype=np.float32)

    def reset(self, seed: int | None = None):
        """Resets world ``i`` with ``seed + i`` (the constructor's seed when ``None``)."""
        if seed is not None:
            self._seed = int(seed)
        self._core.reset_all(self._seed)
        if self.observations_enabled:
            self._core.observe(self.obs["worker"], self.obs["station"])
        return self.obs

    def step(self, actions: np.ndarray):
        actions = np.ascontiguousarray(actions, dtype=np.float32)
        if self.observations_enabled:
            self._core.step(
                actions,
                self.rewards,
                self.terminated,
                self.truncated,
                self.episode_coverage,
                self.episode_t_finish,
                self.obs["worker"],
                self.obs["station"],
                self.final_obs["worker"],
                self.final_obs["station"],
            )
        else:
            self._core.step(
                actions, self.rewards, self.terminated, self.truncated, self.episode_coverage, self.episode_t_finish
            )
        return self.obs, self.rewards, self.terminated, self.truncated

    @property
    def seeds(self) -> list[int]:
        """The seed each world's current episode was reset with."""
        return self._core.seeds

    def close(self):
        pass


def split_observation(flat: np.ndarray, role: str) -> dict[str, np.ndarray]:
    """Views of one flat observation (a row of ``VectorEnv.obs[role]``) as the Dict space's arrays."""
    return _split_observation(flat, role)


class Planner:
    """A planner of ``tender run`` acting on a :class:`TenderParallelEnv`: ``greedy``, ``mobile-bcd``,
    ``static-mstc``, ``mobile-mstc`` or ``learned`` (``checkpoint`` a policy file; by default the shipped
    policy of the env's scenario). The planner decides every world step, so the env's decision period must
    be 1 (a learned policy holds its actions for the period it was trained with itself)."""

    names = tuple(_tender.planner_names())

    def __init__(self, name: str, checkpoint: str | None = None):
        if name not in self.names:
            raise TenderError(f"unknown planner {name!r}; available: {', '.join(self.names)}")
        self.name = name
        self.checkpoint = checkpoint
        self._core: _tender.Planner | None = None
        self._bound: tuple[int, int] | None = None

    def act(self, env: TenderParallelEnv) -> dict[str, np.ndarray]:
        """One action per live agent of ``env`` for its next step."""
        world = env.unwrapped.world
        if world.decision_period != 1:
            raise TenderError(
                f"planners decide every world step; this env holds actions for {world.decision_period} (make it with decision_period=1)"
            )
        key = (id(world), world.episode)
        if self._core is None or self._bound is None or self._bound[0] != id(world):
            self._core = _tender.Planner(self.name, world, self.checkpoint)
        if self._bound != key:
            self._core.reset(world)
            self._bound = key
        actions = self._core.act(world)
        return {agent: actions[i] for i, agent in enumerate(env.possible_agents) if agent in env.agents}

    def give_up(self, env: TenderParallelEnv) -> str | None:
        """``None``, or why the planner has done all it can (the rest of the area is beyond it)."""
        if self._core is None:
            return None
        return self._core.give_up(env.unwrapped.world)

    @property
    def waits(self) -> int:
        return 0 if self._core is None else self._core.waits
