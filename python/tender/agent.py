"""``python -m tender.agent``: a Python agent process for a running ``tender world-server``.

It attaches to a cluster through iceoryx2's Python bindings and drives every agent of one role in every
world of the server's batch, answering each step with one action sample, as the Rust ``tender agent``
does, so the two are interchangeable while a cluster runs (kill one, start the other). Two kinds of
policy:

- ``--policy module:function``: ``function(observations) -> actions`` gets the role's observations as a
  read-only float32 numpy array of shape ``(worlds, agents, observation_len)`` that is a view of the
  server's shared-memory sample (no copy; Table I layout, see ``tender.split_observation``; valid only
  during the call, as the sample goes back to the server after it: copy what you keep) and returns
  ``(worlds, agents, 2)`` actions in [-1, 1]. The world-server must publish observations (its default).
- ``--planner NAME``: one of ``tender run``'s planners (``--checkpoint`` for ``learned``), run on mirrors of
  the worlds restored from the server's state samples, as the Rust agent does.

The message headers are ctypes mirrors of the Rust ``#[repr(C)]`` types with the same iceoryx2 type names
(``runtime/src/lib.rs``); :func:`check_layouts` compares them with what the Rust core reports, and the
agent refuses to start when they differ.
"""

from __future__ import annotations

import argparse
import ctypes
import importlib
import re
import signal
import sys
import time
from typing import Callable

import numpy as np

from . import _tender
from .env import observation_len

SETTINGS = _tender.service_settings()
PROTOCOL_VERSION = SETTINGS["protocol_version"]
# How often an agent waiting for state checks that the world-server still exists (the Rust agent's
# SERVER_CHECK_PERIOD).
SERVER_CHECK_SECONDS = 0.3
WAIT_MILLISECONDS = 50


class TenderStateHeader(ctypes.Structure):
    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("header_size", ctypes.c_uint32),
        ("worlds", ctypes.c_uint32),
        ("snapshot_len", ctypes.c_uint32),
        ("server_step", ctypes.c_uint64),
        ("shutdown", ctypes.c_uint32),
        ("actions_len", ctypes.c_uint32),
        ("energy", ctypes.c_uint32),
        ("first_world", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "TenderStateHeader"


class TenderObservationHeader(ctypes.Structure):
    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("worlds", ctypes.c_uint32),
        ("floats_per_world", ctypes.c_uint32),
        ("first_world", ctypes.c_uint32),
        ("server_step", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "TenderObservationHeader"


class TenderActionHeader(ctypes.Structure):
    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("header_size", ctypes.c_uint32),
        ("role", ctypes.c_uint32),
        ("worlds", ctypes.c_uint32),
        ("agents", ctypes.c_uint32),
        ("first_world", ctypes.c_uint32),
        ("server_step", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "TenderActionHeader"


HEADERS = (TenderStateHeader, TenderObservationHeader, TenderActionHeader)


def python_layouts() -> dict[str, tuple[int, int, list[tuple[str, int, int]]]]:
    """The ctypes mirrors in the shape of ``_tender.message_layouts()``."""
    return {
        h.type_name(): (
            ctypes.sizeof(h),
            ctypes.alignment(h),
            [(name, getattr(h, name).offset, getattr(h, name).size) for name, _ in h._fields_],
        )
        for h in HEADERS
    }


def check_layouts() -> None:
    """Raises ``tender.TenderError`` naming the first header this agent uses whose Python mirror differs
    from Rust (the runtime has more messages, for distributed training, that an agent never reads)."""
    rust = {name: (size, align, [tuple(f) for f in fields]) for name, (size, align, fields) in _tender.message_layouts().items()}
    python = python_layouts()
    for name in sorted(python):
        if rust.get(name) != python.get(name):
            raise _tender.TenderError(
                f"message {name}: the Rust runtime has {rust.get(name)}, the Python mirror {python.get(name)}; "
                "update tender/agent.py with runtime/src/lib.rs"
            )


def payload_array(sample, ctype, dtype) -> np.ndarray:
    """A numpy view (no copy) of a slice sample's payload.

    Built from the sample's element count rather than ``sample.payload()``: iceoryx2 0.10's Python
    ``Slice`` takes the payload's byte length as its element count, so for ``float32`` it would reach four
    times past the end (upstream issue eclipse-iceoryx/iceoryx2#1533).
    """
    count = sample.header.number_of_elements
    return np.frombuffer((ctype * count).from_address(sample.payload_ptr), dtype=dtype)


class ServerGone(Exception):
    """The world-server stopped publishing and no process publishes the state any more."""


class Agent:
    """One role's agent process attached to a cluster (see the module's docstring)."""

    def __init__(self, cluster: str, role: str, policy: Callable | None = None, planner: str | None = None,
                 checkpoint: str | None = None, idle_exit: float | None = None,
                 protocol_version: int = PROTOCOL_VERSION):
        try:
            import iceoryx2 as iox2
        except ImportError as e:
            raise _tender.TenderError(
                "the Python agent needs iceoryx2's Python bindings: pip install './python[agent]'"
            ) from e
        if not re.fullmatch(r"[A-Za-z0-9_-]{1,64}", cluster):
            raise _tender.TenderError(
                f"cluster {cluster!r}: a cluster name is 1-64 characters of letters, digits, '-' and '_'"
            )
        if role not in ("worker", "station"):
            raise _tender.TenderError(f"role {role!r}: must be 'worker' or 'station'")
        if (policy is None) == (planner is None):
            raise _tender.TenderError("give exactly one of a policy (--policy) and a planner (--planner)")
        check_layouts()
        self.iox2 = iox2
        self.cluster, self.role = cluster, role
        self.policy, self.planner_name, self.checkpoint = policy, planner, checkpoint
        self.idle_exit = idle_exit
        self.protocol_version = protocol_version
        self.answered = 0
        self.rejected = 0
        iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
        # iceoryx2 would otherwise catch SIGINT/SIGTERM itself (and only report them from `Node.wait`, which
        # this loop does not call): leave them to Python, so that an interrupt ends the agent.
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(f"tender-py-agent-{cluster}-{role}"))
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        # Processes killed with SIGKILL leave their ports behind; remove them before we connect.
        self.node.try_cleanup_dead_nodes()
        u8, f32 = iox2.Slice[ctypes.c_uint8], iox2.Slice[ctypes.c_float]
        ports = SETTINGS["max_ports"]

        def pubsub(suffix: str, payload, header=None):
            builder = self.node.service_builder(iox2.ServiceName.new(f"tender/{cluster}/{suffix}")).publish_subscribe(payload)
            if header is not None:
                builder = builder.user_header(header)
            return builder.max_publishers(ports).max_subscribers(ports)

        self.scenario_service = pubsub("scenario", u8).history_size(1).subscriber_max_buffer_size(1).open_or_create()
        self.state_service = (
            pubsub("state", u8, TenderStateHeader).history_size(1).subscriber_max_buffer_size(SETTINGS["state_buffer"]).open_or_create()
        )
        self.observation_service = (
            pubsub("observations", f32, TenderObservationHeader)
            .history_size(1)
            .subscriber_max_buffer_size(SETTINGS["observation_buffer"])
            .open_or_create()
        )
        self.action_service = (
            pubsub(f"actions/{role}", f32, TenderActionHeader).subscriber_max_buffer_size(SETTINGS["action_buffer"]).open_or_create()
        )

        def event(suffix: str):
            return (
                self.node.service_builder(iox2.ServiceName.new(f"tender/{cluster}/{suffix}"))
                .event()
                .max_notifiers(ports)
                .max_listeners(ports)
                .open_or_create()
            )

        self.step_listener = event("step").listener_builder().create()
        self.acted_notifier = event("acted").notifier_builder().create()
        self.scenario_subscriber = self.scenario_service.subscriber_builder().create()
        self.state_subscriber = self.state_service.subscriber_builder().create()
        self.observation_subscriber = self.observation_service.subscriber_builder().create() if policy else None
        self.publisher = None
        self._observation_sample = None
        # A sample received while looking ahead (`_next_state`, `_observations`), taken next.
        self._state_ahead = None
        self._observation_ahead = None
        self.mirrors: list = []
        self.planners: list = []
        self.last_state = time.monotonic()
        self.last_server_check = time.monotonic()

    def _idle(self) -> bool:
        return self.idle_exit is not None and time.monotonic() - self.last_state > self.idle_exit

    def _wait(self) -> None:
        try:
            self.step_listener.timed_wait(self.iox2.Duration.from_millis(WAIT_MILLISECONDS))
        except self.iox2.ListenerWaitError as e:
            # A signal that arrives during the wait ends it with EINTR, which iceoryx2 reports as this error
            # ("InterruptSignal"), possibly before Python has run its own handler: treat it as the interrupt
            # it is, so that SIGTERM/SIGINT always end the agent with 130 and never with this error.
            if "InterruptSignal" in repr(e):
                raise KeyboardInterrupt from None
            raise

    def _check_server(self) -> None:
        now = time.monotonic()
        if now - self.last_state > SERVER_CHECK_SECONDS and now - self.last_server_check > SERVER_CHECK_SECONDS:
            self.last_server_check = now
            self.node.try_cleanup_dead_nodes()
            if self.state_service.dynamic_config.number_of_publishers == 0:
                raise ServerGone(
                    f"cluster {self.cluster}: the world-server is gone (no state for {now - self.last_state:.1f} s and no "
                    "process publishes it any more); this agent exits: start it again with the next world-server"
                )

    def _scenario(self):
        while True:
            sample = self.scenario_subscriber.receive()
            if sample is not None:
                self.scenario_text = payload_array(sample, ctypes.c_uint8, np.uint8).tobytes().decode("utf-8", errors="replace")
                return _tender.World.from_toml(self.scenario_text, f"cluster {self.cluster}")
            if self._idle():
                raise _tender.TenderError(f"cluster {self.cluster}: no world-server published a scenario")
            time.sleep(0.005)

    def _next_state(self):
        """The state to answer: the oldest waiting, unless the next one waiting is a newer state of the
        same worlds (the older is stale and returned at once). A pipelining server (`--pipeline`) has one
        state of each half of its batch in flight; at most two samples are held at a time, as the Rust agent
        does (runtime/src/agent.rs)."""
        current, self._state_ahead = self._state_ahead, None
        if current is None:
            current = self.state_subscriber.receive()
        while current is not None:
            following = self.state_subscriber.receive()
            if following is None:
                break
            if following.user_header().contents.first_world == current.user_header().contents.first_world:
                current.delete()
                current = following
            else:
                self._state_ahead = following
                break
        return current

    def _check_version(self, version: int) -> None:
        if version != self.protocol_version:
            raise _tender.TenderError(
                f"cluster {self.cluster}: the world-server speaks protocol version {version}, this agent version "
                f"{self.protocol_version}: run the same tender build on both sides"
            )

    def run(self) -> dict:
        """Answers steps until the server shuts down or ``idle_exit`` passes; returns the totals."""
        base = self._scenario()
        m, agents = base.workers, base.agents
        first, count = (0, m) if self.role == "worker" else (m, agents - m)
        worker_len, station_len = observation_len("worker"), observation_len("station")
        obs_per_world = m * worker_len + (agents - m) * station_len
        snapshot_len = base.snapshot_len
        # A state block: a world's snapshot, then the actions applied to its agents (runtime/src/lib.rs).
        applied = SETTINGS["applied_action_bytes"]
        last_answered = 0
        state = None
        while True:
            if state is not None:
                state.delete()
            state = self._next_state()
            if state is None:
                if self._idle():
                    return self._totals()
                self._check_server()
                self._wait()
                continue
            self.last_state = time.monotonic()
            h = state.user_header().contents
            self._check_version(h.protocol_version)
            worlds, first_world = h.worlds, h.first_world
            if h.snapshot_len != snapshot_len or h.actions_len != agents * applied or state.header.number_of_elements != worlds * (snapshot_len + agents * applied):
                self.rejected += 1
                continue
            if h.shutdown:
                return self._totals()
            if h.server_step <= last_answered:
                continue
            server_step = h.server_step
            actions = np.zeros((worlds, count, 2), dtype=np.float32)
            if self.policy is not None:
                observations = self._observations(server_step, worlds, obs_per_world)
                if observations is None:
                    continue
                if self.role == "worker":
                    mine = observations[:, : m * worker_len].reshape(worlds, m, worker_len)
                else:
                    mine = observations[:, m * worker_len :].reshape(worlds, agents - m, station_len)
                answer = np.asarray(self.policy(mine), dtype=np.float32)
                if answer.shape != actions.shape or not np.all(np.isfinite(answer)):
                    raise _tender.TenderError(
                        f"policy answered shape {answer.shape} (finite: {bool(np.all(np.isfinite(answer)))}), "
                        f"expected finite actions of shape {actions.shape}"
                    )
                actions[:] = answer
            else:
                blocks = payload_array(state, ctypes.c_uint8, np.uint8).reshape(worlds, snapshot_len + agents * applied)
                self._plan(blocks, first_world, snapshot_len, first, count, actions)
            state.delete()
            state = None
            self._send(actions, worlds, first_world, count, server_step)
            last_answered = server_step
            self.answered += 1

    def _observations(self, server_step: int, worlds: int, obs_per_world: int):
        """The observations of ``server_step`` (published right after its state), as a zero-copy view;
        ``None`` for a sample of the wrong shape (counted)."""
        if self._observation_sample is not None:
            self._observation_sample.delete()
            self._observation_sample = None
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            # In order: a pipelining server publishes each half's observations, so the next sample may
            # be the other half's (kept for its state) rather than a stale one.
            sample, self._observation_ahead = self._observation_ahead, None
            if sample is None:
                sample = self.observation_subscriber.receive()
            if sample is None:
                time.sleep(0.0002)
                continue
            h = sample.user_header().contents
            self._check_version(h.protocol_version)
            if h.server_step < server_step:
                sample.delete()
                continue
            if h.server_step > server_step:
                # This state's observations were overwritten before we read them: skip the state.
                self._observation_ahead = sample
                return None
            if h.worlds != worlds or h.floats_per_world != obs_per_world or sample.header.number_of_elements != worlds * obs_per_world:
                sample.delete()
                self.rejected += 1
                return None
            view = payload_array(sample, ctypes.c_float, np.float32).reshape(worlds, obs_per_world)
            view.flags.writeable = False
            self._observation_sample = sample  # keeps the shared memory loaned while the view is used
            return view
        raise _tender.TenderError(
            f"cluster {self.cluster}: no observations came with step {server_step} within 1 s: the world-server "
            "publishes none (started with --no-observations?); use --planner, or start it without that flag"
        )

    def _plan(self, blocks: np.ndarray, first_world: int, snapshot_len: int, first: int, count: int, actions: np.ndarray) -> None:
        while len(self.mirrors) < first_world + blocks.shape[0]:
            self.mirrors.append(_tender.World.from_toml(self.scenario_text, f"cluster {self.cluster}"))
            self.planners.append(None)
        for i, block in enumerate(blocks):
            w = first_world + i
            mirror = self.mirrors[w]
            try:
                mirror.restore_snapshot(block[:snapshot_len])
            except _tender.TenderError:
                self.rejected += 1
                continue
            if self.planners[w] is None:
                self.planners[w] = [_tender.Planner(self.planner_name, mirror, self.checkpoint), -1]
            planner, episode = self.planners[w]
            if episode != mirror.episode:
                planner.reset(mirror)
                self.planners[w][1] = mirror.episode
            actions[i] = planner.act(mirror)[first : first + count]

    def _send(self, actions: np.ndarray, worlds: int, first_world: int, count: int, server_step: int) -> None:
        if self.publisher is None:
            # A pipelining server's halves of an odd batch differ by one world.
            self.publisher = self.action_service.publisher_builder().initial_max_slice_len((worlds + 1) * count * 2).create()
        sample = self.publisher.loan_slice_uninit(worlds * count * 2)
        header = sample.user_header().contents
        header.protocol_version = self.protocol_version
        header.header_size = ctypes.sizeof(TenderActionHeader)
        header.role = 0 if self.role == "worker" else 1
        header.worlds = worlds
        header.agents = count
        header.first_world = first_world
        header.server_step = server_step
        payload_array(sample, ctypes.c_float, np.float32)[:] = actions.ravel()
        sample.assume_init().send()
        self.acted_notifier.notify()

    def _totals(self) -> dict:
        return {"answered": self.answered, "rejected": self.rejected}


def cruise(observations: np.ndarray) -> np.ndarray:
    """An example observation policy: full speed ahead, turning away from obstacles in front.

    Reads the perception image's obstacle channel (worker channel 2, station channel 0; Table I) in the
    rows ahead of the robot.
    """
    worlds, agents, length = observations.shape
    zero, _, size, _, _ = _tender.observation_layout("worker")
    channel = 2 if length == observation_len("worker") else 0
    plane = observations[:, :, zero + channel * size * size : zero + (channel + 1) * size * size].reshape(worlds, agents, size, size)
    ahead = plane[:, :, 4:10, 7:13].sum(axis=(2, 3))
    actions = np.empty((worlds, agents, 2), dtype=np.float32)
    actions[..., 0] = np.where(ahead > 0, 0.2, 1.0)
    actions[..., 1] = np.where(ahead > 0, 1.0, 0.1)
    return actions


def load_policy(spec: str) -> Callable:
    """``module:function`` to the function."""
    module_name, sep, function_name = spec.partition(":")
    if not sep or not module_name or not function_name:
        raise _tender.TenderError(f"--policy {spec!r}: expected module:function, e.g. tender.agent:cruise")
    try:
        module = importlib.import_module(module_name)
    except ImportError as e:
        raise _tender.TenderError(f"--policy {spec!r}: cannot import {module_name}: {e}") from e
    policy = getattr(module, function_name, None)
    if not callable(policy):
        raise _tender.TenderError(f"--policy {spec!r}: {module_name} has no function {function_name}")
    return policy


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tender.agent", description=__doc__.splitlines()[0])
    parser.add_argument("--cluster", required=True, help="the world-server's cluster name")
    parser.add_argument("--role", required=True, choices=["worker", "station"])
    kind = parser.add_mutually_exclusive_group(required=True)
    kind.add_argument("--policy", help="module:function acting on observations, e.g. tender.agent:cruise")
    kind.add_argument("--planner", choices=_tender.planner_names(), help="a tender planner run on mirrored worlds")
    parser.add_argument("--checkpoint", help="policy file for --planner learned")
    parser.add_argument("--idle-exit", type=float, help="exit after this many seconds without state")
    parser.add_argument("--protocol-version", type=int, default=PROTOCOL_VERSION, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    # Both set explicitly: a process started in the background by a shell inherits SIGINT ignored, and
    # Python then installs no KeyboardInterrupt for it.
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        policy = load_policy(args.policy) if args.policy else None
        agent = Agent(args.cluster, args.role, policy=policy, planner=args.planner, checkpoint=args.checkpoint,
                      idle_exit=args.idle_exit, protocol_version=args.protocol_version)
        totals = agent.run()
    except (_tender.TenderError, ServerGone) as e:
        print(f"python -m tender.agent: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        if "agent" in locals():
            print(f"python -m tender.agent ({args.role}): stopped by a signal after answering {agent.answered} steps", file=sys.stderr)
        return 130
    print(f"python -m tender.agent ({args.role}): answered {totals['answered']} steps, rejected {totals['rejected']} samples")
    return 0


if __name__ == "__main__":
    sys.exit(main())
