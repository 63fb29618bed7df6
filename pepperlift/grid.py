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

import argparse
import io
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import yaml

from pepperlift.io import atomic_write_bytes, staged_folder, write_json

#: The remote's name inside workspaces (and in the driver's ``.dvc/config.local`` for the default one).
GRID_REMOTE = "grid"
#: Where the default remote lives when none is named: a local folder (DVC ignores ``.dvc/tmp``).
LOCAL_REMOTE = Path(".dvc") / "tmp" / "grid-remote"
#: Runs a command in its own process group and kills that group when its parent (the shim below) dies.
_GUARD = """
import os, signal, subprocess, sys
child = None
def stop(signum, frame):
    if child is not None:
        os.killpg(child.pid, signal.SIGKILL)
    os._exit(128 + signum)
signal.signal(signal.SIGTERM, stop)
signal.signal(signal.SIGHUP, stop)
child = subprocess.Popen(sys.argv[1:], start_new_session=True)
if os.getppid() == 1:
    stop(signal.SIGTERM, None)
code = child.wait()
sys.exit(128 - code if code < 0 else code)
"""
#: The Ray worker's direct child: runs the guard with SIGTERM as its parent-death signal. A worker that
#: exits SIGKILLs its direct children (Ray's kill_child_processes_on_worker_exit), which the guard, a
#: process that must act when it is told, would not survive; the shim has nothing to do when it dies,
#: and a worker killed outright takes it down through its own parent-death signal.
_SHIM = """
import ctypes, signal, subprocess, sys
arm = lambda: ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
code = subprocess.call(sys.argv[1:], preexec_fn=arm)
sys.exit(128 - code if code < 0 else code)
"""


#: How long joining a named cluster may take before the address is reported as unreachable (s).
CONNECT_TIMEOUT_S = 15
_PROBE = "import sys, ray; ray.init(address=sys.argv[1], include_dashboard=False, log_to_driver=False); ray.shutdown()"


class GridError(RuntimeError):
    """Bad input (cluster address, remote, dvc file) or a result DVC does not confirm."""


class StageFailed(RuntimeError):
    """A stage's command exited non-zero in its workspace; nothing of it was pushed."""

    def __init__(self, stage: str, returncode: int, output: str) -> None:
        super().__init__(f"{stage}: `dvc repro` exited {returncode}\n{output}")
        self.stage, self.returncode, self.output = stage, returncode, output

    def __reduce__(self):
        return type(self), (self.stage, self.returncode, self.output)


class StageKilled(StageFailed):
    """The stage's command was killed by a signal (e.g. the OOM killer): Ray retries the task."""


class GridInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped the grid: ``outcome`` holds the stages recorded so far and, as ``interrupted``, those it
    cut short (running, or being recorded); `grid run` again runs whatever DVC still finds stale."""

    def __init__(self, outcome: Outcome) -> None:
        super().__init__("grid run stopped")
        self.outcome = outcome


@dataclass(frozen=True)
class Stage:
    """One stage as the grid schedules it."""

    name: str                       # DVC's address: ``name`` or ``path/dvc.yaml:name``
    dvcfile: str                    # its dvc.yaml, relative to the root
    key: str                        # its name inside that file (the lock file's key)
    upstream: tuple[str, ...]       # stages whose outputs it depends on
    cached_outs: tuple[str, ...]    # outputs in DVC's cache (they travel through the remote)
    small_outs: tuple[str, ...]     # ``cache: false`` outputs (they travel with the task's result)

    @property
    def lockfile(self) -> str:
        return str(Path(self.dvcfile).with_suffix(".lock"))


@dataclass(frozen=True)
class Remote:
    name: str
    url: str | None = None          # set: the default local remote (the driver's .dvc/config.local, which
                                    # the snapshot carries to the workspaces); unset: in the tracked config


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


#: Thread-pool sizes that change floating-point results (BLAS, OpenMP): a task runs its stage with the
#: driver's values, not Ray's (Ray sets OMP_NUM_THREADS to a task's CPUs), so it computes what `dvc repro` does.
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "TF_NUM_INTRAOP_THREADS",
               "TF_NUM_INTEROP_THREADS")


def dvc_env(threads: dict[str, str | None] | None = None) -> dict[str, str]:
    """The environment of every DVC call: this interpreter's bin first (stage commands call ``python``),
    no analytics (DVC sends them from a detached process that opens the repository in its working folder,
    so it could still be writing there while the workspace is deleted), ``threads`` (name -> value,
    None = unset) as the driver had them."""
    bin_dir = str(Path(sys.executable).parent)
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}", "DVC_NO_ANALYTICS": "1"}
    for name, value in (threads or {}).items():
        if value is None:
            env.pop(name, None)
        else:
            env[name] = value
    return env


def _dvc_bin() -> str:
    return str(Path(sys.executable).parent / "dvc")


def dvc(root: Path, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    """``dvc args`` in ``root``; GridError with DVC's output when it fails and ``check``."""
    result = subprocess.run([_dvc_bin(), *args], cwd=root, env=dvc_env(), stdin=subprocess.DEVNULL,
                            capture_output=True, text=True)
    if check and result.returncode != 0:
        raise GridError(f"`dvc {' '.join(args)}` in {root} exited {result.returncode}:\n"
                        f"{(result.stdout + result.stderr)[-3000:]}")
    return result


def pipeline(root: Path, dvcfile: str = "dvc.yaml") -> dict[str, Stage]:
    """The stages of ``dvcfile`` and everything upstream of them, upstream first (DVC's own graph)."""
    import networkx as nx
    from dvc.repo import Repo

    root = Path(root).resolve()
    if not (root / dvcfile).is_file():
        raise GridError(f"--dvcfile: no {dvcfile} in {root}")
    with Repo(str(root)) as repo:
        graph = repo.index.graph  # edges point from a stage to the stages it depends on
        target = (root / dvcfile).resolve()
        mine = [s for s in graph.nodes if Path(s.dvcfile.path).resolve() == target]
        wanted = set(mine).union(*(nx.descendants(graph, s) for s in mine))
        order = [s for s in reversed(list(nx.topological_sort(graph))) if s in wanted]

        def rel(out) -> str:
            return os.path.relpath(out.fs_path, root)

        def address(stage) -> str:  # as DVC names it from the root: ``name`` or ``sub/dvc.yaml:name``
            file = os.path.relpath(stage.dvcfile.path, root)
            return stage.name if file == "dvc.yaml" else f"{file}:{stage.name}"

        return {address(s): Stage(address(s), os.path.relpath(s.dvcfile.path, root), s.name,
                                  tuple(sorted(address(t) for t in graph.successors(s))),
                                  tuple(rel(o) for o in s.outs if o.use_cache),
                                  tuple(rel(o) for o in s.outs if not o.use_cache)) for s in order}


def status(root: Path, *args: str) -> dict:
    """``dvc status --json args``, parsed: each stale stage -> its changes ({} when nothing is stale; DVC
    may print warnings before the JSON)."""
    output = dvc(root, "status", "--json", *args).stdout
    start = output.find("{")
    return json.loads(output[start:]) if start >= 0 else {}


def changed(root: Path, targets: list[str]) -> set[str]:
    """The stages among ``targets`` (stage names or dvc files) and upstream of them that ``dvc status``
    reports as changed."""
    return set(status(root, "--with-deps", *targets))


def resolve_remote(root: Path, name: str | None) -> Remote:
    """The remote named ``name`` (GridError if the repository has none of that name), or the default: the
    local folder ``.dvc/tmp/grid-remote`` under the name ``grid`` (see :func:`ensure_remote`)."""
    names = dvc(root, "remote", "list").stdout.split()[::2]
    if name is None:
        return Remote(GRID_REMOTE, str(Path(root).resolve() / LOCAL_REMOTE))
    if name not in names:
        raise GridError(f"--remote: no DVC remote named {name!r} in {root} (configured: {names or 'none'}); "
                        f"add it with `dvc remote add {name} URL`")
    return Remote(name)


def ensure_remote(root: Path, remote: Remote) -> None:
    """The default local remote: its folder made and its name in ``.dvc/config.local`` (not committed)."""
    if remote.url is not None:
        Path(remote.url).mkdir(parents=True, exist_ok=True)
        dvc(root, "remote", "add", "--local", "--force", remote.name, remote.url)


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


def worktree_files(root: Path) -> list[str]:
    """The repository's files as a clone plus its uncommitted work has them: git-tracked and unignored."""
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=root,
                            capture_output=True, check=True).stdout.decode().split("\0")
    return [name for name in listed if name and (Path(root) / name).is_file()]


def snapshot(root: Path) -> bytes:
    """The repository's files as DVC needs them in a workspace (:func:`worktree_files`, with the current
    lock files and small outputs, and ``.dvc/config.local``); a gzipped tar."""
    names = worktree_files(root)
    if (root / ".dvc" / "config.local").is_file():
        names.append(".dvc/config.local")
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz", compresslevel=1) as tar:
        for name in names:
            tar.add(root / name, arcname=name, recursive=False)
    return buffer.getvalue()


def _die_with_parent() -> None:
    """``preexec_fn``: SIGTERM to this child when the process that started it dies (Linux)."""
    import ctypes
    import signal

    ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _guarded(command: list[str], cwd: Path, threads: dict | None = None) -> subprocess.CompletedProcess:
    """``command`` in its own process group, killed with it if this worker dies or exits mid-run."""
    return subprocess.run([sys.executable, "-c", _SHIM, sys.executable, "-c", _GUARD, *command], cwd=cwd,
                          env=dvc_env(threads),
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, preexec_fn=_die_with_parent)


def _read_outs(root: Path, outs: tuple[str, ...]) -> dict[str, bytes]:
    """path -> bytes of every file of ``outs`` (files or folders) under ``root``."""
    files = {}
    for out in outs:
        path = root / out
        for item in sorted(path.rglob("*")) if path.is_dir() else [path]:
            if item.is_file():
                files[str(item.relative_to(root))] = item.read_bytes()
    return files


def _host() -> str:
    """This host's name as a workspace's name carries it (letters, digits and ``_``)."""
    return re.sub(r"[^A-Za-z0-9]", "_", socket.gethostname())


def workspace_prefix(stage: str, pid: int | None = None) -> str:
    """The start of a workspace's name: the stage, then the process id and host of the task that owns it
    (``tempfile.mkdtemp`` adds a random tail of letters, digits and ``_``; :data:`WORKSPACE_NAME` parses it)."""
    return re.sub(r"[^\w.-]", "_", stage) + f"-p{os.getpid() if pid is None else pid}-h{_host()}-"


WORKSPACE_NAME = re.compile(r"-p(\d+)-h([A-Za-z0-9_]+)-[a-z0-9_]+$")


def sweep(base: Path) -> list[Path]:
    """Delete the workspaces in ``base`` whose task process on this host is gone (a worker killed mid-stage
    cannot delete its own; each workspace's name carries its process id and host, so a folder that several
    hosts share loses only this host's leftovers); the deleted folders."""
    removed = []
    for folder in base.iterdir():
        match = WORKSPACE_NAME.search(folder.name)
        if match is None or match.group(2) != _host() or not folder.is_dir():
            continue
        try:
            os.kill(int(match.group(1)), 0)
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
            removed.append(folder)
        except PermissionError:  # alive, another user's
            pass
    return removed


def run_stage(archive: bytes, stage: Stage, remote: Remote, workspaces: str | None = None,
              threads: dict | None = None) -> dict:
    """Run one stage in a fresh workspace (the body of the Ray task); its lock entry and small outputs."""
    started = time.perf_counter()
    base = Path(workspaces or os.environ.get("PEPPERLIFT_GRID_WORKSPACES") or tempfile.gettempdir()) / "pepperlift-grid"
    base.mkdir(parents=True, exist_ok=True)
    sweep(base)
    workspace = Path(tempfile.mkdtemp(prefix=workspace_prefix(stage.name), dir=base))
    seconds = {}
    try:
        with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
            tar.extractall(workspace, filter="data")
        for command in (["git", "init", "-q"], ["git", "add", "-A"],  # a commit: stages may read the revision
                        ["git", "-c", "user.name=grid", "-c", "user.email=grid@localhost", "commit", "-q",
                         "--no-verify", "-m", f"grid workspace for {stage.name}"]):
            subprocess.run(command, cwd=workspace, check=True, capture_output=True)
        seconds["workspace"] = time.perf_counter() - started
        mark = time.perf_counter()
        if stage.upstream:
            dvc(workspace, "pull", "--remote", remote.name, *stage.upstream)
        seconds["pull"] = time.perf_counter() - mark
        mark = time.perf_counter()
        gpus = _gpu_ids()
        visible = {} if gpus is None else {"CUDA_VISIBLE_DEVICES": ",".join(gpus)}
        result = _guarded([_dvc_bin(), "repro", "--single-item", stage.name], workspace, {**(threads or {}), **visible})
        seconds["repro"] = time.perf_counter() - mark
        output = (result.stdout + result.stderr)[-4000:]
        if result.returncode != 0:
            killed = result.returncode > 128 or re.search(r"exited with -\d+", output)
            raise (StageKilled if killed else StageFailed)(stage.name, result.returncode, output)
        mark = time.perf_counter()
        if stage.cached_outs:
            dvc(workspace, "push", "--remote", remote.name, stage.name)
        seconds["push"] = time.perf_counter() - mark
        entry = yaml.safe_load((workspace / stage.lockfile).read_text())["stages"][stage.key]
        files = _read_outs(workspace, stage.small_outs)
        seconds["task"] = time.perf_counter() - started
        return {"stage": stage.name, "lock": entry, "files": files, "seconds": seconds, "node": _node_id(),
                "pid": os.getpid(), "host": socket.gethostname(), "workspace": str(workspace), "gpus": gpus}
    finally:
        shutil.rmtree(workspace, ignore_errors=True)


def _gpu_ids() -> list[str] | None:
    """The GPUs Ray gave this task (``[]``: none, and the stage's command sees none: Ray itself leaves
    ``CUDA_VISIBLE_DEVICES`` alone for a task that asked for no GPU); None outside Ray."""
    try:
        import ray

        if not ray.is_initialized():
            return None
        return [str(i) for i in ray.get_gpu_ids()]
    except Exception:  # outside a Ray task
        return None


def _node_id() -> str | None:
    try:
        import ray

        return ray.get_runtime_context().get_node_id()
    except Exception:  # outside Ray (tests call run_stage directly)
        return None


def _replace_outs(root: Path, outs: tuple[str, ...], files: dict[str, bytes]) -> None:
    """Put a stage's small outputs in place: a file written atomically, a folder staged beside it and renamed
    (``pepperlift.io``); an output the stage left empty is removed."""
    for out in outs:
        final = root / out
        prefix = out.rstrip("/") + "/"
        inside = {name[len(prefix):]: data for name, data in files.items() if name.startswith(prefix)}
        if final.is_dir() and (out in files or not inside):
            shutil.rmtree(final)
        if out in files:
            atomic_write_bytes(final, files[out])
        elif inside:
            with staged_folder(final) as staging:
                for name, data in inside.items():
                    (staging / name).parent.mkdir(parents=True, exist_ok=True)
                    (staging / name).write_bytes(data)
        else:
            final.unlink(missing_ok=True)


def _outs_hashes(entry: dict) -> dict[str, str]:
    return {o["path"]: o.get("md5") for o in entry.get("outs", [])}


def integrate(root: Path, stage: Stage, result: dict, remote: Remote) -> None:
    """Record a finished stage in the driver's repository; DVC writes its lock entry (``dvc commit``)."""
    _replace_outs(root, stage.small_outs, result["files"])
    lock_path = root / stage.lockfile
    before = lock_path.read_bytes() if lock_path.exists() else None
    lock = (yaml.safe_load(before) if before else None) or {"schema": "2.0", "stages": {}}
    lock.setdefault("stages", {})[stage.key] = result["lock"]
    atomic_write_bytes(lock_path, yaml.safe_dump(lock, sort_keys=False).encode())
    try:
        if stage.cached_outs:
            dvc(root, "pull", "--remote", remote.name, stage.name)
        dvc(root, "commit", "--force", stage.name)
    except BaseException:  # the stage stays unrecorded (and so stale): the lock as it was
        if before is None:
            lock_path.unlink(missing_ok=True)
        else:
            lock_path.write_bytes(before)
        raise
    recorded = yaml.safe_load(lock_path.read_text())["stages"][stage.key]
    if _outs_hashes(recorded) != _outs_hashes(result["lock"]):
        raise GridError(f"{stage.name}: the outputs DVC recorded here {_outs_hashes(recorded)} differ from the "
                        f"workspace's {_outs_hashes(result['lock'])}")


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


def policy_resources(params, cluster: list[dict]) -> Callable[[Stage], dict]:
    """Ray options per stage of this project from its params (a ``Params``): a policy cell takes
    ``max(policy.n_envs, policy.torch_threads)`` CPUs, capture and mining their workers, others one; never
    more than the largest node of ``cluster`` (a list of node resources) offers, else it could never start.
    GPUs follow ``policy.device``: ``cpu`` asks for none; ``auto`` gives one to each pixel cell when a node of
    ``cluster`` has one (the other cells train on the CPU); ``cuda`` gives one to every training cell, and a
    cluster without GPUs is a GridError. A stage that asked for no GPU sees none (:func:`run_stage`)."""
    largest = max((node.get("CPU", 1.0) for node in cluster), default=1.0)
    has_gpu = max((node.get("GPU", 0.0) for node in cluster), default=0.0) >= 1.0
    policy = params.policy
    if policy.device == "cuda" and not has_gpu:
        raise GridError("policy.device is cuda but no node of the Ray cluster has a GPU; set policy.device to "
                        "auto (GPUs where there are some) or cpu, or join a cluster with GPU nodes")

    def pixels(stage: Stage) -> bool:
        if stage.key.startswith("ablation_cell"):
            return params.ablation.representation.startswith("pixels_")
        return "-pixels_" in stage.key  # train_policy@<algo>-<representation>-<seed>

    def options(stage: Stage) -> dict:
        cpus, gpus = 1.0, 0.0
        if stage.key.startswith(("train_policy", "ablation_cell")):
            cpus = float(max(policy.n_envs, policy.torch_threads))
            gpus = float(policy.device == "cuda" or (policy.device == "auto" and has_gpu and pixels(stage)))
        elif stage.key.startswith("capture"):
            cpus = float(params.capture.workers)
        elif stage.key.startswith("mine_examples"):
            cpus = float(params.mining.workers)
        return {"num_cpus": min(cpus, largest), **({"num_gpus": gpus} if gpus else {})}

    return options


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pepperlift.grid", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    go = sub.add_parser("run", help="reproduce the pipeline with its stale stages as Ray tasks")
    go.add_argument("--address", default=None, help="auto, HOST:PORT or ray://HOST:PORT (default: a local cluster)")
    go.add_argument("--remote", default=None, help="a DVC remote of this repository (default: a local folder)")
    go.add_argument("--dvcfile", default="dvc.yaml", help="the pipeline file (default dvc.yaml)")
    go.add_argument("--workspaces", default=None, help="where workspaces go on each node (default: "
                                                       "$PEPPERLIFT_GRID_WORKSPACES there, else its temp dir)")
    go.add_argument("--record", type=Path, default=None, help="write per-stage timings and nodes to this JSON file")
    args = parser.parse_args(argv)
    root = Path.cwd()
    try:
        from pepperlift.config import ConfigError, parse_params

        try:
            params = parse_params(yaml.safe_load((root / "params.yaml").read_text()))
        except (ConfigError, OSError, yaml.YAMLError):
            params = None
            print("grid: no pepperlift params.yaml here: one CPU per stage", file=sys.stderr)
        import ray

        shape: dict = {}

        def resources(stage: Stage) -> dict:  # the cluster's shape is known once Ray is up
            if params is None:
                return {"num_cpus": 1}
            if "options" not in shape:
                shape["options"] = policy_resources(params, [n["Resources"] for n in ray.nodes() if n["Alive"]])
            return shape["options"](stage)

        try:
            outcome = run(root, args.address, args.remote, args.dvcfile, resources, args.workspaces)
        except GridInterrupted as stop:
            outcome = stop.outcome
    except GridError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    interrupted = "interrupted" in outcome.state.values()
    if interrupted:
        print("grid: stopped by Ctrl-C; what ran is recorded, `grid run` again runs the rest", file=sys.stderr)
    counts = {state: sum(s == state for s in outcome.state.values()) for state in sorted(set(outcome.state.values()))}
    print("grid: " + ", ".join(f"{n} {state}" for state, n in counts.items()))
    for name, error in outcome.errors.items():
        tail = "\n".join("    " + line for line in error.strip().splitlines()[-20:])
        print(f"grid: failed: {name}:\n{tail}", file=sys.stderr)
    if args.record is not None:
        write_json(args.record, asdict(outcome))
    return 130 if interrupted else 0 if outcome.ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
