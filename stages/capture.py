"""Stage capture: sessions of labelled mouth-camera images -> data/capture, metrics/capture.json.

One process per session (capture.workers at a time). The whole dataset is assembled in a
temporary folder and renamed to data/capture only when every session is complete.
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

from tqdm import tqdm

from common import ROOT, all_or_nothing, exit_cleanly_on_sigterm, load_params, worker_pool
from pepperlift.capture.sessions import SHEET_NAME, capture_session
from pepperlift.core.host import timing_file, write_timing
from pepperlift.core.io import staged_folder, write_json

OUT = ROOT / "data" / "capture"


def _run(job):
    params, session, staging = job
    return capture_session(params, session, Path(staging) / f"session_{session:02d}")


def main() -> None:
    params = load_params()
    exit_cleanly_on_sigterm()
    for leftover in OUT.parent.glob(".capture.*"):  # from a run killed with SIGKILL
        shutil.rmtree(leftover, ignore_errors=True)
    start = time.perf_counter()
    sheet = ROOT / "reports" / "capture_contact_sheet_session_00.png"
    with all_or_nothing([OUT], [sheet, ROOT / "metrics" / "capture.json", timing_file(ROOT, "capture")]):
        with staged_folder(OUT, prefix=".capture.") as staging:
            jobs = [(params, session, str(staging)) for session in range(params.capture.sessions)]
            workers = min(params.capture.workers, len(jobs))
            with worker_pool(workers) as pool:
                summaries = list(tqdm(pool.imap(_run, jobs), total=len(jobs), desc="capture sessions", unit="session"))
        elapsed = time.perf_counter() - start
        images = sum(s["success"] + s["failure"] for s in summaries)
        shutil.copyfile(OUT / "session_00" / SHEET_NAME, sheet)
        write_json(ROOT / "metrics" / "capture.json", {
            "images": images,
            "success": sum(s["success"] for s in summaries),
            "failure": sum(s["failure"] for s in summaries),
            "sessions": [{key: value for key, value in s.items() if key != "seconds"} for s in summaries],
            "workers": workers,
            "resolution": [params.camera.width, params.camera.height],
        })
        write_timing(ROOT, "capture", {"seconds": round(elapsed, 1), "images_per_second": round(images / elapsed, 2),
                                       "session_seconds": [s["seconds"] for s in summaries]})
    print(f"captured {images} images in {elapsed:.0f} s ({images / elapsed:.1f} images/s) into {OUT}")


if __name__ == "__main__":
    main()
