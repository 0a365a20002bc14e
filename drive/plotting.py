"""matplotlib, which is the optional ``plots`` extra."""

from __future__ import annotations

from typing import Any

MISSING = "plots need matplotlib: pip install 'friction-drive[plots]'"


def pyplot() -> Any:
    """matplotlib.pyplot on the file-only Agg backend, or ImportError naming the extra."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise ImportError(MISSING) from exc
    return plt
