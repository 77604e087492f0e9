"""The Sionna RT bridge: conversions on a hand-made case (always), Sionna itself when installed."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fgslam.constants import SPEED_OF_LIGHT_M_S
from fgslam.errors import DataFormatError
from fgslam.io.sionna import SionnaArrays, from_sionna
from fgslam.types import DIFFUSE, Anchor, PlaneTable, Trajectory

C = SPEED_OF_LIGHT_M_S
TILT = math.atan(0.5)  # the floor bounce's depression angle: 1 m down over 2 m


def _hand_case() -> tuple[SionnaArrays, list[Anchor], Trajectory, PlaneTable]:
    """Anchor at (0, 0, 1) facing +y, receiver at (4, 0, 1) facing −x, the floor z = 0 (face 7,
    Sionna object 3). Slots: LoS, floor bounce, a diffuse path, an invalid slot."""
    anchor = Anchor(0, np.array([0.0, 0.0, 1.0]), np.array([math.pi / 2, 0.0, 0.0]))
    traj = Trajectory(np.array([0.0]), np.array([[4.0, 0.0, 1.0]]), np.array([[math.pi, 0.0, 0.0]]))
    planes = PlaneTable(np.array([7]), np.array([[0.0, 0.0, 1.0]]), np.array([0.0]))
    down = math.pi / 2 + TILT  # zenith angle of a ray going down at TILT
    shape = (1, 1, 4)
    arr = SionnaArrays(
        tau_s=np.array([4.0, math.sqrt(20.0), 5.0, 1.0]).reshape(shape) / C,
        theta_t_rad=np.array([math.pi / 2, down, 1.0, 0.0]).reshape(shape),
        phi_t_rad=np.array([0.0, 0.0, 0.3, 0.0]).reshape(shape),
        theta_r_rad=np.array([math.pi / 2, down, 1.0, 0.0]).reshape(shape),
        phi_r_rad=np.array([math.pi, math.pi, 0.3, 0.0]).reshape(shape),
        a=np.array([1e-4, 0.5e-4 + 0.5e-4j, 1e-6, 1.0]).reshape(shape),
        interactions=np.array([[0, 1, 2, 1], [0, 0, 0, 0]]).reshape(2, *shape),
        objects=np.array([[-1, 3, 3, 3], [-1, -1, -1, -1]]).reshape(2, *shape),
        vertices_m=np.zeros((2, *shape, 3)),
        valid=np.array([True, True, True, False]).reshape(shape),
    )
    arr.vertices_m[0, 0, 0, 1] = [2.0, 0.0, 0.0]
    return arr, [anchor], traj, planes


def test_conversion_by_hand() -> None:
    arr, anchors, traj, planes = _hand_case()
    data, truth = from_sionna(arr, anchors, traj, planes, {3: 7}, tx_power_dbm=30.0)
    p = data.paths
    assert p.snapshot.tolist() == [0, 0, 0]  # the invalid slot is gone
    np.testing.assert_allclose(p.toa_s[:2], [4.0 / C, math.sqrt(20.0) / C], rtol=1e-12)
    # AoD in the anchor's frame (yaw 90°): world +x is the anchor's −y.
    np.testing.assert_allclose(p.aod_az_rad[:2], [-math.pi / 2, -math.pi / 2], atol=1e-12)
    # Elevation = π/2 − zenith: the floor bounce leaves and arrives from below.
    np.testing.assert_allclose(p.aod_el_rad[:2], [0.0, -TILT], atol=1e-12)
    # AoA in the receiver's frame (yaw 180°): towards world −x is straight ahead.
    np.testing.assert_allclose(np.cos(p.aoa_az_rad[:2]), [1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(p.aoa_el_rad[:2], [0.0, -TILT], atol=1e-12)
    np.testing.assert_allclose(p.power_dbm[:2], [-50.0, 30.0 - 80.0 - 10 * math.log10(2)])
    lab = truth.labels
    assert lab.order.tolist() == [0, 1, DIFFUSE]
    assert lab.faces[1].tolist() == [7, -1] and lab.faces[2].tolist() == [-1, -1]
    np.testing.assert_allclose(lab.virtual_anchor_m[1], [0.0, 0.0, -1.0])
    np.testing.assert_allclose(lab.por_m[1, 0], [2.0, 0.0, 0.0])
    assert np.isnan(lab.virtual_anchor_m[2]).all()
    vat = truth.virtual_anchors
    assert vat.order.tolist() == [0, 1] and vat.faces.tolist() == [[-1, -1], [7, -1]]
    np.testing.assert_allclose(vat.position_m, [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])


def test_virtual_anchor_without_planes_from_the_arrival_ray() -> None:
    arr, anchors, traj, _ = _hand_case()
    _, truth = from_sionna(arr, anchors, traj, None, {3: 7})
    np.testing.assert_allclose(truth.labels.virtual_anchor_m[1], [0.0, 0.0, -1.0], atol=1e-12)


def test_an_object_without_a_face_id_is_named() -> None:
    arr, anchors, traj, planes = _hand_case()
    with pytest.raises(DataFormatError, match="object_faces: no face id for Sionna object 3"):
        from_sionna(arr, anchors, traj, planes, {4: 7})


def test_arrays_from_a_paths_object_sum_the_antenna_pairs() -> None:
    arr, anchors, traj, planes = _hand_case()
    a = np.repeat(arr.a[:, None, :, None, :], 2, axis=1)  # [R, 2 rx antennas, T, 1, N]
    paths = SimpleNamespace(
        tau=arr.tau_s,
        theta_t=arr.theta_t_rad,
        phi_t=arr.phi_t_rad,
        theta_r=arr.theta_r_rad,
        phi_r=arr.phi_r_rad,
        a=(a.real, a.imag),
        interactions=arr.interactions,
        objects=arr.objects,
        vertices=arr.vertices_m,
        valid=arr.valid,
    )
    data, _ = from_sionna(paths, anchors, traj, planes, {3: 7})
    np.testing.assert_allclose(data.paths.power_dbm[0], -80.0 + 10 * math.log10(2))


def test_without_sionna_simulate_says_what_to_install(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from fgslam.cli.main import EXIT_USAGE, main

    monkeypatch.setitem(sys.modules, "mitsuba", None)  # import mitsuba raises ImportError
    out = tmp_path / "data"
    assert main(["simulate", "indoor-3d", "--out", str(out), "--engine", "sionna"]) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "fgslam[sionna]" in err and "libllvm19" in err and "DRJIT_LIBLLVM_PATH" in err
    assert not out.exists()


# -- With Sionna RT installed (the extra fgslam[sionna] and LLVM >= 16) ----------------------------

#: indoor-3d at a few snapshots: the shipped 3D room with box and pillar obstacles.
FEW = ["trajectory.rate_hz=0.5"]
#: A path whose point of reflection lies this close to a face's edge may be found by one tracer
#: and not the other (Sionna traces in float32): the path sets are compared away from edges.
EDGE_M = 0.01


def _sionna_or_skip() -> None:
    from fgslam.io.sionna_engine import SionnaUnavailableError, import_sionna

    try:
        import_sionna()
    except SionnaUnavailableError as exc:
        pytest.skip(f"Sionna RT not usable here: {exc}")


@pytest.fixture(scope="module")
def traced():
    _sionna_or_skip()
    from fgslam.io.sionna_engine import match_paths, sionna_tracer
    from fgslam.scenario.load import load_scenario
    from fgslam.sim.channel import image_method

    sc = load_scenario("indoor-3d", FEW)
    geo_s, clean_s = sionna_tracer(sc)
    geo_i, clean_i = image_method(sc)
    return sc, (geo_i, clean_i), (geo_s, clean_s), match_paths(geo_i, geo_s)


def test_a_slant_polarization_is_refused_by_the_sionna_engine_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from fgslam.cli.main import EXIT_USAGE, main

    out = tmp_path / "data"
    args = ["simulate", "indoor-3d", "--out", str(out), "--engine", "sionna"]
    assert main([*args, "--set", "radio.rx_polarization=[1, 1]"]) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "radio.rx_polarization = [" in err and '"V" or "H"' in err
    assert not out.exists()


def test_horizontal_antennas_agree_with_sionna_on_power_too() -> None:
    """H on both sides: walls reflect TM and floor and ceiling TE, the opposite of V."""
    _sionna_or_skip()
    from fgslam.io.sionna_engine import match_paths, sionna_tracer
    from fgslam.scenario.load import load_scenario
    from fgslam.sim.channel import image_method

    sc = load_scenario("indoor-3d", ["trajectory.rate_hz=0.25", 'radio.polarization="H"'])
    geo_s, clean_s = sionna_tracer(sc)
    geo_i, clean_i = image_method(sc)
    rows_i, rows_s, _, _ = match_paths(geo_i, geo_s)
    for order in (0, 1, 2):
        sel = geo_i.order[rows_i] == order
        assert sel.sum() > 5
        diff = clean_i.power_dbm[rows_i][sel] - clean_s.power_dbm[rows_s][sel]
        assert abs(float(np.median(diff))) < 1.0, order


def _edge_distance_m(sc, face_id: int, point_m: np.ndarray) -> float:
    v = sc.scene.faces.face(face_id).vertices_m
    a, b = v, np.roll(v, -1, axis=0)
    t = np.clip(
        np.einsum("ij,ij->i", point_m - a, b - a) / np.einsum("ij,ij->i", b - a, b - a), 0, 1
    )
    return float(np.min(np.linalg.norm(point_m - (a + t[:, None] * (b - a)), axis=1)))


def test_sionna_and_image_method_find_the_same_paths(traced) -> None:
    sc, (geo_i, _), (geo_s, _), (rows_i, _, only_i, only_s) = traced
    assert rows_i.size > 100
    for geo, only in ((geo_i, only_i), (geo_s, only_s)):
        for r in only:  # a path one tracer alone finds must graze an edge
            d = min(
                _edge_distance_m(sc, int(geo.faces[r, j]), geo.por_m[r, j])
                for j in range(int(geo.order[r]))
            )
            assert d < EDGE_M, (geo.snapshot[r], geo.faces[r])


def test_sionna_and_image_method_agree_on_delays_and_angles(traced) -> None:
    _, (_, clean_i), (_, clean_s), (rows_i, rows_s, _, _) = traced
    assert np.max(np.abs(clean_i.toa_s[rows_i] - clean_s.toa_s[rows_s])) < 1e-12
    for name in ("aoa_az_rad", "aoa_el_rad", "aod_az_rad", "aod_el_rad"):
        diff = getattr(clean_i, name)[rows_i] - getattr(clean_s, name)[rows_s]
        assert np.degrees(np.max(np.abs(np.angle(np.exp(1j * diff))))) < 0.01, name


@pytest.mark.parametrize("order", [0, 1, 2])
def test_sionna_and_image_method_agree_on_power(traced, order: int) -> None:
    _, (geo_i, clean_i), (_, clean_s), (rows_i, rows_s, _, _) = traced
    sel = geo_i.order[rows_i] == order
    diff = clean_i.power_dbm[rows_i][sel] - clean_s.power_dbm[rows_s][sel]
    assert abs(float(np.median(diff))) < 1.0


def test_floor_and_ceiling_bounces_agree_with_sionna_on_power_not_only_walls(traced) -> None:
    """One polarization for every face met the per-order median on walls' majority alone: TE
    missed floor and ceiling by 7-10 dB. The polarimetric model splits TE/TM at every bounce."""
    sc, (geo_i, clean_i), (_, clean_s), (rows_i, rows_s, _, _) = traced
    horizontal = {f.id for f in sc.scene.faces.faces if abs(f.normal[2]) > 0.99}
    faces = geo_i.faces[rows_i]
    touches = np.array([any(int(f) in horizontal for f in row if f >= 0) for row in faces])
    sel = touches & (geo_i.order[rows_i] >= 1)
    assert sel.sum() > 50
    diff = clean_i.power_dbm[rows_i][sel] - clean_s.power_dbm[rows_s][sel]
    assert abs(float(np.median(diff))) < 1.0


def test_a_sionna_trace_runs_end_to_end_and_maps_the_planes(tmp_path: Path) -> None:
    _sionna_or_skip()
    from fgslam.cli.main import EXIT_OK, main

    # At the scenario's own noise: 0.28° and 0.9 cm (the image method's trace of the same room,
    # same noise: 0.45° and 1.7 cm).
    sets = [x for kv in FEW for x in ("--set", kv)]
    data = tmp_path / "data"
    assert main(["simulate", "indoor-3d", "--out", str(data), "--engine", "sionna", *sets]) == 0
    out = tmp_path / "run"
    assert main(["run", str(data), "--out", str(out), "--no-plots", "--quiet"]) == EXIT_OK
    metrics = json.loads((out / "metrics.json").read_text())
    assert len(metrics["planes"]) >= 4
    for p in metrics["planes"]:
        assert p["normal_error_deg"] < 0.5 and abs(p["offset_error_m"]) < 0.02, p
