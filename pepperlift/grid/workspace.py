"""One stale stage in a fresh workspace (:func:`run_stage`, the Ray task) and its result integrated into the
driver's repository (:func:`integrate`): the repository shipped as a snapshot, the command guarded so that a
killed worker leaves no process behind, workspaces named by driver and host so that a later run can sweep them."""

from __future__ import annotations

import io
import os
import re
import shutil
import socket
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import yaml

from pepperlift.core.io import atomic_write_bytes, staged_folder
from pepperlift.grid.dvc import _dvc_bin, dvc, dvc_env, GridError, Remote, Stage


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


class StageFailed(RuntimeError):
    """A stage's command exited non-zero in its workspace; nothing of it was pushed."""

    def __init__(self, stage: str, returncode: int, output: str) -> None:
        super().__init__(f"{stage}: `dvc repro` exited {returncode}\n{output}")
        self.stage, self.returncode, self.output = stage, returncode, output

    def __reduce__(self):
        return type(self), (self.stage, self.returncode, self.output)


class StageKilled(StageFailed):
    """The stage's command was killed by a signal (e.g. the OOM killer): Ray retries the task."""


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
    (``pepperlift.core.io``); an output the stage left empty is removed."""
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
