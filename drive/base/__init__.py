"""The ground floor both programs stand on, below the controller's runtime: opening the
bus, the clock (:mod:`~drive.base.timesource`), the real-time set-up of a process, and the
command line's helpers.  The emulator imports the core, the protocol layer and this, and
nothing of the controller (``tests/test_architecture.py``)."""
