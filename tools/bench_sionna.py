"""Benchmark: fgslam's image-method simulator against Sionna RT on the same room.

Usage:
    python tools/bench_sionna.py [--scenario indoor-3d] [--set KEY=VALUE ...] [--markdown]

The scenario's room and obstacles are ray-traced once by Sionna RT (the extra ``fgslam[sionna]``;
specular paths up to ``max_order``, isotropic antennas, V polarization, ITU materials of the same
names, slabs 0.1 m thick) and by the image method three times: polarimetric (the default in 3D:
TE/TM from the geometry at every bounce), and with one polarization for every face (TE, then TM),
the model before it. The noise-free paths are matched by (snapshot, anchor, order, faces); per
order and face kind the table gives the paths both find and each alone, and the differences
image − Sionna of ToA [ps], of the largest of the four angles [°] and of power [dB] (median and
95th percentile of the absolute value; the power's median signed). The antenna patterns are the
same on both sides, so they cancel in the power difference.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from tools_common import machine

from fgslam.io.sionna_engine import match_paths, sionna_tracer
from fgslam.scenario.load import load_scenario
from fgslam.sim.channel import image_method


def face_kinds(sc) -> dict[int, str]:
    """Face id → wall, floor, ceiling (the room's), or an obstacle's side or cap."""
    obstacle_rows = {int(r) for o in sc.scene.obstacles for r in o.rows}
    out = {}
    for row, f in enumerate(sc.scene.faces.faces):
        vertical = abs(f.normal[2]) < 0.5
        if row in obstacle_rows:
            out[f.id] = "obstacle side" if vertical else "obstacle cap"
        elif vertical:
            out[f.id] = "wall"
        else:
            out[f.id] = "floor" if f.normal[2] > 0 else "ceiling"
    return out


def edge_distance_m(sc, face_id: int, point_m: np.ndarray) -> float:
    """Distance [m] of a point of a face to the face's nearest edge."""
    v = sc.scene.faces.face(face_id).vertices_m
    a, b = v, np.roll(v, -1, axis=0)
    t = np.einsum("ij,ij->i", point_m - a, b - a) / np.einsum("ij,ij->i", b - a, b - a)
    t = np.clip(t, 0.0, 1.0)
    return float(np.min(np.linalg.norm(point_m - (a + t[:, None] * (b - a)), axis=1)))


def unmatched_edges(sc, geo, rows: np.ndarray) -> str:
    """The largest distance [mm] of an unmatched path's points of reflection to a face edge."""
    if rows.size == 0:
        return "none"
    worst = max(
        min(
            edge_distance_m(sc, int(geo.faces[r, j]), geo.por_m[r, j])
            for j in range(int(geo.order[r]))
        )
        for r in rows
    )
    return (
        f"{rows.size}, every one with a point of reflection within {worst * 1e3:.1f} mm of an edge"
    )


def path_kind(order: int, faces: np.ndarray, kinds: dict[int, str]) -> str:
    if order == 0:
        return "LoS"
    return "+".join(sorted(kinds[int(f)] for f in faces[:order]))


def _row(label: str, n_both: int, n_i: int, n_s: int, toa, ang, pw) -> str:
    def q(x: np.ndarray, p: float) -> str:
        return f"{np.percentile(x, p):.3g}" if x.size else "–"

    med = f"{np.median(pw):+.2f}" if pw.size else "–"
    return (
        f"| {label} | {n_both} | {n_i} | {n_s} | {q(np.abs(toa), 50)} / {q(np.abs(toa), 95)} "
        f"| {q(ang, 50)} / {q(ang, 95)} | {med} / {q(np.abs(pw), 95)} |"
    )


def table(sc, image, sionna, polarization: str) -> list[str]:
    (geo_i, clean_i), (geo_s, clean_s) = image, sionna
    rows_i, rows_s, only_i, only_s = match_paths(geo_i, geo_s)
    kinds = face_kinds(sc)
    k_both = np.array([path_kind(int(geo_i.order[r]), geo_i.faces[r], kinds) for r in rows_i])
    k_i = [path_kind(int(geo_i.order[r]), geo_i.faces[r], kinds) for r in only_i]
    k_s = [path_kind(int(geo_s.order[r]), geo_s.faces[r], kinds) for r in only_s]
    toa = (clean_i.toa_s[rows_i] - clean_s.toa_s[rows_s]) * 1e12
    ang = np.zeros(rows_i.size)
    for name in ("aoa_az_rad", "aoa_el_rad", "aod_az_rad", "aod_el_rad"):
        d = getattr(clean_i, name)[rows_i] - getattr(clean_s, name)[rows_s]
        ang = np.maximum(ang, np.degrees(np.abs(np.angle(np.exp(1j * d)))))
    pw = clean_i.power_dbm[rows_i] - clean_s.power_dbm[rows_s]
    orders = geo_i.order[rows_i]
    lines = [
        f"Image method ({polarization}) against Sionna RT:",
        "",
        "| order · faces | both | image only | Sionna only | ToA ps, median / p95 "
        "| angle °, median / p95 | power dB, median / p95 abs |",
        "|---|---|---|---|---|---|---|",
    ]
    for order in range(int(sc.cfg.max_order) + 1):
        for kind in sorted({k for k, o in zip(k_both, orders, strict=True) if o == order}):
            sel = (orders == order) & (k_both == kind)
            n_i, n_s = k_i.count(kind), k_s.count(kind)
            lines.append(
                _row(f"{order} · {kind}", int(sel.sum()), n_i, n_s, toa[sel], ang[sel], pw[sel])
            )
        sel = orders == order
        n_i = int(np.sum(geo_i.order[only_i] == order))
        n_s = int(np.sum(geo_s.order[only_s] == order))
        lines.append(
            _row(f"**{order} · all**", int(sel.sum()), n_i, n_s, toa[sel], ang[sel], pw[sel])
        )
    lines += [
        "",
        f"Paths the image method alone finds: {unmatched_edges(sc, geo_i, only_i)}; "
        f"Sionna alone: {unmatched_edges(sc, geo_s, only_s)}.",
    ]
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="indoor-3d")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--markdown", action="store_true", help="(the output is always Markdown)")
    args = ap.parse_args()
    sc = load_scenario(args.scenario, args.overrides)
    t0 = time.perf_counter()
    sionna = sionna_tracer(sc)
    t_sionna = time.perf_counter() - t0
    print(f"{args.scenario}: {len(sc.trajectory)} snapshots, {len(sc.scene.faces)} faces; ")
    print(f"Sionna RT traced {sionna[0].snapshot.size} paths in {t_sionna:.1f} s; {machine()}")
    models = {
        "polarimetric": [],
        "TE for every face": ['radio.reflection.polarization="te"'],
        "TM for every face": ['radio.reflection.polarization="tm"'],
    }
    for name, extra in models.items():
        sc_p = load_scenario(args.scenario, [*args.overrides, *extra])
        t0 = time.perf_counter()
        image = image_method(sc_p)
        print(
            f"\nimage method ({name}): {image[0].snapshot.size} paths in "
            f"{time.perf_counter() - t0:.2f} s\n"
        )
        print("\n".join(table(sc_p, image, sionna, name)))


if __name__ == "__main__":
    main()
