"""This project's rules for the grid: how many CPUs and GPUs each of its stages asks Ray for."""

from __future__ import annotations

from collections.abc import Callable

from pepperlift.grid.dvc import GridError, Stage


def policy_resources(params, cluster: list[dict]) -> Callable[[Stage], dict]:
    """Ray options per stage of this project from its params (a ``Params``): a policy cell takes
    ``max(policy.n_envs, policy.torch_threads)`` CPUs, capture and mining their workers, others one; never
    more than the largest node of ``cluster`` (a list of node resources) offers, else it could never start.
    GPUs follow ``policy.device``: ``cpu`` asks for none; ``auto`` gives one to each cell whose representation
    needs one (``Representation.needs_gpu``: a CNN policy) when a node of ``cluster`` has one (the other cells train on the CPU); ``cuda`` gives one to every training cell, and a
    cluster without GPUs is a GridError. A stage that asked for no GPU sees none (:func:`run_stage`)."""
    largest = max((node.get("CPU", 1.0) for node in cluster), default=1.0)
    has_gpu = max((node.get("GPU", 0.0) for node in cluster), default=0.0) >= 1.0
    policy = params.policy
    if policy.device == "cuda" and not has_gpu:
        raise GridError("policy.device is cuda but no node of the Ray cluster has a GPU; set policy.device to "
                        "auto (GPUs where there are some) or cpu, or join a cluster with GPU nodes")

    def needs_gpu(stage: Stage) -> bool:
        """Whether the cell's representation trains a convolutional policy (its registry entry says so)."""
        from pepperlift.rl.representations import get

        if stage.key.startswith("ablation_cell"):
            name = params.ablation.representation
        else:
            name = stage.key.split("@", 1)[1].split("-")[1]  # train_policy@<algo>-<representation>-<seed>
        return get(name).needs_gpu

    def options(stage: Stage) -> dict:
        cpus, gpus = 1.0, 0.0
        if stage.key.startswith(("train_policy", "ablation_cell", "paper_protocol")):
            cpus = float(max(policy.n_envs, policy.torch_threads))
            gpus = float(policy.device == "cuda" or (policy.device == "auto" and has_gpu and needs_gpu(stage)))
        elif stage.key.startswith("capture"):
            cpus = float(params.capture.workers)
        elif stage.key.startswith("mine_examples"):
            cpus = float(params.mining.workers)
        return {"num_cpus": min(cpus, largest), **({"num_gpus": gpus} if gpus else {})}

    return options
