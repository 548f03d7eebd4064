"""A Python controller of the second machine, the passive magnetic-bearing motor.

Velocity feedback to the active radial damper, the law of the built-in controller
(`maglev_controller::mb`): the rotor axis at the actuator plane is interpolated
between the two probe planes, differentiated at the control rate, low-passed
(first order), and the force is -GAIN * velocity, limited in magnitude. It raises
the passive machine's damping ratio (0.0655) to about 0.14 after the documented
impulse. The probe and actuator planes and the force limit come from the machine
description the launcher writes (`MAGLEV_MACHINE`).

    maglev run --config deploy/mb-motor.toml --controller-cmd "python3 examples/python/mb_damper.py"
"""

import math
import os
import sys

try:
    import maglev_sdk
except ImportError:  # not installed: use the SDK of this checkout
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "sdk", "python"))
    import maglev_sdk

# Velocity-feedback gain, N·s/m (the built-in controller's default).
GAIN = 4.0
# Cut-off of the velocity low-pass, Hz.
CUTOFF_HZ = 200.0


class Damper:
    """Velocity feedback from the probes to the active damper."""

    def setup(self, ctx: maglev_sdk.Context) -> None:
        """Takes the geometry and the period from the run (before any port exists)."""
        m = ctx.machine_json
        if m.get("machine") != "mb-motor":
            raise RuntimeError("mb_damper.py is a controller of the mb-motor machine")
        ls = float(m["probe_offset_m"])
        plane = float(m["actuator_offset_m"])
        self.limit = float(m["force_limit_n"])
        self.wu = (plane + ls) / (2.0 * ls)
        self.wl = 1.0 - self.wu
        self.dt = ctx.period_s
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * CUTOFF_HZ * self.dt)
        self.last = None
        self.v = [0.0, 0.0]
        self.command = maglev_sdk.MbDamperCommand()
        self.command.controller_id = 2

    def step(self, frame: maglev_sdk.MbSensorFrame) -> maglev_sdk.MbDamperCommand:
        """The command answering one sensor frame."""
        p = frame.probes_m
        x = (self.wu * p[0] + self.wl * p[2], self.wu * p[1] + self.wl * p[3])
        cmd = self.command
        if not all(math.isfinite(c) for c in x):
            cmd.damper_force_n[0] = cmd.damper_force_n[1] = 0.0
            cmd.status = maglev_sdk.STATUS_BAD_INPUT | maglev_sdk.STATUS_SAFE_STATE
            return cmd
        cmd.status = 0
        if self.last is None:
            # The first frame only sets the position: +0.0 N, as the built-in
            # answers (-GAIN * 0.0 would be -0.0, another bit pattern on the wire).
            self.last = x
            cmd.damper_force_n[0] = cmd.damper_force_n[1] = 0.0
            return cmd
        for i in range(2):
            raw = (x[i] - self.last[i]) / self.dt
            self.v[i] += self.alpha * (raw - self.v[i])
        self.last = x
        fx, fy = -GAIN * self.v[0], -GAIN * self.v[1]
        mag = math.hypot(fx, fy)
        if mag > self.limit:
            k = self.limit / mag
            fx, fy = fx * k, fy * k
            cmd.status = maglev_sdk.STATUS_SATURATED
        cmd.damper_force_n[0] = fx
        cmd.damper_force_n[1] = fy
        return cmd


if __name__ == "__main__":
    d = Damper()
    maglev_sdk.run(d.step, d.setup, "mb_damper.py",
                   sensor_type=maglev_sdk.MbSensorFrame, command_type=maglev_sdk.MbDamperCommand)
