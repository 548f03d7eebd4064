"""The smallest Python controller that levitates the rotor.

A PD law per axis written in forces and torques: the wrench `[Fx, Fy, Fz, τx, τy]`
pushes the pose `(x, y, z, θx, θy)` back to the centre, with the rotor's weight added
to Fz (gravity feed-forward); `Machine.currents` turns it into the six lateral
currents and the axial imbalance. The velocities are first-order filtered
differences of the pose. No integral action: a constant load leaves an offset of
load / KP.

    maglev run --duration 0.5 --controller-cmd "python3 examples/python/hover.py"
"""

import math
import os
import sys

try:
    import maglev_sdk
except ImportError:  # not installed: use the SDK of this checkout
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "sdk", "python"))
    import maglev_sdk

# Stiffness and damping per axis: N/m and N·s/m for x, y, z; N·m/rad and N·m·s/rad for θx, θy.
KP = (160_000.0, 160_000.0, 160_000.0, 25_000.0, 25_000.0)
KD = (3_000.0, 3_000.0, 3_000.0, 400.0, 400.0)
# Cut-off of the velocity filter, Hz.
VELOCITY_FILTER_HZ = 1000.0


class Hover:
    """A PD controller per axis with gravity feed-forward."""

    def setup(self, ctx: maglev_sdk.Context) -> None:
        """Takes the machine and the period from the run (before any port exists)."""
        self.machine = ctx.machine
        self.dt = ctx.period_s
        self.alpha = self.dt / (self.dt + 1.0 / (2.0 * math.pi * VELOCITY_FILTER_HZ))
        self.previous = None
        self.velocity = [0.0] * 5
        self.command = maglev_sdk.ActuatorCommand()
        self.command.controller_id = os.getpid()

    def step(self, frame: maglev_sdk.SensorFrame) -> maglev_sdk.ActuatorCommand:
        """The command answering one sensor frame."""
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
    hover = Hover()
    maglev_sdk.run(hover.step, setup=hover.setup, name="python hover")
