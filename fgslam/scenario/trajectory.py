"""Receiver trajectories: waypoints, circle, lawnmower, random walk, points, uniform."""

from __future__ import annotations

import numpy as np

from fgslam.caveats import RunWarnings
from fgslam.errors import ScenarioError
from fgslam.geometry.intersect import points_inside_closed
from fgslam.scenario import schema as S
from fgslam.scenario.scene import Scene
from fgslam.types import Trajectory, wrap_angle

#: The warning code of receiver snapshots dropped for lying inside an obstacle.
RECEIVERS_DROPPED = "receivers-in-obstacle"

#: Largest trajectory a scenario may ask for.
MAX_SNAPSHOTS: int = 10_000_000


def _vec(values: list[float], dim: int, key: str) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    if v.shape != (dim,) or not np.all(np.isfinite(v)):
        raise ScenarioError(f"{key}: expected {dim} finite coordinates, got {values}")
    return v


def _polyline(points: np.ndarray, speed: float, rate: float) -> np.ndarray:
    seg = np.diff(points, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    if cum[-1] <= 0:
        raise ScenarioError("trajectory.waypoints_m: the waypoints do not span any distance")
    step = speed / rate
    n = int(np.floor(cum[-1] / step + 1e-9)) + 1
    if n > MAX_SNAPSHOTS:
        raise ScenarioError(f"trajectory: {n} snapshots is more than {MAX_SNAPSHOTS}")
    s = np.arange(n) * step
    return np.column_stack([np.interp(s, cum, points[:, d]) for d in range(points.shape[1])])


def _headings(
    positions: np.ndarray,
    cfg: S.TrajBase,
    rng: np.random.Generator,
    turn_rng: np.random.Generator | None,
) -> np.ndarray:
    k = positions.shape[0]
    ypr = np.zeros((k, 3))
    ypr[:, 1], ypr[:, 2] = cfg.pitch_rad, cfg.roll_rad
    if cfg.orientation == "fixed":
        ypr[:, 0] = cfg.yaw_rad
    elif cfg.orientation == "random":
        ypr[:, 0] = rng.uniform(-np.pi, np.pi, k)
    elif cfg.orientation == "turning":
        # Own stream: a turning heading must not reshuffle the positions' draws.
        turn = turn_rng if turn_rng is not None else np.random.default_rng(0)
        steps = turn.normal(0.0, cfg.yaw_step_std_rad, k)
        steps[0] = 0.0
        ypr[:, 0] = wrap_angle(cfg.yaw_rad + np.cumsum(steps))
    else:
        vel = np.zeros((k, 2))
        if k > 1:
            vel[:-1] = positions[1:, :2] - positions[:-1, :2]
            vel[-1] = vel[-2]
        moving = np.linalg.norm(vel, axis=1) > 1e-12
        yaw = np.full(k, cfg.yaw_rad)
        yaw[moving] = np.arctan2(vel[moving, 1], vel[moving, 0])
        # Hold the last heading through stops.
        for i in range(1, k):
            if not moving[i]:
                yaw[i] = yaw[i - 1]
        ypr[:, 0] = wrap_angle(yaw)
    return ypr


def _uniform(
    scene: Scene, count: int, margin: float, z: float | None, rng: np.random.Generator
) -> np.ndarray:
    lo, hi = scene.bounds_m()
    dim = scene.dimension
    out: list[np.ndarray] = []
    have = 0
    for _ in range(1000):
        cand = rng.uniform(lo, hi, size=(max(2 * (count - have), 64), dim))
        if dim == 3 and z is not None:
            cand[:, 2] = z
        cand = cand[scene.is_free(cand, margin)]
        out.append(cand[: count - have])
        have += min(cand.shape[0], count - have)
        if have >= count:
            return np.concatenate(out)
    raise ScenarioError("trajectory: could not find free space for uniform receiver positions")


def _random_walk(scene: Scene, cfg: S.RandomWalkTraj, rng: np.random.Generator) -> np.ndarray:
    dim = scene.dimension
    pos = np.empty((cfg.steps, dim))
    pos[0] = _vec(cfg.start_m, dim, "trajectory.start_m")
    # Proposals in the horizontal plane; a proposal that leaves the free space is drawn again.
    planar = 2
    for k in range(1, cfg.steps):
        for _ in range(100):
            cand = pos[k - 1].copy()
            cand[:planar] += rng.normal(0.0, cfg.step_std_m, planar)
            if scene.is_free(cand[None], cfg.margin_m)[0]:
                break
        else:
            cand = pos[k - 1]
        pos[k] = cand
    return pos


def build_trajectory(
    cfg: S.TrajectoryCfg,
    scene: Scene,
    rng: np.random.Generator,
    turn_rng: np.random.Generator | None = None,
    warnings: RunWarnings | None = None,
) -> Trajectory:
    """Sample the receiver trajectory and check it stays in the room.

    ``turn_rng`` draws the heading steps of ``orientation = "turning"`` (its own stream).
    Snapshots inside a solid obstacle are dropped, each obstacle's count added to ``warnings``;
    the kept ones keep their times and headings (the time base has gaps).
    """
    dim = scene.dimension
    rate = cfg.rate_hz
    if dim == 2 and (cfg.pitch_rad or cfg.roll_rad):
        raise ScenarioError("trajectory: a 2D scene has only a yaw; remove pitch and roll")
    if isinstance(cfg, S.WaypointsTraj):
        pts = np.stack(
            [_vec(p, dim, f"trajectory.waypoints_m[{i}]") for i, p in enumerate(cfg.waypoints_m)]
        )
        if pts.shape[0] < 2:
            raise ScenarioError("trajectory.waypoints_m: need at least 2 waypoints")
        if cfg.loop:
            pts = np.vstack([pts, pts[:1]])
        pos = _polyline(pts, cfg.speed_m_s, rate)
    elif isinstance(cfg, S.CircleTraj):
        c = _vec(cfg.center_m, dim, "trajectory.center_m")
        omega = cfg.speed_m_s / cfg.radius_m
        n = int(np.floor(cfg.laps * 2 * np.pi / omega * rate)) + 1
        if n > MAX_SNAPSHOTS:
            raise ScenarioError(f"trajectory: {n} snapshots is more than {MAX_SNAPSHOTS}")
        phi = omega * np.arange(n) / rate
        pos = np.tile(c, (n, 1))
        pos[:, 0] += cfg.radius_m * np.cos(phi)
        pos[:, 1] += cfg.radius_m * np.sin(phi)
    elif isinstance(cfg, S.LawnmowerTraj):
        lo, hi = _vec(cfg.min_m, 2, "trajectory.min_m"), _vec(cfg.max_m, 2, "trajectory.max_m")
        if np.any(hi <= lo):
            raise ScenarioError("trajectory.max_m: must exceed min_m")
        ys = np.arange(lo[1], hi[1] + 1e-9, cfg.spacing_m)
        way = []
        for i, y in enumerate(ys):
            xs = (lo[0], hi[0]) if i % 2 == 0 else (hi[0], lo[0])
            way += [[xs[0], y], [xs[1], y]]
        pts = np.asarray(way)
        if dim == 3:
            if cfg.z_m is None:
                raise ScenarioError("trajectory.z_m: a 3D lawnmower needs the receiver height")
            pts = np.column_stack([pts, np.full(len(pts), cfg.z_m)])
        pos = _polyline(pts, cfg.speed_m_s, rate)
    elif isinstance(cfg, S.RandomWalkTraj):
        pos = _random_walk(scene, cfg, rng)
    elif isinstance(cfg, S.PointsTraj):
        pos = (
            np.stack(
                [_vec(p, dim, f"trajectory.points_m[{i}]") for i, p in enumerate(cfg.points_m)]
            )
            if cfg.points_m
            else None
        )
        if pos is None:
            raise ScenarioError("trajectory.points_m: the list is empty")
    else:
        if dim == 3 and cfg.z_m is None:
            raise ScenarioError("trajectory.z_m: 3D uniform positions need the receiver height")
        pos = _uniform(scene, cfg.count, cfg.margin_m, cfg.z_m, rng)
    room = scene.inside_room(pos)
    if not np.all(room):
        k = int(np.argmin(room))
        raise ScenarioError(
            f"trajectory: the receiver at snapshot {k} {np.round(pos[k], 3).tolist()} "
            "is outside the room"
        )
    times = np.arange(pos.shape[0]) / rate
    full = Trajectory(times, pos, _headings(pos, cfg, rng, turn_rng))
    keep = _outside_obstacles(scene, pos, warnings)
    if keep.all():
        return full
    # Dropped snapshots keep their time stamps: a gap in the time base, not a shifted clock.
    return Trajectory(times[keep], pos[keep], full.ypr_rad[keep])


def _outside_obstacles(scene: Scene, pos: np.ndarray, warnings: RunWarnings | None) -> np.ndarray:
    """``[K]`` bool: receivers outside every solid obstacle; a warning per obstacle holding some."""
    keep = np.ones(pos.shape[0], dtype=bool)
    for obs in scene.obstacles:
        if not obs.closed:
            continue  # an open shell (no caps, an open surface) has no inside
        inside = points_inside_closed(pos, scene.faces, obs.rows)
        if not inside.any():
            continue
        keep &= ~inside
        first = int(np.argmax(inside))
        message = (
            f"trajectory: {int(inside.sum())} of {pos.shape[0]} receiver snapshots inside the "
            f"obstacle '{obs.name}' (first: snapshot {first} at {np.round(pos[first], 3).tolist()})"
            " are dropped; the others keep their times"
        )
        if warnings is not None:
            warnings.add(RECEIVERS_DROPPED, message)
    if not keep.any():
        raise ScenarioError("trajectory: every receiver snapshot is inside an obstacle")
    return keep
