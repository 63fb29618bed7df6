"""pepperlift: reward-based environment states for robot manipulation policy learning (Pepper grab-and-lift).

Sub-packages, in layer order (docs/architecture.md; tests/test_layers.py enforces it): ``core`` (leaves),
``config`` (the params schema), ``sim`` (the simulator), ``capture``, ``reward`` and ``features`` (the ML side,
which never imports the simulator), ``rl`` (env, state representations, training), ``reporting``, and ``grid``
(the scale-out). Every ``__init__.py`` is a docstring only: importing a sub-package runs nothing.
"""
