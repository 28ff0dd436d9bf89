"""One snake's body in its own PyBullet DIRECT client, and the physics helpers the batch uses."""

from __future__ import annotations

import operator
import os
import sys
import threading
from contextlib import contextmanager, suppress

import numpy as np

from snake_trl.sim.config import GRAVITY, SnakeConfig

_SILENCING = threading.Lock()


@contextmanager
def _silenced(*fds: int):
    """Point file descriptors at /dev/null: PyBullet's C code prints a banner on import and
    "argv[0]=" on every connect, which no option turns off. A descriptor that is closed (a
    command run with ``>&-``) has nothing to silence, and is left closed. One thread at a time:
    two interleaved would restore /dev/null for good."""
    with _SILENCING:
        saved = {}
        for fd in fds:
            with suppress(OSError):
                saved[fd] = os.dup(fd)
        null = os.open(os.devnull, os.O_WRONLY)
        try:
            for fd in saved:
                os.dup2(null, fd)
            yield
        finally:
            for fd, copy in saved.items():
                os.dup2(copy, fd)
                os.close(copy)
            os.close(null)


with _silenced(1, 2):
    import pybullet
    from pybullet_utils.bullet_client import BulletClient


def substep_power(torque: np.ndarray, start_velocity: np.ndarray, velocity: np.ndarray):
    """Motor power (..., substeps, joints) in W: each substep's applied torque times the joint's
    mean velocity over that substep, the midpoint of its start and end velocities. Over a step,
    ``tau * (v0 + v1) / 2 * dt = I (v1^2 - v0^2) / 2``: the work equals the change of kinetic
    energy, which the end-of-substep velocity alone overstates. `start_velocity` (..., joints)
    is the velocity before the first substep."""
    start = np.concatenate([np.asarray(start_velocity)[..., None, :], velocity[..., :-1, :]], -2)
    return torque * 0.5 * (start + velocity)


def yaw(quaternions: np.ndarray) -> np.ndarray:
    x, y, z, w = (quaternions[..., i] for i in range(4))
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def norms(vectors: np.ndarray) -> np.ndarray:
    """Each row's Euclidean norm, rounded as `np.linalg.norm` rounds one vector."""
    return np.array([np.linalg.norm(v) for v in vectors])


def dots(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-by-row dot products, rounded as ``@`` rounds two vectors."""
    return np.array([float(x @ y) for x, y in zip(a, b, strict=True)])


_ANGLE_VELOCITY_TORQUE = operator.itemgetter(0, 1, 3)
"""From a PyBullet joint state: position, velocity and applied motor torque (not the forces)."""


class Body:
    """One snake in its own PyBullet DIRECT client: building it, stepping its physics, reading
    its links. Every snake has its own client, so no snake's rounding depends on another's."""

    def __init__(self, config: SnakeConfig):
        if not isinstance(config, SnakeConfig):
            raise TypeError(
                f"config={config!r:.60} is not accepted; accepted: a SnakeConfig "
                "(SnakeConfig(**fields) from a mapping)"
            )
        self.config = config
        sys.stdout.flush()
        with _silenced(1):
            self.client = BulletClient(connection_mode=pybullet.DIRECT)
        self.cid = self.client._client
        self.joint_ids = list(range(config.num_joints))
        self.forces = [config.motor_force] * config.num_joints
        self.body = None

    def close(self):
        if self.client is not None:
            self.client.disconnect()
            self.client = None

    def build(self, joint_angles: np.ndarray, target: np.ndarray):
        cfg, c = self.config, self.client
        c.resetSimulation()
        c.setGravity(0, 0, -GRAVITY)
        c.setPhysicsEngineParameter(
            fixedTimeStep=1.0 / cfg.physics_hz,
            numSubSteps=0,
            numSolverIterations=cfg.solver_iterations,
        )
        plane = c.createCollisionShape(pybullet.GEOM_PLANE)
        c.createMultiBody(0, plane)
        r, n = cfg.sphere_radius, cfg.num_joints
        shape = c.createCollisionShape(pybullet.GEOM_SPHERE, radius=r)
        look = c.createVisualShape(pybullet.GEOM_SPHERE, radius=r, rgbaColor=[0.9, 0.6, 0.2, 1])
        head = c.createVisualShape(pybullet.GEOM_SPHERE, radius=r, rgbaColor=[0.8, 0.1, 0.1, 1])
        self.body = c.createMultiBody(
            cfg.link_mass,
            shape,
            head,
            [0, 0, r],
            [0, 0, 0, 1],
            linkMasses=[cfg.link_mass] * n,
            linkCollisionShapeIndices=[shape] * n,
            linkVisualShapeIndices=[look] * n,
            linkPositions=[[0, 2 * r + cfg.link_gap, 0]] * n,
            linkOrientations=[[0, 0, 0, 1]] * n,
            linkInertialFramePositions=[[0, 0, 0]] * n,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
            linkParentIndices=list(range(n)),
            linkJointTypes=[pybullet.JOINT_REVOLUTE] * n,
            linkJointAxis=[[0, 0, 1]] * n,
        )
        for link in range(-1, n):
            c.changeDynamics(
                self.body,
                link,
                lateralFriction=cfg.lateral_friction,
                anisotropicFriction=list(cfg.anisotropic_friction),
            )
        for j, angle in zip(self.joint_ids, joint_angles, strict=True):
            c.resetJointState(self.body, j, float(angle))
        marker = c.createVisualShape(
            pybullet.GEOM_CYLINDER, radius=0.3, length=0.6, rgbaColor=[0.1, 0.8, 0.2, 1]
        )
        c.createMultiBody(0, -1, marker, [*target, 0.3])

    def physics(self, targets: list[float]) -> list[tuple]:
        """Command the joint targets, run the substeps; each substep's (angle, velocity, applied
        torque) per joint. PyBullet is called straight with the client id (no BulletClient
        indirection)."""
        cid, body, ids = self.cid, self.body, self.joint_ids
        pybullet.setJointMotorControlArray(
            body,
            ids,
            pybullet.POSITION_CONTROL,
            targetPositions=targets,
            forces=self.forces,
            physicsClientId=cid,
        )
        step, joint_states = pybullet.stepSimulation, pybullet.getJointStates
        out = []
        for _ in range(self.config.substeps):
            step(physicsClientId=cid)
            out.extend(map(_ANGLE_VELOCITY_TORQUE, joint_states(body, ids, physicsClientId=cid)))
        return out

    def links(self) -> tuple[list, list]:
        """Positions and orientations (quaternions) of every sphere, head first."""
        cid = self.cid
        pos, orn = pybullet.getBasePositionAndOrientation(self.body, physicsClientId=cid)
        links = pybullet.getLinkStates(self.body, self.joint_ids, physicsClientId=cid)
        return [pos, *(s[0] for s in links)], [orn, *(s[1] for s in links)]
