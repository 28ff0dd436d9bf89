"""The bare PyBullet loop every benchmark measures against: motor commands and the substeps of
one control step on one snake's body, nothing read back and no Python around it."""

from __future__ import annotations

import pybullet


def bare_control_step(body, targets: list[float]):
    """One control step of `body` (a `snake_trl.sim.body.Body`): the same commands and substeps
    `SnakeBatch.step` sends, without its reads, metering, observation or reward."""
    pybullet.setJointMotorControlArray(
        body.body,
        body.joint_ids,
        pybullet.POSITION_CONTROL,
        targetPositions=targets,
        forces=body.forces,
        physicsClientId=body.cid,
    )
    for _ in range(body.config.substeps):
        pybullet.stepSimulation(physicsClientId=body.cid)
