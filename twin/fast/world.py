"""The world's compiled tick (``FORCEU_TICK=compiled``): the tip pose from the joints through Pinocchio, the tissue
contact and the F/T sample as numba kernels; PyBullet is asked only for what only it knows (the step, the joint
states with the sensor joint's reaction, the motor commands and the external force).

``ScannerWorld`` builds a :class:`FastTick` when the mode is compiled and hands its ``_contact_tick`` and
``_read_sensor`` to it. The tip pose: PyBullet's ``getLinkState`` (a copy of the whole body's state, ≈ 55k
instructions) is replaced by Pinocchio's FK + Jacobian at the measured joints, which ``robot_state`` computes at
the same joints in the same tick anyway (``RobotKinematics.forward_and_jacobian``'s memo), so it costs nothing
extra. It differs from PyBullet's link frame by up to 3e-8 m (PyBullet rounds it through single precision).
"""

from __future__ import annotations

import numpy as np
import pybullet as pb

from twin.body import TorsoShape
from twin.contact import ContactState
from twin.fast import writable
from twin.fast.kernels import ft_sample, sensor_rotation, world_contact_tick
from twin.probe import ConvexProbe

MAX_FACE_SPEED_M_S = 3.0  # as twin.world (the skip of far ticks)


def refresh_link_transform(robot: int, link: int, c: int) -> None:
    """Bring PyBullet's cached transform of ``link`` to the present joints (forward kinematics, ~9 us).

    ``applyExternalForce`` in the world frame takes its torque arm from that cache, which otherwise holds the pose
    of the last forward kinematics: a tick old, or fresh where something else (a camera's ``link_pose``) queried
    the body. Refreshed before every applied force, an episode no longer depends on what else looked at it, and
    the arm is the present one, as on the Python tick (whose ``getLinkState`` does the same)."""
    pb.getLinkState(robot, link, computeForwardKinematics=1, physicsClientId=c)


def contact_arrays(cm) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A ``ContactModel``'s constants as ``twin.fast.kernels.contact_tick`` takes them: the skin's (bulge_x,
    bulge_sigma, half_width, half_depth, bulge, centre_height), the probe's (half width, half sector, radius) and
    the tissue's (A, B, c, μ, v_s)."""
    s, t = cm.shape, cm.tissue
    return (np.array([s.bulge_x_m, s.bulge_sigma_m, s.half_width_m, s.half_depth_m, s.bulge_m, s.centre_height_m]),
            np.array([cm._half_w, cm._half_sector, cm._radius]),
            np.array([t.scale_n, t.rate_per_m, t.damping_s_per_m, t.friction, t.slip_speed_m_s]))


class FastTick:
    """The compiled tick of one world (its constants; the per-episode ones are looked up from the world)."""

    def __init__(self, world, t_world_base):
        from twin.kinematics import HOME_Q

        t_world_base = np.asarray(t_world_base)  # passed by twin.world: importing it here would be a cycle

        if not np.array_equal(t_world_base[:3, :3], np.eye(3)):
            raise ValueError("the compiled tick assumes the robot base is axis-aligned with the world")
        self.world = world
        self._base = t_world_base[:3, 3].copy()
        kin = world.kin
        T_tip, T_ft = kin.forward(HOME_Q, "probe_tip"), kin.forward(HOME_Q, "ft_sensor")
        self._R_tip_sensor = np.ascontiguousarray(T_tip[:3, :3].T @ T_ft[:3, :3])  # fixed: the tool is rigid
        self._st = np.zeros(5)
        self._out = np.zeros(12)
        self._base_off = np.zeros(3)
        self._offset = None  # the torso offset base_off was computed for
        self._model = None  # the ContactModel the constants below belong to

    def _constants(self, cm) -> bool:
        """Pack the contact model's constants; False when it has a skin or probe the kernel does not know."""
        self._model = cm
        if not isinstance(cm.shape, TorsoShape) or type(cm.probe).arc_support is not ConvexProbe.arc_support:
            self._sh = None
            return False
        self._sh, self._probe, self._tissue = contact_arrays(cm)
        return True

    def contact_tick(self, robot: int, tip: int, c: int) -> None:
        """``ScannerWorld._contact_tick`` on the compiled path."""
        w = self.world
        if w._joints_tick != w._tick or w._tip_state is None:  # the joints moved since they were read
            w._read_joints()
            w._tip_state = True
        T, J = writable(*w.kin.forward_and_jacobian(w.q))
        cm = w.contact_model
        if cm is not self._model:
            self._constants(cm)
        off = w.torso_offset
        if off is not self._offset:  # a reset or a patient shift
            self._offset, self._base_off = off, self._base - off
        if self._sh is None:  # a skin or probe of its own: the Python model at the Pinocchio pose
            return self._python_contact(T, J, T[:3, 3] + self._base_off, robot, tip, c)
        st, out = self._st, self._out
        st[0] = cm._last_indentation
        hint = cm._normal_hint
        if hint is None:
            st[1] = 0.0
        else:
            st[1], st[2], st[3], st[4] = 1.0, hint[0], hint[1], hint[2]
        world_contact_tick(T, J, w.qd, self._base_off, w.wall_lift_m(), self._sh, self._probe, self._tissue, cm.dt,
                           st, out)
        cm._last_indentation = st[0]
        cm._normal_hint = (st[2], st[3], st[4]) if st[1] > 0.5 else None
        o = out.tolist()
        point, normal = (o[6], o[7], o[8]), (o[9], o[10], o[11])
        if o[0] > 0.5:
            force = (o[3], o[4], o[5])
            refresh_link_transform(robot, tip, c)
            pb.applyExternalForce(robot, tip, force, (o[6] + off[0], o[7] + off[1], o[8] + off[2]),
                                  pb.WORLD_FRAME, physicsClientId=c)
            w.contact = ContactState(True, o[1], o[2], force, point, normal)
        else:
            w._skip_ticks = int(max(0.0, -o[1] - 0.002) / (MAX_FACE_SPEED_M_S * cm.dt))
            w.contact = ContactState(False, o[1], 0.0, (0.0, 0.0, 0.0), point, normal)

    def _python_contact(self, T, J, p, robot: int, tip: int, c: int) -> None:
        w = self.world
        R9 = tuple(T[:3, :3].reshape(9).tolist())
        px, py, pz = p.tolist()
        contact = w.contact_model.evaluate(R9, (px, py, pz), None, w.wall_lift_m())
        off = w._offset_xyz
        if contact.in_contact:
            v, om = (J @ w.qd).reshape(2, 3).tolist()
            rx, ry, rz = (contact.point[0] - px, contact.point[1] - py, contact.point[2] - pz)
            v_point = (v[0] + om[1] * rz - om[2] * ry, v[1] + om[2] * rx - om[0] * rz, v[2] + om[0] * ry - om[1] * rx)
            contact = w.contact_model.friction(contact, v_point)
            pt = contact.point
            refresh_link_transform(robot, tip, c)
            pb.applyExternalForce(robot, tip, contact.force, (pt[0] + off[0], pt[1] + off[1], pt[2] + off[2]),
                                  pb.WORLD_FRAME, physicsClientId=c)
        else:
            w._skip_ticks = int(max(0.0, -contact.indentation_m - 0.002) / (MAX_FACE_SPEED_M_S * w.contact_model.dt))
        w.contact = contact

    def read_sensor(self, at_rest: bool = False, with_joints: bool = False) -> None:
        """``ScannerWorld._read_sensor`` on the compiled path: one joint-state query gives the arm's joints and the
        sensor joint's reaction; the sensor's orientation is the tip's (Pinocchio) times the tool's fixed rotation."""
        w = self.world
        if at_rest:
            w._read_joints()
            reaction = None
        else:
            reaction = w._reaction(with_joints=True)
        w._tip_state = True
        T, _ = writable(*w.kin.forward_and_jacobian(w.q))
        R_world_sensor = w._R_world_sensor = np.empty((3, 3))
        sensor_rotation(T, self._R_tip_sensor, R_world_sensor)
        ft = w.ft
        if reaction is None:
            w._wrench = ft.tool_gravity_wrench(R_world_sensor)
            flange = getattr(w, "flange", None)  # the flange F/T channel, where the world models one
            if flange is not None:
                flange.prime(w._wrench, R_world_sensor)
        else:
            w._wrench = -np.array(reaction)
        self.sample(ft, w._wrench, R_world_sensor)

    @staticmethod
    def sample(ft, true_wrench: np.ndarray, R_world_sensor: np.ndarray) -> np.ndarray:
        """``FTSensor.sample`` with its arithmetic compiled (the same draws from the episode's generator)."""
        c = ft.config
        if c.drift_n_per_s:
            ft._bias[:3] += ft.rng.normal(0.0, c.drift_n_per_s * np.sqrt(ft.period_ticks / ft_rate_hz()), 3)
        noise = ft.rng.standard_normal(6)
        raw, held = np.empty(6), np.empty(6)
        ft_sample(np.asarray(true_wrench, float), noise, ft._noise_scale, ft._bias, ft._resolution, ft._range,
                  R_world_sensor, float(ft.tool_mass), ft.tool_com, raw, held)
        ft.raw, ft._held = raw, held
        if ft.fault is not None:
            ft._held = np.asarray(ft.fault(held), float)
        return ft._held


def ft_rate_hz() -> int:
    """The simulation rate the sensor's drift is scaled with (``twin.sensors``' SIM_HZ)."""
    from twin.spec import SIM_HZ

    return SIM_HZ
