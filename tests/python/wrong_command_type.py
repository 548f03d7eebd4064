"""A Python controller that speaks a command type the plant does not: the
`ActuatorCommand` mirror under another iceoryx2 type name (same layout), run through
the SDK. The SDK must fail to open `maglev/<ns>/command`, still announce what it
speaks so that the plant names both types, and exit with status 2.

usage: python wrong_command_type.py   (with the MAGLEV_* environment of `maglev run`)
"""

import os
import sys

try:
    import maglev_sdk
except ImportError:  # not installed: use the SDK of this checkout
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "sdk", "python"))
    import maglev_sdk

#: The type name this controller speaks instead of `maglev::ActuatorCommandV1`.
WRONG_TYPE_NAME = "maglev::ActuatorCommandV0"


class OldActuatorCommand(maglev_sdk.ActuatorCommand):
    """The command mirror with another iceoryx2 type name."""

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name this controller speaks."""
        return WRONG_TYPE_NAME


if __name__ == "__main__":
    command = OldActuatorCommand()
    maglev_sdk.run(lambda frame: command, name="wrong command type", command_type=OldActuatorCommand)
