"""The replay's loops in C (``_replay_kernel.c``): each fills its output arrays in place,
over the candidates ``j0 <= j < j1``."""

from typing import Any

def observe(
    u: Any,
    h: Any,
    dy: Any,
    y: Any,
    k1: Any,
    v: Any,
    x2h: Any,
    t1: Any,
    t2: Any,
    resid: Any,
    level: Any,
    held: Any,
    cell: bool,
    half: float,
    q: float,
    dt: float,
    blocks: int,
    block: int,
    j0: int,
    j1: int,
) -> None: ...
def horizon(
    y: Any,
    u: Any,
    h: Any,
    v: Any,
    x2h: Any,
    t1: Any,
    t2: Any,
    out: Any,
    steps: int,
    start: int,
    stride: int,
    j0: int,
    j1: int,
) -> None: ...
