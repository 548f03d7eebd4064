"""The machine as a controller sees it: pose from the sensors, wrench to currents.

A port of the Rust `MachineView` (services/controller/src/machine.rs) that reads its
numbers from the JSON `maglev model allocation --json` prints and `maglev run` writes
to `DIR/machine.json` (path in `MAGLEV_MACHINE`). With it a controller is written in
forces and torques, not in currents.

Frames and signs: world frame, stator fixed, z up, origin at the nominal centre of
mass; forces and torques act on the rotor; tilt `θx` is the rotation of the rotor
axis about x (its top moves to −y), `θy` about y (its top moves to +x).

Both methods do the same floating-point operations in the same order as the Rust
code, so a controller built on them is deterministic (a lockstep run is bit-exact
for a seed). Neither allocates more than its result tuple.
"""

from __future__ import annotations

import json
import os
from typing import Sequence

#: Environment variable holding the path of the machine JSON (`maglev run` sets it).
MACHINE_ENV = "MAGLEV_MACHINE"

Pose = tuple[float, float, float, float, float]
"""`(x, y, z, θx, θy)`: m, m, m, rad, rad."""

Wrench = Sequence[float]
"""`[Fx, Fy, Fz, τx, τy]`: N, N, N, N·m, N·m (forces and torques on the rotor)."""


class Machine:
    """The controller's nominal view of the machine (pose formulas, allocation, limit).

    Attributes:
        allocation_method: `"pseudo-inverse"` or `"basic"`.
        allocation: the 6×4 matrix from the demand `[Fx, Fy, τx, τy]` to the lateral
            currents `A_U, B_U, C_U, A_L, B_L, C_L`, as six row tuples.
        wrench_per_ampere: the 4×6 matrix from the lateral currents to `[Fx, Fy, τx,
            τy]` (thesis Eq. 50), as four row tuples; None in a description without
            it (then `wrench` fails, saying so).
        axial_n_per_a: axial force per ampere of the imbalance ΔI_P, N/A (Eq. 48).
        current_limit_a: thermal limit of each control current, A.
        radial_spacing_m: distance between the upper and lower radial sensors, m.
        axial_offset_m: height of the centre of mass above the axial sensor's point, m.
        mass_kg: rotor mass, kg.
        inertia_kg_m2: principal moments of inertia `(Ix, Iy, Iz)`, kg·m².
        gravity_m_s2: gravitational acceleration of the model, m/s².
        weight_n: rotor weight m·g, N: the Fz that holds the rotor up.
    """

    __slots__ = (
        "allocation_method",
        "allocation",
        "wrench_per_ampere",
        "axial_n_per_a",
        "current_limit_a",
        "radial_spacing_m",
        "axial_offset_m",
        "mass_kg",
        "inertia_kg_m2",
        "gravity_m_s2",
        "weight_n",
        "source",
    )

    def __init__(self, data: dict, source: str = "<dict>") -> None:
        """Builds the view from the parsed machine JSON (`source` names it in errors)."""
        try:
            alloc = data["allocation"]
            rows = alloc["matrix_a_per_demand"]
            sensors = data["sensors"]
            rotor = data["rotor"]
            self.allocation_method = str(alloc["method"])
            self.allocation = tuple(tuple(float(v) for v in row) for row in rows)
            forward = data.get("lateral_wrench_per_ampere")
            self.wrench_per_ampere = None if forward is None else tuple(
                tuple(float(v) for v in row) for row in forward["matrix"])
            self.axial_n_per_a = float(data["axial_n_per_a"])
            self.current_limit_a = float(data["current_limit_a"])
            self.radial_spacing_m = float(sensors["radial_spacing_m"])
            self.axial_offset_m = float(sensors["axial_offset_m"])
            self.mass_kg = float(rotor["mass_kg"])
            self.inertia_kg_m2 = tuple(float(v) for v in rotor["inertia_kg_m2"])
            self.gravity_m_s2 = float(rotor["gravity_m_s2"])
            self.weight_n = float(rotor["weight_n"])
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{source}: not a maglev machine description ({e!r})") from e
        if len(self.allocation) != 6 or any(len(r) != 4 for r in self.allocation):
            raise ValueError(f"{source}: the allocation matrix must be 6x4")
        if self.wrench_per_ampere is not None and (
                len(self.wrench_per_ampere) != 4 or any(len(r) != 6 for r in self.wrench_per_ampere)):
            raise ValueError(f"{source}: the lateral wrench per ampere matrix must be 4x6")
        if len(self.inertia_kg_m2) != 3:
            raise ValueError(f"{source}: inertia_kg_m2 must have 3 entries")
        if not (self.current_limit_a > 0.0 and self.axial_n_per_a != 0.0):
            raise ValueError(f"{source}: current_limit_a and axial_n_per_a must be set")
        if not self.radial_spacing_m > 0.0:
            raise ValueError(f"{source}: radial_spacing_m must be positive")
        self.source = source

    @classmethod
    def from_json(cls, path: str | os.PathLike) -> "Machine":
        """Reads a machine description written by `maglev model allocation --json`."""
        with open(path, encoding="utf-8") as f:
            return cls(json.load(f), str(path))

    @classmethod
    def from_env(cls) -> "Machine":
        """Reads the file named by `MAGLEV_MACHINE` (set by `maglev run`)."""
        path = os.environ.get(MACHINE_ENV)
        if not path:
            raise RuntimeError(
                f"{MACHINE_ENV} is not set: run the controller through `maglev run`, or write "
                "the file with `maglev model allocation --json > machine.json` and pass "
                "--machine machine.json"
            )
        return cls.from_json(path)

    def pose(self, f) -> Pose:
        """Pose `(x, y, z, θx, θy)` (m, rad) from a `SensorFrame` (thesis Eqs. 21-22)."""
        ux = f.upper_x_m
        uy = f.upper_y_m
        lx = f.lower_x_m
        ly = f.lower_y_m
        s = self.radial_spacing_m
        return (
            0.5 * (ux + lx),
            0.5 * (uy + ly),
            f.axial_z_m + self.axial_offset_m,
            (ly - uy) / s,
            (ux - lx) / s,
        )

    def currents(self, wrench: Wrench) -> tuple[list[float], float, bool]:
        """Currents for the wrench `[Fx, Fy, Fz, τx, τy]` (Fz includes the weight if
        the rotor is to be held up).

        Returns `(lateral, axial, limited)`: the six lateral currents (A_U, B_U, C_U,
        A_L, B_L, C_L, A) by the allocation, the axial imbalance ΔI_P (A) by the axial
        gain, and whether the thermal limit cut them (the lateral vector is scaled
        down as a whole so that its largest entry is the limit; ΔI_P is clipped).
        """
        fx = wrench[0]
        fy = wrench[1]
        tx = wrench[3]
        ty = wrench[4]
        lateral = [m0 * fx + m1 * fy + m2 * tx + m3 * ty for m0, m1, m2, m3 in self.allocation]
        axial = wrench[2] / self.axial_n_per_a
        limit = self.current_limit_a
        limited = False
        peak = max(abs(lateral[0]), abs(lateral[1]), abs(lateral[2]),
                   abs(lateral[3]), abs(lateral[4]), abs(lateral[5]))
        if peak > limit:
            scale = limit / peak
            lateral = [c * scale for c in lateral]
            limited = True
        if abs(axial) > limit:
            axial = limit if axial > 0.0 else -limit
            limited = True
        return lateral, axial, limited

    def wrench(self, cmd) -> list[float]:
        """The wrench `[Fx, Fy, Fz, τx, τy]` (N, N·m) the nominal machine makes of an
        `ActuatorCommand`'s currents: Eq. 50 forward for the lateral ones, the axial
        gain for ΔI_P (what `currents` inverts; the formula of the Rust
        `MachineView::wrench`)."""
        m = self.wrench_per_ampere
        if m is None:
            raise ValueError(
                f"{self.source}: no lateral_wrench_per_ampere matrix (written by an older "
                "maglev): write the description again with `maglev model allocation --json`"
            )
        i = cmd.control_currents_a
        fx, fy, tx, ty = (
            r[0] * i[0] + r[1] * i[1] + r[2] * i[2] + r[3] * i[3] + r[4] * i[4] + r[5] * i[5]
            for r in m
        )
        return [fx, fy, cmd.axial_imbalance_a * self.axial_n_per_a, tx, ty]

    def __repr__(self) -> str:
        """A one-line summary."""
        return (
            f"Machine({self.allocation_method}, axial {self.axial_n_per_a:.4g} N/A, "
            f"limit {self.current_limit_a:.4g} A, mass {self.mass_kg:g} kg, from {self.source})"
        )
