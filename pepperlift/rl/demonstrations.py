"""Learning from scripted demonstrations: the exploration lever that makes the reward-state policy lift.

Without it, DDPG/TD3 on ``rewards15`` never find the three precise poses of a grasp: the reward
model pays nothing until a cube is held and shown, and a uniform random reach hits each pose with a
probability of about 2e-4. The lever, in the manner of DDPGfD (Vecerik et al. 2017) and
"Overcoming exploration with demonstrations" (Nair et al. 2018):

1. :func:`collect` plays ``episodes`` demonstrations in the training envs: the demo's grasp
   (:func:`grasp_cycle`, repeated after a failed lift, each retry at its own roll when the aim has
   ``retry_rolls``) with Gaussian noise on every command. Their
   transitions, rewarded by the reward model like any other, go into the replay buffer and count
   against the training budget;
2. :func:`pretrain` clones the commands of the demonstrations that the **reward model** ended as a
   success (never the simulator's ground truth) into the actor, then fits the critic to the buffer
   with the actor frozen;
3. during training, :func:`pepperlift.rl.learners.with_behaviour_cloning` adds ``bc_weight`` x that cloning
   loss after every SB3 update of the actor, so the critic's early gradients do not erase the grasp;
4. optionally (``policy.demonstrations.demo_batch_fraction``, RLPD's symmetric sampling at 0.5),
   :func:`~pepperlift.rl.learners.mixed_replay_buffer`: that share of every learner batch comes from the
   demonstrations' transitions;
5. optionally (``policy.demonstrations.intervene_after``, HIL-SERL's interventions with the script as the human),
   :class:`~pepperlift.rl.learners.Interventions`: the demonstrator plays the rest of each training episode still
   open after that many steps, and the pairs of those the reward model ends are cloned too.

The demonstrations are the open-loop grasp of the nominal cube, or (``policy.demonstrations.aim.track_cube``) the
same grasp turned sideways to where the cube is: the demonstrator plays a teleoperator who sees the table
(:class:`GraspAimer`). Either way the policy's observation and reward never hold the cube's position.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pepperlift.core.joints import ARM_JOINTS, ARM_LIMITS, ELBOW_REACH, ROLL_REACH

#: Where the lift goes (RShoulderPitch, RElbowRoll, RShoulderRoll): straight up from the grasp the hand
#: hides the cube, and a reward model that sees no cube cannot pay for it (the capture keeps only
#: success frames where the held cube is visible). This pose turns the held cube into the camera's view.
SHOW_POSE = (0.1, 0.8, -0.3)
#: The same grasp as joint velocities for ``arm.action_mode: delta`` (one command per action).
DELTA_GRASP = ([[1, 0, 0, 0]] * 2 + [[0, 0, -1, 0]] * 2 + [[-1, 0, 0, 0]] * 4 + [[0, 1, 0, -1]] * 3
               + [[0, 1, 0, 0]] * 5 + [[0, 0, 0, 0]])


def turned_to(demo, roll: float, cube_dy: float) -> tuple[float, float]:
    """(RShoulderRoll, RElbowRoll) that move the grasp closing at ``roll`` (the elbow at ``demo.elbow_roll``)
    ``cube_dy`` metres sideways: the roll first, and what its upper limit leaves to the elbow; both within their
    joint limits (a cube beyond them is reached as far as they go)."""
    low, high = ARM_LIMITS["RShoulderRoll"]
    turned = roll + cube_dy / ROLL_REACH
    elbow = demo.elbow_roll + max(0.0, turned - high) * ROLL_REACH / ELBOW_REACH
    elbow_low, elbow_high = ARM_LIMITS["RElbowRoll"]
    return float(np.clip(turned, low, high)), float(np.clip(elbow, elbow_low, elbow_high))


def grasp_angles(demo, aim=None, cube_dy: float = 0.0) -> list[list[float]]:
    """The demo's grasp as reach targets (joint angles), three per attempt: descend open, close, lift and show.

    ``aim`` (a ``DemonstrationAim``, optional) moves where the grasp closes (its shoulder roll) and the
    pose it shows the cube in; unset fields keep the demo's values and :data:`SHOW_POSE`. Its
    ``retry_rolls`` add one attempt each, closing at that roll (a retry after a lift nobody rewarded).
    ``cube_dy`` (m, world y: the cube's sideways offset from its nominal place) turns every attempt's descent and
    close towards it (:func:`turned_to`); 0 is the grasp of the nominal cube.
    """
    roll = demo.shoulder_roll if aim is None or aim.shoulder_roll is None else aim.shoulder_roll
    show = SHOW_POSE if aim is None or aim.show_pose is None else aim.show_pose
    pitch, elbow, show_roll = show
    rolls = [roll, *(() if aim is None else aim.retry_rolls)]
    targets = []
    for attempt in rolls:
        attempt_roll, attempt_elbow = turned_to(demo, attempt, cube_dy) if cube_dy else (attempt, demo.elbow_roll)
        targets += [[demo.grasp_pitch, attempt_elbow, demo.open_hand, attempt_roll],
                    [demo.grasp_pitch, attempt_elbow, demo.closed_hand, attempt_roll],
                    [pitch, elbow, demo.closed_hand, show_roll]]
    return targets


def grasp_cycle(demo, arm, aim=None, margin: float = 0.0, cube_dy: float = 0.0) -> list[list[float]]:
    """The grasp as normalised actions in ``arm.action_mode`` (``reach`` or ``delta``); ``arm`` is an
    ArmConfig, ``aim`` an optional ``DemonstrationAim`` (reach only). A target outside ``arm.ranges`` is an error,
    except where ``cube_dy`` (:func:`grasp_angles`) turns it: that one is brought within them (as far as the arm may go).
    ``margin`` is ``env.action_margin``: the actions are the commands / (1 + margin), which the env widens back."""
    aimed = aim is not None and (aim.shoulder_roll is not None or aim.show_pose is not None or bool(aim.retry_rolls)
                                 or aim.track_cube)
    if arm.action_mode == "delta":
        if aimed:
            raise ValueError("policy.demonstrations.aim needs arm.action_mode reach (the delta grasp is fixed)")
        return [[float(x) / (1.0 + margin) for x in c] for c in DELTA_GRASP]
    if arm.action_mode != "reach":
        raise ValueError(f"demonstrations need arm.action_mode reach or delta, got {arm.action_mode!r}")
    low, high = map(np.array, arm.bounds())
    cycle = []
    nominal = grasp_angles(demo, aim)
    for index, angles in enumerate(grasp_angles(demo, aim, cube_dy)):
        if angles != nominal[index]:  # turned to the cube: within the arm's ranges
            angles = [float(x) for x in np.clip(angles, low, high)]
        outside = [f"{joint} {angle:g} not in [{lo:g}, {hi:g}]"
                   for joint, angle, lo, hi in zip(ARM_JOINTS, angles, low, high) if not lo <= angle <= hi]
        if outside:
            raise ValueError("policy.demonstrations.aim / demo: grasp target outside arm.ranges: " + ", ".join(outside))
        command = 2.0 * (np.asarray(angles) - low) / (high - low) - 1.0
        cycle.append([round(float(x) / (1.0 + margin), 6) for x in command])
    return cycle


@dataclass(frozen=True)
class GraspAimer:
    """The demonstrator's grasp for one episode: :func:`grasp_cycle` of the nominal cube, or, when ``aim.track_cube``
    is on, turned to where the demo's cube lies (the teleoperator's view: ``PepperGrabLiftEnv.cube_offset``, read
    from the simulator by the demonstrator only). ``demo``, ``arm``, ``aim``: DemoConfig, ArmConfig,
    DemonstrationAim; ``margin``: ``env.action_margin``."""

    demo: object
    arm: object
    aim: object
    margin: float = 0.0

    @property
    def tracks_cube(self) -> bool:
        return bool(self.aim is not None and self.aim.track_cube)

    def cycle(self, cube_dy: float = 0.0) -> list[list[float]]:
        """The commands for a cube ``cube_dy`` m sideways of its nominal place (ignored unless it tracks the cube)."""
        return grasp_cycle(self.demo, self.arm, self.aim, self.margin, cube_dy if self.tracks_cube else 0.0)

    def cycle_in(self, env) -> list[list[float]]:
        """The commands for the episode ``env`` (a Gymnasium env, wrapped or not) has just reset to."""
        if not self.tracks_cube:
            return self.cycle()
        return self.cycle(env.unwrapped.cube_offset(self.demo.cube)[1])


@dataclass
class Demonstrations:
    """What :func:`collect` played: its size, and the (observation, action) pairs to clone."""

    episodes: int
    steps: int
    predicted_successes: int
    observations: np.ndarray
    actions: np.ndarray

    def summary(self) -> dict:
        return {"episodes": self.episodes, "steps": self.steps, "predicted_successes": self.predicted_successes,
                "cloned_pairs": int(len(self.actions))}


def noisy_commands(cycle: np.ndarray, positions: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """The commands at ``positions`` of ``cycle`` (repeated from its start), each plus N(0, sigma) noise, clipped to
    [-1, 1]: one row per position, float32."""
    return with_noise(cycle[positions % len(cycle)], sigma, rng)


def with_noise(commands: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """``commands`` (one row each) plus N(0, sigma) noise, clipped to [-1, 1], float32."""
    noise = rng.normal(0.0, sigma, commands.shape)
    return np.clip(commands + noise, -1.0, 1.0).astype(np.float32)


class ScriptedDemonstrator:
    """The demonstrator as a policy, for the ``scripted`` control of the test episodes: every episode replays
    ``cycle`` (:func:`grasp_cycle`) from its start, each command plus N(0, ``sigma``) noise clipped to [-1, 1]
    (``sigma`` 0: the clean grasp), exactly as :func:`collect` plays a demonstration. It reads no observation:
    it plays the teleoperator, and its noise is seeded per episode from (``noise_seed``, the episode's seed), so
    the control is the same whatever ran before. :func:`pepperlift.rl.evaluation.run_episode` calls
    :meth:`start_episode` at each reset. With ``aimer`` and ``env`` (an aimer that tracks the cube), each episode's
    cycle is ``aimer.cycle_in(env)``: the grasp turned to that episode's cube."""

    def __init__(self, cycle: list[list[float]], sigma: float, noise_seed: int, aimer: GraspAimer | None = None,
                 env=None) -> None:
        if not cycle:
            raise ValueError("ScriptedDemonstrator needs a grasp cycle of at least one command")
        if sigma < 0:
            raise ValueError(f"ScriptedDemonstrator: sigma must be >= 0, got {sigma}")
        if aimer is not None and aimer.tracks_cube and env is None:
            raise ValueError("ScriptedDemonstrator: an aimer that tracks the cube needs the env it plays in")
        self.cycle, self.sigma, self.noise_seed = np.asarray(cycle, dtype=np.float32), float(sigma), int(noise_seed)
        self.aimer, self.env = (aimer, env) if aimer is not None and aimer.tracks_cube else (None, None)
        self.position, self.rng = 0, np.random.default_rng([self.noise_seed, 0])

    def start_episode(self, seed: int) -> None:
        self.position, self.rng = 0, np.random.default_rng([self.noise_seed, int(seed)])
        if self.aimer is not None:
            self.cycle = np.asarray(self.aimer.cycle_in(self.env), dtype=np.float32)

    def predict(self, observation, deterministic: bool = True):
        action = noisy_commands(self.cycle, np.array([self.position]), self.sigma, self.rng)[0]
        self.position += 1
        return action, None


def collect(model, vec_env, cycle: list[list[float]], episodes: int, sigma: float,
            rng: np.random.Generator, max_steps: int | None = None,
            cycle_for: Callable[[int], list[list[float]]] | None = None) -> Demonstrations:
    """Play ``episodes`` noisy grasp demonstrations in ``vec_env`` into ``model.replay_buffer``.

    Each env repeats ``cycle`` from its start until its episode ends; every command gets N(0, sigma)
    noise, clipped to [-1, 1]. The pairs of episodes that the reward model ended are returned for cloning.
    Playing stops early once ``max_steps`` transitions are in the buffer (episodes still open then are
    left unfinished there, as a truncation; they are not cloned). ``cycle_for(i)``, when given, is env ``i``'s
    cycle for the episode it has just reset to (:func:`tracking_cycles`), asked at every episode's start.
    """
    n_envs = vec_env.num_envs
    observations = vec_env.reset()
    cycles = [np.asarray(cycle if cycle_for is None else cycle_for(i), dtype=np.float32) for i in range(n_envs)]
    position = np.zeros(n_envs, dtype=int)
    open_pairs: list[list[tuple[np.ndarray, np.ndarray]]] = [[] for _ in range(n_envs)]
    kept: list[tuple[np.ndarray, np.ndarray]] = []
    finished = steps = successes = 0
    while finished < episodes and (max_steps is None or steps < max_steps):
        actions = with_noise(np.stack([c[p % len(c)] for c, p in zip(cycles, position)]), sigma, rng)
        new_observations, rewards, dones, infos = vec_env.step(actions)
        next_observations = np.array(new_observations, copy=True)
        for i, done in enumerate(dones):
            if done:  # the VecEnv already reset this env: the episode's last observation is in info
                next_observations[i] = infos[i]["terminal_observation"]
        model.replay_buffer.add(observations, next_observations, actions, rewards, dones, infos)
        steps += n_envs
        for i in range(n_envs):
            open_pairs[i].append((np.array(observations[i], copy=True), actions[i]))
            position[i] += 1
            if dones[i]:
                finished += 1
                if infos[i]["ended_on_success"]:
                    successes += 1
                    kept += open_pairs[i]
                open_pairs[i], position[i] = [], 0
                if cycle_for is not None:  # the env has reset already: its next episode's cube
                    cycles[i] = np.asarray(cycle_for(i), dtype=np.float32)
        observations = new_observations
    if not kept:
        raise RuntimeError(f"no demonstration of {finished} finished in {steps} steps ended on predicted success; "
                           "raise policy.demonstrations.episodes (or the cell's timesteps: demonstrations take at "
                           "most half) or lower its sigma")
    return Demonstrations(finished, steps, successes, np.stack([o for o, _ in kept]).astype(np.float32),
                          np.stack([a for _, a in kept]).astype(np.float32))


def tracking_cycles(aimer: GraspAimer, vec_env) -> Callable[[int], list[list[float]]] | None:
    """``collect``'s ``cycle_for`` for ``aimer`` in ``vec_env`` (SB3's, subprocess envs too): env ``i``'s grasp turned
    to its current cube; ``None`` when the aimer does not track the cube."""
    if not aimer.tracks_cube:
        return None
    return lambda i: aimer.cycle(vec_env.env_method("cube_offset", aimer.demo.cube, indices=[i])[0][1])


def pretrain(model, demos: Demonstrations, bc_steps: int, critic_steps: int, seed: int) -> dict:
    """Clone the demonstrations into the actor (``bc_steps`` full-batch Adam steps), copy it to the target
    actor, then fit the critic to the replay buffer for ``critic_steps`` SB3 updates with the actor frozen."""
    import torch as th
    from stable_baselines3.common.logger import Logger

    th.manual_seed(seed)
    observations, actions = th.as_tensor(demos.observations), th.as_tensor(demos.actions)
    # An optimiser of its own: SB3's actor optimiser keeps its Adam moments for the RL updates that follow.
    optimizer = th.optim.Adam(model.actor.parameters(), lr=model.lr_schedule(1.0))
    loss = th.zeros(())
    for _ in range(bc_steps):
        loss = ((model.actor(observations) - actions) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    model.actor_target.load_state_dict(model.actor.state_dict())
    if critic_steps:
        model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's update logs; before learn() it has no logger
        for parameter in model.actor.parameters():  # SB3's update then leaves the actor as it is
            parameter.requires_grad_(False)
        try:
            model.train(gradient_steps=critic_steps, batch_size=model.batch_size)
        finally:
            for parameter in model.actor.parameters():
                parameter.requires_grad_(True)
    return {"bc_loss": round(float(loss.detach()), 6), "bc_steps": bc_steps, "critic_steps": critic_steps}
