"""The pipeline on a Ray cluster: DVC decides what is stale, Ray runs it, DVC records it.

    python -m pepperlift.grid run [--address auto|HOST:PORT|ray://HOST:PORT] [--remote NAME] [--dvcfile dvc.yaml]

How one stale stage runs (:func:`run_stage`, a Ray task, retried by Ray if its worker dies):

1. a fresh workspace on the node the task lands on: the repository's files as the driver sees them
   (git-tracked and unignored files with the current ``dvc.lock``), shipped through Ray's object store;
2. ``dvc pull`` of its upstream stages' outputs from the DVC remote, then ``dvc repro --single-item``;
3. only when that exited 0: ``dvc push`` of its cached outputs; the stage's lock entry and its small
   ``cache: false`` outputs (metrics, reports) are the task's result. The workspace is deleted.

The driver writes those small outputs, puts the entry into the lock file, ``dvc pull``s the cached
outputs and lets ``dvc commit`` write the stage's entry itself; afterwards ``dvc status`` is clean and
``dvc repro`` runs nothing. Which stages run is DVC's answer (``dvc status``), asked again for a stage
whose upstream ran, as ``dvc repro`` does (identical upstream outputs leave a stage up to date). Ready
stages are submitted while the cluster has CPUs for them, deepest in the graph first, so a cell's evaluation
starts on the next free CPU rather than behind every training (:func:`next_to_submit`).
Nothing but the DVC remote is shared between the driver and the nodes.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from dataclasses import field
from pathlib import Path

from pepperlift.grid.dvc import THREAD_VARS, changed, dvc, ensure_remote, GridError, pipeline, resolve_remote, Stage
from pepperlift.grid.workspace import integrate, run_stage, snapshot, StageKilled


#: How long joining a named cluster may take before the address is reported as unreachable (s).
CONNECT_TIMEOUT_S = 15


_PROBE = "import sys, ray; ray.init(address=sys.argv[1], include_dashboard=False, log_to_driver=False); ray.shutdown()"


@dataclass
class Outcome:
    """What happened to each stage: ``ran``, ``up to date``, ``failed``, ``blocked`` (an upstream failed) or
    ``interrupted`` (submitted, not yet recorded when Ctrl-C stopped the grid)."""

    state: dict[str, str] = field(default_factory=dict)
    errors: dict[str, str] = field(default_factory=dict)
    runs: dict[str, dict] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not any(s in ("failed", "blocked", "interrupted") for s in self.state.values())


class GridInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped the grid: ``outcome`` holds the stages recorded so far and, as ``interrupted``, those it
    cut short (running, or being recorded); `grid run` again runs whatever DVC still finds stale."""

    def __init__(self, outcome: Outcome) -> None:
        super().__init__("grid run stopped")
        self.outcome = outcome


def check_address(address: str | None, timeout: float = 10.0) -> None:
    """GridError within ``timeout`` s if a ``HOST:PORT`` or ``ray://HOST:PORT`` address does not answer."""
    if address in (None, "auto", "local"):
        return
    target = address.removeprefix("ray://")
    host, _, port = target.rpartition(":")
    if not host or not port.isdigit():
        raise GridError(f"--address: expected auto, HOST:PORT or ray://HOST:PORT, got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as error:
        raise GridError(f"--address: cannot reach the Ray cluster at {address} ({error})") from None


def depths(stages: dict[str, Stage]) -> dict[str, int]:
    """Each stage's depth in the graph: 0 without upstream stages, else one more than its deepest upstream
    (``stages`` upstream first, as :func:`pipeline` lists them)."""
    depth: dict[str, int] = {}
    for name, stage in stages.items():
        depth[name] = 1 + max((depth[up] for up in stage.upstream), default=-1)
    return depth


def next_to_submit(ready: dict[str, dict], depth: dict[str, int], in_flight: float, capacity: float) -> list[str]:
    """Which of the ``ready`` stages (name -> Ray options) to submit now: deepest first (a cell's evaluation
    before a training that has not started; ties by name), while the CPUs asked for by the tasks in
    flight stay under the cluster's ``capacity``. Ray starts queued tasks in the order they came, so a stage
    submitted early would wait behind every one before it; held back here, the next free CPU goes to the
    deepest stage ready then. The last one submitted may go over ``capacity`` (it starts next, and an
    autoscaler sees the demand); with nothing in flight one is submitted whatever ``capacity`` says."""
    chosen = []
    for name in sorted(ready, key=lambda n: (-depth[n], n)):
        if in_flight > 0 and in_flight >= capacity:
            break
        chosen.append(name)
        in_flight += ready[name].get("num_cpus", 1)
    return chosen


@dataclass(frozen=True)
class _Running:
    name: str
    options: dict


def run(root: Path, address: str | None = None, remote: str | None = None, dvcfile: str = "dvc.yaml",
        resources: Callable[[Stage], dict] | None = None, workspaces: str | None = None, max_retries: int = 2,
        log: Callable[[str], None] = print) -> Outcome:
    """Reproduce ``dvcfile`` (and what it depends on) with every stale stage as a Ray task.

    ``address``: None starts a local Ray cluster; ``auto`` or ``HOST:PORT`` / ``ray://HOST:PORT`` joins one.
    ``remote``: a DVC remote of the repository (None: a local folder). ``resources(stage)``: Ray options
    such as ``{"num_cpus": 2, "num_gpus": 1}`` (default one CPU). Every bad argument is refused before
    anything runs.
    """
    import ray

    root = Path(root).resolve()
    stages = pipeline(root, dvcfile)
    chosen = resolve_remote(root, remote)
    check_address(address)
    stale = changed(root, [dvcfile])
    outcome = Outcome()
    # A named cluster is joined even when nothing is stale (a wrong address is an error either way).
    started_here = _connect(address) if stale or address not in (None, "local") else False
    if not stale:
        log("grid: everything is up to date")
        outcome.state = {name: "up to date" for name in stages}
        if started_here:
            ray.shutdown()
        return outcome
    task = ray.remote(run_stage)
    depth = depths(stages)
    running: dict = {}
    ready: dict[str, dict] = {}     # stages to run, not submitted yet -> their Ray options
    pushed: set[str] = set()
    archive = None
    started: set[str] = set()       # every stage submitted; those without a state yet are in flight
    try:
        ensure_remote(root, chosen)
        while True:
            for stage in stages.values():
                if stage.name in outcome.state or stage.name in started or stage.name in ready:
                    continue
                decision = _decide(root, stage, outcome.state, stale)
                if decision is None:
                    continue  # an upstream stage is still running
                if decision != "run":
                    outcome.state[stage.name] = decision
                    if decision == "blocked":
                        log(f"grid: {stage.name} blocked (an upstream stage failed)")
                    continue
                ready[stage.name] = resources(stage) if resources else {"num_cpus": 1}
            in_flight = sum(entry.options.get("num_cpus", 1) for entry in running.values())
            for name in next_to_submit(ready, depth, in_flight, ray.cluster_resources().get("CPU", 0.0)):
                stage, options = stages[name], ready.pop(name)
                for up in stage.upstream:  # outputs made before this run: into the remote once
                    if outcome.state[up] == "up to date" and stages[up].cached_outs and up not in pushed:
                        dvc(root, "push", "--remote", chosen.name, up)
                        pushed.add(up)
                archive = archive or ray.put(snapshot(root))
                ref = task.options(max_retries=max_retries, retry_exceptions=[StageKilled], **options).remote(
                    archive, stage, chosen, workspaces, {var: os.environ.get(var) for var in THREAD_VARS})
                running[ref] = _Running(name, options)
                started.add(name)
                log(f"grid: {name} submitted")
            if not running:
                break
            done, _ = ray.wait(list(running), num_returns=1)
            for ref in done:
                name = running.pop(ref).name
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayError as error:  # the command failed, or retries ran out
                    cause = getattr(error, "cause", None) or error
                    outcome.state[name], outcome.errors[name] = "failed", str(cause)
                    log(f"grid: {name} FAILED: {str(cause)[-2000:]}")
                    continue
                mark = time.perf_counter()
                try:
                    integrate(root, stages[name], result, chosen)
                except GridError as error:
                    outcome.state[name], outcome.errors[name] = "failed", str(error)
                    log(f"grid: {name} FAILED to record: {error}")
                    continue
                archive = None  # the lock changed: the next workspaces get the new one
                result["seconds"]["integrate"] = time.perf_counter() - mark
                outcome.state[name] = "ran"
                outcome.runs[name] = {k: v for k, v in result.items() if k not in ("files", "lock")}
                log(f"grid: {name} ran on node {str(result['node'])[:8]} in {result['seconds']['repro']:.1f} s "
                    f"(task {result['seconds']['task']:.1f} s)")
    except KeyboardInterrupt:
        for name in started - outcome.state.keys():  # running, or finished but not yet recorded
            outcome.state[name] = "interrupted"
        raise GridInterrupted(outcome) from None
    finally:
        if started_here:
            ray.shutdown()
    return outcome


def _decide(root: Path, stage: Stage, state: dict[str, str], stale: set[str]) -> str | None:
    """``run``, ``up to date`` or ``blocked`` once every upstream stage is settled (None before): a stage
    runs if it was stale at the start, or if an upstream stage ran and changed what it reads."""
    if any(up not in state for up in stage.upstream):
        return None
    if any(state[up] in ("failed", "blocked") for up in stage.upstream):
        return "blocked"
    if stage.name in stale:
        return "run"
    upstream_ran = any(state[up] == "ran" for up in stage.upstream)
    return "run" if upstream_ran and stage.name in changed(root, [stage.name]) else "up to date"


def _connect(address: str | None) -> bool:
    """Join (or, for None, start) the Ray cluster; True if this call initialised Ray."""
    import ray

    if ray.is_initialized():
        return False
    if address not in (None, "local"):  # Ray's own connect retries for longer than a user should wait
        try:
            probe = subprocess.run([sys.executable, "-c", _PROBE, address], capture_output=True, text=True,
                                   timeout=CONNECT_TIMEOUT_S, stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            raise GridError(f"--address: no Ray cluster answered at {address} within {CONNECT_TIMEOUT_S} s") from None
        if probe.returncode != 0:
            last = (probe.stderr.strip().splitlines() or ["no output"])[-1]
            raise GridError(f"--address: cannot reach the Ray cluster at {address} ({last})")
    try:
        ray.init(address=None if address in (None, "local") else address, include_dashboard=False,
                 log_to_driver=False, configure_logging=False)
    except (ConnectionError, TimeoutError, RuntimeError, ValueError) as error:
        raise GridError(f"--address: cannot reach the Ray cluster at {address} ({error})") from None
    return True
