"""What a cube is doing at one step, read from the simulator by the diagnostic benchmarks (never by the pipeline)."""

from __future__ import annotations

from pepperlift.task import cube_lifted


def in_hand_in_air(cube, table_top_z: float, grasp) -> bool:
    """``cube`` is lifted, off the table and touched by the hand at this step, held by the GT predicate's
    contact count or not."""
    return bool(cube_lifted(cube, table_top_z, grasp)) and not cube.touches_table and cube.hand_contacts > 0
