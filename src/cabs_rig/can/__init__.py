"""The CAN edge: the DBC contract, E2E protection, codec and bus helpers.

- :mod:`cabs_rig.can.codec`: frames <-> engineering-unit dicts, compiled from the DBC.
- :mod:`cabs_rig.can.e2e`: AUTOSAR E2E profile 1 CRC and the receiver's counter check.
- :mod:`cabs_rig.can.bus`: opening any python-can interface from command-line options
  (imported on its own, so that code without a bus does not import python-can).

Bytes stop here: everything above this package speaks engineering units.
"""

from cabs_rig.can.codec import (
    BrakeSystem,
    Codec,
    Decoded,
    FaultBit,
    HostMode,
    MessageCodec,
    RigState,
    SignalSpec,
    bus_load,
    dbc_hash,
    default_dbc_path,
    fault_names,
    frame_bits_worst_case,
    load_codec,
    load_database,
    short_hash,
)
from cabs_rig.can.e2e import E2EReceiver, E2EStatus, crc8, e2e_crc, next_counter

__all__ = [
    "BrakeSystem",
    "Codec",
    "Decoded",
    "E2EReceiver",
    "E2EStatus",
    "FaultBit",
    "HostMode",
    "MessageCodec",
    "RigState",
    "SignalSpec",
    "bus_load",
    "crc8",
    "dbc_hash",
    "default_dbc_path",
    "e2e_crc",
    "fault_names",
    "frame_bits_worst_case",
    "load_codec",
    "load_database",
    "next_counter",
    "short_hash",
]
