"""@NAME@: a maglev-rt controller of the cone machine (written by `maglev new controller`).

A PD law per axis in forces and torques with the rotor's weight added to Fz; the
SDK's `Machine` turns the wrench into currents.

    maglev run --controller-cmd "python3 @DIR@/controller.py"
"""

import math
import sys

try:
    import maglev_sdk
except ImportError:  # not installed: the SDK of the checkout that wrote this file
    sys.path.insert(0, "@ROOT@/sdk/python")
    import maglev_sdk

# Stiffness and damping per axis: N/m and N·s/m for x, y, z; N·m/rad and N·m·s/rad for θx, θy.
KP = (160_000.0, 160_000.0, 160_000.0, 25_000.0, 25_000.0)
KD = (3_000.0, 3_000.0, 3_000.0, 400.0, 400.0)
VELOCITY_FILTER_HZ = 1000.0


class Law:
    """The controller: `setup` once before any port opens, `step` every frame."""

    def setup(self, ctx: maglev_sdk.Context) -> None:
        self.machine = ctx.machine
        self.dt = ctx.period_s
        self.alpha = self.dt / (self.dt + 1.0 / (2.0 * math.pi * VELOCITY_FILTER_HZ))
        self.previous = None
        self.velocity = [0.0] * 5
        self.command = maglev_sdk.ActuatorCommand()
        self.command.controller_id = 1

    def step(self, frame: maglev_sdk.SensorFrame) -> maglev_sdk.ActuatorCommand:
        pose = self.machine.pose(frame)
        previous = self.previous if self.previous is not None else pose
        self.previous = pose
        v = self.velocity
        wrench = [0.0] * 5
        for i in range(5):
            v[i] += self.alpha * ((pose[i] - previous[i]) / self.dt - v[i])
            wrench[i] = -KP[i] * pose[i] - KD[i] * v[i]
        wrench[2] += self.machine.weight_n
        lateral, axial, limited = self.machine.currents(wrench)
        cmd = self.command
        cmd.control_currents_a[:] = lateral
        cmd.axial_imbalance_a = axial
        cmd.status = maglev_sdk.STATUS_CURRENT_LIMITED if limited else 0
        return cmd


if __name__ == "__main__":
    law = Law()
    maglev_sdk.run(law.step, setup=law.setup, name="@NAME@")
