"""The Ray scale-out (pepperlift.grid) on a small DVC project: same lock and metrics as `dvc repro`,
two nodes, a killed worker retried, a failing stage stopping only its dependents, bad input refused."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
import yaml

from pepperlift.grid.dvc import GridError, LOCAL_REMOTE, Stage, dvc, pipeline
from pepperlift.grid.resources import policy_resources
from pepperlift.grid.scheduler import CONNECT_TIMEOUT_S, depths, next_to_submit, run as grid_run
from pepperlift.grid.workspace import _replace_outs, sweep, workspace_prefix

BIN = Path(sys.executable).parent
# The toy projects keep DVC's default (analytics on), as a user's `dvc init` does: the grid must cope with
# it; the tests' own DVC calls turn it off.
ENV = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}", "DVC_NO_ANALYTICS": "1"}

A = "import yaml; p = yaml.safe_load(open('params.yaml')); open('a.txt', 'w').write(str(p['n']))\n"
B = """import os, sys, time, yaml
i, p = int(sys.argv[1]), yaml.safe_load(open('params.yaml'))
if i in p['fail']:
    sys.exit(f'b{i}: told to fail')
if p['marks']:  # the kill check: record this attempt, and make the first one last
    with open(os.path.join(p['marks'], f'b{i}'), 'a') as marks:
        marks.write(f'{os.getpid()}\\n')
    if len(open(os.path.join(p['marks'], f'b{i}')).read().split()) == 1 and i == 1:
        time.sleep(120)
time.sleep(p['sleep'])
open(f'b{i}.txt', 'w').write(open('a.txt').read() * i)
"""
D = """import json, os
text = open('b1.txt').read() + open('b2.txt').read()
json.dump({'len': len(text)}, open('m.json', 'w'))
os.makedirs('report', exist_ok=True)
open('report/summary.txt', 'w').write(text)
"""
C = "open('c.txt', 'w').write(open('a.txt').read()[::-1])\n"
DVC_YAML = """stages:
  a:
    cmd: python a.py
    deps: [a.py]
    params: [n]
    outs: [a.txt]
  b:
    foreach: [1, 2]
    do:
      cmd: python b.py ${item}
      deps: [a.txt, b.py]
      params: [fail, sleep]
      outs: ["b${item}.txt"]
  c:
    cmd: python c.py
    deps: [a.txt, c.py]
    outs: [c.txt]
  d:
    cmd: python d.py
    deps: [b1.txt, b2.txt, d.py]
    metrics: [{m.json: {cache: false}}]
    outs: [{report: {cache: false}}]
"""


def sh(root: Path, *args: str) -> subprocess.CompletedProcess:
    result = subprocess.run(list(args), cwd=root, env=ENV, capture_output=True, text=True, stdin=subprocess.DEVNULL)
    assert result.returncode == 0, f"{args}: {result.stdout}\n{result.stderr}"
    return result


T = "import sys; open(f'model{sys.argv[1]}.txt', 'w').write(sys.argv[1] * 3)\n"
E = "open('score1.txt', 'w').write(str(len(open('model1.txt').read())))\n"
#: Two cells' trainings and the first one's evaluation: the least that shows the order of the ready stages.
CELLS_YAML = """stages:
  train:
    foreach: [1, 2]
    do:
      cmd: python train.py ${item}
      deps: [train.py]
      outs: ["model${item}.txt"]
  evaluate:
    cmd: python evaluate.py
    deps: [model1.txt, evaluate.py]
    outs: [score1.txt]
"""


TOY = {"a.py": A, "b.py": B, "c.py": C, "d.py": D, "dvc.yaml": DVC_YAML}
CELLS = {"train.py": T, "evaluate.py": E, "dvc.yaml": CELLS_YAML}


def make_project(root: Path, files: dict[str, str] = TOY, **params) -> Path:
    root.mkdir(parents=True)
    for name, text in files.items():
        (root / name).write_text(text)
    (root / "params.yaml").write_text(yaml.safe_dump({"n": 3, "fail": [], "sleep": 0, "marks": "", **params}))
    sh(root, "git", "init", "-q")
    sh(root, str(BIN / "dvc"), "init", "-q")
    sh(root, "git", "add", "-A")
    sh(root, "git", "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "toy")
    return root


def lock(root: Path) -> dict:
    return yaml.safe_load((root / "dvc.lock").read_text())


def up_to_date(root: Path) -> bool:
    return "up to date" in sh(root, str(BIN / "dvc"), "status").stdout


@pytest.fixture(autouse=True)
def _no_ray_left():
    yield
    import ray

    if ray.is_initialized():
        ray.shutdown()


def test_pipeline_lists_dvcs_graph_upstream_first_with_the_outputs_by_kind(tmp_path):
    stages = pipeline(make_project(tmp_path / "toy"))
    order = list(stages)
    assert sorted(order) == ["a", "b@1", "b@2", "c", "d"]
    assert all(order.index(up) < order.index(name) for name, stage in stages.items() for up in stage.upstream)
    assert stages["d"].upstream == ("b@1", "b@2") and stages["b@2"].upstream == ("a",)
    assert stages["d"].cached_outs == () and set(stages["d"].small_outs) == {"m.json", "report"}
    assert stages["a"].cached_outs == ("a.txt",) and stages["a"].lockfile == "dvc.lock"


def test_grid_run_records_what_a_sequential_repro_records(tmp_path):
    sequential, distributed = make_project(tmp_path / "seq"), make_project(tmp_path / "grid")
    sh(sequential, str(BIN / "dvc"), "repro")
    outcome = grid_run(distributed, log=lambda line: None)
    assert outcome.ok and set(outcome.state.values()) == {"ran"}
    assert lock(distributed) == lock(sequential)
    assert (distributed / "m.json").read_bytes() == (sequential / "m.json").read_bytes() == b'{"len": 3}'
    assert (distributed / "report" / "summary.txt").read_text() == "333"
    assert up_to_date(distributed)
    assert "Running stage" not in sh(distributed, str(BIN / "dvc"), "repro").stdout
    # A changed param re-runs the stages that read it, as `dvc repro` does; their outputs are the same as
    # before, so what depends on them stays up to date.
    params = yaml.safe_load((distributed / "params.yaml").read_text())
    (distributed / "params.yaml").write_text(yaml.safe_dump({**params, "sleep": 0.1}))
    again = grid_run(distributed, log=lambda line: None)
    assert again.state == {"a": "up to date", "b@1": "ran", "b@2": "ran", "c": "up to date", "d": "up to date"}
    assert lock(distributed)["stages"]["b@1"]["params"]["params.yaml"]["sleep"] == 0.1
    assert up_to_date(distributed)


def test_ready_stages_go_deepest_first_while_the_cluster_has_cpus_for_them():
    graph = {"a": (), "b@1": ("a",), "b@2": ("a",), "c": ("a",), "e@1": ("b@1",), "e@2": ("b@2",),
             "d": ("e@1", "e@2", "c")}
    depth = depths({name: Stage(name, "dvc.yaml", name, ups, (), ()) for name, ups in graph.items()})
    assert depth == {"a": 0, "b@1": 1, "b@2": 1, "c": 1, "e@1": 2, "e@2": 2, "d": 3}
    one = {"num_cpus": 1}
    # b@1 done, e@1 ready: it goes before b@2 and c, which were ready before it; ties by name.
    assert next_to_submit({"b@2": one, "c": one, "e@1": one}, depth, 0, 1) == ["e@1"]
    assert next_to_submit({"c": one, "b@2": one, "e@1": one}, depth, 0, 2) == ["e@1", "b@2"]
    assert next_to_submit({"c": one, "b@2": one}, depth, 1, 1) == []           # the one CPU is taken
    assert next_to_submit({"c": one, "b@2": one}, depth, 0, 16) == ["b@2", "c"]
    # The last one may ask for more than is free (it starts next); with nothing in flight one always goes.
    assert next_to_submit({"b@2": {"num_cpus": 2}, "c": one}, depth, 1, 2) == ["b@2"]
    assert next_to_submit({"b@2": {"num_cpus": 4}}, depth, 0, 0) == ["b@2"]
    assert next_to_submit({}, depth, 0, 2) == []


def test_on_one_cpu_a_cells_next_stage_runs_before_the_cells_still_waiting(tmp_path):
    # Ray starts queued tasks in the order they came: with both trainings submitted at the start, the first
    # cell's evaluation waited behind the second training (in the default profile, every evaluation behind
    # every training).
    import ray

    root = make_project(tmp_path / "toy", files=CELLS)
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False, configure_logging=False)
    lines: list[str] = []
    outcome = grid_run(root, log=lines.append)
    assert outcome.ok and set(outcome.state.values()) == {"ran"}, outcome.errors
    events = [(line.split()[1], "submitted" if line.endswith(" submitted") else "ran")
              for line in lines if line.endswith(" submitted") or " ran on node " in line]
    assert events == [(name, event) for name in ("train@1", "evaluate", "train@2") for event in ("submitted", "ran")]
    assert (root / "score1.txt").read_text() == "3" and (root / "model2.txt").read_text() == "222"
    assert up_to_date(root)


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def ray_node(temp: Path, log: Path, workspaces: Path, *args: str) -> subprocess.Popen:
    """One Ray node, as a user starts it: ``ray start --block`` with its own temp dir (short: Ray's socket
    paths must fit in 107 bytes), workspace folder and one CPU; stopped by terminating its process group.
    With no drain on SIGTERM: the group's GCS goes down with it, and Ray would wait 30 s for it to answer."""
    env = {**ENV, "PEPPERLIFT_GRID_WORKSPACES": str(workspaces), "RAY_GRACEFUL_SHUTDOWN_DRAIN_TIMEOUT_S": "0"}
    command = [str(BIN / "ray"), "start", "--block", "--num-cpus", "1", "--node-ip-address", "127.0.0.1",
               "--temp-dir", str(temp), *args]
    with log.open("w") as output:
        return subprocess.Popen(command, env=env, stdout=output, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)


def wait_for_nodes(address: str, count: int, timeout: float = 120) -> None:
    import ray

    deadline = time.monotonic() + timeout
    ray.init(address=address, logging_level="ERROR")
    try:
        while sum(node["Alive"] for node in ray.nodes()) < count:
            assert time.monotonic() < deadline, f"{count} Ray nodes not up within {timeout} s: {ray.nodes()}"
            time.sleep(0.5)
    finally:
        ray.shutdown()


def test_two_nodes_each_run_cells_in_their_own_workspace_folders(tmp_path):
    root = make_project(tmp_path / "toy", sleep=3)
    folders = {name: tmp_path / f"workspaces-{name}" for name in ("head", "worker")}
    temps = {name: Path(tempfile.mkdtemp(prefix=f"ray-{name}-", dir="/tmp")) for name in folders}
    port = free_port()
    address = f"127.0.0.1:{port}"
    nodes = [ray_node(temps["head"], tmp_path / "head.log", folders["head"], "--head", "--port", str(port),
                      "--include-dashboard", "false", "--ray-client-server-port", str(free_port()))]
    try:
        nodes.append(ray_node(temps["worker"], tmp_path / "worker.log", folders["worker"], "--address", address))
        wait_for_nodes(address, 2)
        outcome = grid_run(root, address=address, log=lambda line: None)
    finally:
        for node in reversed(nodes):
            os.killpg(node.pid, signal.SIGTERM)
            node.wait(timeout=60)
        for temp in temps.values():
            shutil.rmtree(temp, ignore_errors=True)
    assert outcome.ok
    nodes_used = {run["node"] for run in outcome.runs.values()}
    assert len(nodes_used) == 2, outcome.runs  # b@1 and b@2 run at once, one on each node
    used = {Path(run["workspace"]).parent.parent for run in outcome.runs.values()}
    assert used == set(folders.values())
    assert all(not any(folder.glob("pepperlift-grid/*")) for folder in folders.values())  # workspaces removed
    assert up_to_date(root)


def first_attempt_pid(marks: Path, timeout: float = 300) -> int:
    """The process id of b1's first attempt (the toy's kill checks make it sleep for 120 s), once it has started."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:  # the file can exist before its pid is written: wait for the pid
        written = (marks / "b1").read_text().split() if (marks / "b1").exists() else []
        if written:
            return int(written[0])
        time.sleep(0.2)
    raise AssertionError(f"b1's first attempt wrote no pid to {marks / 'b1'} in {timeout} s")


def test_a_worker_killed_mid_cell_is_retried_and_the_grid_completes(tmp_path):
    import psutil

    marks = tmp_path / "marks"
    marks.mkdir()
    root = make_project(tmp_path / "toy", marks=str(marks))
    workspaces = tmp_path / "workspaces"
    result: dict = {}
    runner = threading.Thread(target=lambda: result.update(
        outcome=grid_run(root, workspaces=str(workspaces), log=lambda line: None)))
    runner.start()
    first_pid = first_attempt_pid(marks)
    worker = next(p for p in psutil.Process(first_pid).parents() if "ray::run_stage" in " ".join(p.cmdline()))
    os.kill(worker.pid, signal.SIGKILL)
    runner.join(timeout=600)
    outcome = result["outcome"]
    assert outcome.ok and outcome.state["b@1"] == "ran", outcome.errors
    assert len((marks / "b1").read_text().split()) == 2  # killed once, then run again
    assert not psutil.pid_exists(first_pid) or psutil.Process(first_pid).status() == psutil.STATUS_ZOMBIE
    assert (root / "b1.txt").read_text() == "3" and up_to_date(root)
    assert list((workspaces / "pepperlift-grid").iterdir()) == []  # the killed attempt's workspace swept too


def test_a_grid_stopped_with_ctrl_c_leaves_no_stage_command_running(tmp_path):
    # Ctrl-C of `grid run` shuts its local cluster down: each Ray worker exits and SIGKILLs its direct children
    # (Ray's kill_child_processes_on_worker_exit), so the guard between the worker and the stage's command
    # cannot be what kills the command; left alone it trained on as an orphan (a default-profile cell did).
    import psutil

    marks = tmp_path / "marks"
    marks.mkdir()
    root = make_project(tmp_path / "toy", marks=str(marks))
    record = tmp_path / "record.json"
    driver = subprocess.Popen([sys.executable, "-m", "pepperlift.grid", "run", "--workspaces", str(tmp_path / "ws"),
                               "--record", str(record)],
                              cwd=root, env=ENV, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        stage_pid = first_attempt_pid(marks)
        driver.send_signal(signal.SIGINT)
        assert driver.wait(timeout=120) == 130
        deadline = time.monotonic() + 30
        while psutil.pid_exists(stage_pid) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not psutil.pid_exists(stage_pid) or psutil.Process(stage_pid).status() == psutil.STATUS_ZOMBIE
        # The record of a stopped run says what ran and what the stop cut short; nothing of the latter is locked.
        state = json.loads(record.read_text())["state"]
        assert state["a"] == "ran" and state["b@1"] == "interrupted" and "d" not in state
        assert set(state.values()) <= {"ran", "interrupted"}
        assert "b@1" not in lock(root)["stages"]
        assert all(name in lock(root)["stages"] for name, s in state.items() if s == "ran")
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
            driver.wait()


def test_a_dvc_call_leaves_no_process_behind_in_its_folder(tmp_path):
    # With analytics on (a fresh `dvc init`), DVC sends them from a detached process that opens the
    # repository where it was called and writes `.dvc/tmp/btime` there: in a workspace that is being
    # deleted, it left a folder behind.
    import psutil

    root = make_project(tmp_path / "toy")
    assert dvc(root, "status").returncode == 0
    assert [p.pid for p in psutil.process_iter(["cwd"]) if p.info["cwd"] == str(root)] == []


def test_sweep_deletes_only_the_workspaces_of_processes_that_are_gone(tmp_path):
    gone = subprocess.Popen(["true"])
    gone.wait()
    dead = tmp_path / (workspace_prefix("b@1", gone.pid) + "abc_12")
    alive = tmp_path / (workspace_prefix("b@2") + "xyz9")
    elsewhere = tmp_path / f"b_1-p{gone.pid}-hanother_host-abc_12"  # its process is on a host we cannot see
    other = tmp_path / "not-a-workspace"
    for folder in (dead, alive, elsewhere, other):
        (folder / "sub").mkdir(parents=True)
    assert sweep(tmp_path) == [dead]
    assert sorted(tmp_path.iterdir()) == sorted([alive, elsewhere, other])


def test_small_outputs_replace_what_was_there_and_leave_no_staging_behind(tmp_path):
    (tmp_path / "metrics" / "old").mkdir(parents=True)
    (tmp_path / "metrics" / "old" / "stale.json").write_text("{}")
    (tmp_path / "report.md").write_text("old")
    (tmp_path / "gone").mkdir()
    files = {"metrics/old/a.json": b"1", "metrics/old/sub/b.json": b"2", "report.md": b"new"}
    _replace_outs(tmp_path, ("metrics/old", "report.md", "gone"), files)
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file()) == [
        "metrics/old/a.json", "metrics/old/sub/b.json", "report.md"]
    assert (tmp_path / "metrics" / "old" / "sub" / "b.json").read_bytes() == b"2"
    assert (tmp_path / "report.md").read_text() == "new" and not (tmp_path / "gone").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics", "report.md"]  # no hidden staging left


def test_a_failing_cell_stops_only_its_dependents_and_the_command_exits_non_zero(tmp_path):
    root = make_project(tmp_path / "toy", fail=[2])
    result = subprocess.run([sys.executable, "-m", "pepperlift.grid", "run"], cwd=root, env=ENV,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 1, result.stdout + result.stderr
    assert "failed: b@2" in result.stderr and "b2: told to fail" in result.stderr
    assert set(lock(root)["stages"]) == {"a", "b@1", "c"}  # what finished keeps its results
    assert not (root / "b2.txt").exists() and not (root / "m.json").exists()
    status = sh(root, str(BIN / "dvc"), "status").stdout
    assert "b@2:" in status and "d:" in status and "b@1:" not in status and "c:" not in status


def test_bad_input_is_refused_before_anything_runs(tmp_path):
    import ray

    root = make_project(tmp_path / "toy")
    with pytest.raises(GridError, match="--remote: no DVC remote named 'nowhere'"):
        grid_run(root, remote="nowhere")
    with pytest.raises(GridError, match="--address: cannot reach the Ray cluster at 127.0.0.1:9"):
        grid_run(root, address="127.0.0.1:9")  # nothing listens there: refused at once
    with pytest.raises(GridError, match="--dvcfile: no other/dvc.yaml"):
        grid_run(root, dvcfile="other/dvc.yaml")
    assert not ray.is_initialized() and not (root / "dvc.lock").exists()
    assert not (root / LOCAL_REMOTE).exists() and not (root / ".dvc" / "config.local").exists()
    # A port that takes the connection and never answers, as a hung head node would (on loopback: a test sends
    # nothing off this machine). The connect probe gives up after CONNECT_TIMEOUT_S; the subprocess
    # timeout fails the check if it ever waits on Ray's own, much longer, retries.
    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen(8)
        address = "127.0.0.1:%d" % silent.getsockname()[1]
        cli = subprocess.run([sys.executable, "-m", "pepperlift.grid", "run", "--address", address],
                             cwd=root, env=ENV, capture_output=True, text=True,
                             timeout=CONNECT_TIMEOUT_S + 45)
    assert cli.returncode == 2, cli.stderr
    assert re.search(rf"error: --address: (no Ray cluster answered at {address} within {CONNECT_TIMEOUT_S} s"
                     rf"|cannot reach the Ray cluster at {address})", cli.stderr), cli.stderr
    shutil.rmtree(root)


def stage(key: str) -> Stage:
    """A stage of the default pipeline as far as its Ray options go: its name."""
    return Stage(key, "dvc.yaml", key, (), (), ())


def test_policy_cells_ask_for_their_cores_capped_at_the_largest_node(smoke_params):
    params = smoke_params.model_copy(update={"policy": smoke_params.policy.model_copy(
        update={"n_envs": 3, "torch_threads": 2})})
    options = policy_resources(params, [{"CPU": 16.0}, {"CPU": 2.0}])
    assert options(stage("train_policy@ddpg-pixels_80x60-0")) == {"num_cpus": 3.0}
    assert options(stage("capture")) == {"num_cpus": float(params.capture.workers)}
    assert options(stage("report")) == {"num_cpus": 1.0}
    assert policy_resources(params, [{"CPU": 2.0}])(stage("train_policy@td3-rewards15-0")) == {"num_cpus": 2.0}


@pytest.mark.parametrize("device, pixel_gpus, vector_gpus", [("cpu", 0, 0), ("auto", 1, 0), ("cuda", 1, 1)])
def test_policy_cells_ask_for_a_gpu_as_policy_device_says_when_the_cluster_has_one(smoke_params, device,
                                                                                   pixel_gpus, vector_gpus):
    params = smoke_params.model_copy(update={"policy": smoke_params.policy.model_copy(update={"device": device})})
    options = policy_resources(params, [{"CPU": 2.0}, {"CPU": 4.0, "GPU": 1.0}])
    assert options(stage("train_policy@td3-pixels_80x60-0")).get("num_gpus", 0) == pixel_gpus
    assert options(stage("train_policy@td3-rewards15-0")).get("num_gpus", 0) == vector_gpus
    assert "num_gpus" not in options(stage("evaluate_policy@td3-pixels_80x60-0"))  # policies are evaluated on the CPU
    if device == "cuda":  # a GPU required where there is none: refused before anything runs
        with pytest.raises(GridError, match="policy.device is cuda but no node of the Ray cluster has a GPU"):
            policy_resources(params, [{"CPU": 2.0}])
    else:  # no GPU in the cluster: every cell on the CPU
        assert "num_gpus" not in policy_resources(params, [{"CPU": 2.0}])(stage("train_policy@td3-pixels_80x60-0"))


GPU_TRAIN = "import os, sys; open(f'model{sys.argv[1]}.txt', 'w').write(os.environ.get('CUDA_VISIBLE_DEVICES', 'unset'))\n"


def test_a_stage_given_a_gpu_sees_only_that_one_and_the_others_see_none(tmp_path):
    """A node with one (logical) GPU: the stage that asked for it sees GPU 0; one that did not sees none
    (Ray itself leaves CUDA_VISIBLE_DEVICES alone for a task that asked for no GPU)."""
    root = make_project(tmp_path / "toy", {**CELLS, "train.py": GPU_TRAIN})
    temp = Path(tempfile.mkdtemp(prefix="ray-gpu-", dir="/tmp"))
    port = free_port()
    node = ray_node(temp, tmp_path / "head.log", tmp_path / "workspaces", "--head", "--port", str(port),
                    "--num-gpus", "1", "--include-dashboard", "false", "--ray-client-server-port", str(free_port()))
    try:
        wait_for_nodes(f"127.0.0.1:{port}", 1)
        outcome = grid_run(root, address=f"127.0.0.1:{port}", log=lambda line: None,
                           resources=lambda stage: {"num_cpus": 1, **({"num_gpus": 1} if stage.name == "train@1" else {})})
    finally:
        os.killpg(node.pid, signal.SIGTERM)
        node.wait(timeout=60)
        shutil.rmtree(temp, ignore_errors=True)
    assert outcome.ok, outcome.errors
    assert ((root / "model1.txt").read_text(), (root / "model2.txt").read_text()) == ("0", "")
    assert (outcome.runs["train@1"]["gpus"], outcome.runs["train@2"]["gpus"]) == (["0"], [])
    assert up_to_date(root)
