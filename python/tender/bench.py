"""``python -m tender.bench``: agent-steps per second through Python, beside the Rust figures of one run.

Rows, each measured for ``--seconds`` on the same scenario with uniform random actions in soft energy (as
``tender bench world``): the PettingZoo ``ParallelEnv`` (one world; with observations, the Dict of numpy
arrays per agent, and without, the Rust world stepped from Python), ``VectorEnv`` (``--worlds`` worlds stepped
in one call, with and without observations), and, when the ``tender`` binary is found, ``tender bench world``
itself run in the same invocation (one thread and all cores), so that each Python rate can be read as a ratio
of the Rust in-process rate. PettingZoo's MPE2 ``simple_spread`` is measured too when it is installed.
Cluster rows: a ``tender world-server`` (one world) with a Rust station agent and a worker agent in Rust or
in Python (``python -m tender.agent``), as world steps per second times agents.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import shutil
import subprocess
import sys
import time

import numpy as np

import tender


def _timed(seconds: float, step) -> tuple[int, float]:
    """Calls ``step()`` (which returns agent-steps done) until ``seconds`` pass; returns (agent-steps, s)."""
    done = 0
    start = time.perf_counter()
    while True:
        done += step()
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return done, elapsed


def parallel_env_rate(scenario: str, seconds: float, observations: bool) -> float:
    env = tender.parallel_env(scenario, seed=0, energy="soft")
    env.reset()
    rng = np.random.default_rng(7)
    table = rng.uniform(-1, 1, (64, len(env.possible_agents), 2)).astype(np.float32)
    agents = len(env.possible_agents)
    world = env.world
    counter = [0]

    def with_obs() -> int:
        if not env.agents:
            env.reset()
        a = table[counter[0] % 64]
        counter[0] += 1
        env.step({agent: a[i] for i, agent in enumerate(env.possible_agents)})
        return agents

    def without_obs() -> int:
        if world.terminated or world.truncated:
            world.reset(world.seed + 1)
        world.step(table[counter[0] % 64])
        counter[0] += 1
        return agents

    done, elapsed = _timed(seconds, with_obs if observations else without_obs)
    return done / elapsed


def vector_env_rate(scenario: str, seconds: float, worlds: int, observations: bool) -> float:
    vec = tender.VectorEnv(scenario, num_envs=worlds, energy="soft", observations=observations)
    vec.reset()
    rng = np.random.default_rng(7)
    table = rng.uniform(-1, 1, (16, worlds, vec.agents, 2)).astype(np.float32)
    counter = [0]

    def step() -> int:
        vec.step(table[counter[0] % 16])
        counter[0] += 1
        return worlds * vec.agents

    done, elapsed = _timed(seconds, step)
    return done / elapsed


def mpe2_rate(seconds: float) -> float | None:
    try:
        from mpe2 import simple_spread_v4
    except ImportError:
        return None
    env = simple_spread_v4.parallel_env(N=3, max_cycles=25)
    env.reset(seed=0)
    for agent in env.possible_agents:
        env.action_space(agent).seed(7)

    def step() -> int:
        if not env.agents:
            env.reset()
        n = len(env.agents)
        env.step({agent: env.action_space(agent).sample() for agent in env.agents})
        return n

    done, elapsed = _timed(seconds, step)
    return done / elapsed


def cluster_rate(binary: pathlib.Path, scenario: str, steps: int, worker: str, observations: bool) -> float:
    """Agent-steps/s of a `tender world-server` with a Rust station agent and a worker agent that is
    ``worker``: "rust" (`tender agent --planner greedy`), "python-planner" (`python -m tender.agent --planner
    greedy`) or "python-policy" (`--policy tender.agent:cruise`, reading the published observations)."""
    name = f"bench-py-{os.getpid()}-{worker}-{int(observations)}"
    server_args = [str(binary), "world-server", "--cluster", name, "--scenario", scenario, "--steps", str(steps),
                   "--action-timeout", "1000", "--json"]
    if not observations:
        server_args.append("--no-observations")
    server = subprocess.Popen(server_args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    station = subprocess.Popen([str(binary), "agent", "--cluster", name, "--role", "station", "--planner", "greedy",
                                "--idle-exit", "20"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    if worker == "rust":
        worker_args = [str(binary), "agent", "--cluster", name, "--role", "worker", "--planner", "greedy"]
    else:
        kind = ["--planner", "greedy"] if worker == "python-planner" else ["--policy", "tender.agent:cruise"]
        worker_args = [sys.executable, "-m", "tender.agent", "--cluster", name, "--role", "worker", *kind]
    agent = subprocess.Popen([*worker_args, "--idle-exit", "20"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    out, err = server.communicate(timeout=600)
    station.wait(timeout=60)
    agent.wait(timeout=60)
    if server.returncode != 0:
        raise RuntimeError(f"world-server failed: {err}")
    report = json.loads(out)
    agents = tender.parallel_env(scenario).world.agents
    return report["world_steps_per_second"] * agents


def find_tender_bin() -> pathlib.Path | None:
    if "TENDER_BIN" in os.environ:
        return pathlib.Path(os.environ["TENDER_BIN"])
    # Run from a checkout (the package installed from it): its release build.
    repo_bin = pathlib.Path.cwd() / "target" / "release" / "tender"
    if repo_bin.exists():
        return repo_bin
    found = shutil.which("tender")
    return pathlib.Path(found) if found else None


def rust_rates(binary: pathlib.Path, scenario: str, seconds: float, worlds: int) -> list[dict]:
    out = subprocess.run(
        [str(binary), "bench", "world", "--json", "--scenarios", scenario, "--worlds", str(worlds), "--seconds", str(seconds)],
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout)["tables"]["rates"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tender.bench", description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="star")
    parser.add_argument("--seconds", type=float, default=2.0, help="seconds per row")
    parser.add_argument("--worlds", type=int, default=256, help="worlds of the VectorEnv rows and of the Rust rows")
    parser.add_argument("--cluster-steps", type=int, default=3000, help="world steps of each cluster row")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    args = parser.parse_args(argv)
    if not (args.seconds > 0 and args.worlds > 0 and args.cluster_steps > 0):
        parser.error(f"--seconds {args.seconds}, --worlds {args.worlds} and --cluster-steps {args.cluster_steps} must be positive")

    rows: list[dict] = []

    def add(path: str, worlds: int, observations: str, threads: str, rate: float | None, note: str = "") -> None:
        rows.append(
            {"path": path, "worlds": worlds, "observations": observations, "threads": threads, "agent_steps_per_second": rate, "note": note}
        )

    binary = find_tender_bin()
    rust_full_all_cores = None
    if binary is not None:
        for r in rust_rates(binary, args.scenario, args.seconds, args.worlds):
            add("Rust WorldBatch (tender bench world)", args.worlds, r["observations"], str(r["threads"]), r["agent_steps_per_second"])
            if r["observations"] == "full" and r["threads"] > 1:
                rust_full_all_cores = r["agent_steps_per_second"]
    for observations in (False, True):
        add("ParallelEnv (one world)", 1, "full" if observations else "none", "1", parallel_env_rate(args.scenario, args.seconds, observations))
    for observations in (False, True):
        add(
            "VectorEnv",
            args.worlds,
            "full" if observations else "none",
            "all",
            vector_env_rate(args.scenario, args.seconds, args.worlds, observations),
        )
    if binary is not None:
        steps = str(args.cluster_steps)
        for worker, observations, label in (
            ("rust", False, "cluster: Rust worker agent (greedy on mirrors)"),
            ("python-planner", False, "cluster: Python worker agent (greedy on mirrors)"),
            ("rust", True, "cluster: Rust worker agent (greedy), observations published"),
            ("python-policy", True, "cluster: Python worker agent (policy on the observations)"),
        ):
            rate = cluster_rate(binary, args.scenario, args.cluster_steps, worker, observations)
            add(label, 1, "published" if observations else "none", "processes", rate, f"{steps} steps")
    mpe = mpe2_rate(args.seconds)
    add("MPE2 simple_spread_v4 (N=3)", 1, "vector", "1", mpe, "" if mpe is not None else "mpe2 not installed")

    for row in rows:
        rate = row["agent_steps_per_second"]
        row["ratio_to_rust_full_all_cores"] = (
            rate / rust_full_all_cores if rate is not None and rust_full_all_cores else None
        )
    if args.json:
        print(json.dumps({"scenario": args.scenario, "seconds": args.seconds, "rows": rows}, indent=2))
        return 0
    print(
        f"python -m tender.bench: {args.scenario}, {args.seconds:.1f} s per row, random actions, soft energy; "
        f"ratio = agent-steps/s over the Rust batch's with full observations on all cores, same run"
    )
    print()
    print("| path | worlds | observations | threads | agent-steps/s | ratio |")
    print("|---|---:|---|---:|---:|---:|")
    for row in rows:
        rate = row["agent_steps_per_second"]
        ratio = row["ratio_to_rust_full_all_cores"]
        print(
            f"| {row['path']} | {row['worlds']} | {row['observations']} | {row['threads']} | "
            f"{'-' if rate is None else f'{rate:,.0f}'} | {'-' if ratio is None else f'{ratio:.2f}'} |"
            + (f" {row['note']}" if row["note"] else "")
        )
    if binary is None:
        print("\n(no `tender` binary found: set TENDER_BIN or build it with `cargo build --release` for the Rust rows)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
