"""The drive profiles, one a protocol: the built-in DBC, ODrive CAN Simple, CiA 402 (CST),
MIT mode and moteus.  Each turns frames into the loop's events and the loop's steps into frames,
on the machinery of drive.protocol (DBC codecs, E2E, drive time, replies)."""
