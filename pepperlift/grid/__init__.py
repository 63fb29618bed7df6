"""The pipeline as Ray tasks (python -m pepperlift.grid run, docs/scaleout.md): DVC as the grid uses it (dvc), one
stage in a workspace (workspace), the scheduler (scheduler), this project's resource rules (resources) and the
command line (cli)."""
