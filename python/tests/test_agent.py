"""Python agent processes in a live cluster: the ctypes mirrors against Rust, a Python worker beside a Rust
station, a live swap across languages, observations read from shared memory, refusals and exits.

Needs `pip install './python[agent]'` (iceoryx2's Python bindings) and the `tender` binary
(`$TENDER_BIN`, else `target/release/tender`).
"""

from __future__ import annotations

import ctypes
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import tender
import tender.agent as agent_module

REPO = pathlib.Path(__file__).resolve().parents[2]
PYTHON_DIR = REPO / "python"


def tender_bin() -> str:
    path = pathlib.Path(os.environ.get("TENDER_BIN", REPO / "target" / "release" / "tender"))
    if not path.exists():
        pytest.fail(f"{path} does not exist: build it with `cargo build --release` or set TENDER_BIN")
    return str(path)


def cluster(name: str) -> str:
    return f"py-{name}-{os.getpid()}"


def spawn(args: list[str], env: dict | None = None) -> subprocess.Popen:
    # From the repository root (not python/, whose source folder `tender/` would shadow the installed
    # package), with the test policies importable as `policies`.
    env = {**os.environ, "PYTHONPATH": str(PYTHON_DIR / "tests"), **(env or {})}
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO, env=env)


def world_server(name: str, scenario: str, timeout_ms: str, *extra: str) -> subprocess.Popen:
    return spawn([tender_bin(), "world-server", "--cluster", name, "--scenario", scenario, "--action-timeout", timeout_ms, "--json", *extra])


def rust_agent(name: str, role: str) -> subprocess.Popen:
    return spawn([tender_bin(), "agent", "--cluster", name, "--role", role, "--planner", "greedy", "--idle-exit", "20"])


def python_agent(name: str, role: str, *kind: str, env: dict | None = None) -> subprocess.Popen:
    return spawn([sys.executable, "-m", "tender.agent", "--cluster", name, "--role", role, *kind, "--idle-exit", "20"], env)


def finish(process: subprocess.Popen, seconds: float = 120) -> tuple[int, str, str]:
    try:
        out, err = process.communicate(timeout=seconds)
    except subprocess.TimeoutExpired:
        process.kill()
        out, err = process.communicate()
        pytest.fail(f"{process.args} did not end within {seconds} s: {err}")
    return process.returncode, out, err


def test_ctypes_mirrors_match_the_rust_headers():
    agent_module.check_layouts()
    agent_headers = {"TenderStateHeader", "TenderObservationHeader", "TenderActionHeader"}
    assert set(agent_module.python_layouts()) == agent_headers
    assert agent_headers <= set(tender._tender.message_layouts())


def test_a_drifted_mirror_is_refused(monkeypatch):
    class TenderActionHeader(ctypes.Structure):
        # `role` left out: every later field moves.
        _fields_ = [(n, t) for n, t in agent_module.TenderActionHeader._fields_ if n != "role"]

        @staticmethod
        def type_name() -> str:
            return "TenderActionHeader"

    monkeypatch.setattr(agent_module, "HEADERS", (agent_module.TenderStateHeader, agent_module.TenderObservationHeader, TenderActionHeader))
    with pytest.raises(tender.TenderError, match="message TenderActionHeader"):
        agent_module.check_layouts()


def test_python_worker_beside_a_rust_station_finishes_like_tender_run():
    name = cluster("same")
    server = world_server(name, "star", "1000")
    station = rust_agent(name, "station")
    worker = python_agent(name, "worker", "--planner", "greedy")
    code, out, err = finish(server)
    assert code == 0, err
    for p in (station, worker):
        c, _, e = finish(p, 30)
        assert c == 0, e
    episode = json.loads(out)["episodes"][0]
    assert episode["misses"] == [0, 0, 0], out
    run = subprocess.run(
        [tender_bin(), "run", "--json", "--scenario", "star", "--planner", "greedy", "--seed", "0", "--out", os.devnull],
        check=True, capture_output=True, text=True,
    )
    assert episode["t_finish"] == json.loads(run.stdout)["t_finish"]


def test_python_worker_answers_a_pipelined_server_like_a_sequential_one():
    # Three worlds in two halves (`--pipeline`): the Python worker answers each half's samples, every
    # episode is the sequential server's, none with a miss.
    runs = []
    for pipeline in ([], ["--pipeline"]):
        name = cluster(f"pipeline-{len(pipeline)}")
        server = world_server(name, "star", "1000", "--worlds", "3", "--episodes", "3", *pipeline)
        station = rust_agent(name, "station")
        worker = python_agent(name, "worker", "--planner", "greedy")
        code, out, err = finish(server)
        assert code == 0, err
        for p in (station, worker):
            c, _, e = finish(p, 30)
            assert c == 0, e
        episodes = sorted(json.loads(out)["episodes"], key=lambda e: e["world"])
        assert len(episodes) == 3, out
        assert all(e["misses"] == [0, 0, 0] and e["t_finish"] is not None for e in episodes), out
        runs.append(episodes)
    assert runs[0] == runs[1]


def test_live_swap_across_languages_rust_python_rust():
    # Six corridor episodes (greedy takes 10,977 steps each, `tender run --scenario corridor --planner greedy`):
    # far more than the 3.7 s of swapping below can use up on a fast machine (one corridor episode alone was
    # over before the Python agent's two seconds on one), so the worker agent is swapped twice while the
    # server runs (Rust, then Python, then Rust to the end), with a second without a worker agent before each
    # new one (20-ms deadlines: about 50 missed steps each time).
    name = cluster("swap")
    server = world_server(name, "corridor", "20", "--episodes", "6")
    station = rust_agent(name, "station")
    worker = rust_agent(name, "worker")
    time.sleep(0.7)
    worker.send_signal(signal.SIGKILL)
    worker.wait()
    time.sleep(1.0)
    worker = python_agent(name, "worker", "--planner", "greedy")
    time.sleep(2.0)
    assert server.poll() is None, f"the server ran all its episodes before the swap: {server.communicate()}"
    assert worker.poll() is None, f"the Python worker agent is driving: {worker.communicate()}"
    worker.send_signal(signal.SIGTERM)
    code, _, err = finish(worker, 30)
    assert code == 130, err
    answered = int(err.split("after answering ")[1].split()[0])  # the agent's own count, printed on SIGTERM
    assert answered > 0, err
    time.sleep(1.0)
    worker = rust_agent(name, "worker")
    code, out, err = finish(server, 300)
    assert code == 0, err
    summary = json.loads(out)
    episodes = summary["episodes"]
    assert len(episodes) == 6, out
    assert all(e["coverage"] == 1.0 for e in episodes), f"every episode went on and finished: {episodes}"
    misses = [sum(e["misses"][k] for e in episodes) for k in range(len(episodes[0]["misses"]))]
    workers = misses[:-1]
    assert all(m >= 20 for m in workers), f"workers missed during the two swaps: {misses}"
    assert misses[-1] < workers[0], f"the station agent kept answering: {misses}"
    assert summary["world_steps"] > answered + workers[0], "the Rust agents drove before and after the Python one"
    for p in (worker, station):
        c, _, e = finish(p, 30)
        assert c == 0, e


def test_a_policy_agent_reads_the_observations_and_its_actions_drive(tmp_path):
    log = tmp_path / "policy.log"
    name = cluster("policy")
    server = world_server(name, "star", "1000", "--steps", "300")
    station = rust_agent(name, "station")
    worker = python_agent(name, "worker", "--policy", "policies:logged_cruise", env={"TENDER_POLICY_LOG": str(log)})
    code, out, err = finish(server)
    assert code == 0, err
    c, wout, e = finish(worker, 30)
    assert c == 0, e
    assert "answered 300 steps" in wout
    finish(station, 30)
    rows = np.array([[float(x) for x in line.split()] for line in log.read_text().splitlines()])
    assert rows.shape == (300, 2 * 8), "one call per step, two workers' zero-range vectors"
    zero = rows.reshape(300, 2, 8)
    assert np.all((zero[..., :2] >= 0) & (zero[..., :2] <= 1)), "positions over the area's bounding box"
    np.testing.assert_allclose(zero[..., 2] ** 2 + zero[..., 3] ** 2, 1.0, atol=1e-4)
    assert np.all(np.diff(zero[..., 6], axis=0) <= 1e-6), "charge only falls while driving"
    moved = np.abs(zero[-1, :, :2] - zero[0, :, :2]).sum(axis=1)
    assert np.all(moved > 0.02), f"cruise's actions moved both workers: {moved}"
    assert np.mean(zero[50:, :, 4]) > 0.3, "linear velocity follows the policy's forward command"


def test_an_agent_of_another_protocol_version_is_refused():
    name = cluster("version")
    server = world_server(name, "star", "20", "--steps", "200", "--startup-timeout", "3")
    other = agent_module.PROTOCOL_VERSION + 1
    worker = python_agent(name, "worker", "--planner", "greedy", "--protocol-version", str(other))
    code, _, err = finish(worker, 30)
    assert code == 1
    assert f"protocol version {agent_module.PROTOCOL_VERSION}, this agent version {other}" in err
    finish(server, 60)


def test_an_agent_exits_soon_after_the_world_server_is_killed():
    name = cluster("gone")
    server = world_server(name, "corridor", "20")
    worker = python_agent(name, "worker", "--planner", "greedy")
    time.sleep(2.0)
    assert worker.poll() is None
    server.send_signal(signal.SIGKILL)
    server.wait()
    killed = time.monotonic()
    code, _, err = finish(worker, 30)
    took = time.monotonic() - killed
    assert code == 1 and "the world-server is gone" in err, err
    assert took < 3.0, f"the agent noticed after {took:.1f} s"


@pytest.mark.parametrize(
    "args, message",
    [
        (["--policy", "no_such_module:act"], "cannot import no_such_module"),
        (["--policy", "tender.agent"], "expected module:function"),
        (["--policy", "tender.agent:no_such_function"], "has no function no_such_function"),
    ],
)
def test_bad_policy_names_exit_with_a_clear_error(args, message):
    code, _, err = finish(python_agent(cluster("bad"), "worker", *args), 30)
    assert code == 1 and message in err, err


def test_a_policy_of_the_wrong_shape_is_refused():
    name = cluster("shape")
    server = world_server(name, "star", "20", "--steps", "50", "--startup-timeout", "5")
    code, _, err = finish(python_agent(name, "worker", "--policy", "policies:wrong_shape"), 30)
    assert code == 1 and "expected finite actions of shape (1, 2, 2)" in err, err
    finish(server, 60)


def test_a_policy_agent_says_when_the_server_publishes_no_observations():
    name = cluster("no-obs")
    server = world_server(name, "star", "20", "--steps", "100", "--startup-timeout", "5", "--no-observations")
    code, _, err = finish(python_agent(name, "worker", "--policy", "tender.agent:cruise"), 30)
    assert code == 1 and "--no-observations" in err, err
    finish(server, 60)
