"""Shared stage plumbing: the numerical libraries' kernels pinned, params.yaml read once and validated, errors
reported without a traceback. Every stage imports this module first."""

from __future__ import annotations

import argparse
import shutil
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any


from pepperlift.core import numerics

numerics.pin()  # before any stage loads TensorFlow, torch or MKL (they read these variables once)

from pepperlift.core.artifacts import ArtifactError  # noqa: E402
from pepperlift.config.base import ConfigError  # noqa: E402
from pepperlift.config.params import Params, read_params  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def load_params(then: Callable[[Params], Params] | None = None, path: Path = ROOT / "params.yaml") -> Params:
    """Parse and validate params.yaml, then ``then(params)`` (e.g. merging a lever setting);
    exit 2 with the offending keys named on failure."""
    try:
        return read_params(path, then)
    except ConfigError as error:
        fail(error)


def fail(error: BaseException | str) -> None:
    """Exit 2 with a one-line error (bad params, a refused artifact): no traceback."""
    print(f"error: {error}", file=sys.stderr)
    raise SystemExit(2) from None


def load_cell(description: str | None, then: Callable[[Params], Params], cell: Callable) -> tuple[Params, Any]:
    """params.yaml (``then`` applied) and the policy-grid cell named by ``--algo --representation --seed``,
    as ``cell(params, algo, representation, seed)`` makes it; exit 2 naming what is wrong."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--algo", required=True)
    parser.add_argument("--representation", required=True)
    parser.add_argument("--seed", type=int, required=True)
    args = parser.parse_args()
    params = load_params(then=then)
    try:
        return params, cell(params, args.algo, args.representation, args.seed)
    except ConfigError as error:
        fail(error)


_held: list[int] | None = None  # while worker processes start (worker_pool): the SIGTERMs that came meanwhile
_received: list[int] = []  # every SIGTERM the handler took, whether or not its SystemExit reached the stage
_pending: list[int] = []  # a SIGTERM that came during an import, until the import is over


#: How often a SIGTERM that came during an import asks again whether the import is over (s).
IMPORT_RECHECK_SECONDS = 0.05


def importing(frame) -> bool:
    """Whether ``frame`` runs inside an ``import`` (an importlib frame below it on the stack)."""
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib."):
            return True
        frame = frame.f_back
    return False


def exit_cleanly_on_sigterm() -> None:
    """Turn SIGTERM into SystemExit so stages clean up their temporary outputs (as on Ctrl-C).

    A SIGTERM that comes while a module is being imported waits until the import is over (checked every
    :data:`IMPORT_RECHECK_SECONDS` by SIGALRM): raised inside a C extension's initialisation, the SystemExit would
    come out as that extension's ``ImportError: initialization failed`` (ONNX Runtime's pybind11 module does so), a
    traceback and exit 1 instead of a clean exit 143. A library may still swallow the SystemExit (Keras's
    ``load_model`` and ``save_model`` wrap their temporary-file steps in a bare ``except:``): :func:`all_or_nothing`
    then stops the stage when its block ends (:func:`stop_if_terminated`)."""

    def _stop(signum: int, frame) -> None:
        if importing(frame):
            _pending.append(signum)
            signal.setitimer(signal.ITIMER_REAL, IMPORT_RECHECK_SECONDS)
            return
        raise SystemExit(128 + signum)

    def _handler(signum, frame):
        _received.append(signum)
        if _held is not None:
            _held.append(signum)
            return
        _stop(signum, frame)

    def _recheck(signum, frame):
        if _pending:
            _stop(_pending.pop(), frame)

    signal.signal(signal.SIGALRM, _recheck)
    signal.signal(signal.SIGTERM, _handler)


def stop_if_terminated() -> None:
    """Exit 128 + signal if the SIGTERM handler took a signal (:func:`exit_cleanly_on_sigterm`)."""
    if _received:
        raise SystemExit(128 + _received[0])


@contextmanager
def worker_pool(processes: int) -> Iterator:
    """A ``multiprocessing`` pool of ``processes`` spawned workers, terminated on leaving. A SIGTERM while the
    workers are being started is held until they are, then acts as usual: cut short mid-start, a worker would be
    left reading half of its start-up message (an ``EOFError`` traceback of its own after the stage exited)."""
    import multiprocessing

    global _held
    _held = []
    try:
        pool = multiprocessing.get_context("spawn").Pool(processes)
    finally:
        held, _held = _held, None
    with pool:
        if held:
            raise SystemExit(128 + held[0])
        yield pool


@contextmanager
def all_or_nothing(folders: Sequence[Path], files: Sequence[Path]) -> Iterator[None]:
    """A stage's outputs all or none: on any failure inside (Ctrl-C and SIGTERM too) each of ``folders`` and
    ``files`` is removed before the error goes on, so DVC never caches half a result; a refused artifact
    (:class:`ArtifactError`) exits 2 naming it. A SIGTERM taken before or inside the block stops the stage at
    the latest when the block ends, even where a library swallowed its SystemExit."""
    try:
        stop_if_terminated()
        yield
        stop_if_terminated()
    except BaseException as error:
        signal.setitimer(signal.ITIMER_REAL, 0)  # stopping now: a re-check still due must not cut the clean-up short
        _pending.clear()
        _received.clear()
        for folder in folders:
            shutil.rmtree(folder, ignore_errors=True)
        for path in files:
            if not path.is_dir():
                path.unlink(missing_ok=True)
        if isinstance(error, ArtifactError):
            fail(error)
        raise
