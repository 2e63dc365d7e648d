"""The PyBullet world at 500 Hz: a UR7e on a pedestal beside a patient bed, the patient, contact, sensor, cameras.

Frames: world z up, the bed along world x, its top at ``BED_TOP_M``. The torso frame (twin/spec.py) has the
world's axes and sits on the bed top, shifted along x by the lying position (and a mid-scan patient shift).
The robot is commanded like a UR: joint position targets (servoj, with a velocity feed-forward) or joint
velocity targets (speedj), tracked by PyBullet's motors under the datasheet torque limits.
"""

from __future__ import annotations

import os

import numpy as np
import pybullet as pb

from twin.breathing import Breathing
from twin.contact import ContactModel, ContactState
from twin.flange_ft import FlangeFTConfig, FlangeFTSensor
from twin.kinematics import HOME_Q, JOINT_NAMES, URDF_PATH, RobotKinematics
from twin.probe import DEFAULT_PROBE
# re-exported: RobotState and the room (twin/scene.py) live in modules of their own; callers import them from here
from twin.robot_state import RobotState
from twin.scene import (BED_SIZE_M, BED_TOP_M, SIDE_CAMERA, T_WORLD_BASE, WRIST_CAMERA_FOV_DEG,  # noqa: F401
                        add_patient, add_static_bodies, render_camera, tool_inertia)
from twin.sensors import FTSensor, FTSensorConfig
from twin.spec import DEFAULT_CAMERA_SIZE, LYING_POSITIONS, SIM_DT

_KP, _KD = [0.6] * 6, [1.0] * 6  # the servo's position and velocity gains (PyBullet's motor)
MAX_CACHED_SKINS = 64  # skin meshes kept loaded across resets; one more rebuilds the scene (which frees them)
MAX_FACE_SPEED_M_S = 3.0  # bound on the probe face speed at the UR7e's 180°/s joint limit (0.85 m reach × π rad/s ≈ 2.7 m/s)


def _floats(values) -> list[float]:
    """A joint vector as the list of Python floats PyBullet parses fastest."""
    return values.tolist() if isinstance(values, np.ndarray) and values.dtype == np.float64 \
        else np.asarray(values, float).tolist()


class ScannerWorld:
    """The twin's physics. One PyBullet DIRECT client per instance.

    Args:
        camera_size: default (height, width) of the RGB cameras.
        sensor: FT 300-S noise model.
    """

    def __init__(self, camera_size: tuple[int, int] = DEFAULT_CAMERA_SIZE, sensor: FTSensorConfig | None = None):
        from twin.threads import single_blas_thread

        single_blas_thread()  # small arrays: BLAS threads only cost (twin/threads.py)
        self.client = pb.connect(pb.DIRECT)
        self.camera_size = tuple(camera_size)
        self.sensor_config = sensor or FTSensorConfig()
        self.flange_config = FlangeFTConfig()
        self.kin = RobotKinematics()
        self._effort = self.kin.effort_limit.tolist()
        self._joints_tick = -1  # the tick the joints were last read at
        self._fast = None  # the compiled tick (FORCEU_TICK=compiled, twin/fast/world.py) or the Python one
        from twin.fast import compiled

        if compiled():
            from twin.fast.world import FastTick

            self._fast = FastTick(self, T_WORLD_BASE)
        self.probe = DEFAULT_PROBE
        self.subject = None
        self._robot = None
        self._skins: dict = {}
        self.rebuilds = 0  # full scene builds so far (the first reset, forced ones, skin-cache overflows)

    # ------------------------------------------------------------------ setup
    def reset(self, seed: int = 0, subject=0, lying_position: str = "nominal", breathing: str = "normal",
              q0: np.ndarray | None = None, rebuild: bool = False) -> None:
        """Set the scene up for an episode; the same arguments give a bit-identical trajectory.

        The first call builds the PyBullet scene; later calls reuse it — the robot and the static bed stay
        loaded, the patient's skin is swapped (its visual mesh cached per skin shape), the joints, motors,
        sensor, contact and clock start afresh — which gives the same trajectory, bit for bit, as a freshly
        built world (tests/twin/test_twin_world_reuse.py) in about a twentieth of a rebuild's time
        (``forceu bench --only setup``). ``rebuild`` forces a full rebuild (``resetSimulation``), as happens by
        itself once :data:`MAX_CACHED_SKINS` skins are cached.

        Args:
            seed: seeds the sensor noise and the breathing phase.
            subject: a subject id (twin.anatomy.make_subject) or a subject object with ``shape`` and ``tissue``.
            lying_position: one of LYING_POSITIONS (offset of the body along the bed).
            breathing: ``none``, ``normal`` or ``deep``.
            q0: initial joint positions (default HOME_Q).
            rebuild: rebuild the PyBullet scene from scratch.
        """
        if lying_position not in LYING_POSITIONS:
            raise ValueError(f"unknown lying position {lying_position!r}; valid: {', '.join(LYING_POSITIONS)}")
        if isinstance(subject, (int, np.integer)):
            from twin.anatomy import make_subject

            subject = make_subject(int(subject))
        breathing_mode = Breathing(mode=breathing)  # validates before the scene is touched
        self.subject = subject
        self.rng = np.random.default_rng(seed)
        self.breathing = Breathing(mode=breathing_mode.mode, phase_rad=float(self.rng.uniform(0, 2 * np.pi)))
        self._set_torso_offset(np.array([LYING_POSITIONS[lying_position], 0.0, BED_TOP_M]))
        self.t_s = 0.0
        self._tick = 0
        self._tip_state, self._tip_state_tick = None, -1  # the probe tip's link state fetched with an FT sample
        if rebuild or self._robot is None or len(self._skins) >= MAX_CACHED_SKINS:
            self._build_scene()
            self.rebuilds += 1
        else:
            pb.removeBody(self._patient, physicsClientId=self.client)
        self._patient = add_patient(self.client, self._skins, subject.shape, self.torso_offset)
        self._reset_robot(HOME_Q if q0 is None else np.asarray(q0, float))
        self.contact_model = ContactModel(subject.shape, subject.tissue, self.probe, SIM_DT)
        self.contact = ContactState(False, -1.0, 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
        tool_mass, tool_com = tool_inertia()
        self.ft = FTSensor(self.sensor_config, tool_mass, tool_com, self.rng)
        # the flange sensor's own generator: the FT 300-S's stream and the breathing phase stay as they were
        self.flange = FlangeFTSensor(self.flange_config, tool_mass, tool_com, np.random.default_rng([seed, 500]))
        self._wrench = np.zeros(6)
        self._skip_ticks = 0
        self._read_joints()
        self._read_sensor(at_rest=True)

    def _reset_robot(self, q0: np.ndarray) -> None:
        """Joints at ``q0`` at rest, the servo holding them (every motor parameter set, whatever the last
        episode commanded)."""
        c = self.client
        for i, j in enumerate(self._arm_joints):
            pb.resetJointState(self._robot, j, float(q0[i]), 0.0, physicsClientId=c)
        self.command(q=q0)

    def _build_scene(self) -> None:
        """A fresh PyBullet scene: the robot on its pedestal and the bed (the patient comes with each reset)."""
        c = self.client
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setTimeStep(SIM_DT, physicsClientId=c)
        pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1, numSolverIterations=10, physicsClientId=c)
        self._skins: dict = {}  # skin shape -> PyBullet visual shape id (gone with resetSimulation)
        self._robot = pb.loadURDF(str(URDF_PATH), T_WORLD_BASE[:3, 3].tolist(), [0, 0, 0, 1], useFixedBase=True,
                                  flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
        names = [pb.getJointInfo(self._robot, i, physicsClientId=c)[1].decode()
                 for i in range(pb.getNumJoints(self._robot, physicsClientId=c))]
        link_names = [pb.getJointInfo(self._robot, i, physicsClientId=c)[12].decode() for i in range(len(names))]
        self._arm_joints = [names.index(n) for n in JOINT_NAMES]
        self._links = {n: i for i, n in enumerate(link_names)}
        self._ft_joint = names.index("ft_sensor_joint")
        self._tip = self._links["probe_tip"]
        self._ft_link = self._links["ft_sensor"]
        self._sensor_and_tip = [self._ft_link, self._tip]
        self._arm_and_ft_joints = [*self._arm_joints, self._ft_joint]
        pb.enableJointForceTorqueSensor(self._robot, self._ft_joint, 1, physicsClientId=c)
        for j in self._arm_joints:  # PyBullet's default link damping (0.04) would drag the arm
            pb.changeDynamics(self._robot, j, linearDamping=0, angularDamping=0, physicsClientId=c)
        # the robot has no PyBullet contact with the patient: the tissue force comes from ContactModel
        for link in range(-1, pb.getNumJoints(self._robot, physicsClientId=c)):
            pb.setCollisionFilterGroupMask(self._robot, link, 0, 0, physicsClientId=c)
        add_static_bodies(c)  # pedestal and bed

    # ------------------------------------------------------------------ geometry
    @property
    def T_world_torso(self) -> np.ndarray:
        """Pose of the torso frame in the world (a translation)."""
        T = np.eye(4)
        T[:3, 3] = self.torso_offset
        return T

    @property
    def T_base_torso(self) -> np.ndarray:
        """Pose of the torso frame in base_link."""
        return np.linalg.inv(T_WORLD_BASE) @ self.T_world_torso

    def shift_patient(self, dx_m: float, dy_m: float = 0.0, dz_m: float = 0.0) -> None:
        """Move the patient on the bed mid-episode (robustness scenarios; ``dz_m`` lifts the body, e.g. a cough)."""
        self._set_torso_offset(self.torso_offset + np.array([dx_m, dy_m, dz_m]))
        pb.resetBasePositionAndOrientation(self._patient, self.torso_offset.tolist(), [0, 0, 0, 1],
                                           physicsClientId=self.client)

    def _set_torso_offset(self, offset: np.ndarray) -> None:
        self.torso_offset = offset
        self._offset_xyz = tuple(float(v) for v in offset)

    def wall_lift_m(self) -> float:
        """Current breathing lift of the anterior abdominal wall [m]."""
        return self.breathing.displacement_m("wall", self.t_s)

    # ------------------------------------------------------------------ control
    def command(self, q: np.ndarray | None = None, qd: np.ndarray | None = None) -> None:
        """Joint targets like a UR: positions (servoj, ``qd`` as feed-forward) or velocities alone (speedj)."""
        if q is not None:
            if qd is None:
                pb.setJointMotorControlArray(self._robot, self._arm_joints, pb.POSITION_CONTROL,
                                             targetPositions=_floats(q), forces=self._effort, positionGains=_KP,
                                             velocityGains=_KD, physicsClientId=self.client)
            else:
                pb.setJointMotorControlArray(self._robot, self._arm_joints, pb.POSITION_CONTROL,
                                             targetPositions=_floats(q), targetVelocities=_floats(qd),
                                             forces=self._effort, positionGains=_KP, velocityGains=_KD,
                                             physicsClientId=self.client)
        elif qd is not None:
            pb.setJointMotorControlArray(self._robot, self._arm_joints, pb.VELOCITY_CONTROL,
                                         targetVelocities=_floats(qd), forces=self._effort,
                                         physicsClientId=self.client)
        else:
            raise ValueError("command needs joint positions q or velocities qd")

    def step(self, n: int = 1) -> None:
        """Advance ``n`` ticks of 2 ms: tissue force, physics, sensor."""
        c, robot, tip, period = self.client, self._robot, self._tip, self.ft.period_ticks
        for i in range(n):
            if self._skip_ticks > 0:  # far from the skin: the face cannot reach it before the next check
                self._skip_ticks -= 1
            else:
                self._contact_tick(robot, tip, c)
            pb.stepSimulation(physicsClientId=c)
            self._tick += 1
            self.t_s = self._tick * SIM_DT
            last = i == n - 1  # the last tick's sensor query brings the arm's joints along
            if self._tick % period == 0:
                self._read_sensor(with_joints=last)
            else:  # the flange reads every tick (the sensor's pose from the last FT sample: 8 ms at most)
                self._wrench = -np.array(self._reaction(last))
            self.flange.sample(self._wrench, self._R_world_sensor)
        if n < 1:  # no tick: the joints as they are
            self._read_joints()

    def _contact_tick(self, robot: int, tip: int, c: int) -> None:
        if self._fast is not None:
            return self._fast.contact_tick(robot, tip, c)
        ls = self._tip_state
        if ls is None or self._tip_state_tick != self._tick:  # not fetched with this tick's FT sample
            ls = pb.getLinkState(robot, tip, computeLinkVelocity=1, computeForwardKinematics=1, physicsClientId=c)
        R9 = pb.getMatrixFromQuaternion(ls[5])
        pos = ls[4]
        off = self._offset_xyz  # Python floats: numpy scalars would slow this path tenfold
        p_torso = (pos[0] - off[0], pos[1] - off[1], pos[2] - off[2])
        contact = self.contact_model.evaluate(R9, p_torso, None, self.wall_lift_m())
        if contact.in_contact:
            w, v = ls[7], ls[6]
            rx, ry, rz = (contact.point[0] - p_torso[0], contact.point[1] - p_torso[1], contact.point[2] - p_torso[2])
            v_point = (v[0] + w[1] * rz - w[2] * ry, v[1] + w[2] * rx - w[0] * rz, v[2] + w[0] * ry - w[1] * rx)
            contact = self.contact_model.friction(contact, v_point)
            pt = contact.point
            pb.applyExternalForce(robot, tip, contact.force, (pt[0] + off[0], pt[1] + off[1], pt[2] + off[2]),
                                  pb.WORLD_FRAME, physicsClientId=c)
        else:
            # the face moves at most MAX_FACE_SPEED per tick (joint speed limits), so skip exact checks until it could touch
            self._skip_ticks = int(max(0.0, -contact.indentation_m - 0.002) / (MAX_FACE_SPEED_M_S * SIM_DT))
        self.contact = contact

    def _read_sensor(self, at_rest: bool = False, with_joints: bool = False) -> None:
        """Take an FT sample. ``at_rest``: before any physics step PyBullet has no reaction yet, so the sample is
        the static load of the tool's weight (what the sensor reads on a still arm in free space).

        PyBullet answers every state query with a copy of the whole body's state, so one query serves several
        reads: the sensor link's pose comes with the probe tip's state (kept for the next tick's contact, the
        physics has not moved in between), and with ``with_joints`` the sensor joint's reaction with the arm's
        joint states.
        """
        if self._fast is not None:
            return self._fast.read_sensor(at_rest, with_joints)
        c, robot = self.client, self._robot
        sensor, tip = pb.getLinkStates(robot, self._sensor_and_tip, computeLinkVelocity=1,
                                       computeForwardKinematics=1, physicsClientId=c)
        self._tip_state, self._tip_state_tick = tip, self._tick
        R_world_sensor = self._R_world_sensor = np.array(pb.getMatrixFromQuaternion(sensor[5])).reshape(3, 3)
        if at_rest:
            self._wrench = self.ft.tool_gravity_wrench(R_world_sensor)
            self.flange.prime(self._wrench, R_world_sensor)
        else:
            # PyBullet reports the force the sensor body exerts on the tool; the tool loads the sensor with its negative
            self._wrench = -np.array(self._reaction(with_joints))
        self.ft.sample(self._wrench, R_world_sensor)

    def _reaction(self, with_joints: bool):
        """The sensor joint's reaction wrench (PyBullet's: the sensor body on the tool); ``with_joints``: from one
        query that also sets the arm's joint states."""
        if with_joints:
            states = pb.getJointStates(self._robot, self._arm_and_ft_joints, physicsClientId=self.client)
            self._set_joints(states[:6])
            return states[6][2]
        return pb.getJointState(self._robot, self._ft_joint, physicsClientId=self.client)[2]

    def _read_joints(self) -> None:
        self._set_joints(pb.getJointStates(self._robot, self._arm_joints, physicsClientId=self.client))

    def _set_joints(self, states) -> None:
        self._joints_tick = self._tick
        self.q = np.array([s[0] for s in states])
        self.qd = np.array([s[1] for s in states])

    # ------------------------------------------------------------------ observation
    def robot_state(self) -> RobotState:
        """The controllers' observation at the current tick."""
        # the pose through forward_and_jacobian (the same placement as kin.forward, bit for bit): its memo then
        # serves the supervisor and the controller, which ask for both at these joints
        T = self.kin.forward_and_jacobian(self.q)[0].copy()
        return RobotState(self.t_s, self.q.copy(), self.qd.copy(), self.ft.reading.copy(), T,
                          self.flange.reading.copy())

    @property
    def stage(self) -> int:
        """Ground-truth stage label: 1 when the probe face touches the skin, else 0."""
        return int(self.contact.in_contact)

    def link_pose(self, link: str) -> np.ndarray:
        """World pose of a robot link frame as PyBullet simulates it (for tests and cameras)."""
        ls = pb.getLinkState(self._robot, self._links[link], computeForwardKinematics=1, physicsClientId=self.client)
        T = np.eye(4)
        T[:3, :3] = np.array(pb.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
        T[:3, 3] = ls[4]
        return T

    def T_torso_probe(self) -> np.ndarray:
        """Current probe_tip pose in the torso frame."""
        return np.linalg.inv(self.T_world_torso) @ self.link_pose("probe_tip")

    def render_camera(self, name: str, size: tuple[int, int] | None = None) -> np.ndarray:
        """RGB image (h, w, 3) uint8 of the ``wrist`` or ``side`` camera (TinyRenderer, no shadows; twin/scene.py)."""
        T_wrist = self.link_pose("wrist_camera") if name == "wrist" else None
        return render_camera(self.client, name, size or self.camera_size, T_wrist)

    # ------------------------------------------------------------------ helpers
    def ik_torso(self, T_torso_probe: np.ndarray, q0: np.ndarray | None = None):
        """IK for a probe pose given in the torso frame (elbow kept within ±π)."""
        return self.kin.ik(self.T_base_torso @ T_torso_probe, "probe_tip", q0=self.q if q0 is None else q0)

    def place_probe(self, T_torso_probe: np.ndarray, force_n: float = 5.0, settle_ticks: int = 100,
                    corrections: int = 3) -> bool:
        """Teleport the arm so the probe presses with about ``force_n`` at a skin pose, then settle.

        The first placement uses the tissue law's indentation for ``force_n``; the breathing lift of the wall
        and the tilt of the face against the skin change the real indentation, so up to ``corrections`` passes
        move the probe along its axis by the force error over the local stiffness. Returns IK success.
        """
        tissue = self.subject.tissue
        depth = tissue.indentation_for(force_n) if force_n > 0 else -0.005  # lifted 5 mm
        result = None
        for attempt in range(1 + (corrections if force_n > 0 else 0)):
            if attempt:
                error = force_n - self.contact.normal_force_n
                if abs(error) < 0.1:
                    break
                current = max(self.contact.indentation_m, 0.0)
                depth += error / tissue.stiffness(current) if self.contact.in_contact else 0.002
            T = T_torso_probe.copy()
            T[:3, 3] = T[:3, 3] + depth * T[:3, 2]
            result = self.ik_torso(T, q0=None if result is None else result.q)
            for i, j in enumerate(self._arm_joints):
                pb.resetJointState(self._robot, j, float(result.q[i]), 0.0, physicsClientId=self.client)
            self._tip_state = None  # the joints moved without a step
            self.contact_model.reset()
            self._skip_ticks = 0
            self.command(q=result.q)
            self.step(settle_ticks)
        return bool(result.success)

    def close(self) -> None:
        """Disconnect the PyBullet client."""
        if self.client is not None and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = None

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown
            pass


_PROCESS_WORLDS: dict[tuple, ScannerWorld] = {}


def process_world(camera_size: tuple[int, int] = DEFAULT_CAMERA_SIZE,
                  sensor: FTSensorConfig | None = None) -> ScannerWorld:
    """This process's world for a configuration: built on the first call, the same instance afterwards.

    For runners that play many episodes in one process (a pool worker, a DAgger collector): pass it as the
    episode's world and each episode's ``reset`` reuses the loaded scene instead of rebuilding it. Keyed by the
    process id as well, so a forked worker builds its own rather than sharing its parent's PyBullet client; a
    closed world is replaced.

    Args:
        camera_size: the world's default (height, width) of the RGB cameras.
        sensor: the FT 300-S noise model (default ``FTSensorConfig()``).
    """
    pid = os.getpid()
    for key in [k for k in _PROCESS_WORLDS if k[0] != pid]:  # inherited from a parent process
        del _PROCESS_WORLDS[key]
    key = (pid, tuple(int(v) for v in camera_size), sensor or FTSensorConfig())
    world = _PROCESS_WORLDS.get(key)
    if world is None or world.client is None:
        world = _PROCESS_WORLDS[key] = ScannerWorld(camera_size, sensor)
    return world
