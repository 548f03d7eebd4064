"""The thesis PID controller in Python: a port of the built-in `PidController`.

Five PIDs (x, y, z, θx, θy) with a first-order filtered derivative, clamping
anti-windup and output saturation (`force_limit_n`, `torque_limit_nm`), gravity
feed-forward on Fz, gyroscopic compensation (thesis Eq. 14) from filtered tilt
rates, then `Machine.currents` (allocation, axial gain, thermal limit). Gains,
limits and the reference (a constant pose plus steps) come from the run config's
`[controller]` table, so the step scenarios work as with the built-in controller;
missing keys take the built-in defaults (thesis Tables 3 and 4).

Every floating-point operation is the one of services/controller/src/{lib,pid}.rs,
in the same order.

    maglev run --duration 0.5 --controller-cmd "python3 examples/python/pid.py"
"""

import math
import os
import sys

try:
    import maglev_sdk
except ImportError:  # not installed: use the SDK of this checkout
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "sdk", "python"))
    import maglev_sdk

AXES = ("x", "y", "z", "theta_x", "theta_y")


class Pid:
    """One axis: `u = KP·e + ∫KI·e + KD·ė`, ė low-pass filtered, output clamped."""

    __slots__ = ("kp", "ki", "kd", "dt", "limit", "alpha", "integral", "prev_error", "derivative", "primed")

    def __init__(self, gains: dict, dt: float, filter_hz: float, limit: float) -> None:
        """A PID sampled every `dt` s, derivative filtered at `filter_hz` (0: not
        filtered), output clamped to ±`limit`."""
        self.kp = float(gains["kp"])
        self.ki = float(gains["ki"])
        self.kd = float(gains["kd"])
        self.dt = dt
        self.limit = limit
        if filter_hz > 0.0:
            tau = 1.0 / (math.tau * filter_hz)
            self.alpha = dt / (tau + dt)
        else:
            self.alpha = 1.0
        self.integral = 0.0
        self.prev_error = 0.0
        self.derivative = 0.0
        self.primed = False

    def update(self, error: float) -> tuple[float, bool]:
        """One sample: the saturated output and whether it saturated."""
        if not self.primed:
            # No derivative kick on the first sample.
            self.prev_error = error
            self.primed = True
        raw = (error - self.prev_error) / self.dt
        self.prev_error = error
        self.derivative += self.alpha * (raw - self.derivative)
        unsat = self.kp * error + self.integral + self.kd * self.derivative
        limit = self.limit
        out = -limit if unsat < -limit else (limit if unsat > limit else unsat)
        saturated = out != unsat
        # Clamping anti-windup: no integration while saturated in the error's direction.
        if not (saturated and math.copysign(1.0, unsat) == math.copysign(1.0, error)):
            i = self.integral + self.ki * error * self.dt
            self.integral = -limit if i < -limit else (limit if i > limit else i)
        return out, saturated


    def align(self, output: float) -> None:
        """Sets the integral so that the last sample's output would have been
        `output` (bumpless transfer), clamped like the output."""
        i = output - (self.kp * self.prev_error + self.kd * self.derivative)
        limit = self.limit
        self.integral = -limit if i < -limit else (limit if i > limit else i)


class ThesisPid:
    """The thesis controller: five PIDs, feed-forward, gyroscopic compensation."""

    def setup(self, ctx: maglev_sdk.Context) -> None:
        """Builds the PIDs from `[controller]` (before any port exists)."""
        cfg = ctx.controller
        m = ctx.machine
        self.machine = m
        dt = 1.0 / ctx.rate_hz
        f = float(cfg.get("derivative_filter_hz", 1000.0))
        force_limit = float(cfg.get("force_limit_n", 2.0 * m.weight_n))
        torque_limit = float(cfg.get("torque_limit_nm", m.weight_n))
        position = cfg.get("position", {"kp": 160_000.0, "ki": 5_000_000.0, "kd": 3_000.0})
        orientation = cfg.get("orientation", {"kp": 25_000.0, "ki": 1_000_000.0, "kd": 400.0})
        self.pids = [Pid(position, dt, f, force_limit) for _ in range(3)]
        self.pids += [Pid(orientation, dt, f, torque_limit) for _ in range(2)]
        # Pure filtered differentiators of the measured tilts, for the compensator.
        diff = {"kp": 0.0, "ki": 0.0, "kd": 1.0}
        self.rate_x = Pid(diff, dt, f, math.inf)
        self.rate_y = Pid(diff, dt, f, math.inf)
        self.gravity_feedforward = bool(cfg.get("gravity_feedforward", True))
        self.gyro_compensation = bool(cfg.get("gyro_compensation", True))
        self.align_on_switch = bool(cfg.get("align_on_switch", True))
        self.weight = m.mass_kg * m.gravity_m_s2
        self.iz = m.inertia_kg_m2[2]
        self.momentum = 0.0
        reference = cfg.get("reference", {})
        self.pose_ref = [float(v) for v in reference.get("pose", [0.0] * 5)]
        self.steps = [(float(s["at_s"]), AXES.index(s["axis"]), float(s["value"]))
                      for s in reference.get("steps", [])]
        self.command = maglev_sdk.ActuatorCommand()
        self.command.controller_id = int(cfg.get("controller_id", 1))

    def reference(self, t: float) -> list[float]:
        """The reference pose at simulated time `t` (s): the constant plus the steps."""
        r = list(self.pose_ref)
        for at_s, axis, value in self.steps:
            if t >= at_s:
                r[axis] += value
        return r

    def step(self, frame: maglev_sdk.SensorFrame) -> maglev_sdk.ActuatorCommand:
        """The command answering one sensor frame."""
        cmd = self.command
        if not (math.isfinite(frame.upper_x_m) and math.isfinite(frame.upper_y_m)
                and math.isfinite(frame.lower_x_m) and math.isfinite(frame.lower_y_m)
                and math.isfinite(frame.axial_z_m) and math.isfinite(frame.rotor_speed_rad_s)):
            # Hold the last output.
            cmd.status |= maglev_sdk.STATUS_BAD_INPUT
            return cmd
        meas = self.machine.pose(frame)
        ref = self.reference(frame.sim_time_ns * 1e-9)
        out = [0.0] * 5
        flags = 0
        for i, pid in enumerate(self.pids):
            u, saturated = pid.update(ref[i] - meas[i])
            out[i] = u
            if saturated:
                flags |= maglev_sdk.STATUS_SATURATED
        # Measured tilt rates (the compensator needs the motion, not the error).
        self.rate_x.update(meas[3])
        self.rate_y.update(meas[4])
        if self.gravity_feedforward:
            out[2] += self.weight
        h = self.momentum = frame.rotor_speed_rad_s * self.iz
        if self.gyro_compensation:
            # Eq. 14: τx = Ix θ̈x + ωz Iz θ̇y, τy = Iy θ̈y − ωz Iz θ̇x.
            out[3] += h * self.rate_y.derivative
            out[4] -= h * self.rate_x.derivative
        lateral, axial, limited = self.machine.currents(out)
        if limited:
            flags |= maglev_sdk.STATUS_CURRENT_LIMITED
        cmd.control_currents_a[:] = lateral
        cmd.axial_imbalance_a = axial
        cmd.status = flags
        return cmd

    def align(self, applied: maglev_sdk.ActuatorCommand) -> bool:
        """Bumpless transfer: the wrench `applied` makes, less the feed-forward and
        the compensation of the last frame, is what the five PIDs would have put
        out; each integral is set to give it. A command equal to this controller's
        own last one leaves it as it is (it is aligned already)."""
        if not self.align_on_switch:
            return False
        own = self.command
        if (list(applied.control_currents_a) == list(own.control_currents_a)
                and applied.axial_imbalance_a == own.axial_imbalance_a):
            return True
        w = self.machine.wrench(applied)
        if not all(math.isfinite(v) for v in w):
            return False
        if self.gravity_feedforward:
            w[2] -= self.weight
        if self.gyro_compensation:
            w[3] -= self.momentum * self.rate_y.derivative
            w[4] += self.momentum * self.rate_x.derivative
        for pid, target in zip(self.pids, w):
            pid.align(target)
        return True


if __name__ == "__main__":
    controller = ThesisPid()
    maglev_sdk.run(controller.step, setup=controller.setup, name="python pid",
                   align=controller.align)
