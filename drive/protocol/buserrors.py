"""SocketCAN error frames (``linux/can/error.h``): what the CAN controller reports.

An error frame's id carries the error class, its data the details; python-can hands
them over with ``is_error_frame`` set (the error mask is on by default).  Bus-off and
error-passive mean the node is no longer a full member of the bus: the run stops.
"""

from __future__ import annotations

import can

CAN_ERR_TX_TIMEOUT = 0x001
CAN_ERR_LOSTARB = 0x002
CAN_ERR_CRTL = 0x004  # details in data[1]
CAN_ERR_PROT = 0x008
CAN_ERR_TRX = 0x010
CAN_ERR_ACK = 0x020
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100

CRTL_RX_OVERFLOW = 0x01
CRTL_TX_OVERFLOW = 0x02
CRTL_RX_WARNING = 0x04
CRTL_TX_WARNING = 0x08
CRTL_RX_PASSIVE = 0x10
CRTL_TX_PASSIVE = 0x20

CLASSES = {
    CAN_ERR_TX_TIMEOUT: "tx-timeout",
    CAN_ERR_LOSTARB: "lost-arbitration",
    CAN_ERR_PROT: "protocol-violation",
    CAN_ERR_TRX: "transceiver",
    CAN_ERR_ACK: "no-ack",
    CAN_ERR_BUSOFF: "bus-off",
    CAN_ERR_BUSERROR: "bus-error",
    CAN_ERR_RESTARTED: "restarted",
}
CONTROLLER = {
    CRTL_RX_OVERFLOW: "rx-overflow",
    CRTL_TX_OVERFLOW: "tx-overflow",
    CRTL_RX_WARNING: "error-warning",
    CRTL_TX_WARNING: "error-warning",
    CRTL_RX_PASSIVE: "error-passive",
    CRTL_TX_PASSIVE: "error-passive",
}
FATAL = ("bus-off", "error-passive")


def kinds(msg: can.Message) -> list[str]:
    """What an error frame reports, by name (``error`` where it names nothing known)."""
    found = [name for bit, name in CLASSES.items() if msg.arbitration_id & bit]
    if msg.arbitration_id & CAN_ERR_CRTL and len(msg.data) > 1:
        found += [name for bit, name in CONTROLLER.items() if msg.data[1] & bit and name not in found]
    return found or ["error"]


def error_frame(error_class: int, controller: int = 0) -> can.Message:
    """An error frame as a SocketCAN controller reports it (for tests and the emulator)."""
    return can.Message(
        arbitration_id=error_class,
        is_error_frame=True,
        is_extended_id=False,
        data=bytes([0, controller]) + bytes(6),
    )
