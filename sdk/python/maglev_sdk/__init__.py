"""maglev_sdk: write a maglev-rt controller in Python.

A controller is one function, `step(frame) -> command`, called for every
`SensorFrame` the plant publishes at 10 kHz; `run` turns it into a complete
controller service (real-time set-up, the handshake with the plant, the realtime and
lockstep loops, statistics and HdrHistogram logs, a clean stop on SIGINT/SIGTERM),
started by `maglev run --controller-cmd "python my_controller.py"`. `Machine` is the
machine as a controller sees it: the pose from the sensors and the currents for a
force and torque demand.

    import maglev_sdk

    command = maglev_sdk.ActuatorCommand()

    def step(frame):
        ...                      # fill command.control_currents_a, axial_imbalance_a
        return command

    maglev_sdk.run(step)

The payload types and constants (`SensorFrame`, `ActuatorCommand`, `STATUS_*`, …)
are those of `maglev_sdk.contract`, generated from the Rust field tables.
"""

from .contract import (
    CONTRACT_VERSION,
    LATERAL_CURRENTS,
    STATUS_BAD_INPUT,
    STATUS_CURRENT_LIMITED,
    STATUS_SAFE_STATE,
    STATUS_SATURATED,
    ActuatorCommand,
    MbDamperCommand,
    MbSensorFrame,
    SensorFrame,
)
from .machine import Machine
from .runner import VERSION as __version__
from .runner import Context, run

__all__ = [
    "CONTRACT_VERSION",
    "LATERAL_CURRENTS",
    "STATUS_BAD_INPUT",
    "STATUS_CURRENT_LIMITED",
    "STATUS_SAFE_STATE",
    "STATUS_SATURATED",
    "ActuatorCommand",
    "Context",
    "Machine",
    "MbDamperCommand",
    "MbSensorFrame",
    "SensorFrame",
    "__version__",
    "run",
]
