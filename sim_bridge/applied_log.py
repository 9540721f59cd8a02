"""The applied_log parameter: what the arm applied each step, written to a .npz at exit."""

import json

import mujoco
import numpy as np


class AppliedLog:
    """Record each physics step; :meth:`write` saves the rows to ``path``.

    A row: t [s sim time], the effort controller active, a fresh command (applied since the
    last step), the effort command [N m] (zeros while inactive or holding), the torque
    applied [N m] and the camera position b_t_c [m]. ``commands``: the intake
    (commands.CommandIntake, its ``fresh``); ``contract``: franka_contract.FrankaContract
    (the controller's state and the controller-manager events).
    """

    def __init__(self, path, phys, commands, contract, logger):
        self.path = path
        self.phys = phys
        self.commands = commands
        self.contract = contract
        self.logger = logger
        self._rows = []
        self._data = mujoco.MjData(phys.model)

    def step(self):
        """Step the physics once (lock held) and record what the arm applied."""
        ph = self.phys
        t = ph.time
        d = self._data
        d.qpos[:] = ph.data.qpos
        _, b_t_c = ph.camera_pose(d)
        active = self.contract.controller_active
        effort = ph.command if active and ph.command is not None and not ph.holding \
            else np.zeros(7)
        ph.step()
        self._rows.append(np.concatenate(
            ([t, float(active), float(self.commands.fresh)], effort, ph.applied, b_t_c)))
        self.commands.fresh = False

    def write(self):
        """Write the rows and the controller-manager events to the .npz."""
        rows = np.array(self._rows).reshape(-1, 20)
        np.savez(self.path, t=rows[:, 0], active=rows[:, 1] > 0.5,
                 fresh=rows[:, 2] > 0.5, effort=rows[:, 3:10], applied=rows[:, 10:17],
                 camera=rows[:, 17:20], events=json.dumps(self.contract.events))
        self.logger.info(f"applied_log: {len(rows)} steps written to {self.path}")
