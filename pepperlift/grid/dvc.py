"""DVC as the grid uses it: the pipeline's stages and their status, the remote, and the environment a stage's
command runs with (the driver's thread-pool sizes, not Ray's)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path


#: The remote's name inside workspaces (and in the driver's ``.dvc/config.local`` for the default one).
GRID_REMOTE = "grid"


#: Where the default remote lives when none is named: a local folder (DVC ignores ``.dvc/tmp``).
LOCAL_REMOTE = Path(".dvc") / "tmp" / "grid-remote"


class GridError(RuntimeError):
    """Bad input (cluster address, remote, dvc file) or a result DVC does not confirm."""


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
