"""The scene: camera frames, determinism, arm control, the grasp and the ground-truth predicate."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pepperlift.core.joints import ARM_JOINTS
from pepperlift.sim.demo import filmstrip, run_grab_and_lift
from pepperlift.core.io import png_bytes
from pepperlift.sim.scene import GrabLiftScene
from pepperlift.sim.task import CubeState, WorldState, is_success


def fresh_scene(params) -> GrabLiftScene:
    return GrabLiftScene(params.scene, params.camera, params.arm, params.grasp)


def test_scene_loads_with_both_cubes_on_the_table(scene):
    scene.reset(np.random.default_rng(0))
    state = scene.state()
    assert [c.name for c in state.cubes] == ["red", "blue"]
    for cube in state.cubes:
        assert cube.touches_table and cube.hand_contacts == 0
        assert abs(cube.bottom_z - state.table_top_z) < 0.005
    assert not is_success(state, scene.grasp)


def test_the_geometry_params_are_checked_against_is_the_simulators(scene):
    """config's table, cube, shoulder and reach figures (what bad scene params are refused with) as measured."""
    from pepperlift.config.scene import ARM_REACH, CUBE_EDGE, RIGHT_SHOULDER_XY, TABLE_TOP_SIZE

    low, high = (np.asarray(v) for v in scene.sim.aabb("table"))
    np.testing.assert_allclose(high[:2] - low[:2], TABLE_TOP_SIZE, atol=1e-3)
    cube = scene.config.cubes[0].name
    low, high = (np.asarray(v) for v in scene.sim.aabb(cube))
    assert CUBE_EDGE - 1e-3 <= high[2] - low[2] <= CUBE_EDGE + 1e-3  # its height at any yaw about z
    links = scene.sim.link_indices("pepper")
    shoulder = scene.sim.link_pose("pepper", links["RShoulder"])[0]
    np.testing.assert_allclose(shoulder[:2], RIGHT_SHOULDER_XY, atol=2e-3)
    # At home the arm is close to straight: its farthest finger is just inside the reach figure.
    tips = max(float(np.linalg.norm(scene.sim.link_pose("pepper", index)[0] - shoulder))
               for name, index in links.items() if name.startswith("RFinger"))
    assert ARM_REACH - 0.02 <= tips <= ARM_REACH, tips


def test_camera_frame_shape_dtype_and_content(scene):
    scene.reset(np.random.default_rng(0))
    frame = scene.render()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    red = (frame[:, :, 0] > 150) & (frame[:, :, 1] < 60) & (frame[:, :, 2] < 60)
    blue = (frame[:, :, 2] > 150) & (frame[:, :, 0] < 60)
    assert red.sum() > 200 and blue.sum() > 200, "both cubes must be visible from the mouth camera"
    assert scene.render(80, 60).shape == (60, 80, 3)


def test_same_seed_same_bytes_different_seed_different(smoke_params):
    with fresh_scene(smoke_params) as one, fresh_scene(smoke_params) as two:
        frames = []
        for world, seed in ((one, 5), (two, 5), (one, 6)):
            world.reset(np.random.default_rng(seed))
            world.act([0.3, -0.2, 0.5, 0.1])
            frames.append(png_bytes(world.render()))
    assert frames[0] == frames[1]
    assert frames[0] != frames[2]


def test_reset_restores_the_same_world_after_an_episode(scene):
    scene.reset(np.random.default_rng(3))
    before = png_bytes(scene.render())
    for _ in range(5):
        scene.act([1.0, 0.5, -1.0, -0.5])
    scene.reset(np.random.default_rng(3))
    assert png_bytes(scene.render()) == before


def test_cube_stays_put_when_untouched(scene):
    scene.reset(np.random.default_rng(1))
    start = scene.state()
    scene.sim.step(480)  # 2 s with the arm at home
    end = scene.state()
    for a, b in zip(start.cubes, end.cubes):
        assert np.linalg.norm(np.subtract(a.position, b.position)) < 1e-3
        assert b.touches_table


def test_commands_map_to_range_ends_and_joints_move_at_constant_speed(scene):
    arm = scene.arm
    assert np.allclose(arm.command_to_angles([-1] * 4), arm.low)
    assert np.allclose(arm.command_to_angles([1] * 4), arm.high)
    assert np.allclose(arm.command_to_angles([5, -5, 5, -5]), arm.command_to_angles([1, -1, 1, -1]))
    assert np.allclose(arm.angles_to_command(arm.command_to_angles([0.2, -0.4, 0.6, 0.0])), [0.2, -0.4, 0.6, 0.0])
    scene.reset(np.random.default_rng(0))
    pitch = ARM_JOINTS.index("RShoulderPitch")
    start = arm.angles()[pitch]
    target = arm.angles()
    target[pitch] = start - 1.0  # raise the arm by 1 rad, away from the table
    hz, speed = scene.config.physics_hz, arm.config.joint_speed
    arm.drive(target)
    scene.sim.step(hz // 4)
    quarter = start - arm.angles()[pitch]
    scene.sim.step(hz // 4)
    half = start - arm.angles()[pitch]
    assert quarter == pytest.approx(speed * 0.25, rel=0.1)
    assert half == pytest.approx(speed * 0.5, rel=0.1)


def test_an_open_hand_speed_moves_the_arm_faster_only_while_the_hand_is_open(smoke_params):
    """``arm.open_hand_speed``: the arm joints move at it where the hand is open before and after (it holds
    nothing), at ``joint_speed`` where the hand is closed or closing; the reach lasts as long as that speed needs
    (measured over 0.1 s of steady motion)."""
    fast = 3.0 * smoke_params.arm.joint_speed
    arm_config = smoke_params.arm.model_copy(update={"open_hand_speed": fast})
    with GrabLiftScene(smoke_params.scene, smoke_params.camera, arm_config, smoke_params.grasp) as world:
        world.reset(np.random.default_rng(0))
        arm, hz = world.arm, world.config.physics_hz
        pitch, hand = ARM_JOINTS.index("RShoulderPitch"), ARM_JOINTS.index("RHand")
        moved = {}
        for opening in (arm.high[hand], arm.low[hand]):  # open, then closed
            world.arm.teleport([*arm.angles()[:hand], opening, *arm.angles()[hand + 1:]])
            start = arm.angles()
            target = start.copy()
            target[pitch] = start[pitch] - 1.0  # raise the arm by 1 rad, away from the table
            assert arm.travel_seconds(target) == pytest.approx(1.0 / (fast if opening == arm.high[hand]
                                                                      else smoke_params.arm.joint_speed))
            arm.drive(target)
            world.sim.step(hz // 10)  # past the motor's ~0.03 s of acceleration: then at constant speed
            before = arm.angles()[pitch]
            world.sim.step(hz // 10)
            moved[float(opening)] = before - arm.angles()[pitch]
        assert moved[float(arm.high[hand])] == pytest.approx(fast * 0.1, rel=0.15)
        assert moved[float(arm.low[hand])] == pytest.approx(smoke_params.arm.joint_speed * 0.1, rel=0.15)


def test_scripted_grab_and_lift_satisfies_the_predicate(scene, smoke_params):
    frames = run_grab_and_lift(scene, smoke_params.demo, np.random.default_rng(smoke_params.seed))
    assert not frames[0].success
    assert frames[-1].success and frames[-2].success
    cube = next(c for c in frames[-1].state.cubes if c.name == smoke_params.demo.cube)
    assert cube.bottom_z - frames[-1].state.table_top_z >= smoke_params.grasp.lift_height
    assert not cube.touches_table and cube.hand_links >= 2
    sheet = filmstrip(frames)
    assert sheet.size[0] == 6 * 320


def test_deliberate_miss_does_not_satisfy_the_predicate(scene, smoke_params):
    frames = run_grab_and_lift(scene, smoke_params.demo, np.random.default_rng(smoke_params.seed), miss=True)
    assert not any(frame.success for frame in frames)
    cube = next(c for c in frames[-1].state.cubes if c.name == smoke_params.demo.cube)
    assert cube.touches_table


def test_predicate_needs_both_hold_and_lift(smoke_params):
    grasp = smoke_params.grasp
    held_high = CubeState("red", (0.3, -0.2, 0.80), 0.78, 10, 5, False)
    state = lambda cube: WorldState(0.70, (cube,))  # noqa: E731
    assert is_success(state(held_high), grasp)
    assert not is_success(state(dataclasses.replace(held_high, bottom_z=0.72)), grasp)  # held, not lifted
    assert not is_success(state(dataclasses.replace(held_high, hand_contacts=0, hand_links=0)), grasp)
    assert not is_success(state(dataclasses.replace(held_high, hand_links=1)), grasp)  # one link only
    assert not is_success(state(dataclasses.replace(held_high, touches_table=True)), grasp)
    assert WorldState.from_dict(state(held_high).to_dict()) == state(held_high)


def _revolute_joints(world: GrabLiftScene) -> set[str]:
    import pybullet

    body, client = world.sim.body("pepper"), world.sim.client
    infos = [pybullet.getJointInfo(body, j, physicsClientId=client)
             for j in range(pybullet.getNumJoints(body, physicsClientId=client))]
    return {info[1].decode() for info in infos if info[2] == pybullet.JOINT_REVOLUTE}


def test_fixed_unused_joints_leave_the_arm_and_fingers_movable_and_the_view_nearly_unchanged(smoke_params):
    from pepperlift.sim.robot import MOVABLE_JOINT_PREFIXES

    assert smoke_params.scene.fixed_unused_joints
    full_scene = smoke_params.scene.model_copy(update={"fixed_unused_joints": False})
    with fresh_scene(smoke_params) as fixed, \
            GrabLiftScene(full_scene, smoke_params.camera, smoke_params.arm, smoke_params.grasp) as full:
        moving = _revolute_joints(fixed)
        assert len(_revolute_joints(full)) == 48
        assert moving == {name for name in _revolute_joints(full) if name.startswith(MOVABLE_JOINT_PREFIXES)}
        assert len(moving) == 18 and set(ARM_JOINTS) <= moving
        for world in (fixed, full):
            world.reset(np.random.default_rng(0))
        # The full model's motors let hips and knee sag by ~0.012 rad; the fixed one holds StandZero.
        camera_fixed, camera_full = (world.sim.link_pose("pepper", world.arm.camera.link) for world in (fixed, full))
        assert np.linalg.norm(camera_fixed[0] - camera_full[0]) < 0.02
        assert abs(np.dot(camera_fixed[1], camera_full[1])) > np.cos(np.radians(2.0) / 2)
        frame_fixed, frame_full = fixed.render(), full.render()
        red = [((frame[:, :, 0] > 150) & (frame[:, :, 1] < 60)).sum() for frame in (frame_fixed, frame_full)]
        assert abs(red[0] - red[1]) < 0.25 * red[1], "the red cube should look about the same size in both"


def test_fixed_joint_urdf_is_shared_and_rejects_unknown_joints(tmp_path):
    from pepperlift.sim.meshes import require_installed
    from pepperlift.sim.world import fixed_joint_urdf

    source = require_installed() / "pepper.urdf"
    one = fixed_joint_urdf(source, ("RShoulder",), {"HeadYaw": -0.15}, tmp_path)
    assert fixed_joint_urdf(source, ("RShoulder",), {"HeadYaw": -0.15}, tmp_path) == one
    assert fixed_joint_urdf(source, ("RShoulder",), {"HeadYaw": 0.0}, tmp_path) != one
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == [], "no staging file left behind"
    text = one.read_text()
    assert text.count('type="revolute"') == 2 and 'filename="meshes/' not in text
    with pytest.raises(ValueError, match="RKnee"):
        fixed_joint_urdf(source, ("RKnee",), {}, tmp_path)
    with pytest.raises(ValueError, match="RShoulderPitch"):
        fixed_joint_urdf(source, ("RShoulder",), {"RShoulderPitch": 0.1}, tmp_path)
    one.unlink()  # the process remembers the file, but a deleted one is written again
    assert fixed_joint_urdf(source, ("RShoulder",), {"HeadYaw": -0.15}, tmp_path) == one and one.is_file()


def test_fixed_joint_urdf_leaves_no_staging_file_when_the_write_fails(tmp_path, monkeypatch):
    from pepperlift.sim.meshes import require_installed
    from pepperlift.sim.world import fixed_joint_urdf

    def refuse(*_):
        raise OSError("disk full")

    monkeypatch.setattr("pepperlift.sim.world.os.replace", refuse)
    with pytest.raises(OSError, match="disk full"):
        fixed_joint_urdf(require_installed() / "pepper.urdf", ("RShoulder",), {"HeadYaw": 0.25}, tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_a_sideways_spread_moves_the_cubes_in_y_only_and_leaves_the_default_draws_as_they_were(smoke_params):
    from pepperlift.sim.task import GrabLiftTask

    class Recorder:  # the task's placements without a simulator
        def __init__(self):
            self.poses = {}

        def set_pose(self, name, position, yaw):
            self.poses[name] = position

    def placements(scene_config, seed: int) -> np.ndarray:
        task = GrabLiftTask.__new__(GrabLiftTask)
        task.sim, task.config, task.table_top_z = Recorder(), scene_config, 0.7
        task.reset(np.random.default_rng(seed))
        return np.array([task.sim.poses[cube.name][:2] for cube in scene_config.cubes])

    base = smoke_params.scene
    nominal = np.array([cube.xy for cube in base.cubes])
    jitter, yaw = base.cube_jitter_xy, base.cube_jitter_yaw
    sideways = base.model_copy(update={"cube_jitter_y": 0.05})
    offsets = []
    for seed in range(40):
        rng, before = np.random.default_rng(seed), []  # the draws as they were before cube_jitter_y
        for cube in base.cubes:
            dx, dy = rng.uniform(-jitter, jitter, size=2)
            rng.uniform(-yaw, yaw) if yaw else None
            before.append((cube.xy[0] + dx, cube.xy[1] + dy))
        assert np.array_equal(placements(base, seed), np.array(before))  # bit for bit
        offsets.append(placements(sideways, seed) - nominal)
    offsets = np.array(offsets)
    assert np.abs(offsets[..., 0]).max() <= base.cube_jitter_xy and np.abs(offsets[..., 1]).max() <= 0.05
    assert np.abs(offsets[..., 1]).max() > 0.04  # the y spread is used
    assert sideways.jitter() == (base.cube_jitter_xy, 0.05) and base.jitter() == (base.cube_jitter_xy,) * 2
