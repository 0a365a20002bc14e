"""Every setting of both programs, on one floor above the protocol layer.

- :mod:`~drive.settings.schema`: the one check (``RANGES``, ``Literal`` choices, a class's
  rules) every settings dataclass runs when it is built, and the file's mapping onto one;
- :mod:`~drive.settings.yamlfile`, :mod:`~drive.settings.loader`: the file read safely,
  the command line's keys laid over it;
- :mod:`~drive.settings.options`: the command line's options, bounded by the same tables;
- :mod:`~drive.settings.shared`: what the controller and the emulated drive share;
- :mod:`~drive.settings.controller` (``drive run``), :mod:`~drive.settings.emulator`
  (``emulator run``), with :mod:`~drive.settings.faults` and :mod:`~drive.settings.realtime`.

A new setting is a field (with its range or choices, where it has them) in one class here;
the file, Python and ``--set`` take it from there.
"""
