"""The CAN protocol: DBC-defined frames as typed records (:mod:`drive.protocol.codec`)."""
