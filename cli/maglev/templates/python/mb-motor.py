"""@NAME@: a maglev-rt controller of the MB motor (written by `maglev new controller`).

Velocity feedback to the active radial damper: the rotor axis at the actuator
plane from the two probe planes, differentiated, low-passed, and the force is
-GAIN * velocity within the force limit.

    maglev run --config @ROOT@/deploy/mb-motor.toml --controller-cmd "python3 @DIR@/controller.py"
"""

import math
import sys

try:
    import maglev_sdk
except ImportError:  # not installed: the SDK of the checkout that wrote this file
    sys.path.insert(0, "@ROOT@/sdk/python")
    import maglev_sdk

GAIN = 4.0  # N·s/m
CUTOFF_HZ = 200.0


class Law:
    """The controller: `setup` once before any port opens, `step` every frame."""

    def setup(self, ctx: maglev_sdk.Context) -> None:
        m = ctx.machine_json
        ls = float(m["probe_offset_m"])
        self.wu = (float(m["actuator_offset_m"]) + ls) / (2.0 * ls)
        self.limit = float(m["force_limit_n"])
        self.dt = ctx.period_s
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * CUTOFF_HZ * self.dt)
        self.last = None
        self.v = [0.0, 0.0]
        self.command = maglev_sdk.MbDamperCommand()
        self.command.controller_id = 1

    def step(self, frame: maglev_sdk.MbSensorFrame) -> maglev_sdk.MbDamperCommand:
        p = frame.probes_m
        wu, wl = self.wu, 1.0 - self.wu
        x = (wu * p[0] + wl * p[2], wu * p[1] + wl * p[3])
        cmd = self.command
        cmd.status = 0
        if self.last is not None:
            for i in range(2):
                self.v[i] += self.alpha * ((x[i] - self.last[i]) / self.dt - self.v[i])
        self.last = x
        fx, fy = -GAIN * self.v[0], -GAIN * self.v[1]
        mag = math.hypot(fx, fy)
        if mag > self.limit:
            fx, fy = fx * self.limit / mag, fy * self.limit / mag
            cmd.status = maglev_sdk.STATUS_SATURATED
        cmd.damper_force_n[0] = fx
        cmd.damper_force_n[1] = fy
        return cmd


if __name__ == "__main__":
    law = Law()
    maglev_sdk.run(law.step, law.setup, "@NAME@",
                   sensor_type=maglev_sdk.MbSensorFrame, command_type=maglev_sdk.MbDamperCommand)
