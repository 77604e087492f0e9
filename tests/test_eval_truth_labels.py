"""Truth without labels: virtual anchors and path labels derived from the true planes, and a
benchmark folder with planes only that runs with the bound."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.eval.association import canonical_labels
from fgslam.eval.truth_labels import complete_truth, derive_labels, derive_virtual_anchors
from fgslam.io import read_data, read_truth
from fgslam.run import RunConfig, run_slam
from fgslam.scenario.load import load_scenario
from fgslam.sim.channel import simulate
from fgslam.types import Anchor, PlaneTable


def test_derived_virtual_anchors_are_the_hand_computed_mirrors() -> None:
    # x = 0 (id 0), y = 0 (id 1), x = 5 written as -x = -5 (id 2), and id 5 the plane x = 0
    # again (flipped): coplanar with id 0, so no images of its own.
    planes = PlaneTable(
        np.array([0, 1, 2, 5]),
        np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [-1.0, 0.0]]),
        np.array([0.0, 0.0, -5.0, 0.0]),
    )
    vat = derive_virtual_anchors([Anchor(3, np.array([1.0, 2.0]))], planes)
    got = {
        tuple(int(f) for f in vat.faces[i, : vat.order[i]]): vat.position_m[i]
        for i in range(len(vat))
    }
    expected = {
        (): [1.0, 2.0],
        (0,): [-1.0, 2.0],
        (1,): [1.0, -2.0],
        (2,): [9.0, 2.0],
        (0, 1): [-1.0, -2.0],  # across x = 0, then y = 0
        (0, 2): [11.0, 2.0],  # (-1, 2) across x = 5
        (1, 0): [-1.0, -2.0],
        (1, 2): [9.0, -2.0],
        (2, 0): [-9.0, 2.0],  # (9, 2) across x = 0
        (2, 1): [9.0, -2.0],
    }
    assert set(got) == set(expected)
    for faces, position in expected.items():
        np.testing.assert_allclose(got[faces], position, atol=1e-12, err_msg=str(faces))
    assert np.all(vat.anchor == 3) and vat.index.tolist() == list(range(10))
    assert vat.order[0] == 0 and np.all(vat.order[1:4] == 1) and np.all(vat.order[4:] == 2)


def test_derived_labels_agree_with_the_simulators() -> None:
    """mosaic-room-2d with 1° / 0.1 ns noise, misses and clutter: the derived label of a path
    is the simulator's (the same image; faces of one plane count as one) for at least 99 % of
    the true paths, and hardly any clutter path is taken for a true one."""
    overrides = [
        "radio.noise.aoa_std_deg=1",
        "radio.noise.aod_std_deg=1",
        "radio.noise.toa_std_ns=0.1",
        "radio.detection.probability=0.9",
        "radio.clutter.mean_per_anchor=1",
    ]
    data, truth = simulate(load_scenario("mosaic-room-2d", overrides))
    bare = dataclasses.replace(truth, labels=None, virtual_anchors=None)
    derived, notes = derive_labels(data, bare)
    assert derived is not None and any("derived from the true planes" in n for n in notes)
    sim = canonical_labels(truth.labels, truth.planes)
    real = sim.order >= 0
    assert real.sum() > 600 and (~real).sum() > 50
    same = (derived.order == sim.order) & np.all(
        np.isclose(derived.virtual_anchor_m, sim.virtual_anchor_m, atol=1e-6), axis=1
    )
    assert same[real].mean() >= 0.99
    assert (derived.order[~real] >= 0).mean() <= 0.02
    # The derived labels name the true planes' ids.
    assert set(derived.faces[derived.order >= 1, 0].tolist()) <= set(truth.planes.id.tolist())


# ----------------------------------------------------------------------- a bench folder


#: A 6 x 4 m room (walls x = 0, x = 6, y = 0, y = 4), one anchor in a corner.
ROOM = {0: ([1.0, 0.0], 0.0), 1: ([-1.0, 0.0], -6.0), 2: ([0.0, 1.0], 0.0), 3: ([0.0, -1.0], -4.0)}
ANCHOR = np.array([0.5, 0.6])
ANCHOR_YAW = 0.6
STEPS = 24
TOA_STD_S, ANGLE_STD_RAD = 0.1e-9, np.radians(1.0)


def _mirror(p: np.ndarray, fid: int) -> np.ndarray:
    n, d = np.array(ROOM[fid][0]), ROOM[fid][1]
    return p - 2.0 * (p @ n - d) * n


def _write_bench(folder: Path, rng: np.random.Generator, with_toa: bool = True) -> list[int]:
    """The room's LoS and single-bounce paths (hand computed), noisy, and one clutter path per
    step; returns the true order per measurement row (-1 clutter)."""
    (folder / "truth").mkdir(parents=True)
    track = np.column_stack([np.linspace(1.5, 4.5, STEPS), 2.0 + 0.5 * np.sin(np.arange(STEPS))])
    kinds = ["toa", "aoa", "aod"] if with_toa else ["aoa", "aod"]
    scene = {
        "format": "fgslam-bench/1",
        "dimension": 2,
        "name": "hand-room",
        "steps": STEPS,
        "step_period_s": 1.0,
        "anchors": [{"id": 0, "position": ANCHOR.tolist(), "yaw_rad": ANCHOR_YAW}],
        "measurements": {
            "kinds": kinds,
            "toa_std_s": TOA_STD_S,
            "aoa_std_rad": ANGLE_STD_RAD,
            "aod_std_rad": ANGLE_STD_RAD,
        },
        "receiver": {"orientation": "known"},
        "initial_position": track[0].tolist(),
        "initial_position_std_m": 0.0,
    }
    (folder / "scene.json").write_text(json.dumps(scene))
    cols = ["step", "anchor", *(["toa_s"] if with_toa else []), "aoa_az_rad", "aod_az_rad"]
    rows, orders = [",".join(cols)], []
    for k, p in enumerate(track):
        for faces in [(), (0,), (1,), (2,), (3,)]:
            image = _mirror(ANCHOR, faces[0]) if faces else ANCHOR
            first = ANCHOR + (_mirror(p, faces[0]) - ANCHOR) if faces else p  # along the AoD
            toa = np.linalg.norm(image - p) / SPEED_OF_LIGHT_M_S + rng.normal(0, TOA_STD_S)
            aoa = np.arctan2(*(image - p)[::-1]) + rng.normal(0, ANGLE_STD_RAD)
            aod = np.arctan2(*(first - ANCHOR)[::-1]) - ANCHOR_YAW + rng.normal(0, ANGLE_STD_RAD)
            rows.append(_row(k, toa, aoa, aod, with_toa))
            orders.append(len(faces))
        toa, aoa, aod = rng.uniform(10e-9, 40e-9), rng.uniform(-3, 3), rng.uniform(-3, 3)
        rows.append(_row(k, toa, aoa, aod, with_toa))
        orders.append(-1)
    (folder / "measurements.csv").write_text("\n".join(rows) + "\n")
    traj = ["step,x,y,yaw_rad"] + [
        f"{k},{float(p[0])!r},{float(p[1])!r},0.0" for k, p in enumerate(track)
    ]
    (folder / "truth" / "trajectory.csv").write_text("\n".join(traj) + "\n")
    planes = ["id,nx,ny,d"] + [f"{f},{n[0]},{n[1]},{d}" for f, (n, d) in ROOM.items()]
    (folder / "truth" / "planes.csv").write_text("\n".join(planes) + "\n")
    return orders


def _row(k: int, toa: float, aoa: float, aod: float, with_toa: bool) -> str:
    cells = [str(k), "0", *([repr(float(toa))] if with_toa else [])]
    return ",".join([*cells, repr(float(aoa)), repr(float(aod))])


def test_a_bench_folder_with_planes_only_runs_with_the_bound(tmp_path: Path) -> None:
    folder = tmp_path / "bench"
    orders = _write_bench(folder, np.random.default_rng(4))
    data, truth = read_data(folder), read_truth(folder)
    assert truth is not None and truth.labels is None and truth.virtual_anchors is None
    derived = complete_truth(data, truth)
    assert derived.labels_source == "derived" and derived.virtual_anchors_source == "derived"
    np.testing.assert_array_equal(derived.truth.labels.order, orders)
    report = run_slam(data, truth, RunConfig(plots=False))
    m = report.metrics
    assert m is not None and m["truth_labels"] == "derived"
    assert m["crlb_rmse_m"] is not None and m["crlb_rmse_m"] > 0
    assert m["association"] == "frontend" and m["plane_matching"] == "geometric"
    assert m["planes"], "the front end found walls"
    for p in m["planes"]:
        assert p["true_id"] in ROOM and p["normal_error_deg"] < 5.0
        assert abs(p["offset_error_m"]) < 0.2
    assert m["wall_precision"] == 1.0
    assert "path labels derived from the true planes" in report.table
    assert "online max error" in report.table and "mean" in report.table
    assert m["nees_verdict"] in ("consistent", "overconfident", "underconfident")


def test_a_bench_folder_without_any_usable_measurement_says_so(tmp_path: Path) -> None:
    folder = tmp_path / "bench"
    _write_bench(folder, np.random.default_rng(5), with_toa=False)
    scene = json.loads((folder / "scene.json").read_text())
    del scene["measurements"]["aoa_std_rad"], scene["measurements"]["aod_std_rad"]
    (folder / "scene.json").write_text(json.dumps(scene))
    data, truth = read_data(folder), read_truth(folder)
    derived = complete_truth(data, truth)
    assert derived.labels_source == "none" and derived.truth.labels is None
    assert any(n.startswith("no path can be labelled") for n in derived.notes)
    assert all("\n" not in n for n in derived.notes)


@pytest.mark.parametrize("with_toa", [True, False])
def test_bench_labels_from_angles_alone_or_with_toa(tmp_path: Path, with_toa: bool) -> None:
    folder = tmp_path / "bench"
    orders = _write_bench(folder, np.random.default_rng(6), with_toa=with_toa)
    labels, _ = derive_labels(read_data(folder), read_truth(folder))
    assert labels is not None
    agree = np.mean(labels.order == np.array(orders))
    assert agree >= (0.99 if with_toa else 0.9)


def test_a_bound_that_fails_on_derived_labels_is_a_note(tmp_path: Path, monkeypatch) -> None:
    import fgslam.run as run_module
    from fgslam.errors import FgslamError

    def singular(*args, **kwargs):
        raise FgslamError("the Fisher information is singular at the truth: \nIndeterminate. More")

    monkeypatch.setattr(run_module, "scenario_bound", singular)
    folder = tmp_path / "bench"
    _write_bench(folder, np.random.default_rng(7))
    report = run_slam(read_data(folder), read_truth(folder), RunConfig(plots=False))
    m = report.metrics
    assert m["crlb_rmse_m"] is None and m["ate_rmse_m"] < 0.1
    assert m["truth_notes"][-1] == (
        "no Cramér–Rao bound with the derived labels: the Fisher information is singular at "
        "the truth: Indeterminate"
    )


def test_the_derived_truth_keeps_the_images_some_path_came_from(tmp_path: Path) -> None:
    folder = tmp_path / "bench"
    _write_bench(folder, np.random.default_rng(8))
    derived = complete_truth(read_data(folder), read_truth(folder))
    vat = derived.truth.virtual_anchors
    got = {(int(vat.index[i] == 0), tuple(vat.faces[i, : vat.order[i]])) for i in range(len(vat))}
    assert got == {(1, ()), (0, (0,)), (0, (1,)), (0, (2,)), (0, (3,))}
