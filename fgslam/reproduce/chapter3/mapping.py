"""Obstacle mapping as in section 3.4 (approach 2), the pipeline of figs. 3.11–3.12: each
(anchor, side)'s virtual anchor estimated from the receivers that see it, its bisector side
(eqs. 3.41–3.42), the sides fused over the anchors by medians, adjacent sides intersected into
vertices, and the vertex cloud clustered by K-medians (section 3.4.4)."""

from __future__ import annotations

import warnings

import numpy as np

from fgslam.classic import mosaic, obstacles
from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.geometry.intersect import occluded
from fgslam.geometry.mirror import mirror_points
from fgslam.reproduce.chapter3.common import ROOM_M

#: Known receiver positions, fixed and random in the free room, that map the obstacles.
MAP_RECEIVERS = 200


def _map_receivers(scene) -> np.ndarray:
    """MAP_RECEIVERS fixed random receiver positions in the free room (0.3 m clear)."""
    rng = np.random.default_rng(311)
    pts = rng.uniform(0.3, ROOM_M - 0.3, (4 * MAP_RECEIVERS, 2))
    return pts[scene.is_free(pts, margin_m=0.3)][:MAP_RECEIVERS]


def _visible_paths(scenario, obstacle: str, receivers: np.ndarray) -> list[dict]:
    """Every (anchor, side) pair of ``obstacle`` whose single-bounce path reaches at least three
    receivers: the true VA and the receivers' mask (PoR on the side, legs not blocked)."""
    scene = scenario.scene
    obs = next(o for o in scene.obstacles if o.name == obstacle)
    out = []
    for m, a in enumerate(scene.anchors):
        for s, row in enumerate(obs.rows):
            f = scene.faces.faces[row]
            if f.normal @ a.position_m <= f.offset_m:
                continue  # the anchor is behind this side
            ends = f.vertices_m
            seen = obstacles.reflection_region(receivers[None], a.position_m, ends[0], ends[1])[0]
            if seen.sum() < 3:
                continue
            va = mirror_points(a.position_m, f.normal, f.offset_m)
            n_seen = int(seen.sum())
            por = obstacles.points_of_reflection(
                receivers[seen], np.tile(a.position_m, (n_seen, 1)), np.tile(va, (n_seen, 1, 1))
            ).point_m[:, 0]
            rows = np.flatnonzero(seen)
            A = np.tile(a.position_m, (rows.size, 1))
            free = ~(occluded(A, por, scene.faces) | occluded(por, receivers[rows], scene.faces))
            if free.sum() < 3:
                continue
            out.append({"anchor": m, "side": s, "va": va, "rows": rows[free]})
    return out


def map_obstacle(
    scenario, obstacle: str, R: int, metric: str, sigma: float, rng: np.random.Generator
) -> dict[str, dict]:
    """Vertex estimates ``[R, S, 2]`` of one obstacle, per VA estimator: every visible (anchor,
    side)'s VA from the receivers that see it — by TL (``metric = "aoa"``, σ in rad: the thesis'
    ray intersection ``"TL"`` and the ML of the same AoAs ``"ML"``) or by TDoA LS (``"tdoa"``, σ
    in s: ``"LS"``) — its bisector side (eqs. 3.41–3.42), the sides fused over the anchors by
    component-wise medians, and the vertices as intersections of adjacent sides (approach 2)."""
    scene = scenario.scene
    pT_all = np.stack([a.position_m for a in scene.anchors])
    receivers = _map_receivers(scene)
    paths = _visible_paths(scenario, obstacle, receivers)
    obs = next(o for o in scene.obstacles if o.name == obstacle)
    S = len(obs.rows)
    names = ("TL", "ML") if metric == "aoa" else ("LS",)
    sides = {n: [[] for _ in range(S)] for n in names}  # per side: [R, 3] (n, d) estimates
    offset = {n: [] for n in names}  # per path: |median VA estimate − VA| [m]
    distance = []  # per path: the VA's mean distance from the receivers that see it [m]
    for p in paths:
        pR = np.broadcast_to(receivers[p["rows"]], (R, p["rows"].size, 2))
        d = p["va"] - pR
        pT = pT_all[p["anchor"]]
        if metric == "aoa":
            th = np.arctan2(d[..., 1], d[..., 0]) + rng.normal(0, sigma, pR.shape[:2])
            tl = mosaic.virtual_anchor_tl(pR, th)
            vas = {"TL": tl, "ML": mosaic.virtual_anchor_tl_ml(pR, th)}
        else:
            rd = np.linalg.norm(d, axis=-1) - np.linalg.norm(pR - pT, axis=-1)
            rd = rd + rng.normal(0, SPEED_OF_LIGHT_M_S * sigma, rd.shape)
            vas = {"LS": mosaic.virtual_anchor_tdoa(pR, rd, pT)}
        distance.append(float(np.mean(np.linalg.norm(d[0], axis=-1))))
        for n, va in vas.items():
            hit = va.position_m[va.valid]
            offset[n].append(np.linalg.norm(np.median(hit, 0) - p["va"]) if hit.size else np.nan)
            est = obstacles.bisector_sides(
                pT, np.where(va.valid[:, None], va.position_m, 0.0)[:, None]
            )
            ok = va.valid & est.valid[:, 0]
            nd = np.concatenate([est.normal[:, 0], est.offset_m], axis=1)
            sides[n][p["side"]].append(np.where(ok[:, None], nd, np.nan))
    truth = np.stack([scene.faces.faces[r].vertices_m[1] for r in obs.rows])  # vertex s
    out = {}
    for n in names:
        vert, seen_by = _vertices_from_sides(sides[n], R, S)
        out[n] = {"vertices": vert, "truth": truth, "seen_by": seen_by, "paths": len(paths),
                  "anchors": pT_all, "receivers": receivers, "va_offset": np.array(offset[n]),
                  "va_distance": np.array(distance)}  # fmt: skip
    return out


def _vertices_from_sides(sides: list[list[np.ndarray]], R: int, S: int):
    """Each side's estimates fused by component-wise medians, adjacent sides intersected:
    the vertices ``[R, S, 2]`` and how many anchors saw each side ``[S]``."""
    normal = np.full((R, S, 2), np.nan)
    offset = np.full((R, S), np.nan)
    seen_by = np.zeros(S, int)
    for s in range(S):
        if not sides[s]:
            continue
        seen_by[s] = len(sides[s])
        with warnings.catch_warnings():  # a realization where no anchor's side is valid
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(np.stack(sides[s], axis=1), axis=1)  # [R, 3]
        scale = np.linalg.norm(med[:, :2], axis=1)
        normal[:, s] = med[:, :2] / scale[:, None]
        offset[:, s] = med[:, 2] / scale
    okside = np.all(np.isfinite(normal), axis=-1) & np.isfinite(offset)
    v = obstacles.vertices_from_sides(np.where(okside[..., None], normal, 1.0),
                                       np.where(okside, offset, 0.0))  # fmt: skip
    both = okside & np.roll(okside, -1, axis=1)
    return np.where((v.valid & both)[..., None], v.point_m, np.nan), seen_by


def cluster_map(result: dict) -> dict:
    """Section 3.4.4 on the pooled vertex cloud: K-medians (K-means with the city-block distance,
    `fgslam.classic.obstacles.cluster_vertices`) with K = the number of vertices found, each true
    vertex matched to its cluster's component-wise median."""
    cloud = result["vertices"].reshape(-1, 2)
    # an obstacle's vertex lies in the room: estimates outside the walls' box (+1 m) come from
    # nearly parallel side estimates and would otherwise take a K-means cluster of their own
    inside = np.all((cloud > -1.0) & (cloud < ROOM_M + 1.0), axis=1)
    cloud = cloud[np.all(np.isfinite(cloud), axis=1) & inside]
    truth = result["truth"]
    found = int(np.sum(np.any(np.all(np.isfinite(result["vertices"]), axis=-1), axis=0)))
    err = np.full(truth.shape[0], np.nan)
    centres = np.full((0, 2), np.nan)
    if found and cloud.shape[0] >= found:
        cl = obstacles.cluster_vertices(cloud, found, seed=3)
        centres = cl.vertex_m
        err = obstacles.match_vertices(centres, truth)
    per = np.linalg.norm(result["vertices"] - truth[None], axis=-1)  # [R, S]
    with np.errstate(invalid="ignore"):
        rmse = np.sqrt(np.nanmean(per**2, axis=0)) if np.isfinite(per).any() else per[0]
    return {"centres": centres, "error": err, "found": found, "per_rmse": rmse, "cloud": cloud,
            "complete": float(np.mean(np.all(np.isfinite(per), axis=1)))}  # fmt: skip
