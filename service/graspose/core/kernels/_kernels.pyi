"""Types of the compiled placement kernel (``_kernels.c``); the buffers are numpy arrays."""

from typing import Any

SOURCE_SHA256: str

def roots(
    rows: Any,
    rel_zero_tol: float,
    theta: Any,
    t: Any,
    residual: Any,
    ok: Any,
    degenerate: Any,
    /,
) -> None: ...
def place(
    rows: Any,
    triples: Any,
    kind: Any,
    seg_a: Any,
    seg_b: Any,
    feature: Any,
    side_a: Any,
    side_b: Any,
    theta_bits: Any,
    distance: float,
    side_slack: float,
    out_pose: Any,
    out_which: Any,
    /,
) -> int: ...
def blocked(
    corner: Any,
    velocity: Any,
    speed: Any,
    end: Any,
    normal: Any,
    pivot: Any,
    sense: Any,
    joint: Any,
    n_joints: int,
    points: Any,
    nxt: Any,
    normals: Any,
    n_vertices: int,
    distance: float,
    direction: float,
    resolution: float,
    out: Any,
    /,
) -> None: ...
def touched(
    features: Any,
    n_vertices: int,
    n_features: int,
    roots: Any,
    segment: Any,
    limit: Any,
    touch_eps: float,
    out: Any,
    /,
) -> None: ...
def triples(
    adjacency: Any,
    masks: Any,
    n_anchor: int,
    start: int,
    chunk_pairs: int,
    out: Any,
    /,
) -> tuple[int, int, int]: ...
def overlaps(
    features: Any,
    n_vertices: int,
    n_features: int,
    factor: Any,
    corner_y: Any,
    next_corner: Any,
    y0: Any,
    y1: Any,
    dir_y: Any,
    out: Any,
    /,
) -> None: ...
def pairs(
    ve: Any,
    ev: Any,
    v_of: Any,
    f_of: Any,
    p_of: Any,
    e_of: Any,
    vpos: Any,
    fa: Any,
    fb: Any,
    ppos: Any,
    ea: Any,
    eb: Any,
    masks: Any,
    slack: float,
    out: Any,
    /,
) -> None: ...
