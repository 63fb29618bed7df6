# The pipeline. Each stage lists exactly the params and code it depends on.
# Small results (metrics/, reports/) are cache: false and committed to git; big ones live in the DVC cache.
stages:
  grasp_demo:
    cmd: python stages/grasp_demo.py
    deps:
      - stages/grasp_demo.py
      - stages/common.py
      - pepperlift/config.py
      - pepperlift/sim.py
      - pepperlift/meshes.py
      - pepperlift/robot.py
      - pepperlift/task.py
      - pepperlift/scene.py
      - pepperlift/demo.py
      - pepperlift/io.py
      - pepperlift/assets
    params:
      - seed
      - scene
      - camera
      - arm
      - grasp
      - demo
    outs:
      - reports/grasp_filmstrip.png:
          cache: false
      - reports/grasp_miss_filmstrip.png:
          cache: false
    metrics:
      - metrics/grasp_demo.json:
          cache: false

  capture:
    cmd: python stages/capture.py
    deps:
      - stages/capture.py
      - stages/common.py
      - pepperlift/capture.py
      - pepperlift/config.py
      - pepperlift/sim.py
      - pepperlift/meshes.py
      - pepperlift/robot.py
      - pepperlift/task.py
      - pepperlift/scene.py
      - pepperlift/demo.py
      - pepperlift/io.py
      - pepperlift/assets
    params:
      - seed
      - scene
      - camera
      - arm
      - grasp
      - demo
      - capture
    outs:
      - data/capture
      - reports/capture_contact_sheet_session_00.png:
          cache: false
    metrics:
      - metrics/capture.json:
          cache: false

# Written by benchmark scripts (not stages): `make bench`.
metrics:
  - metrics/benchmark_sim.json
